//! The bank's verdict on a gesture: the candidates ranked, the confidence V, and the
//! decision to act or to ask.

use serde::{Deserialize, Serialize};

/// When the bank acts and when it asks.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DecisionConfig {
    /// Certain only when V ≤ this (V = -1: the best model is ten times likelier than all
    /// others together). Above it, the bank asks: ambiguous.
    pub certain_v: f64,
    /// Unknown when the best log-likelihood per symbol falls this many nats below the
    /// worst of that gesture's own examples.
    pub unknown_margin: f64,
    /// Gestures are ranked by ln P(O | λ) less this × T × how far the model's breadth
    /// (its mean log-likelihood per symbol of other gestures' examples) exceeds the
    /// bank's mean (see [`Bank::scores`](super::Bank::scores)); 0 ranks by likelihood alone (the paper).
    #[serde(default)]
    pub breadth_penalty: f64,
}

impl Default for DecisionConfig {
    fn default() -> Self {
        Self {
            certain_v: -1.0,
            unknown_margin: 2.0,
            breadth_penalty: 0.0,
        }
    }
}

/// The bank's verdict on one gesture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Decision {
    /// Act on it.
    Certain,
    /// Ask: the best gestures are too close.
    Ambiguous,
    /// Ask: no known gesture explains it well.
    Unknown,
}

impl Decision {
    /// The name on the wire and on screen.
    pub fn as_str(self) -> &'static str {
        match self {
            Decision::Certain => "certain",
            Decision::Ambiguous => "ambiguous",
            Decision::Unknown => "unknown",
        }
    }
}

/// One gesture's score.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    /// Index in the bank.
    pub index: usize,
    /// ln P(O | λ), each stream counted as often as its rank weight.
    pub log_likelihood: f64,
    /// What it is ranked by: the log-likelihood less the breadth penalty.
    pub score: f64,
}

/// A scored and decided observation.
#[derive(Clone, Debug, PartialEq)]
pub struct Classification {
    /// All gestures, best first.
    pub candidates: Vec<Candidate>,
    /// V of the best gesture: log10 of the others' total likelihood over the best's;
    /// -∞ when there is only one gesture.
    pub v: f64,
    /// What to do.
    pub decision: Decision,
}

impl Classification {
    /// Index of the best gesture, if the bank has any.
    pub fn best(&self) -> Option<usize> {
        self.candidates.first().map(|c| c.index)
    }
}

/// The index of the highest of `scores`, the lowest index among equals (as
/// [`Bank::classify`](super::Bank::classify) ranks them); `None` if there are none.
pub fn best_index(scores: &[f64]) -> Option<usize> {
    (0..scores.len()).max_by(|&a, &b| scores[a].total_cmp(&scores[b]).then(b.cmp(&a)))
}

/// The paper's confidence V = log10(Σ_{i≠c} P_i / P_c) from natural-log likelihoods,
/// computed in the log domain. V < 0 means gesture `c` beats all others together.
pub fn confidence(log_likelihoods: &[f64], c: usize) -> f64 {
    let pc = log_likelihoods[c];
    let others = log_likelihoods
        .iter()
        .enumerate()
        .filter(|&(i, _)| i != c)
        .map(|(_, &l)| l);
    let m = others.clone().fold(f64::NEG_INFINITY, f64::max);
    if m == f64::NEG_INFINITY {
        return f64::NEG_INFINITY;
    }
    if pc == f64::NEG_INFINITY {
        return f64::INFINITY;
    }
    let sum: f64 = others.map(|l| (l - m).exp()).sum();
    (m + sum.ln() - pc) / std::f64::consts::LN_10
}
