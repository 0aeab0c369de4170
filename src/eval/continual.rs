//! A bank left running and learning: each class is taught a few takes, then a long shuffled
//! stream of the others is recognised one by one. Uncertain recognitions are answered by the
//! user with the true label. Certain ones are added automatically, and the experiment
//! controls how many of those are wrong: each goes to the likeliest wrong gesture with
//! probability `wrong`, to the true one otherwise, so that the error rate is the one asked
//! for whatever the recogniser's own (reported beside it as `natural_wrong`).
//! Accuracy on held-out takes is followed over the stream, side by side for four arms on the
//! same stream: no learning from recognitions, learning with no safeguard, with the drift
//! safeguard alone, and with the admission gate too (the default).

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::{fit_encoder_and_bank, parallel_map, pipeline_err, EvalError};
use crate::core::bank::{Bank, Decision, Example, Origin};
use crate::core::config::Config;
use crate::core::hmm::Observations;
use crate::core::recording::Recording;
use crate::dataset::Dataset;

/// What to run.
#[derive(Clone, Debug)]
pub struct Options {
    /// Takes per class taught before the stream starts.
    pub initial: usize,
    /// Held-out takes per class, scored along the way.
    pub test_per_class: usize,
    /// Fraction of certain recognitions made wrong on purpose.
    pub wrong: f64,
    /// Score the held-out takes after every this many streamed gestures.
    pub every: usize,
    /// Shuffles and the wrong recognitions.
    pub seed: u64,
    /// Certain recognitions not made wrong keep the recogniser's own label, its mistakes
    /// included, as in use; otherwise they go to the true gesture, so that `wrong` is the
    /// whole error rate.
    pub natural: bool,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            initial: 2,
            test_per_class: 10,
            wrong: 0.1,
            every: 50,
            seed: 1,
            natural: false,
        }
    }
}

/// One way of running the bank.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Arm {
    /// Its name in tables.
    pub name: &'static str,
    /// Learn from certain recognitions.
    pub auto_learn: bool,
    /// With the drift safeguard.
    pub drift: bool,
    /// With the admission gate.
    pub gate: bool,
}

/// The four arms compared.
pub const ARMS: [Arm; 4] = [
    Arm {
        name: "answers only",
        auto_learn: false,
        drift: false,
        gate: false,
    },
    Arm {
        name: "auto, no safeguard",
        auto_learn: true,
        drift: false,
        gate: false,
    },
    Arm {
        name: "auto + drift",
        auto_learn: true,
        drift: true,
        gate: false,
    },
    Arm {
        name: "auto + drift + gate",
        auto_learn: true,
        drift: true,
        gate: true,
    },
];

/// What one arm did over the stream.
#[derive(Clone, Debug, Serialize)]
pub struct ArmReport {
    /// The arm.
    pub arm: Arm,
    /// Held-out accuracy after each scoring point (the first before the stream).
    pub accuracy: Vec<f64>,
    /// Certain recognitions offered as examples (some refused by the safeguards).
    pub auto_offered: usize,
    /// Of those, how many went to the wrong gesture.
    pub auto_wrong: usize,
    /// Of those offered, how many the admission gate refused.
    pub refused: usize,
    /// Of those refused, how many went to the wrong gesture.
    pub refused_wrong: usize,
    /// Of those, how many the recogniser itself had got wrong.
    pub natural_wrong: usize,
    /// Queries the user answered.
    pub answered: usize,
    /// Of those, how many came in each interval between scoring points: how fast the bank
    /// stops asking as its gestures gather examples.
    pub answered_per_interval: Vec<usize>,
    /// Times the drift safeguard fired.
    pub drift_resets: usize,
}

/// The whole run.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Data set name.
    pub dataset: String,
    /// Classes.
    pub classes: usize,
    /// Gestures streamed.
    pub streamed: usize,
    /// Gestures streamed at each scoring point.
    pub at: Vec<usize>,
    /// One per arm.
    pub arms: Vec<ArmReport>,
}

struct Prepared {
    bank: Bank,
    stream: Vec<(usize, Observations)>,
    tests: Vec<(usize, Observations)>,
    /// Per stream position: whether a certain recognition there is made wrong.
    flip: Vec<bool>,
    /// See [`Options::natural`].
    natural: bool,
}

/// Runs the four arms on the same stream.
pub fn run(data: &Dataset, config: &Config, o: &Options) -> Result<Report, EvalError> {
    let bad = |what: &str| Err(EvalError::Protocol(what.to_string()));
    if o.initial == 0 {
        return bad("the initial takes per class must be at least 1: a bank needs a gesture to recognise");
    }
    if o.test_per_class == 0 || o.every == 0 {
        return bad("held-out takes per class and the scoring interval must be at least 1");
    }
    if !(0.0..=1.0).contains(&o.wrong) {
        return bad("the fraction of wrong recognitions must be within 0 and 1");
    }
    let by_class = data.by_class();
    if by_class.len() < 2 {
        return Err(EvalError::TooFewClasses(data.name.clone()));
    }
    let need = o.initial + o.test_per_class + 1;
    for (c, takes) in by_class.iter().enumerate() {
        if takes.len() < need {
            return Err(EvalError::TooFewTakes {
                class: data.classes()[c].clone(),
                takes: takes.len(),
                k: need - 1,
            });
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(o.seed);
    let mut initial = Vec::new();
    let mut tests = Vec::new();
    let mut pool = Vec::new();
    for (c, takes) in by_class.iter().enumerate() {
        let mut t = takes.clone();
        t.shuffle(&mut rng);
        initial.push(t[..o.initial].to_vec());
        tests.extend(t[o.initial..o.initial + o.test_per_class].iter().map(|&i| (c, i)));
        pool.extend(t[o.initial + o.test_per_class..].iter().map(|&i| (c, i)));
    }
    pool.shuffle(&mut rng);
    let flip: Vec<bool> = pool.iter().map(|_| rng.gen_bool(o.wrong.clamp(0.0, 1.0))).collect();
    let rec = |i: usize| &data.takes[i].recording;
    let codebook_takes: Vec<&Recording> = initial.iter().flatten().map(|&i| rec(i)).collect();
    let (encoder, mut bank) = fit_encoder_and_bank(config, &codebook_takes)?;
    for round in 0..o.initial {
        for (c, takes) in initial.iter().enumerate() {
            let origin = if round == 0 { Origin::Named } else { Origin::Confirmed };
            let ex = Example::new(encoder.encode(rec(takes[round])), None, origin, 0);
            bank.learn(&name(c), ex).map_err(|e| pipeline_err(&e))?;
        }
    }
    let encode = |v: &[(usize, usize)]| -> Vec<(usize, Observations)> {
        v.iter().map(|&(c, i)| (c, encoder.encode(rec(i)))).collect()
    };
    let prepared = Prepared {
        bank,
        stream: encode(&pool),
        tests: encode(&tests),
        flip,
        natural: o.natural,
    };
    let every = o.every.max(1);
    let arms = parallel_map(&ARMS, ARMS.len(), |arm| run_arm(&prepared, config, *arm, every))?;
    let points = arms[0].accuracy.len();
    Ok(Report {
        dataset: data.name.clone(),
        classes: by_class.len(),
        streamed: prepared.stream.len(),
        at: (0..points).map(|p| (p * every).min(prepared.stream.len())).collect(),
        arms,
    })
}

fn name(c: usize) -> String {
    format!("c{c}")
}

fn run_arm(p: &Prepared, config: &Config, arm: Arm, every: usize) -> Result<ArmReport, EvalError> {
    let mut bank = p.bank.clone();
    let mut learning = config.learning;
    if !arm.drift {
        learning.drift_margin = None;
    }
    if !arm.gate {
        learning.admit_margin = None;
    }
    bank.set_learning(learning);
    let mut report = ArmReport {
        arm,
        accuracy: vec![accuracy(&bank, &p.tests)],
        auto_offered: 0,
        auto_wrong: 0,
        refused: 0,
        refused_wrong: 0,
        natural_wrong: 0,
        answered: 0,
        answered_per_interval: Vec::new(),
        drift_resets: 0,
    };
    let mut answered_before = 0;
    for (n, ((truth, o), &flip)) in p.stream.iter().zip(&p.flip).enumerate() {
        let c = bank.classify(o);
        let best = c.best().expect("classes");
        let true_index = bank.find(&name(*truth)).expect("every class is taught");
        let (label, origin) = if c.decision == Decision::Certain {
            if !arm.auto_learn {
                (None, Origin::Auto)
            } else {
                report.natural_wrong += usize::from(best != true_index);
                // A mistake on purpose: the likeliest gesture that is not the true one.
                let likeliest_wrong = c.candidates.iter().map(|k| k.index).find(|&i| i != true_index);
                let target = match (flip, likeliest_wrong) {
                    (true, Some(w)) => w,
                    _ if p.natural => best,
                    _ => true_index,
                };
                (Some(bank.gestures()[target].name.clone()), Origin::Auto)
            }
        } else {
            report.answered += 1;
            let right = bank.gestures()[best].name == name(*truth);
            (
                Some(name(*truth)),
                if right { Origin::Confirmed } else { Origin::Corrected },
            )
        };
        if let Some(label) = label {
            let is_wrong = label != name(*truth);
            let learned = bank
                .learn(&label, Example::new(o.clone(), None, origin, 0))
                .map_err(|e| pipeline_err(&e))?;
            if origin == Origin::Auto {
                report.auto_offered += 1;
                report.auto_wrong += usize::from(is_wrong);
                if learned.refused.is_some() {
                    report.refused += 1;
                    report.refused_wrong += usize::from(is_wrong);
                }
            }
            report.drift_resets += usize::from(learned.drift.is_some());
        }
        if (n + 1) % every == 0 || n + 1 == p.stream.len() {
            report.accuracy.push(accuracy(&bank, &p.tests));
            report.answered_per_interval.push(report.answered - answered_before);
            answered_before = report.answered;
        }
    }
    Ok(report)
}

fn accuracy(bank: &Bank, tests: &[(usize, Observations)]) -> f64 {
    let right = tests
        .iter()
        .filter(|(c, o)| {
            let best = bank.classify(o).best().expect("classes");
            bank.gestures()[best].name == name(*c)
        })
        .count();
    right as f64 / tests.len().max(1) as f64
}
