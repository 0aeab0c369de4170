//! Spotting on continuous streams (`gestured eval --continuous`): each split's test takes
//! joined into one stream with no stillness (see [`stream`]), a class left untaught so that
//! its takes must be rejected, gestured's spotter and the SPRING baseline run over the
//! same stream, and both scored by detection (see [`score`]).
//!
//! gestured's spotter is [`crate::core::spot`], over the bank taught as in isolated
//! recognition.

pub mod score;
pub mod stream;

use std::sync::Arc;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::{dtw, fit_encoder_and_bank, parallel_map, splits, spring, teach, EvalError, Protocol, Split};
use crate::core::bank::{best_index, Bank};
use crate::core::config::Config;
use crate::core::encoder::Encoder;
use crate::core::recording::Recording;
use crate::core::spot::{Found, SpotConfig, Spotter};
use crate::dataset::Dataset;
use score::{Detection, Tally};
use stream::{join, Continuous};

/// One untaught take is joined in for about this many taught ones.
const TAUGHT_PER_UNTAUGHT: usize = 5;

/// What a continuous run measures at one k.
#[derive(Clone, Debug, Serialize)]
pub struct KContinuous {
    /// Training takes per class.
    pub k: usize,
    /// gestured's F1 over detections.
    pub f1: f64,
    /// Right detections over all detections.
    pub precision: f64,
    /// Taught takes detected rightly over all taught takes.
    pub recall: f64,
    /// From a take's true end to its right detection, stream time, median.
    pub latency_ms_p50: f64,
    /// The same, 95th percentile.
    pub latency_ms_p95: f64,
    /// Isolated accuracy on the same split's test takes of the taught classes.
    pub accuracy: f64,
    /// The SPRING spotter's F1 on the same streams.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dtw_f1: Option<f64>,
    /// SPRING's precision.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dtw_precision: Option<f64>,
    /// SPRING's recall.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dtw_recall: Option<f64>,
    /// SPRING's latency, median, ms.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dtw_latency_ms_p50: Option<f64>,
    /// Taught takes in the streams, over repeats.
    pub takes: usize,
    /// Untaught takes in the streams, over repeats.
    pub untaught: usize,
}

/// The report of a continuous run.
#[derive(Clone, Debug, Serialize)]
pub struct ContinuousReport {
    /// Data set name.
    pub dataset: String,
    /// One entry per k.
    pub results: Vec<KContinuous>,
    /// Wall-clock seconds.
    pub total_s: f64,
}

/// What one split measured.
struct SplitOutcome {
    k: usize,
    gestured: Tally,
    dtw: Option<Tally>,
    correct: usize,
    tested: usize,
    untaught: usize,
}

/// Runs the continuous protocol.
pub fn evaluate(data: &Dataset, config: &Config, p: &Protocol) -> Result<ContinuousReport, EvalError> {
    let start = std::time::Instant::now();
    let splits = splits(data, p)?;
    let outcomes = parallel_map(&splits, p.threads, |s| run_split(data, config, s, p))?;
    let results =
        p.ks.iter()
            .map(|&k| {
                let at: Vec<&SplitOutcome> = outcomes.iter().filter(|o| o.k == k).collect();
                let gestured = Tally::sum(at.iter().map(|o| &o.gestured));
                let dtw = p.dtw.then(|| Tally::sum(at.iter().filter_map(|o| o.dtw.as_ref())));
                KContinuous {
                    k,
                    f1: gestured.f1(),
                    precision: gestured.precision(),
                    recall: gestured.recall(),
                    latency_ms_p50: gestured.latency_ms(0.5),
                    latency_ms_p95: gestured.latency_ms(0.95),
                    accuracy: at.iter().map(|o| o.correct as f64 / o.tested as f64).sum::<f64>() / at.len() as f64,
                    dtw_f1: dtw.as_ref().map(Tally::f1),
                    dtw_precision: dtw.as_ref().map(Tally::precision),
                    dtw_recall: dtw.as_ref().map(Tally::recall),
                    dtw_latency_ms_p50: dtw.as_ref().map(|d| d.latency_ms(0.5)),
                    takes: gestured.truths,
                    untaught: at.iter().map(|o| o.untaught).sum(),
                }
            })
            .collect();
    Ok(ContinuousReport {
        dataset: data.name.clone(),
        results,
        total_s: start.elapsed().as_secs_f64(),
    })
}

fn run_split(data: &Dataset, config: &Config, split: &Split, p: &Protocol) -> Result<SplitOutcome, EvalError> {
    let classes = &data.classes();
    let rec = |i: usize| &data.takes[i].recording;
    // Each repeat leaves another class untaught.
    let untaught = split.repeat % classes.len();
    let taught: Vec<usize> = (0..classes.len()).filter(|&c| c != untaught).collect();
    let per_class: Vec<(String, Vec<&Recording>)> = taught
        .iter()
        .map(|&c| (classes[c].clone(), split.train[c].iter().map(|&i| rec(i)).collect()))
        .collect();
    let train: Vec<&Recording> = per_class.iter().flat_map(|(_, t)| t.iter().copied()).collect();
    let (encoder, mut bank) = fit_encoder_and_bank(config, &train)?;
    // Kept with their readings: the spotter takes its stretch lengths from them.
    teach(&mut bank, &encoder, &per_class, true)?;

    // Isolated accuracy on the same test takes.
    let mut pre = encoder.preprocessor();
    let (mut correct, mut tested) = (0, 0);
    for &c in &taught {
        for &i in &split.test[c] {
            let o = pre.encode(rec(i));
            let best = best_index(&bank.scores(&o, &bank.log_likelihoods(&o))).expect("taught");
            correct += usize::from(bank.gestures()[best].name == classes[c]);
            tested += 1;
        }
    }

    let mut rng = ChaCha8Rng::seed_from_u64(p.seed ^ ((split.repeat as u64) << 20) ^ ((split.k as u64) << 40));
    let mut order: Vec<(&Recording, Option<String>)> = taught
        .iter()
        .flat_map(|&c| split.test[c].iter().map(move |&i| (rec(i), Some(classes[c].clone()))))
        .collect();
    let extra = (order.len() / TAUGHT_PER_UNTAUGHT).min(split.test[untaught].len());
    order.extend(split.test[untaught][..extra].iter().map(|&i| (rec(i), None)));
    order.shuffle(&mut rng);
    let stream = join(&order, &mut rng);

    let detections = spot(&stream, &encoder, &bank);
    let gestured = Tally::of(&stream.truth, &detections);
    let dtw = p
        .dtw
        .then(|| Tally::of(&stream.truth, &spring_detections(&stream, &per_class)));
    Ok(SplitOutcome {
        k: split.k,
        gestured,
        dtw,
        correct,
        tested,
        untaught: extra,
    })
}

/// gestured's detections on a stream.
fn spot(stream: &Continuous, encoder: &Arc<Encoder>, bank: &Bank) -> Vec<Detection> {
    let mut spotter = Spotter::new(encoder, SpotConfig::default());
    let detection = |f: Found, at_ms: f64| Detection {
        label: bank.gestures()[f.gesture].name.clone(),
        start_ms: f.start_ms,
        end_ms: f.end_ms,
        at_ms,
    };
    let mut out = Vec::new();
    for (t, v) in stream.recording.readings() {
        out.extend(spotter.push(bank, t, v).into_iter().map(|f| detection(f, t)));
    }
    let end = stream.recording.times().last().copied().unwrap_or(0.0);
    out.extend(spotter.finish().map(|f| detection(f, end)));
    out
}

/// SPRING's detections on a stream: every training take a template, overlapping matches
/// resolved after the fact in favour of the one furthest under its threshold (which
/// flatters the baseline: a live spotter could not wait).
fn spring_detections(stream: &Continuous, per_class: &[(String, Vec<&Recording>)]) -> Vec<Detection> {
    let train: Vec<&Recording> = per_class.iter().flat_map(|(_, t)| t.iter().copied()).collect();
    let stats = spring::channel_stats(&train);
    let channels = stream.recording.channels();
    let templates: Vec<(usize, Vec<f64>)> = per_class
        .iter()
        .enumerate()
        .flat_map(|(c, (_, takes))| takes.iter().map(move |r| (c, *r)))
        .map(|(c, r)| (c, spring::scaled(r, &stats)))
        .collect();
    // Full DTW between every two training takes, each pair once.
    let series: Vec<dtw::DtwSeries> = templates
        .iter()
        .map(|(_, q)| dtw::DtwSeries::scaled(channels, q.clone()))
        .collect();
    let n = templates.len();
    let mut distances = vec![0.0; n * n];
    for i in 0..n {
        for j in i + 1..n {
            let d = dtw::distance(&series[i], &series[j]);
            (distances[i * n + j], distances[j * n + i]) = (d, d);
        }
    }
    let mut matchers: Vec<(usize, spring::Spring)> = templates
        .iter()
        .enumerate()
        .map(|(i, (c, q))| {
            let (mut own, mut others) = (Vec::new(), Vec::new());
            for j in (0..n).filter(|&j| j != i) {
                let side = if templates[j].0 == *c { &mut own } else { &mut others };
                side.push(distances[i * n + j]);
            }
            let epsilon = spring::threshold(&own, &others);
            (*c, spring::Spring::new(q.clone(), channels, epsilon))
        })
        .collect();
    let series = spring::scaled(&stream.recording, &stats);
    let mut found: Vec<(usize, spring::Match, f64)> = Vec::new();
    for x in series.chunks_exact(channels) {
        for (c, m) in &mut matchers {
            if let Some(hit) = m.push(x) {
                found.push((*c, hit, hit.distance / m.epsilon().max(1e-300)));
            }
        }
    }
    found.sort_by(|a, b| a.2.total_cmp(&b.2));
    let mut kept: Vec<(usize, spring::Match)> = Vec::new();
    for (c, m, _) in found {
        if kept.iter().all(|(_, k)| m.end < k.start || m.start > k.end) {
            kept.push((c, m));
        }
    }
    let t = stream.recording.times();
    kept.into_iter()
        .map(|(c, m)| Detection {
            label: per_class[c].0.clone(),
            start_ms: t[m.start],
            end_ms: t[m.end],
            at_ms: t[m.reported.min(t.len() - 1)],
        })
        .collect()
}
