//! The shape of a Bakis model: its states, the jumps allowed, where it may end, and the
//! pace band.

use serde::{Deserialize, Serialize};

use super::pace::Pace;
use super::{HmmError, MAX_STATES};

/// The shape of a Bakis model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Topology {
    /// Number of states N.
    pub states: usize,
    /// From state i the chain may move to i, i+1, …, i+max_jump (2 in the paper).
    pub max_jump: usize,
    /// A sequence should end in one of the last `end_states` states; 0 lets it end anywhere.
    /// The constraint is soft (see [`END_PENALTY`]) so that every sequence keeps a finite
    /// likelihood, however short it is.
    pub end_states: usize,
    /// Paths keep pace with the sequence: at step t of T a path may be only within this
    /// fraction of N states of the diagonal t (N - 1) / (T - 1) (at least 1.5 states), in
    /// training as in scoring (see `pace.rs`). `None`: anywhere the jumps allow, as in the
    /// paper.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pace: Option<f64>,
}

/// Weight of ending outside the last `end_states` states: small, but never zero.
pub const END_PENALTY: f64 = 1e-4;

impl Topology {
    /// The paper's 5-state Bakis model, free to end in any state.
    pub const PAPER: Topology = Topology {
        states: 5,
        max_jump: 2,
        end_states: 0,
        pace: None,
    };

    pub(super) fn check(&self) -> Result<(), HmmError> {
        if self.states == 0 || self.states > MAX_STATES {
            return Err(HmmError::Invalid(format!(
                "{} states (allowed 1..={MAX_STATES})",
                self.states
            )));
        }
        Self::check_pace(self.pace)
    }

    /// Checks a pace band's fraction: a number above 0, where there is one.
    pub(crate) fn check_pace(pace: Option<f64>) -> Result<(), HmmError> {
        match pace {
            Some(p) if !(p.is_finite() && p > 0.0) => {
                Err(HmmError::Invalid(format!("pace must be a number above 0 (got {p})")))
            }
            _ => Ok(()),
        }
    }

    /// The open states of each step of a sequence of `t_len` steps.
    pub(super) fn pace_for(&self, t_len: usize) -> Option<Pace> {
        Pace::new(self.pace, self.states, self.max_jump, t_len)
    }

    /// Whether the topology allows the transition i → j.
    pub fn allows(&self, i: usize, j: usize) -> bool {
        j >= i && j - i <= self.max_jump && j < self.states
    }

    pub(super) fn end_weights(&self) -> Vec<f64> {
        let n = self.states;
        let e = self.end_states.min(n);
        (0..n)
            .map(|i| if e == 0 || i >= n - e { 1.0 } else { END_PENALTY })
            .collect()
    }
}
