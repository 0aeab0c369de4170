//! The few-shot evaluation protocol of the shared data sets, run on gestured and, on the same
//! splits, on the 1-NN DTW baseline.
//!
//! For each repeat r, each class's takes are shuffled with a seed derived from (seed, r);
//! for k training takes the first k are the training set and up to `test_per_class` of the
//! rest are the test set. The codebook is fitted on that split's training takes only, and
//! each gesture learns its k takes one at a time, as it would online.

pub mod continual;
pub mod continuous;
pub mod curve;
pub mod dtw;
pub mod peers;
pub mod spring;
pub mod tune;

use std::sync::Arc;
use std::time::Instant;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::core::bank::{best_index, confidence, Bank, Example, Origin};
use crate::core::config::Config;
use crate::core::encoder::Encoder;
use crate::core::recording::Recording;
use crate::core::vq::LbgOptions;
use crate::dataset::Dataset;

/// What to run.
#[derive(Clone, Debug)]
pub struct Protocol {
    /// Training takes per class.
    pub ks: Vec<usize>,
    /// Test takes per class, at most.
    pub test_per_class: usize,
    /// Repeats with different shuffles.
    pub repeats: usize,
    /// Base seed.
    pub seed: u64,
    /// Also run the DTW baseline.
    pub dtw: bool,
    /// Worker threads.
    pub threads: usize,
}

impl Default for Protocol {
    fn default() -> Self {
        Self {
            ks: vec![1, 2, 4, 8],
            test_per_class: 20,
            repeats: 5,
            seed: 1,
            dtw: true,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }
}

/// Errors that stop an evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Fewer than two classes.
    #[error("data set {0} has fewer than two classes")]
    TooFewClasses(String),
    /// A class with too few takes for the largest k plus one test take.
    #[error("class {class} has {takes} takes; k = {k} needs at least {}", k + 1)]
    TooFewTakes {
        /// The class.
        class: String,
        /// Its takes.
        takes: usize,
        /// The k asked for.
        k: usize,
    },
    /// A protocol that measures nothing: no k, a k of 0, no repeats or no test takes.
    #[error("{0}")]
    Protocol(String),
    /// The pipeline failed.
    #[error("{0}")]
    Pipeline(String),
}

/// One split: per class, training and test take indices.
#[derive(Clone, Debug, Serialize)]
pub struct Split {
    /// Repeat number.
    pub repeat: usize,
    /// Training takes per class.
    pub k: usize,
    /// Per class, indices into the data set's takes.
    pub train: Vec<Vec<usize>>,
    /// Per class, indices into the data set's takes.
    pub test: Vec<Vec<usize>>,
}

/// A split with each take named by its file stem (`CLASS__ID`), for tools outside gestured
/// that evaluate on the same splits (`gestured eval --write-splits`).
#[derive(Clone, Debug, Serialize)]
pub struct NamedSplit {
    /// Repeat number.
    pub repeat: usize,
    /// Training takes per class.
    pub k: usize,
    /// Training takes, class by class, in the order they are learnt.
    pub train: Vec<String>,
    /// Test takes, class by class.
    pub test: Vec<String>,
}

impl Split {
    /// This split with its takes named.
    pub fn named(&self, data: &Dataset) -> NamedSplit {
        let names = |per_class: &[Vec<usize>]| {
            per_class
                .iter()
                .flatten()
                .map(|&i| format!("{}__{}", data.takes[i].class, data.takes[i].id))
                .collect()
        };
        NamedSplit {
            repeat: self.repeat,
            k: self.k,
            train: names(&self.train),
            test: names(&self.test),
        }
    }
}

/// The class with the fewest takes, and their number (`None` for an empty data set).
pub fn smallest_class(data: &Dataset) -> Option<(String, usize)> {
    data.classes()
        .into_iter()
        .zip(data.by_class().iter().map(Vec::len))
        .min_by_key(|&(_, n)| n)
}

/// The splits of the protocol on a data set, in (repeat, k) order.
pub fn splits(data: &Dataset, p: &Protocol) -> Result<Vec<Split>, EvalError> {
    let nothing = |what: &str| {
        Err(EvalError::Protocol(format!(
            "{what}: the protocol would measure nothing"
        )))
    };
    if p.ks.is_empty() || p.ks.contains(&0) {
        return nothing("every k (training takes per class) must be at least 1");
    }
    if p.repeats == 0 {
        return nothing("repeats must be at least 1");
    }
    if p.test_per_class == 0 {
        return nothing("test takes per class must be at least 1");
    }
    let by_class = data.by_class();
    if by_class.len() < 2 {
        return Err(EvalError::TooFewClasses(data.name.clone()));
    }
    let classes = data.classes();
    let kmax = p.ks.iter().copied().max().unwrap_or(1);
    for (c, takes) in by_class.iter().enumerate() {
        if takes.len() <= kmax {
            return Err(EvalError::TooFewTakes {
                class: classes[c].clone(),
                takes: takes.len(),
                k: kmax,
            });
        }
    }
    let mut out = Vec::new();
    for repeat in 0..p.repeats {
        let mut rng = ChaCha8Rng::seed_from_u64(p.seed.wrapping_mul(1_000_003).wrapping_add(repeat as u64));
        let perms: Vec<Vec<usize>> = by_class
            .iter()
            .map(|t| {
                let mut t = t.clone();
                t.shuffle(&mut rng);
                t
            })
            .collect();
        for &k in &p.ks {
            out.push(Split {
                repeat,
                k,
                train: perms.iter().map(|t| t[..k].to_vec()).collect(),
                test: perms
                    .iter()
                    .map(|t| t[k..].iter().take(p.test_per_class).copied().collect())
                    .collect(),
            });
        }
    }
    Ok(out)
}

/// Scores of one split.
#[derive(Clone, Debug, Serialize)]
pub struct SplitResult {
    /// Repeat number.
    pub repeat: usize,
    /// Training takes per class.
    pub k: usize,
    /// Test takes.
    pub tested: usize,
    /// Correctly classified by gestured.
    pub correct: usize,
    /// V of each test take against its true class.
    pub v: Vec<f64>,
    /// Test takes of class i that gestured took for class j, at `[i][j]`.
    pub confusion: Vec<Vec<usize>>,
    /// Correctly classified by 1-NN DTW.
    pub dtw_correct: Option<usize>,
    /// The resampling rate the codebook was fitted with (see
    /// [`crate::core::features::PreprocessConfig::min_frames`]).
    pub resample_hz: f64,
    /// Seconds to fit the codebook.
    pub codebook_s: f64,
    /// Seconds to train all gestures.
    pub train_s: f64,
    /// Seconds to encode and score all test takes.
    pub score_s: f64,
}

pub(crate) fn pipeline_err(e: &dyn std::fmt::Display) -> EvalError {
    EvalError::Pipeline(e.to_string())
}

/// A codebook fitted on `train` and an empty bank over it, as `config` says.
pub fn fit_encoder_and_bank(config: &Config, train: &[&Recording]) -> Result<(Arc<Encoder>, Bank), EvalError> {
    let (encoder, _) =
        Encoder::fit(&config.preprocess, train, &LbgOptions::default(), |_, _| {}).map_err(|e| pipeline_err(&e))?;
    let mut bank = Bank::for_encoder(config.model.clone(), config.decision, &encoder).map_err(|e| pipeline_err(&e))?;
    bank.set_learning(config.learning);
    Ok((Arc::new(encoder), bank))
}

/// Teaches `bank` each class's takes (named by the class) one at a time, round robin over
/// the classes, as a user would; with `keep_recordings`, each example keeps its readings.
pub fn teach(
    bank: &mut Bank,
    encoder: &Arc<Encoder>,
    per_class: &[(String, Vec<&Recording>)],
    keep_recordings: bool,
) -> Result<(), EvalError> {
    let mut pre = encoder.preprocessor();
    let rounds = per_class.iter().map(|(_, t)| t.len()).max().unwrap_or(0);
    for round in 0..rounds {
        for (name, takes) in per_class {
            if let Some(r) = takes.get(round) {
                let kept = keep_recordings.then(|| (*r).clone());
                bank.learn(name, Example::new(pre.encode(r), kept, Origin::Imported, 0))
                    .map_err(|e| pipeline_err(&e))?;
            }
        }
    }
    Ok(())
}

/// Runs gestured (and DTW) on one split.
pub fn run_split(data: &Dataset, config: &Config, split: &Split, dtw: bool) -> Result<SplitResult, EvalError> {
    let rec = |i: usize| &data.takes[i].recording;
    let train: Vec<&Recording> = split.train.iter().flatten().map(|&i| rec(i)).collect();
    let t0 = Instant::now();
    let (encoder, mut bank) = fit_encoder_and_bank(config, &train)?;
    let codebook_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let per_class: Vec<(String, Vec<&Recording>)> = split
        .train
        .iter()
        .enumerate()
        .map(|(c, takes)| (format!("c{c}"), takes[..split.k].iter().map(|&i| rec(i)).collect()))
        .collect();
    teach(&mut bank, &encoder, &per_class, false)?;
    let train_s = t1.elapsed().as_secs_f64();
    let mut pre = encoder.preprocessor();
    let t2 = Instant::now();
    let (mut correct, mut tested, mut v) = (0, 0, Vec::new());
    let classes = split.test.len();
    // Class c is the bank's gesture gesture_of[c], and gesture i is class class_of[i].
    let gesture_of: Vec<usize> = (0..classes)
        .map(|c| bank.find(&format!("c{c}")).expect("every class learned"))
        .collect();
    let mut class_of = vec![0; classes];
    for (c, &i) in gesture_of.iter().enumerate() {
        class_of[i] = c;
    }
    let mut confusion = vec![vec![0; classes]; classes];
    for (c, takes) in split.test.iter().enumerate() {
        let want = gesture_of[c];
        for &i in takes {
            let o = pre.encode(rec(i));
            let scores = bank.scores(&o, &bank.log_likelihoods(&o));
            let best = best_index(&scores).expect("classes");
            correct += usize::from(best == want);
            tested += 1;
            confusion[c][class_of[best]] += 1;
            v.push(confidence(&scores, want));
        }
    }
    let score_s = t2.elapsed().as_secs_f64();
    let dtw_correct = dtw.then(|| {
        let (refs, labels): (Vec<_>, Vec<_>) = split
            .train
            .iter()
            .enumerate()
            .flat_map(|(c, t)| t.iter().map(move |&i| (i, c)))
            .map(|(i, c)| (dtw::DtwSeries::new(rec(i)), c))
            .unzip();
        split
            .test
            .iter()
            .enumerate()
            .flat_map(|(c, t)| t.iter().map(move |&i| (i, c)))
            .filter(|&(i, c)| labels[dtw::nearest(&dtw::DtwSeries::new(rec(i)), &refs)] == c)
            .count()
    });
    Ok(SplitResult {
        repeat: split.repeat,
        k: split.k,
        tested,
        correct,
        v,
        confusion,
        dtw_correct,
        resample_hz: encoder.config().resample_hz,
        codebook_s,
        train_s,
        score_s,
    })
}

/// Aggregated figures for one k.
#[derive(Clone, Debug, Serialize)]
pub struct KResult {
    /// Training takes per class.
    pub k: usize,
    /// Mean accuracy over repeats.
    pub accuracy: f64,
    /// 1 - accuracy.
    pub error_rate: f64,
    /// Mean V over all test takes (finite values; ±∞ are clamped to ±50).
    pub mean_v: f64,
    /// Fraction of test takes with V < 0.
    pub frac_v_negative: f64,
    /// Mean 1-NN DTW accuracy on the same splits.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dtw_accuracy: Option<f64>,
    /// Test takes of class i (in the order of the report's `class_names`) that gestured
    /// took for class j, at `[i][j]`, summed over repeats.
    pub confusion: Vec<Vec<usize>>,
}

/// The report of a whole run.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Data set name.
    pub dataset: String,
    /// Number of classes.
    pub classes: usize,
    /// The classes, in the order of the confusion matrices.
    pub class_names: Vec<String>,
    /// One entry per k.
    pub results: Vec<KResult>,
    /// The lowest and highest resampling rate over the splits' codebooks, Hz (above the
    /// config's when its takes are short; see
    /// [`crate::core::features::PreprocessConfig::min_frames`]).
    pub resample_hz: [f64; 2],
    /// Wall-clock figures, seconds.
    pub timing: Timing,
}

/// Where the time went.
#[derive(Clone, Debug, Serialize)]
pub struct Timing {
    /// The whole run.
    pub total_s: f64,
    /// Fitting codebooks, summed over splits.
    pub codebook_s: f64,
    /// Training gestures, summed over splits.
    pub train_s: f64,
    /// Encoding and scoring test takes, summed over splits.
    pub score_s: f64,
}

/// Runs the whole protocol.
pub fn evaluate(data: &Dataset, config: &Config, p: &Protocol) -> Result<Report, EvalError> {
    evaluate_with_progress(data, config, p, |_, _| {})
}

/// [`evaluate`], calling `progress(done, total)` as each split finishes.
pub fn evaluate_with_progress(
    data: &Dataset,
    config: &Config,
    p: &Protocol,
    progress: impl Fn(usize, usize) + Sync,
) -> Result<Report, EvalError> {
    evaluate_each(data, p, |s| run_split(data, config, s, p.dtw), progress)
}

/// The protocol's report with each split run by `run` (on up to `p.threads` at once),
/// calling `progress(done, total)` as each finishes.
pub fn evaluate_each(
    data: &Dataset,
    p: &Protocol,
    run: impl Fn(&Split) -> Result<SplitResult, EvalError> + Sync,
    progress: impl Fn(usize, usize) + Sync,
) -> Result<Report, EvalError> {
    let start = Instant::now();
    let splits = splits(data, p)?;
    let done = std::sync::atomic::AtomicUsize::new(0);
    let results = parallel_map(&splits, p.threads, |s| {
        let r = run(s);
        progress(
            done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1,
            splits.len(),
        );
        r
    })?;
    let mut out = Vec::new();
    for &k in &p.ks {
        let rs: Vec<&SplitResult> = results.iter().filter(|r| r.k == k).collect();
        let acc = mean(rs.iter().map(|r| r.correct as f64 / r.tested as f64));
        let vs: Vec<f64> = rs
            .iter()
            .flat_map(|r| r.v.iter().map(|v| v.clamp(-50.0, 50.0)))
            .collect();
        out.push(KResult {
            k,
            accuracy: acc,
            error_rate: 1.0 - acc,
            mean_v: mean(vs.iter().copied()),
            frac_v_negative: vs.iter().filter(|&&v| v < 0.0).count() as f64 / vs.len().max(1) as f64,
            dtw_accuracy: p
                .dtw
                .then(|| mean(rs.iter().map(|r| r.dtw_correct.unwrap_or(0) as f64 / r.tested as f64))),
            confusion: sum_confusions(rs.iter().map(|r| &r.confusion)),
        });
    }
    Ok(Report {
        dataset: data.name.clone(),
        classes: data.classes().len(),
        class_names: data.classes(),
        results: out,
        resample_hz: [
            results.iter().map(|r| r.resample_hz).fold(f64::INFINITY, f64::min),
            results.iter().map(|r| r.resample_hz).fold(0.0, f64::max),
        ],
        timing: Timing {
            total_s: start.elapsed().as_secs_f64(),
            codebook_s: results.iter().map(|r| r.codebook_s).sum(),
            train_s: results.iter().map(|r| r.train_s).sum(),
            score_s: results.iter().map(|r| r.score_s).sum(),
        },
    })
}

fn sum_confusions<'a>(ms: impl Iterator<Item = &'a Vec<Vec<usize>>>) -> Vec<Vec<usize>> {
    let mut total: Vec<Vec<usize>> = Vec::new();
    for m in ms {
        if total.is_empty() {
            total = m.clone();
            continue;
        }
        for (row, add) in total.iter_mut().zip(m) {
            row.iter_mut().zip(add).for_each(|(t, a)| *t += a);
        }
    }
    total
}

fn mean(it: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = it.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        0.0
    } else {
        s / n as f64
    }
}

/// Maps `f` over `items` on up to `threads` threads, keeping order; stops at the first error.
pub fn parallel_map<T: Sync, R: Send, E: Send>(
    items: &[T],
    threads: usize,
    f: impl Fn(&T) -> Result<R, E> + Sync,
) -> Result<Vec<R>, E> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let slots: Vec<std::sync::Mutex<Option<Result<R, E>>>> =
        items.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..threads.clamp(1, items.len().max(1)) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if i >= items.len() {
                    break;
                }
                let r = f(&items[i]);
                *slots[i].lock().expect("slot") = Some(r);
            });
        }
    });
    slots
        .into_iter()
        .map(|m| m.into_inner().expect("slot").expect("filled"))
        .collect()
}
