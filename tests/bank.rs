//! The gesture bank: confidence V, learning from one or two examples, decisions, and its
//! file format.

use gestured::core::bank::{best_index, confidence, Bank, BankError, Decision, DecisionConfig, Example, Origin};
use gestured::core::config::Preset;
use gestured::core::hmm::Observations;

fn bank() -> Bank {
    let config = Preset::PaperB.config();
    Bank::new(config.model, DecisionConfig::default(), &[16], &[]).unwrap()
}

fn example(symbols: &[u16]) -> Example {
    Example::new(Observations::single(symbols.to_vec()), None, Origin::Named, 1)
}

/// Three distinct "gestures" as symbol patterns, and a noisy performance of each.
const UP: [u16; 10] = [0, 0, 1, 1, 2, 2, 3, 3, 4, 4];
const DOWN: [u16; 10] = [9, 9, 8, 8, 7, 7, 6, 6, 5, 5];
const FLAT: [u16; 10] = [12, 12, 12, 13, 13, 13, 12, 12, 13, 13];

#[test]
fn confidence_matches_hand_values() {
    let ln = |p: f64| p.ln();
    // P = (0.5, 0.25, 0.25): V for gesture 0 is log10(0.5 / 0.5) = 0.
    let l = [ln(0.5), ln(0.25), ln(0.25)];
    assert!(confidence(&l, 0).abs() < 1e-12);
    // For gesture 1: log10(0.75 / 0.25) = log10 3.
    assert!((confidence(&l, 1) - 3f64.log10()).abs() < 1e-12);
    // Extreme log-likelihoods stay finite in the log domain.
    let l = [-5000.0, -5000.0 - 10.0 * std::f64::consts::LN_10];
    assert!((confidence(&l, 0) + 10.0).abs() < 1e-9);
    assert_eq!(confidence(&[-3.0], 0), f64::NEG_INFINITY);
}

#[test]
fn the_best_index_is_the_highest_score_and_the_first_of_equals() {
    assert_eq!(best_index(&[1.0, 3.0, 3.0, 2.0]), Some(1));
    assert_eq!(best_index(&[f64::NEG_INFINITY, -7.0]), Some(1));
    assert_eq!(best_index(&[f64::NEG_INFINITY; 3]), Some(0));
    assert_eq!(best_index(&[]), None);
}

#[test]
fn learns_from_one_example_and_recognises_the_next_performance() {
    let mut b = bank();
    assert_eq!(
        b.classify(&Observations::single(UP.to_vec())).decision,
        Decision::Unknown
    );
    let learned = b.learn("up", example(&UP)).unwrap();
    assert!(learned.created && learned.examples == 1);
    b.learn("down", example(&DOWN)).unwrap();
    b.learn("flat", example(&FLAT)).unwrap();
    let again = Observations::single(vec![0, 1, 1, 1, 2, 3, 3, 4, 4, 4]);
    let c = b.classify(&again);
    assert_eq!(b.gestures()[c.best().unwrap()].name, "up");
    assert_eq!(c.decision, Decision::Certain, "V = {}", c.v);
    assert!(c.v < -2.0);
    // A second example updates the model in place.
    let learned = b.learn("up", example(&[0, 0, 0, 1, 2, 2, 3, 4, 4, 4])).unwrap();
    assert!(!learned.created && learned.examples == 2);
    assert_eq!(b.len(), 3);
}

#[test]
fn something_new_is_unknown_and_a_blend_is_ambiguous() {
    let mut b = bank();
    b.learn("up", example(&UP)).unwrap();
    b.learn("down", example(&DOWN)).unwrap();
    let never_seen = Observations::single(vec![15, 14, 15, 14, 15, 14, 15, 14, 15, 14]);
    assert_eq!(b.classify(&never_seen).decision, Decision::Unknown);
    // Two gestures taught with the same performance cannot be told apart: V = 0.
    let decision = DecisionConfig {
        certain_v: -1.0,
        unknown_margin: 100.0,
        ..DecisionConfig::default()
    };
    let mut strict = Bank::new(Preset::PaperB.config().model, decision, &[16], &[]).unwrap();
    strict.learn("a", example(&UP)).unwrap();
    strict.learn("b", example(&UP)).unwrap();
    strict.learn("c", example(&DOWN)).unwrap();
    let c = strict.classify(&Observations::single(UP.to_vec()));
    assert_eq!(c.decision, Decision::Ambiguous, "V = {}", c.v);
    assert!(c.v.abs() < 1e-6);
}

#[test]
fn names_are_checked() {
    let mut b = bank();
    for bad in ["", "has space", "x".repeat(65).as_str(), "ünï"] {
        assert!(
            matches!(b.learn(bad, example(&UP)), Err(BankError::BadName(_))),
            "{bad:?}"
        );
    }
    b.learn("halt", example(&UP)).unwrap();
    b.learn("go", example(&DOWN)).unwrap();
    assert!(matches!(b.rename("halt", "go"), Err(BankError::Exists(_))));
    b.rename("halt", "stop").unwrap();
    assert!(b.get("stop").is_some() && b.get("halt").is_none());
    assert!(matches!(b.delete("halt"), Err(BankError::NotFound(_))));
    b.delete("stop").unwrap();
    assert_eq!(b.len(), 1);
}

#[test]
fn examples_outside_the_alphabet_are_refused() {
    let mut b = bank();
    assert!(matches!(b.learn("x", example(&[3, 99])), Err(BankError::BadExample(_))));
    assert!(matches!(b.learn("x", example(&[])), Err(BankError::BadExample(_))));
}

#[test]
fn bank_round_trips_and_rejects_corrupt_files() {
    let mut b = bank();
    b.learn("up", example(&UP)).unwrap();
    b.learn("down", example(&DOWN)).unwrap();
    let json = serde_json::to_string(&b).unwrap();
    let back: Bank = serde_json::from_str(&json).unwrap();
    assert_eq!(back.gestures(), b.gestures());
    let corrupt = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
        f(&mut v);
        serde_json::from_value::<Bank>(v).unwrap_err().to_string()
    };
    assert!(corrupt(&|v| v["version"] = 2.into()).contains("version 2"));
    assert!(corrupt(&|v| v["format"] = "other".into()).contains("format"));
    assert!(corrupt(&|v| v["gestures"][1]["name"] = "up".into()).contains("twice"));
    assert!(corrupt(&|v| v["gestures"][0]["hmm"]["a"][0][0] = 2.0.into()).contains("A"));
    assert!(corrupt(&|v| v["alphabet"] = serde_json::json!([8])).contains("alphabet"));
    assert!(corrupt(&|v| v["gestures"][0]["examples"] = serde_json::json!([])).contains("no examples"));
    // An example whose symbols do not split into its streams is refused as it is read,
    // before anything takes its length (a division by its stream count).
    let symbols = |v: &mut serde_json::Value, o: serde_json::Value| v["gestures"][0]["examples"][0]["symbols"] = o;
    assert!(corrupt(&|v| symbols(v, serde_json::json!({"streams": 0, "symbols": []}))).contains("do not split"));
    assert!(corrupt(&|v| symbols(v, serde_json::json!({"streams": 2, "symbols": [1, 2, 3]}))).contains("do not split"));
    assert!(serde_json::from_str::<Bank>("{\"format\":").is_err());
    assert!(serde_json::from_str::<Bank>("[]").is_err());
}

#[test]
fn batch_retraining_keeps_only_a_better_model() {
    use rand::SeedableRng;
    let mut b = bank();
    b.learn("up", example(&UP)).unwrap();
    b.learn("up", example(&[0, 1, 1, 2, 2, 2, 3, 4, 4, 4])).unwrap();
    let examples: Vec<Observations> = b.gestures()[0].examples.iter().map(|e| e.symbols.clone()).collect();
    let obs: Vec<&Observations> = examples.iter().collect();
    let before = b.gestures()[0].hmm.total_log_likelihood(&obs);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let kept = b.retrain_batch(0, &mut rng).unwrap();
    let after = b.gestures()[0].hmm.total_log_likelihood(&obs);
    assert!(after >= before);
    assert_eq!(kept, after > before);
}

#[test]
fn the_default_bank_judges_the_fit_by_its_joint_codebooks_and_ranks_the_joint_slope_twice() {
    use gestured::core::encoder::Encoder;
    use gestured::core::recording::Recording;
    use gestured::core::vq::LbgOptions;
    // The default's one-channel codebooks do not judge the fit; its joint ones do.
    let wave = |phase: f64| {
        let t: Vec<f64> = (0..60).map(|i| i as f64 * 20.0).collect();
        let v = (0..60)
            .flat_map(|i| {
                let x = i as f64 / 10.0 + phase;
                [x.sin() * 30.0, x.cos() * 20.0, (2.0 * x).sin() * 10.0]
            })
            .collect();
        Recording::new(3, t, v).unwrap()
    };
    let train: Vec<Recording> = (0..8).map(|i| wave(i as f64 * 0.8)).collect();
    let refs: Vec<&Recording> = train.iter().collect();
    let config = Preset::Default.config();
    let (encoder, _) = Encoder::fit(&config.preprocess, &refs, &LbgOptions::default(), |_, _| {}).unwrap();
    // 3 mean + 3 slope one-channel streams, then the joint slope and mean.
    assert_eq!(encoder.streams().len(), 8);
    assert_eq!(encoder.fit_streams(), [6, 7]);
    let mut b = Bank::for_encoder(config.model, config.decision, &encoder).unwrap();
    let encoder = std::sync::Arc::new(encoder);
    let o = encoder.encode(&train[0]);
    b.learn("a", Example::new(o.clone(), None, Origin::Named, 1)).unwrap();
    let g = &b.gestures()[0];
    // The gap is measured on the joint streams' marginal model, and its own example fits
    // with no gap at all.
    assert!(g.fit_gap(&o, b.fit_streams()).abs() < 1e-9);
    let marginal = g.hmm.marginal(&[6, 7]).log_likelihood(&o.select(&[6, 7]));
    assert!((g.self_score - marginal / o.len() as f64).abs() < 1e-9);
    // The bank file keeps the streams, and refuses ones its alphabet does not have.
    let json = serde_json::to_value(&b).unwrap();
    assert_eq!(json["fit_streams"], serde_json::json!([6, 7]));
    let back: Bank = serde_json::from_value(json.clone()).unwrap();
    assert_eq!(back.fit_streams(), b.fit_streams());
    // Its models keep the default's pace band through the file, and so does the marginal
    // model the unknown decision uses; a file from before the band loads as free models.
    let pace = g.hmm.topology().pace;
    assert!(pace.is_some() && pace == Preset::Default.config().model.pace);
    assert_eq!(g.hmm.marginal(&[6, 7]).topology().pace, pace);
    assert_eq!(back.gestures()[0].hmm.topology().pace, pace);
    let mut old = json.clone();
    old["gestures"][0]["hmm"]["topology"]
        .as_object_mut()
        .unwrap()
        .remove("pace");
    let old: Bank = serde_json::from_value(old).unwrap();
    assert_eq!(old.gestures()[0].hmm.topology().pace, None);
    for bad in [serde_json::json!([6, 8]), serde_json::json!([7, 6])] {
        let mut v = json.clone();
        v["fit_streams"] = bad;
        assert!(serde_json::from_value::<Bank>(v)
            .unwrap_err()
            .to_string()
            .contains("fit streams"));
    }

    // The joint slope stream counts twice in ranking, and only there.
    assert_eq!(json["rank_weights"], serde_json::json!([1, 1, 1, 1, 1, 1, 2, 1]));
    assert_eq!(back.rank_weights(), b.rank_weights());
    let ranked = b.classify(&o).candidates[0].log_likelihood;
    assert_eq!(ranked, g.hmm.log_likelihood_weighted(&o, &[6]));
    assert!(ranked < g.hmm.log_likelihood(&o), "probabilities below 1 counted again");
    for bad in [
        serde_json::json!([1, 1, 1, 1, 1, 1, 2]),
        serde_json::json!([1, 1, 1, 1, 1, 1, 0, 1]),
        serde_json::json!([1, 1, 1, 1, 1, 1, 9, 1]),
    ] {
        let mut v = json.clone();
        v["rank_weights"] = bad;
        assert!(serde_json::from_value::<Bank>(v)
            .unwrap_err()
            .to_string()
            .contains("rank weights"));
    }
    let mut plain = json.clone();
    plain.as_object_mut().unwrap().remove("rank_weights");
    let plain: Bank = serde_json::from_value(plain).unwrap();
    assert_eq!(
        plain.classify(&o).candidates[0].log_likelihood,
        g.hmm.log_likelihood(&o),
        "older banks rank as they did"
    );
}

#[test]
fn actions_are_one_line_to_a_host_and_port() {
    use gestured::core::bank::Action;
    let action = |command: &str, target: Option<&str>| Action {
        command: command.into(),
        target: target.map(String::from),
    };
    for target in [None, Some("10.0.0.5:9000"), Some("[::1]:9000"), Some("robot.local:7")] {
        assert_eq!(action("STOP arm1", target).check(), Ok(()), "{target:?}");
    }
    for target in ["nonsense", ":9000", "robot:0", "robot:99999", "ro bot:1", "robot:"] {
        assert!(action("GO", Some(target)).check().is_err(), "{target}");
    }
    for command in ["", "  ", "GO\nSTOP", "GO\r"] {
        assert!(action(command, None).check().is_err(), "{command:?}");
    }
}
