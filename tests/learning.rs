//! A bank that keeps learning: examples added from certain recognitions, the bound on
//! examples per gesture, the drift safeguard, the admission gate, and revising a gesture's
//! examples.

use gestured::core::bank::{Bank, DecisionConfig, Example, LearningConfig, Origin, Revision};
use gestured::core::config::Preset;
use gestured::core::hmm::Observations;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn bank(learning: LearningConfig) -> Bank {
    let mut b = Bank::new(Preset::PaperB.config().model, DecisionConfig::default(), &[16], &[]).unwrap();
    b.set_learning(learning);
    b
}

fn example(symbols: &[u16], origin: Origin) -> Example {
    Example::new(Observations::single(symbols.to_vec()), None, origin, 0)
}

const UP: [u16; 10] = [0, 0, 1, 1, 2, 2, 3, 3, 4, 4];
const DOWN: [u16; 10] = [9, 9, 8, 8, 7, 7, 6, 6, 5, 5];

/// `base` with each symbol moved by one, now and then, and a symbol repeated or skipped.
fn noisy(base: &[u16], rng: &mut ChaCha8Rng) -> Vec<u16> {
    let mut out = Vec::new();
    for &s in base {
        match rng.gen_range(0..10) {
            0 => {}
            1 => out.extend([s, s]),
            2 => out.push((s + 1).min(15)),
            _ => out.push(s),
        }
    }
    if out.is_empty() {
        out.push(base[0]);
    }
    out
}

fn ids(b: &Bank, name: &str) -> Vec<u64> {
    b.get(name).unwrap().examples.iter().map(|e| e.id).collect()
}

#[test]
fn examples_get_unique_increasing_ids_and_keep_their_origin() {
    let mut b = bank(LearningConfig::default());
    b.learn("up", example(&UP, Origin::Named)).unwrap();
    b.learn("down", example(&DOWN, Origin::Named)).unwrap();
    b.learn("up", example(&UP, Origin::Auto)).unwrap();
    b.learn("up", example(&UP, Origin::Confirmed)).unwrap();
    assert_eq!(ids(&b, "up"), [1, 3, 4]);
    assert_eq!(ids(&b, "down"), [2]);
    let origins: Vec<Origin> = b.get("up").unwrap().examples.iter().map(|e| e.origin).collect();
    assert_eq!(origins, [Origin::Named, Origin::Auto, Origin::Confirmed]);
    // A bank file written before examples had ids gets them on load, in order.
    let mut v = serde_json::to_value(&b).unwrap();
    v.as_object_mut().unwrap().remove("next_id");
    for g in v["gestures"].as_array_mut().unwrap() {
        for e in g["examples"].as_array_mut().unwrap() {
            e.as_object_mut().unwrap().remove("id");
        }
    }
    let old: Bank = serde_json::from_value(v).unwrap();
    assert_eq!(ids(&old, "up"), [1, 2, 3]);
    assert_eq!(ids(&old, "down"), [4]);
    let mut old = old;
    old.learn("down", example(&DOWN, Origin::Auto)).unwrap();
    assert_eq!(ids(&old, "down"), [4, 5]);
}

#[test]
fn the_bound_holds_and_drops_the_oldest_auto_added_example_first() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut b = bank(LearningConfig {
        max_examples: 5,
        drift_margin: None,
        admit_margin: None,
        ..LearningConfig::default()
    });
    b.learn("up", example(&UP, Origin::Named)).unwrap();
    b.learn("up", example(&noisy(&UP, &mut rng), Origin::Confirmed))
        .unwrap();
    for _ in 0..3 {
        b.learn("up", example(&noisy(&UP, &mut rng), Origin::Auto)).unwrap();
    }
    assert_eq!(ids(&b, "up"), [1, 2, 3, 4, 5]);
    // Full: an auto-added example pushes out the oldest auto-added one, not a user's.
    let learned = b.learn("up", example(&noisy(&UP, &mut rng), Origin::Auto)).unwrap();
    assert_eq!(learned.removed, [3]);
    assert_eq!(ids(&b, "up"), [1, 2, 4, 5, 6]);
    for _ in 0..20 {
        b.learn("up", example(&noisy(&UP, &mut rng), Origin::Auto)).unwrap();
        assert_eq!(b.get("up").unwrap().examples.len(), 5);
    }
    assert_eq!(
        ids(&b, "up")[..2],
        [1, 2],
        "user-given examples stay while auto ones can go"
    );
    // Only user-given examples: the oldest after the naming one goes.
    for _ in 0..5 {
        b.learn("up", example(&noisy(&UP, &mut rng), Origin::Confirmed))
            .unwrap();
    }
    let g = b.get("up").unwrap();
    assert_eq!(g.examples.len(), 5);
    assert_eq!(g.examples[0].id, 1, "the example that named the gesture is kept");
    assert!(g.examples.iter().all(|e| e.origin.is_user()));
}

#[test]
fn the_drift_safeguard_fires_on_wrong_examples_and_not_on_right_ones() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    // The drift safeguard alone: the admission gate would refuse the wrong examples
    // before they could make the model drift.
    let learning = LearningConfig {
        max_examples: 100,
        readmit_margin: None,
        admit_margin: None,
        ..LearningConfig::default()
    };
    // Clean: many right recognitions added automatically never trip it.
    let mut clean = bank(learning);
    clean.learn("up", example(&UP, Origin::Named)).unwrap();
    clean
        .learn("up", example(&noisy(&UP, &mut rng), Origin::Confirmed))
        .unwrap();
    clean.learn("down", example(&DOWN, Origin::Named)).unwrap();
    for _ in 0..30 {
        let learned = clean.learn("up", example(&noisy(&UP, &mut rng), Origin::Auto)).unwrap();
        assert_eq!(learned.drift, None);
    }
    assert_eq!(clean.get("up").unwrap().examples.len(), 32);
    // Constructed: "down" performances wrongly taken for "up" pull its model away from the
    // user's own examples; the safeguard drops them and retrains from the user's.
    let mut drifting = clean.clone();
    let mut fired = None;
    for i in 0..100 {
        let learned = drifting
            .learn("up", example(&noisy(&DOWN, &mut rng), Origin::Auto))
            .unwrap();
        if let Some(d) = learned.drift {
            fired = Some((i, d, learned.removed.len()));
            break;
        }
    }
    let (after, drift, removed) = fired.expect("the safeguard fired");
    assert!(drift.reference - drift.fit > learning.drift_margin.unwrap());
    assert_eq!(
        drift.dropped,
        30 + after + 1,
        "every auto-added example, the new one included"
    );
    assert_eq!(removed, 30 + after);
    let g = drifting.get("up").unwrap();
    assert!(g.examples.iter().all(|e| e.origin.is_user()));
    assert_eq!(g.examples.len(), 2);
    // Re-admission keeps the auto-added examples that fit the user's own and drops the
    // wrong ones.
    let mut readmitting = clean.clone();
    readmitting.set_learning(LearningConfig {
        readmit_margin: Some(1.0),
        ..learning
    });
    let mut fired = false;
    for _ in 0..100 {
        if readmitting
            .learn("up", example(&noisy(&DOWN, &mut rng), Origin::Auto))
            .unwrap()
            .drift
            .is_some()
        {
            fired = true;
            break;
        }
    }
    assert!(fired);
    let kept = &readmitting.get("up").unwrap().examples;
    let autos: Vec<&Example> = kept.iter().filter(|e| e.origin == Origin::Auto).collect();
    assert!(autos.len() >= 25, "most of the 30 right ones stay: {}", autos.len());
    assert!(
        autos.iter().all(|e| e.symbols.as_slice()[0] < 5),
        "no performance of down stays in up"
    );
    // Without the safeguard the same examples are all kept.
    let mut unguarded = clean.clone();
    unguarded.set_learning(LearningConfig {
        drift_margin: None,
        ..learning
    });
    for _ in 0..=after {
        assert_eq!(unguarded.learn("up", example(&DOWN, Origin::Auto)).unwrap().drift, None);
    }
}

#[test]
fn the_admission_gate_refuses_auto_examples_unlike_the_users_and_changes_nothing() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let gated = bank(LearningConfig {
        max_examples: 100,
        drift_margin: None,
        ..LearningConfig::default()
    });
    let mut b = gated.clone();
    b.learn("up", example(&UP, Origin::Named)).unwrap();
    b.learn("up", example(&noisy(&UP, &mut rng), Origin::Confirmed))
        .unwrap();
    b.learn("down", example(&DOWN, Origin::Named)).unwrap();
    // Performances of up taken for up: most are admitted.
    let mut admitted = 0;
    for _ in 0..30 {
        let learned = b.learn("up", example(&noisy(&UP, &mut rng), Origin::Auto)).unwrap();
        admitted += usize::from(learned.refused.is_none());
    }
    assert!(admitted >= 25, "{admitted} of 30 right examples admitted");
    assert_eq!(b.get("up").unwrap().examples.len(), 2 + admitted);
    // Performances of down taken for up: every one refused, and the gesture is left
    // exactly as it was.
    let before = b.clone();
    for _ in 0..20 {
        let learned = b.learn("up", example(&noisy(&DOWN, &mut rng), Origin::Auto)).unwrap();
        let refusal = learned.refused.expect("refused");
        assert!(refusal.fit < refusal.floor);
        assert_eq!((learned.examples, learned.removed.len()), (2 + admitted, 0));
    }
    assert_eq!(b, before);
    // The gate judges only what the bank adds itself: a user's word is taken.
    let learned = b.learn("up", example(&DOWN, Origin::Corrected)).unwrap();
    assert_eq!(learned.refused, None);
    assert_eq!(b.get("up").unwrap().examples.len(), 3 + admitted);
    // Without the gate the same wrong examples go in.
    let mut open = before.clone();
    open.set_learning(LearningConfig {
        admit_margin: None,
        ..*gated.learning()
    });
    assert_eq!(open.learn("up", example(&DOWN, Origin::Auto)).unwrap().refused, None);
    assert_eq!(open.get("up").unwrap().examples.len(), 3 + admitted);
}

#[test]
fn a_revision_restores_examples_and_model_exactly() {
    let mut b = bank(LearningConfig::default());
    b.learn("up", example(&UP, Origin::Named)).unwrap();
    b.learn("up", example(&[0, 1, 1, 2, 3, 3, 4, 4], Origin::Confirmed))
        .unwrap();
    let before = b.get("up").unwrap().clone();
    let learned = b.learn("up", example(&[0, 0, 1, 2, 2, 3, 4], Origin::Auto)).unwrap();
    let added = *ids(&b, "up").last().unwrap();
    assert_ne!(b.get("up").unwrap().hmm, before.hmm);
    b.apply_revision(
        "up",
        Revision {
            remove: vec![added],
            add: before
                .examples
                .iter()
                .filter(|e| learned.removed.contains(&e.id))
                .cloned()
                .collect(),
            hmm: before.hmm.clone(),
            reference: before.reference,
        },
    )
    .unwrap();
    assert_eq!(b.get("up").unwrap(), &before);
    // Removing one example retrains from the rest; removing the last one is refused.
    let r = b.prepare_removal("up", 2).unwrap();
    b.apply_revision("up", r).unwrap();
    assert_eq!(ids(&b, "up"), [1]);
    assert!(b.prepare_removal("up", 1).is_err());
    assert!(b.prepare_removal("up", 99).is_err());
}

#[test]
fn switches_for_learning_from_recognitions() {
    let mut b = bank(LearningConfig::default());
    b.learn("up", example(&UP, Origin::Named)).unwrap();
    b.learn("down", example(&DOWN, Origin::Named)).unwrap();
    assert!(b.learns_from_recognition(0));
    b.set_auto_learn(Some("up"), false).unwrap();
    assert!(!b.learns_from_recognition(0) && b.learns_from_recognition(1));
    b.set_auto_learn(None, false).unwrap();
    assert!(!b.learns_from_recognition(1));
    assert!(b.set_auto_learn(Some("nope"), true).is_err());
    let back: Bank = serde_json::from_str(&serde_json::to_string(&b).unwrap()).unwrap();
    assert!(!back.auto_learn() && !back.gestures()[0].auto_learn && back.gestures()[1].auto_learn);
}
