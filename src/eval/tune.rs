//! Tuning the preprocessing parameters the paper tuned (section 6: the recorded gesture files
//! were used "for automated testing and tuning of system parameters"): resampling rate,
//! window length and hop, codebook size and states per gesture length, each combination
//! scored by the few-shot protocol on a recorded data set.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::{evaluate_with_progress, EvalError, Protocol};
use crate::core::config::Config;
use crate::core::model::StateRule;
use crate::dataset::Dataset;

/// The values to try for each parameter; an empty list keeps the base configuration's.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    /// Resampling rates, Hz.
    pub rate: Vec<f64>,
    /// Window lengths, frames.
    pub window: Vec<usize>,
    /// Hops, frames.
    pub hop: Vec<usize>,
    /// Factor on every codebook's size (1 keeps the base configuration's sizes).
    pub codebook: Vec<f64>,
    /// Frames per state of a new model (or the number of states, for a fixed rule).
    pub states: Vec<f64>,
}

impl Grid {
    /// A search around gestured's default: 32 combinations.
    pub fn around_default() -> Self {
        Self {
            rate: vec![20.0, 30.0],
            window: vec![2, 4],
            hop: vec![1, 2],
            codebook: vec![0.5, 1.0],
            states: vec![2.5, 4.0],
        }
    }

    /// Parses `rate=20,30 window=2,4 hop=1 codebook=0.5,1 states=2.5,4` (spaces or `;`
    /// between parameters); parameters not named keep the base configuration's value.
    pub fn parse(spec: &str) -> Result<Self, String> {
        let mut g = Grid::default();
        for part in spec.split([' ', ';']).filter(|p| !p.is_empty()) {
            let (key, values) = part
                .split_once('=')
                .ok_or_else(|| format!("{part:?}: write NAME=V1,V2,..."))?;
            let floats = || -> Result<Vec<f64>, String> {
                values
                    .split(',')
                    .map(|v| {
                        v.parse::<f64>()
                            .ok()
                            .filter(|x| x.is_finite() && *x > 0.0)
                            .ok_or_else(|| format!("{key}: {v:?} is not a positive number"))
                    })
                    .collect()
            };
            let ints = || -> Result<Vec<usize>, String> {
                values
                    .split(',')
                    .map(|v| {
                        v.parse::<usize>()
                            .ok()
                            .filter(|&x| x > 0)
                            .ok_or_else(|| format!("{key}: {v:?} is not a positive whole number"))
                    })
                    .collect()
            };
            match key {
                "rate" => g.rate = floats()?,
                "window" => g.window = ints()?,
                "hop" => g.hop = ints()?,
                "codebook" => g.codebook = floats()?,
                "states" => g.states = floats()?,
                other => {
                    return Err(format!(
                        "unknown parameter {other:?}: use rate, window, hop, codebook, states"
                    ))
                }
            }
        }
        Ok(g)
    }

    /// Every valid combination applied to `base` (a hop longer than its window is skipped),
    /// each with a key naming its values.
    pub fn candidates(&self, base: &Config) -> Vec<Candidate> {
        let p = &base.preprocess;
        let or = |v: &[f64], d: f64| if v.is_empty() { vec![d] } else { v.to_vec() };
        let or_n = |v: &[usize], d: usize| if v.is_empty() { vec![d] } else { v.to_vec() };
        let base_states = match base.model.states {
            StateRule::Fixed { states } => states as f64,
            StateRule::PerFrames { frames_per_state, .. } => frames_per_state,
        };
        let mut out = Vec::new();
        for &rate in &or(&self.rate, p.resample_hz) {
            for &window in &or_n(&self.window, p.window) {
                for &hop in &or_n(&self.hop, p.hop) {
                    if hop > window {
                        continue;
                    }
                    for &codebook in &or(&self.codebook, 1.0) {
                        for &states in &or(&self.states, base_states) {
                            let mut c = base.clone();
                            c.preprocess.resample_hz = rate;
                            if !self.rate.is_empty() {
                                // The rate tried is the rate used, however short the takes.
                                c.preprocess.min_frames = None;
                            }
                            c.preprocess.window = window;
                            c.preprocess.hop = hop;
                            for s in &mut c.preprocess.streams {
                                let scaled = (s.codebook_size as f64 * codebook).round() as usize;
                                s.codebook_size = scaled.clamp(2, crate::core::vq::MAX_CODEBOOK);
                            }
                            match &mut c.model.states {
                                StateRule::Fixed { states: n } => *n = (states.round() as usize).max(1),
                                StateRule::PerFrames { frames_per_state, .. } => *frames_per_state = states,
                            }
                            out.push(Candidate {
                                key: format!(
                                    "rate={rate} window={window} hop={hop} codebook={codebook} states={states}"
                                ),
                                config: c,
                            });
                        }
                    }
                }
            }
        }
        out
    }
}

/// One combination to score.
#[derive(Clone, Debug)]
pub struct Candidate {
    /// Its values, as `rate=30 window=2 hop=1 codebook=64 states=2.5`.
    pub key: String,
    /// The configuration.
    pub config: Config,
}

/// How one combination scored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Its values.
    pub key: String,
    /// Mean accuracy over the protocol's k.
    pub accuracy: f64,
    /// Accuracy at each k.
    pub per_k: Vec<f64>,
    /// Seconds it took.
    pub seconds: f64,
}

/// Scores one combination by the few-shot protocol (without the DTW baseline).
pub fn score(data: &Dataset, candidate: &Candidate, protocol: &Protocol) -> Result<Row, EvalError> {
    let t0 = Instant::now();
    let protocol = Protocol {
        dtw: false,
        ..protocol.clone()
    };
    let report = evaluate_with_progress(data, &candidate.config, &protocol, |_, _| {})?;
    let per_k: Vec<f64> = report.results.iter().map(|r| r.accuracy).collect();
    Ok(Row {
        key: candidate.key.clone(),
        accuracy: per_k.iter().sum::<f64>() / per_k.len().max(1) as f64,
        per_k,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// Rows best first (ties: the faster first).
pub fn ranked(mut rows: Vec<Row>) -> Vec<Row> {
    rows.sort_by(|a, b| b.accuracy.total_cmp(&a.accuracy).then(a.seconds.total_cmp(&b.seconds)));
    rows
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::config::Preset;

    #[test]
    fn the_grid_parses_and_expands_over_the_base() {
        let g = Grid::parse("rate=10,20 hop=1,4;window=2").unwrap();
        assert_eq!(g.rate, [10.0, 20.0]);
        let c = g.candidates(&Preset::Default.config());
        // hop 4 > window 2 is skipped: 2 rates x 1 hop.
        assert_eq!(c.len(), 2);
        assert_eq!(c[1].config.preprocess.resample_hz, 20.0);
        assert_eq!(c[0].key, "rate=10 window=2 hop=1 codebook=1 states=2.5");
        let c = Grid::parse("codebook=2").unwrap().candidates(&Preset::Default.config());
        let sizes: Vec<usize> = c[0].config.preprocess.streams.iter().map(|s| s.codebook_size).collect();
        let base: Vec<usize> = Preset::Default
            .config()
            .preprocess
            .streams
            .iter()
            .map(|s| s.codebook_size * 2)
            .collect();
        assert_eq!(sizes, base, "every codebook doubles");
        assert_eq!(Grid::around_default().candidates(&Preset::Default.config()).len(), 32);
        assert!(Grid::parse("rate=fast").is_err());
        assert!(Grid::parse("speed=1").is_err());
        assert!(Grid::parse("window=0").is_err());
        assert!(Grid::parse("rate").is_err());
    }
}
