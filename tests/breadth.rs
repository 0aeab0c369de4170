//! The breadth penalty: each gesture's excess breadth against a brute-force count after
//! every kind of change to the bank, its effect on ranking and V, and its absence when off.

use gestured::core::bank::{confidence, Bank, DecisionConfig, Example, Origin, COHORT_MAX, COHORT_PER_GESTURE};
use gestured::core::config::Preset;
use gestured::core::hmm::Observations;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SYMBOLS: usize = 16;

fn bank(penalty: f64) -> Bank {
    let decision = DecisionConfig {
        breadth_penalty: penalty,
        ..DecisionConfig::default()
    };
    Bank::new(Preset::PaperB.config().model, decision, &[SYMBOLS], &[]).unwrap()
}

/// A take of gesture `class`: a ramp from its own start symbol, with some symbols off.
fn take(class: usize, rng: &mut ChaCha8Rng) -> Example {
    let len = rng.gen_range(6..14);
    let symbols = (0..len)
        .map(|t| {
            let s = if rng.gen_bool(0.2) {
                rng.gen_range(0..SYMBOLS)
            } else {
                (class * 3 + t / 2) % SYMBOLS
            };
            s as u16
        })
        .collect();
    Example::new(Observations::single(symbols), None, Origin::Named, 1)
}

/// The excess breadth of every gesture, counted from scratch as the penalty defines it.
fn brute_force(bank: &Bank) -> Vec<f64> {
    let gestures = bank.gestures();
    let mut cohort = Vec::new();
    for (i, g) in gestures.iter().enumerate() {
        // Newest first, so that a cut at COHORT_MAX keeps a gesture's newest.
        for e in g.examples.iter().rev().take(COHORT_PER_GESTURE) {
            cohort.push((i, e));
        }
    }
    cohort.truncate(COHORT_MAX);
    let breadth: Vec<Option<f64>> = gestures
        .iter()
        .enumerate()
        .map(|(i, g)| {
            let values: Vec<f64> = cohort
                .iter()
                .filter(|(owner, _)| *owner != i)
                .map(|(_, e)| g.hmm.log_likelihood(&e.symbols) / e.symbols.len() as f64)
                .filter(|v| v.is_finite())
                .collect();
            (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
        })
        .collect();
    let known: Vec<f64> = breadth.iter().flatten().copied().collect();
    let mean = known.iter().sum::<f64>() / known.len().max(1) as f64;
    breadth.iter().map(|b| b.map_or(0.0, |b| (b - mean).max(0.0))).collect()
}

fn assert_matches_brute_force(bank: &Bank, what: &str) {
    let want = brute_force(bank);
    for (i, w) in want.iter().enumerate() {
        let got = bank.excess_breadth(i);
        assert!(
            (got - w).abs() <= 1e-9 * (1.0 + w.abs()),
            "{what}: gesture {i}: {got} != {w}"
        );
    }
}

#[test]
fn the_cached_breadths_follow_every_change() {
    for seed in 0..6 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut b = bank(0.5);
        // Enough gestures, on some seeds, for the cohort to be cut at COHORT_MAX.
        let classes = if seed % 2 == 0 { 6 } else { 40 };
        for c in 0..classes {
            for _ in 0..rng.gen_range(1..=3) {
                let e = take(c, &mut rng);
                b.learn(&format!("g{c}"), e).unwrap();
            }
        }
        assert_matches_brute_force(&b, "after teaching");
        assert!(
            (0..b.len()).any(|i| b.excess_breadth(i) > 0.0),
            "some model is broader than the mean"
        );
        for step in 0..30 {
            let name = b.gestures()[rng.gen_range(0..b.len())].name.clone();
            let what = match rng.gen_range(0..5) {
                0 => {
                    let c = rng.gen_range(0..classes + 3);
                    let e = take(c, &mut rng);
                    b.learn(&format!("g{c}"), e).unwrap();
                    "learn"
                }
                1 if b.len() > 2 => {
                    b.delete(&name).unwrap();
                    "delete"
                }
                2 => {
                    let g = b.get(&name).unwrap();
                    if g.examples.len() < 2 {
                        continue;
                    }
                    let id = g.examples[rng.gen_range(0..g.examples.len())].id;
                    let r = b.prepare_removal(&name, id).unwrap();
                    b.apply_revision(&name, r).unwrap();
                    "remove an example"
                }
                3 => {
                    let i = b.find(&name).unwrap();
                    b.retrain_batch(i, &mut rng).unwrap();
                    "batch retraining"
                }
                _ => {
                    let other = &b.gestures()[rng.gen_range(0..b.len())];
                    let hmm = other.hmm.clone();
                    b.replace_model(&name, hmm).unwrap();
                    "replace a model"
                }
            };
            assert_matches_brute_force(&b, &format!("seed {seed}, step {step}, {what}"));
        }
        // A loaded bank rebuilds them.
        let loaded: Bank = serde_json::from_str(&serde_json::to_string(&b).unwrap()).unwrap();
        for i in 0..b.len() {
            assert!((loaded.excess_breadth(i) - b.excess_breadth(i)).abs() < 1e-9);
        }
    }
}

#[test]
fn broad_models_are_ranked_by_the_penalised_score() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut b = bank(0.5);
    for c in 0..5 {
        for _ in 0..2 {
            let e = take(c, &mut rng);
            b.learn(&format!("g{c}"), e).unwrap();
        }
    }
    // A "gesture" taught with takes of every other one explains them all: the broadest.
    for c in 0..5 {
        let e = take(c, &mut rng);
        b.learn("blur", e).unwrap();
    }
    let blur = b.find("blur").unwrap();
    let widest = (0..b.len()).max_by(|&x, &y| b.excess_breadth(x).total_cmp(&b.excess_breadth(y)));
    assert_eq!(widest, Some(blur));
    for _ in 0..20 {
        let o = take(rng.gen_range(0..5), &mut rng).symbols;
        let c = b.classify(&o);
        let lls = b.log_likelihoods(&o);
        for k in &c.candidates {
            assert_eq!(k.log_likelihood, lls[k.index]);
            let want = lls[k.index] - 0.5 * o.len() as f64 * b.excess_breadth(k.index);
            assert!((k.score - want).abs() < 1e-9);
        }
        assert!(
            c.candidates.windows(2).all(|w| w[0].score >= w[1].score),
            "ranked by score"
        );
        let scores: Vec<f64> = b.scores(&o, &lls);
        assert_eq!(c.v, confidence(&scores, c.best().unwrap()), "V from the scores");
    }
}

#[test]
fn without_the_penalty_scores_are_log_likelihoods() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut b = bank(0.0);
    for c in 0..4 {
        let e = take(c, &mut rng);
        b.learn(&format!("g{c}"), e).unwrap();
    }
    let o = take(1, &mut rng).symbols;
    let lls = b.log_likelihoods(&o);
    assert_eq!(b.scores(&o, &lls), lls);
    assert!((0..b.len()).all(|i| b.excess_breadth(i) == 0.0), "nothing is computed");
    let c = b.classify(&o);
    assert_eq!(c.v, confidence(&lls, c.best().unwrap()));
}
