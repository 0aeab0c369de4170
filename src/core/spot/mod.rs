//! Spotting gestures in a continuous stream of symbols, with no stillness between them
//! (Lee and Kim's threshold model, IEEE PAMI 21(10), 1999).
//!
//! Every gesture model and one threshold model run forward together, one Viterbi step per
//! symbol. A gesture path may start at any step from the best path so far (the threshold
//! model's, or a gesture that just ended), and carries the step it started at, as SPRING
//! does, so no back-pointers are kept. A gesture ending at step t is a candidate when its
//! path beats the threshold model's by more than [`SpotConfig::min_margin`]: the threshold
//! model explains any piece of any gesture, but not the order of the pieces, so only a
//! whole gesture performed in order beats it. The best candidate is reported once no
//! later end has beaten it for [`SpotConfig::delay`] steps.
//!
//! - [`threshold`]: the threshold model.
//! - [`readings`]: the spotter behind a streaming preprocessor, in stream time.

pub mod readings;
mod threshold;

use serde::{Deserialize, Serialize};

use super::hmm::{DiscreteHmm, Symbol};
use threshold::Threshold;

/// How candidates become detections.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpotConfig {
    /// Steps a candidate must stay the best before it is reported: a later end of the
    /// same gesture, or a longer gesture that contains it, may still beat it meanwhile.
    pub delay: usize,
    /// Nats by which a gesture's path must beat the threshold model's.
    pub min_margin: f64,
    /// Shortest segment, as a fraction of the gesture's shortest example.
    pub min_length: f64,
    /// Longest segment, as a multiple of the gesture's longest example.
    pub max_length: f64,
}

impl Default for SpotConfig {
    fn default() -> Self {
        Self {
            delay: 3,
            min_margin: 0.0,
            min_length: 0.5,
            max_length: 1.6,
        }
    }
}

/// A gesture the spotter looks for: its model and the lengths of its examples, in steps.
#[derive(Clone, Copy, Debug)]
pub struct Target<'a> {
    /// The gesture's model.
    pub hmm: &'a DiscreteHmm,
    /// Its shortest and longest example, in symbols.
    pub lengths: (usize, usize),
}

/// A spotted gesture: which target, from which step to which (inclusive).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spot {
    /// Index into the targets.
    pub gesture: usize,
    /// First step.
    pub start: u64,
    /// Last step.
    pub end: u64,
    /// Nats by which its path beat the threshold model's.
    pub margin: f64,
}

/// ln p, with a floor so that a zero probability does not make every later score -∞.
fn ln(p: f64) -> f64 {
    p.max(1e-300).ln()
}

/// One gesture's Viterbi column.
#[derive(Clone, Debug)]
struct Lane {
    /// Offset of its states among all states.
    first: usize,
    jump: usize,
    /// (N, jump + 1): ln a(j - d, j) at `j * (jump + 1) + d`.
    log_in: Vec<f64>,
    log_pi: Vec<f64>,
    /// The states a gesture may end in.
    ends: std::ops::Range<usize>,
    min_len: u64,
    max_len: u64,
    /// Best path score into each state, relative to the threshold model's best.
    delta: Vec<f64>,
    /// The step each state's best path started at.
    start: Vec<u64>,
}

impl Lane {
    fn new(target: &Target, first: usize, config: &SpotConfig) -> Self {
        let hmm = target.hmm;
        let (n, jump) = (hmm.n(), hmm.topology().max_jump);
        let mut log_in = vec![f64::NEG_INFINITY; n * (jump + 1)];
        for j in 0..n {
            for d in 0..=jump.min(j) {
                log_in[j * (jump + 1) + d] = ln(hmm.a(j - d, j));
            }
        }
        let end_states = match hmm.topology().end_states {
            0 => n,
            e => e.min(n),
        };
        let (lo, hi) = target.lengths;
        Self {
            first,
            jump,
            log_in,
            log_pi: (0..n).map(|i| ln(hmm.pi(i))).collect(),
            ends: n - end_states..n,
            min_len: ((lo as f64 * config.min_length).floor() as u64).max(1),
            max_len: ((hi as f64 * config.max_length).ceil() as u64).max(1),
            delta: vec![f64::NEG_INFINITY; n],
            start: vec![0; n],
        }
    }

    /// One Viterbi step: paths move on, or start from `enter` (the best score of the step
    /// before, less the cost of starting), and take the emissions `emit` (all states').
    fn step(&mut self, t: u64, enter: f64, emit: &[f64]) {
        let w = self.jump + 1;
        let e = &emit[self.first..self.first + self.delta.len()];
        // From the last state down, so that every source still holds the step before's score.
        for j in (0..self.delta.len()).rev() {
            let (mut best, mut from) = (enter + self.log_pi[j], t);
            for d in 0..=self.jump.min(j) {
                let v = self.delta[j - d] + self.log_in[j * w + d];
                if v > best {
                    (best, from) = (v, self.start[j - d]);
                }
            }
            self.delta[j] = best + e[j];
            self.start[j] = from;
        }
    }

    /// The best path ending at step t in an end state, with a length in bounds: its margin
    /// over the threshold model, and its start.
    fn end(&self, t: u64) -> Option<(f64, u64)> {
        self.ends
            .clone()
            .filter(|&j| (self.min_len..=self.max_len).contains(&(t + 1 - self.start[j])))
            .map(|j| (self.delta[j], self.start[j]))
            .max_by(|a, b| a.0.total_cmp(&b.0))
    }

    /// The best path through any end state, whatever its length (what a following gesture
    /// may start from).
    fn exit(&self) -> f64 {
        self.delta[self.ends.clone()]
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Forgets every path that started at or before `step`.
    fn forget_until(&mut self, step: u64) {
        for (d, &s) in self.delta.iter_mut().zip(&self.start) {
            if s <= step {
                *d = f64::NEG_INFINITY;
            }
        }
    }

    fn shift(&mut self, by: f64) {
        self.delta.iter_mut().for_each(|d| *d -= by);
    }
}

/// The self-transitions a model's states keep in the threshold model. A Bakis model's
/// last state has nowhere to go (a_NN = 1), which in an ergodic model would make it a trap
/// that no path leaves; it keeps the mean of the model's other self-transitions instead.
fn threshold_stays(hmm: &DiscreteHmm) -> Vec<f64> {
    let n = hmm.n();
    let mut stays: Vec<f64> = (0..n).map(|j| hmm.a(j, j)).collect();
    let others = &stays[..n - 1];
    let typical = if others.is_empty() {
        0.5
    } else {
        others.iter().sum::<f64>() / others.len() as f64
    };
    for a in &mut stays {
        if *a > MAX_STAY {
            *a = typical.min(MAX_STAY);
        }
    }
    stays
}

/// The largest self-transition a threshold state keeps.
const MAX_STAY: f64 = 0.99;

/// Spots the targets in a stream of symbols, one step at a time.
#[derive(Clone, Debug)]
pub struct Spotter {
    config: SpotConfig,
    /// Per stream, (K_s, M): ln b of every state of every target for symbol k at `k * M`.
    log_b: Vec<Vec<f64>>,
    alphabet: Vec<usize>,
    lanes: Vec<Lane>,
    threshold: Threshold,
    /// (M) this step's ln emission of every state.
    emit: Vec<f64>,
    /// Steps seen.
    t: u64,
    /// The best score of a path through a gesture's end at the step before, relative to the
    /// threshold model's best (which is 0).
    exit: f64,
    pending: Option<Spot>,
}

impl Spotter {
    /// A spotter for `targets`, which must share one alphabet.
    ///
    /// # Panics
    /// If there are no targets or their alphabets differ.
    pub fn new(targets: &[Target], config: SpotConfig) -> Self {
        let alphabet = targets.first().expect("at least one target").hmm.symbols().to_vec();
        assert!(
            targets.iter().all(|t| t.hmm.symbols() == alphabet),
            "targets must share one alphabet"
        );
        let mut lanes = Vec::new();
        let mut m = 0;
        for t in targets {
            lanes.push(Lane::new(t, m, &config));
            m += t.hmm.n();
        }
        let mut log_b: Vec<Vec<f64>> = alphabet.iter().map(|&k| vec![0.0; k * m]).collect();
        for (t, lane) in targets.iter().zip(&lanes) {
            for (s, table) in log_b.iter_mut().enumerate() {
                for j in 0..t.hmm.n() {
                    for k in 0..alphabet[s] {
                        table[k * m + lane.first + j] = ln(t.hmm.b(s, j, k));
                    }
                }
            }
        }
        let self_loops: Vec<f64> = targets.iter().flat_map(|t| threshold_stays(t.hmm)).collect();
        Self {
            config,
            log_b,
            alphabet,
            lanes,
            threshold: Threshold::new(&self_loops),
            emit: vec![0.0; m],
            t: 0,
            exit: f64::NEG_INFINITY,
            pending: None,
        }
    }

    /// Alphabet size of each stream.
    pub fn alphabet(&self) -> &[usize] {
        &self.alphabet
    }

    /// Steps seen so far.
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// Feeds one step's symbols (one per stream); returns what it lets the spotter report.
    ///
    /// # Panics
    /// If `step` has the wrong number of streams or a symbol outside the alphabet.
    pub fn push(&mut self, step: &[Symbol]) -> Vec<Spot> {
        assert_eq!(step.len(), self.alphabet.len(), "wrong number of streams");
        let m = self.emit.len();
        self.emit.fill(0.0);
        for (table, &k) in self.log_b.iter().zip(step) {
            let column = &table[k as usize * m..(k as usize + 1) * m];
            self.emit.iter_mut().zip(column).for_each(|(e, b)| *e += b);
        }
        let t = self.t;
        // Scores are kept relative to the threshold model's best, which is 0 at every step.
        // A path may start a gesture from the threshold model or from a gesture's end, as it
        // may start a threshold state, and it pays what starting a threshold state costs:
        // were starting a gesture free, the pieces of a gesture in any order would beat the
        // threshold model, which pays to move to the state that explains each piece.
        let from = if t == 0 { 0.0 } else { self.exit.max(0.0) };
        let enter = from + self.threshold.entry();
        for lane in &mut self.lanes {
            lane.step(t, enter, &self.emit);
        }
        let best = self.threshold.step(self.exit, &self.emit, t == 0);
        let mut exit = f64::NEG_INFINITY;
        let mut candidate: Option<Spot> = None;
        for (g, lane) in self.lanes.iter_mut().enumerate() {
            lane.shift(best);
            exit = exit.max(lane.exit());
            if let Some((score, start)) = lane.end(t) {
                if score > self.config.min_margin && candidate.is_none_or(|c| score > c.margin) {
                    candidate = Some(Spot {
                        gesture: g,
                        start,
                        end: t,
                        margin: score,
                    });
                }
            }
        }
        self.exit = exit;
        self.t += 1;
        self.decide(candidate, t)
    }

    fn decide(&mut self, candidate: Option<Spot>, t: u64) -> Vec<Spot> {
        let mut out = Vec::new();
        if let Some(c) = candidate {
            match self.pending {
                Some(p) if c.start > p.end => {
                    out.push(p);
                    self.pending = Some(c);
                }
                Some(p) if c.margin <= p.margin => {}
                _ => self.pending = Some(c),
            }
        }
        if let Some(p) = self.pending.filter(|p| t >= p.end + self.config.delay as u64) {
            out.push(p);
            self.pending = None;
        }
        if let Some(last) = out.last() {
            // A reported stretch is spent: no later detection may reuse its steps.
            let until = last.end;
            self.lanes.iter_mut().for_each(|l| l.forget_until(until));
        }
        out
    }

    /// Ends the stream: reports the candidate still waiting, if any.
    pub fn finish(&mut self) -> Option<Spot> {
        self.pending.take()
    }
}

#[cfg(test)]
mod tests;
