//! The paper's own experiment (section 7, Figure 3): train each gesture with one example,
//! test on up to 20 other examples of each, add examples one at a time, and follow the mean
//! confidence V and the error rate as the number of examples grows, for incremental
//! Baum-Welch (the online system) and for batch training from random starts.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::EvalError;
use crate::core::bank::{confidence, Bank, Example, Origin};
use crate::core::config::Config;
use crate::core::hmm::Observations;
use crate::core::recording::Recording;
use crate::dataset::Dataset;

/// One point of the curve.
#[derive(Clone, Debug, Serialize)]
pub struct CurvePoint {
    /// Examples each gesture has seen.
    pub examples: usize,
    /// Mean V over the test takes, incremental training (V clamped to ±50).
    pub mean_v: f64,
    /// Error rate, incremental training.
    pub error_rate: f64,
    /// Mean V, batch training from random starts.
    pub batch_mean_v: f64,
    /// Error rate, batch training.
    pub batch_error_rate: f64,
}

/// Runs the experiment: `max_examples` per class in order, `test_per_class` held-out takes.
pub fn curve(
    data: &Dataset,
    config: &Config,
    max_examples: usize,
    test_per_class: usize,
    seed: u64,
) -> Result<Vec<CurvePoint>, EvalError> {
    let err = |e: &dyn std::fmt::Display| EvalError::Pipeline(e.to_string());
    // The protocol's own split for k = max_examples: examples are taught in that order.
    let protocol = super::Protocol {
        ks: vec![max_examples],
        test_per_class,
        repeats: 1,
        seed,
        dtw: false,
        threads: 1,
    };
    let split = super::splits(data, &protocol)?.remove(0);
    let (train, test) = (split.train, split.test);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let rec = |i: usize| &data.takes[i].recording;
    let codebook_takes: Vec<&Recording> = train.iter().flatten().map(|&i| rec(i)).collect();
    let (encoder, mut bank) = super::fit_encoder_and_bank(config, &codebook_takes)?;
    let tests: Vec<(usize, Observations)> = test
        .iter()
        .enumerate()
        .flat_map(|(c, t)| t.iter().map(move |&i| (c, i)))
        .map(|(c, i)| (c, encoder.encode(rec(i))))
        .collect();
    let score = |bank: &Bank| {
        let (mut v_sum, mut wrong) = (0.0, 0usize);
        for (c, o) in &tests {
            let want = bank.find(&format!("c{c}")).expect("learned");
            let scores = bank.scores(o, &bank.log_likelihoods(o));
            let v = confidence(&scores, want).clamp(-50.0, 50.0);
            v_sum += v;
            wrong += usize::from(v >= 0.0);
        }
        (v_sum / tests.len() as f64, wrong as f64 / tests.len() as f64)
    };
    let mut out = Vec::new();
    for n in 0..max_examples {
        for (c, t) in train.iter().enumerate() {
            let ex = Example::new(encoder.encode(rec(t[n])), None, Origin::Imported, 0);
            bank.learn(&format!("c{c}"), ex).map_err(|e| err(&e))?;
        }
        let (mean_v, error_rate) = score(&bank);
        let mut batch = bank.clone();
        for i in 0..batch.len() {
            let hmm = batch.batch_model(i, &mut rng).map_err(|e| err(&e))?;
            let name = batch.gestures()[i].name.clone();
            batch.replace_model(&name, hmm).map_err(|e| err(&e))?;
        }
        let (batch_mean_v, batch_error_rate) = score(&batch);
        out.push(CurvePoint {
            examples: n + 1,
            mean_v,
            error_rate,
            batch_mean_v,
            batch_error_rate,
        });
    }
    Ok(out)
}
