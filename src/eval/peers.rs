//! The fixed HMM workload of `../shared/peers` (14 classes of sequences drawn from random
//! 5-state Bakis models over 64 symbols), run by gestured's own HMM the way the peers
//! (GRT, hmmlearn) were measured on it: fit one class model with 30 Baum-Welch updates on
//! k = 1, 2, 5, 20 training sequences; score one sequence against 14 and 100 models;
//! accuracy on the held-out sequences. `tools/peer/` runs hmmlearn on the same file.

use std::time::Instant;

use serde::Serialize;

use crate::core::hmm::{DiscreteHmm, Observations, Topology, TrainOptions};

/// The workload file, parsed.
#[derive(Clone, Debug)]
pub struct Workload {
    /// States of the true models.
    pub states: usize,
    /// Alphabet size.
    pub symbols: usize,
    /// Training-pool size per class; the rest are held out.
    pub pool: usize,
    /// Per class, its sequences.
    pub classes: Vec<Vec<Observations>>,
}

/// Parses the workload layout: `C N M S P`, then per class N lines of A, N lines of B and S
/// lines `T s_1 .. s_T` (the true models are skipped: they are not needed here).
pub fn parse(text: &str) -> Result<Workload, String> {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let head: Vec<usize> = lines
        .next()
        .ok_or("empty workload")?
        .split_whitespace()
        .map(|w| w.parse().map_err(|_| format!("bad header value {w:?}")))
        .collect::<Result<_, _>>()?;
    let [c, n, m, s, p] = head[..] else {
        return Err("the header must be C N M S P".into());
    };
    let mut classes = Vec::with_capacity(c);
    for class in 0..c {
        for _ in 0..2 * n {
            lines
                .next()
                .ok_or(format!("class {class}: the true model is cut short"))?;
        }
        let mut seqs = Vec::with_capacity(s);
        for i in 0..s {
            let line = lines.next().ok_or(format!("class {class}: sequence {i} is missing"))?;
            let v: Vec<usize> = line
                .split_whitespace()
                .map(|w| {
                    w.parse()
                        .map_err(|_| format!("class {class} sequence {i}: bad value {w:?}"))
                })
                .collect::<Result<_, _>>()?;
            let (&t, body) = v.split_first().ok_or(format!("class {class} sequence {i} is empty"))?;
            if t != body.len() || t == 0 || body.iter().any(|&x| x >= m) {
                return Err(format!("class {class} sequence {i}: length or symbols out of range"));
            }
            seqs.push(Observations::single(body.iter().map(|&x| x as u16).collect()));
        }
        classes.push(seqs);
    }
    if p >= s {
        return Err("the training pool must leave held-out sequences".into());
    }
    Ok(Workload {
        states: n,
        symbols: m,
        pool: p,
        classes,
    })
}

/// Figures for one k.
#[derive(Clone, Debug, Serialize)]
pub struct FitResult {
    /// Training sequences.
    pub k: usize,
    /// Median microseconds to fit one class model (30 updates).
    pub fit_us: f64,
    /// Accuracy on the held-out sequences.
    pub accuracy: f64,
}

/// Scoring figures for a bank size.
#[derive(Clone, Debug, Serialize)]
pub struct ScoreResult {
    /// Models in the bank.
    pub models: usize,
    /// Median microseconds to score one sequence against all of them.
    pub score_us: f64,
}

/// The whole run.
#[derive(Clone, Debug, Serialize)]
pub struct PeerReport {
    /// One per k.
    pub fit: Vec<FitResult>,
    /// One per bank size.
    pub score: Vec<ScoreResult>,
}

/// Baum-Welch updates per fit, as the peers ran.
pub const UPDATES: usize = 30;

/// Dirichlet emission prior in pseudo-counts: hmmlearn's `emissionprob_prior = 1.1` adds 0.1.
pub const EMISSION_PRIOR: f64 = 0.1;

/// The median as numpy's takes it, for an even count the mean of the two middle values:
/// the peer script's figures are numpy medians, and both sides of a comparison must take
/// the same statistic (with four classes a split's upper middle is its second slowest fit).
fn median(mut v: Vec<f64>) -> f64 {
    assert!(!v.is_empty(), "the median of nothing");
    v.sort_by(f64::total_cmp);
    let mid = v.len() / 2;
    if v.len().is_multiple_of(2) {
        (v[mid - 1] + v[mid]) / 2.0
    } else {
        v[mid]
    }
}

/// Fits one class model on `train`, as the peers did: 5-state Bakis with jumps of 2,
/// start in state 0, exactly [`UPDATES`] Baum-Welch updates.
pub fn fit(w: &Workload, train: &[&Observations]) -> DiscreteHmm {
    let topology = Topology {
        states: w.states,
        max_jump: 2,
        end_states: 0,
        pace: None,
    };
    let opts = TrainOptions {
        max_iterations: UPDATES,
        tolerance: f64::NEG_INFINITY,
        emission_prior: EMISSION_PRIOR,
    };
    let mut hmm =
        DiscreteHmm::from_segmentation(topology, &[w.symbols], train, EMISSION_PRIOR).expect("valid workload");
    hmm.baum_welch(train, &opts).expect("valid workload");
    hmm
}

/// Runs the workload: `rounds` timed repetitions of every fit and score.
pub fn run(w: &Workload, ks: &[usize], rounds: usize) -> PeerReport {
    let mut fits = Vec::new();
    let mut last_models = Vec::new();
    for &k in ks {
        let k = k.min(w.pool);
        let mut times = Vec::new();
        let mut models = Vec::new();
        for seqs in &w.classes {
            let train: Vec<&Observations> = seqs[..k].iter().collect();
            let mut model = None;
            for _ in 0..rounds.max(1) {
                let t0 = Instant::now();
                let m = std::hint::black_box(fit(w, &train));
                times.push(t0.elapsed().as_secs_f64() * 1e6);
                model = Some(m);
            }
            models.push(model.expect("at least one round"));
        }
        let (mut right, mut total) = (0, 0);
        for (c, seqs) in w.classes.iter().enumerate() {
            for o in &seqs[w.pool..] {
                let best = (0..models.len())
                    .max_by(|&a, &b| models[a].log_likelihood(o).total_cmp(&models[b].log_likelihood(o)))
                    .expect("classes");
                right += usize::from(best == c);
                total += 1;
            }
        }
        fits.push(FitResult {
            k,
            fit_us: median(times),
            accuracy: right as f64 / total as f64,
        });
        last_models = models;
    }
    let held_out: Vec<&Observations> = w.classes.iter().flat_map(|s| &s[w.pool..]).collect();
    let mut scores = Vec::new();
    for n in [w.classes.len(), 100] {
        // 100 models: the 14 trained ones, repeated.
        let bank: Vec<&DiscreteHmm> = (0..n).map(|i| &last_models[i % last_models.len()]).collect();
        let mut times = Vec::new();
        for _ in 0..rounds.max(1) {
            for o in &held_out {
                let t0 = Instant::now();
                let s: f64 = bank
                    .iter()
                    .map(|m| m.log_likelihood(o))
                    .fold(f64::NEG_INFINITY, f64::max);
                std::hint::black_box(s);
                times.push(t0.elapsed().as_secs_f64() * 1e6);
            }
        }
        scores.push(ScoreResult {
            models: n,
            score_us: median(times),
        });
    }
    PeerReport {
        fit: fits,
        score: scores,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TINY: &str = "2 2 3 3 2
0.5 0.5
0 1
0.9 0.05 0.05
0.05 0.05 0.9
3 0 0 2
4 0 0 2 2
3 0 2 2
0.5 0.5
0 1
0.05 0.9 0.05
0.05 0.9 0.05
3 1 1 1
2 1 1
3 1 1 1
";

    #[test]
    fn the_median_of_an_even_count_is_the_mean_of_the_middle_two() {
        assert_eq!(median(vec![3.0]), 3.0);
        assert_eq!(median(vec![9.0, 1.0, 5.0]), 5.0);
        assert_eq!(median(vec![40.0, 10.0, 30.0, 20.0]), 25.0);
        assert_eq!(median(vec![2.0, 1.0]), 1.5);
    }

    #[test]
    fn parses_the_layout_and_refuses_bad_files() {
        let w = parse(TINY).unwrap();
        assert_eq!((w.states, w.symbols, w.pool, w.classes.len()), (2, 3, 2, 2));
        assert_eq!(w.classes[0][1].len(), 4);
        assert!(parse("").is_err());
        assert!(parse("2 2 3 3").is_err());
        assert!(parse(&TINY.replace("4 0 0 2 2", "4 0 0 2")).is_err());
        assert!(parse(&TINY.replace("3 1 1 1\n2", "3 1 1 7\n2")).is_err());
    }

    #[test]
    fn the_run_recognises_the_held_out_sequences() {
        let w = parse(TINY).unwrap();
        let r = run(&w, &[1, 2], 1);
        assert_eq!(r.fit.len(), 2);
        assert_eq!(r.fit[1].accuracy, 1.0);
        assert_eq!(r.score.iter().map(|s| s.models).collect::<Vec<_>>(), [2, 100]);
    }
}

/// One split as the peer sees it: symbols under the split's own codebook.
#[derive(Clone, Debug, Serialize)]
pub struct ExportedSplit {
    /// Repeat number.
    pub repeat: usize,
    /// Training takes per class.
    pub k: usize,
    /// Alphabet size of the (single) stream.
    pub alphabet: usize,
    /// States of each class's model, as gestured chose them.
    pub states: Vec<usize>,
    /// Per class, the training takes' symbols.
    pub train: Vec<Vec<Vec<u16>>>,
    /// Per class, the test takes' symbols.
    pub test: Vec<Vec<Vec<u16>>>,
    /// gestured on the same split: accuracy, median µs to fit one class model from its k
    /// takes (the same number of Baum-Welch updates as the peer), median µs to score one
    /// take against every class.
    pub gestured: SplitFigures,
}

/// Accuracy and median timings of one split.
#[derive(Clone, Debug, Serialize)]
pub struct SplitFigures {
    /// Test accuracy.
    pub accuracy: f64,
    /// Median µs to fit one class model.
    pub fit_us: f64,
    /// µs to fit each class's model, in class order.
    pub fit_each_us: Vec<f64>,
    /// Median µs to score one take against the bank.
    pub score_us: f64,
}

/// The few-shot splits of `protocol` encoded for the peer, with gestured's figures on each.
/// Needs a single-stream configuration: hmmlearn's CategoricalHMM has one alphabet.
pub fn export_splits(
    data: &crate::dataset::Dataset,
    config: &crate::core::config::Config,
    protocol: &super::Protocol,
) -> Result<serde_json::Value, super::EvalError> {
    let channels = data.takes.first().map_or(1, |t| t.recording.channels());
    if config.preprocess.codebook_specs(channels).len() != 1 {
        return Err(super::EvalError::Pipeline(
            "hmmlearn's CategoricalHMM has one alphabet: export with a single-stream preset (paper-a, paper-b)".into(),
        ));
    }
    let rec = |i: usize| &data.takes[i].recording;
    let mut exported = Vec::new();
    for split in super::splits(data, protocol)? {
        let train: Vec<&crate::core::recording::Recording> = split.train.iter().flatten().map(|&i| rec(i)).collect();
        let (encoder, _) = super::fit_encoder_and_bank(config, &train)?;
        let encode = |sets: &[Vec<usize>]| -> Vec<Vec<Observations>> {
            sets.iter()
                .map(|t| t.iter().map(|&i| encoder.encode(rec(i))).collect())
                .collect()
        };
        let (train_o, test_o) = (encode(&split.train), encode(&split.test));
        let alphabet = encoder.alphabet();
        let mut opts = config.model.train;
        opts.tolerance = f64::NEG_INFINITY;
        let mut fit_times = Vec::new();
        let mut models = Vec::new();
        for seqs in &train_o {
            let refs: Vec<&Observations> = seqs.iter().collect();
            let t0 = Instant::now();
            let mut hmm = DiscreteHmm::from_segmentation(
                Topology {
                    states: config.model.states.states(refs[0].len()),
                    max_jump: config.model.max_jump,
                    end_states: config.model.end_states,
                    // CategoricalHMM has no such band.
                    pace: None,
                },
                &alphabet,
                &refs,
                opts.emission_prior,
            )
            .map_err(|e| super::pipeline_err(&e))?;
            hmm.baum_welch(&refs, &opts).map_err(|e| super::pipeline_err(&e))?;
            fit_times.push(t0.elapsed().as_secs_f64() * 1e6);
            models.push(hmm);
        }
        let (mut right, mut total, mut score_times) = (0, 0, Vec::new());
        for (c, seqs) in test_o.iter().enumerate() {
            for o in seqs {
                let t0 = Instant::now();
                let lls: Vec<f64> = models.iter().map(|m| m.log_likelihood(o)).collect();
                score_times.push(t0.elapsed().as_secs_f64() * 1e6);
                let best = (0..lls.len())
                    .max_by(|&a, &b| lls[a].total_cmp(&lls[b]))
                    .expect("classes");
                right += usize::from(best == c);
                total += 1;
            }
        }
        let symbols = |sets: &[Vec<Observations>]| -> Vec<Vec<Vec<u16>>> {
            sets.iter()
                .map(|t| t.iter().map(|o| o.as_slice().to_vec()).collect())
                .collect()
        };
        exported.push(ExportedSplit {
            repeat: split.repeat,
            k: split.k,
            alphabet: alphabet[0],
            states: models.iter().map(DiscreteHmm::n).collect(),
            train: symbols(&train_o),
            test: symbols(&test_o),
            gestured: SplitFigures {
                accuracy: right as f64 / total.max(1) as f64,
                fit_us: median(fit_times.clone()),
                fit_each_us: fit_times,
                score_us: median(score_times),
            },
        });
    }
    Ok(serde_json::json!({
        "dataset": data.name,
        "iterations": config.model.train.max_iterations,
        "max_jump": config.model.max_jump,
        "emission_prior": config.model.train.emission_prior,
        "splits": exported,
    }))
}
