//! Spotting gestures in a continuous stream, with no stillness between them.
//!
//! Every [`SpotConfig::every_ms`] of stream time, the bank classifies the stretches that end
//! now and last about as long as its gestures' examples, exactly as it classifies a gesture
//! the stillness segmenter cut. Of the stretches it does not call unknown, the one it is
//! most confident of (lowest V per symbol, paper section 6) is the candidate; the best candidate is
//! reported once no later stretch has beaten it for [`SpotConfig::delay`] evaluations, and
//! what it covered is spent: no later detection may start inside it.
//!
//! Classifying whole stretches keeps the bank's normalisation over a gesture and needs no
//! model or codebook beyond those taught. A threshold-model spotter (Lee and Kim 1999)
//! over symbols from a streaming codebook, which needs both, was measured against it and
//! did as well only on one set at one k (docs/SPOTTING.md).

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::core::bank::{Bank, Classification, Decision};
use crate::core::encoder::{Encoder, Preprocessor};
use crate::core::hmm::Observations;
use crate::core::recording::Recording;

/// When and what the spotter evaluates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpotConfig {
    /// Stream time between evaluations, ms.
    pub every_ms: f64,
    /// Evaluations a candidate must stay the best before it is reported.
    pub delay: usize,
    /// The stretches tried, as fractions of each gesture's median example duration.
    pub lengths: Vec<f64>,
    /// Candidate lengths closer than this are tried once, ms.
    pub length_step_ms: f64,
}

impl Default for SpotConfig {
    fn default() -> Self {
        Self {
            every_ms: 100.0,
            delay: 2,
            lengths: vec![0.7, 0.85, 1.0, 1.15, 1.3],
            length_step_ms: 50.0,
        }
    }
}

/// A spotted gesture.
#[derive(Clone, Debug, PartialEq)]
pub struct Found {
    /// Its index in the bank.
    pub gesture: usize,
    /// Its stretch of the stream, ms.
    pub start_ms: f64,
    /// Its stretch of the stream, ms.
    pub end_ms: f64,
    /// The bank's classification of the stretch (its best candidate is `gesture`).
    pub classification: Classification,
    /// The stretch's readings.
    pub recording: Recording,
    /// Their symbols.
    pub symbols: Observations,
}

impl Found {
    /// The bank's confidence V in it (paper section 6: lower is surer), per symbol: V grows
    /// with a stretch's length, so stretches of different lengths are compared by this.
    pub fn v_per_symbol(&self) -> f64 {
        self.classification.v / self.symbols.len() as f64
    }
}

/// Spots a bank's gestures in a stream of readings.
#[derive(Clone, Debug)]
pub struct Spotter {
    config: SpotConfig,
    pre: Preprocessor,
    /// The stretch lengths tried, ms, shortest first.
    lengths_ms: Vec<f64>,
    /// The bank's examples when `lengths_ms` was worked out: their count and the sum of
    /// their ids (ids are never reused, so an example replaced at the bound changes it).
    lengths_for: (usize, u64),
    /// The readings of the longest stretch.
    buffer: Recording,
    next_eval_ms: Option<f64>,
    /// Nothing before this time may be reported again.
    spent_ms: f64,
    pending: Option<Found>,
    /// Evaluations since the pending candidate last improved.
    waited: usize,
}

impl Spotter {
    /// A spotter reading through `encoder`, the codebook of the banks it is given.
    pub fn new(encoder: &Arc<Encoder>, config: SpotConfig) -> Self {
        Self {
            pre: encoder.preprocessor(),
            lengths_ms: Vec::new(),
            lengths_for: (0, 0),
            buffer: Recording::empty(encoder.channels()),
            next_eval_ms: None,
            spent_ms: f64::NEG_INFINITY,
            pending: None,
            waited: 0,
            config,
        }
    }

    /// Feeds one reading; returns what it lets the spotter report.
    ///
    /// # Panics
    /// If `values` does not have the codebook's channel count.
    pub fn push(&mut self, bank: &Bank, t_ms: f64, values: &[f64]) -> Vec<Found> {
        // Looking the bank's examples over is cheap beside an evaluation, not beside a
        // reading: it is done at each evaluation, and until there are lengths at all.
        let due = self.next_eval_ms.is_none_or(|next| t_ms >= next);
        if due || self.lengths_ms.is_empty() {
            self.fit_lengths(bank);
        }
        self.buffer.push(t_ms, values);
        let longest = self.lengths_ms.last().copied().unwrap_or(0.0);
        let keep_from = t_ms - longest;
        if self.buffer.times().first().is_some_and(|&t| t < keep_from - longest) {
            // Drop in bulk, so that each reading is copied a bounded number of times.
            self.buffer = self.buffer.between(keep_from, f64::INFINITY);
        }
        let next = *self.next_eval_ms.get_or_insert(t_ms + self.config.every_ms);
        if t_ms < next {
            return Vec::new();
        }
        self.next_eval_ms = Some(t_ms + self.config.every_ms);
        let candidate = self.best_ending(bank, t_ms);
        self.decide(candidate)
    }

    /// Works the stretch lengths out again when the bank's gestures or examples changed:
    /// each gesture's median example duration times each of [`SpotConfig::lengths`].
    /// Examples kept without their readings do not count.
    fn fit_lengths(&mut self, bank: &Bank) {
        let key = bank
            .gestures()
            .iter()
            .flat_map(|g| &g.examples)
            .fold((0, 0u64), |(n, ids), e| (n + 1, ids.wrapping_add(e.id)));
        if key == self.lengths_for {
            return;
        }
        self.lengths_for = key;
        let config = &self.config;
        let mut lengths: Vec<f64> = bank
            .gestures()
            .iter()
            .filter_map(|g| {
                let mut d: Vec<f64> = g
                    .examples
                    .iter()
                    .filter_map(|e| e.recording.as_ref())
                    .map(|r| r.duration_ms())
                    .collect();
                d.sort_by(f64::total_cmp);
                d.get(d.len() / 2).copied()
            })
            .flat_map(|d| config.lengths.iter().map(move |f| f * d))
            .filter(|l| *l > 0.0)
            .map(|l| (l / config.length_step_ms).round().max(1.0) * config.length_step_ms)
            .collect();
        lengths.sort_by(f64::total_cmp);
        lengths.dedup();
        self.lengths_ms = lengths;
    }

    /// Readings it holds (at most those of its longest stretch, twice over).
    pub fn held(&self) -> usize {
        self.buffer.len()
    }

    /// Forgets the readings it holds (the server is over its limit of readings held); the
    /// stretches that end in the next moments are shorter for it.
    pub fn drop_readings(&mut self) {
        self.buffer = Recording::empty(self.buffer.channels());
    }

    /// Ends the stream: reports the candidate still waiting, if any.
    pub fn finish(&mut self) -> Option<Found> {
        self.pending.take()
    }

    /// The stretch ending at `end_ms` that the bank is most confident of, of those it
    /// does not call unknown.
    fn best_ending(&mut self, bank: &Bank, end_ms: f64) -> Option<Found> {
        if bank.is_empty() {
            return None;
        }
        let first = self.buffer.times().first().copied()?;
        let mut best: Option<Found> = None;
        for &len in &self.lengths_ms {
            let start = end_ms - len;
            if start < first || start < self.spent_ms {
                continue;
            }
            let segment = self.buffer.between(start, end_ms);
            if segment.len() < 2 {
                continue;
            }
            let o = self.pre.encode(&segment);
            if bank.check_observation(&o).is_err() {
                continue;
            }
            let c = bank.classify(&o);
            let Some(g) = c.best() else { continue };
            if c.decision == Decision::Unknown {
                continue;
            }
            let found = Found {
                gesture: g,
                start_ms: start,
                end_ms,
                classification: c,
                recording: segment,
                symbols: o,
            };
            // Per symbol: otherwise the longest stretch would win, reaching into the
            // gestures either side.
            if best.as_ref().is_none_or(|b| found.v_per_symbol() < b.v_per_symbol()) {
                best = Some(found);
            }
        }
        best
    }

    fn decide(&mut self, candidate: Option<Found>) -> Vec<Found> {
        let mut out = Vec::new();
        self.waited += 1;
        if let Some(c) = candidate {
            match &self.pending {
                Some(p) if c.start_ms >= p.end_ms => {
                    out.extend(self.pending.replace(c));
                    self.waited = 0;
                }
                Some(p) if c.v_per_symbol() >= p.v_per_symbol() => {}
                _ => {
                    self.pending = Some(c);
                    self.waited = 0;
                }
            }
        }
        if self.waited >= self.config.delay {
            out.extend(self.pending.take());
        }
        if let Some(last) = out.last() {
            self.spent_ms = last.end_ms;
        }
        out
    }
}

#[cfg(test)]
mod tests;
