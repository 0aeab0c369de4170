//! One gesture as the bank keeps it: its name, model, examples (each with where it came
//! from) and action.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::core::hmm::{DiscreteHmm, Observations};
use crate::core::recording::Recording;

use super::{BankError, FitStreams};

/// Longest gesture name, in bytes.
pub const MAX_NAME_LEN: usize = 64;

/// Where an example came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Origin {
    /// A user confirmed the system's guess.
    Confirmed,
    /// A user corrected the guess to this gesture.
    Corrected,
    /// A user named it as a new gesture.
    Named,
    /// Added automatically after a certain recognition.
    Auto,
    /// Loaded from a data set or by a tool.
    Imported,
}

impl Origin {
    /// Whether a person vouched for the example (everything but [`Origin::Auto`]): these
    /// are the ground truth the drift safeguard measures the model against.
    pub fn is_user(self) -> bool {
        self != Origin::Auto
    }
}

/// What to do when a gesture is recognised: a command line for a target (a robot
/// controller, say). The bank only stores it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Action {
    /// The command line to send.
    pub command: String,
    /// Where to send it; `None` means the configured default endpoint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<String>,
}

/// The longest action command, in bytes.
pub const MAX_COMMAND: usize = 1024;

/// An action that cannot be sent as it is meant.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ActionError {
    /// An empty command, or one of more than one line, or with control characters.
    #[error("an action's command must be one line, not empty, with no control characters (got {0:?})")]
    NotOneLine(String),
    /// A command of more than [`MAX_COMMAND`] bytes.
    #[error("an action's command may have at most {MAX_COMMAND} bytes (got {0})")]
    TooLong(usize),
    /// A target not of the form host:port.
    #[error("an action's target must be host:port, not {0:?}")]
    BadTarget(String),
}

impl Action {
    /// Checks that the action can be sent as it is meant: a command of one non-empty line
    /// of at most [`MAX_COMMAND`] bytes with no control characters (it goes to the robot as
    /// one line, and a line break inside would make it two commands, or a terminal's escape
    /// could act on the robot's console), and a target, if any, of the form host:port with
    /// a port of 1-65535.
    pub fn check(&self) -> Result<(), ActionError> {
        let control = |c: char| c.is_control() || c == '\u{2028}' || c == '\u{2029}';
        if self.command.trim().is_empty() || self.command.contains(control) {
            return Err(ActionError::NotOneLine(self.command.clone()));
        }
        if self.command.len() > MAX_COMMAND {
            return Err(ActionError::TooLong(self.command.len()));
        }
        if let Some(target) = &self.target {
            let port = target
                .rsplit_once(':')
                .filter(|(host, _)| !host.is_empty() && !host.contains(char::is_whitespace));
            if !port.is_some_and(|(_, p)| p.parse::<u16>().is_ok_and(|p| p > 0)) {
                return Err(ActionError::BadTarget(target.clone()));
            }
        }
        Ok(())
    }
}

/// One example of a gesture.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Example {
    /// Unique in its bank, increasing with time; 0 until the bank assigns one.
    #[serde(default)]
    pub id: u64,
    /// Its symbols under the bank's encoder.
    pub symbols: Observations,
    /// The raw readings, kept so that a new codebook can re-encode the example (shared:
    /// they are the bulk of a bank, and copies of a bank are taken to train and to write
    /// snapshots off the recognizer's thread).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording: Option<Arc<Recording>>,
    /// Where it came from.
    pub origin: Origin,
    /// When it was added, in milliseconds since the Unix epoch (given by the caller).
    pub added_ms: u64,
}

impl Example {
    /// An example without an id yet: the bank gives it one when it learns it.
    pub fn new(symbols: Observations, recording: Option<Recording>, origin: Origin, added_ms: u64) -> Self {
        Self {
            id: 0,
            symbols,
            recording: recording.map(Arc::new),
            origin,
            added_ms,
        }
    }
}

/// A gesture: its name, model, examples and action.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gesture {
    /// Unique name.
    pub name: String,
    /// The model scored for recognition.
    pub hmm: DiscreteHmm,
    /// Every example it was trained on, oldest first.
    pub examples: Vec<Example>,
    /// Performed when the gesture is recognised with certainty.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action: Option<Action>,
    /// Lowest log-likelihood per symbol of its own examples: the yardstick for "unknown".
    pub self_score: f64,
    /// Whether certain recognitions of it add examples (when the bank's switch is on too).
    #[serde(default = "crate::core::yes")]
    pub auto_learn: bool,
    /// The drift safeguard's reference: the mean log-likelihood per symbol of its
    /// user-given examples under a model trained on them alone, as of the last one added.
    /// `None` in banks written before it existed (then: their fit under the current model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<f64>,
}

impl Gesture {
    /// How far `o` fits this gesture's model above (+) or below (-) the worst of its own
    /// examples, in nats per symbol over the fit streams. Below minus the unknown margin,
    /// the bank says unknown.
    pub fn fit_gap(&self, o: &Observations, streams: &FitStreams) -> f64 {
        streams.fit(&self.hmm, o) - self.self_score
    }

    pub(super) fn refresh_self_score(&mut self, streams: &FitStreams) {
        let model = streams.model(&self.hmm);
        self.self_score = self
            .examples
            .iter()
            .map(|e| model.fit(&e.symbols))
            .fold(f64::INFINITY, f64::min);
    }

    pub(super) fn observations(&self) -> Vec<&Observations> {
        self.examples.iter().map(|e| &e.symbols).collect()
    }

    /// Mean log-likelihood per symbol of its user-given examples under its model; `None`
    /// when it has none.
    pub fn user_fit(&self, streams: &FitStreams) -> Option<f64> {
        mean_user_fit(&self.hmm, self.examples.iter(), streams)
    }
}

pub(super) fn mean_user_fit<'a>(
    hmm: &DiscreteHmm,
    examples: impl Iterator<Item = &'a Example>,
    streams: &FitStreams,
) -> Option<f64> {
    let model = streams.model(hmm);
    let (sum, n) = examples
        .filter(|e| e.origin.is_user())
        .map(|e| model.fit(&e.symbols))
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| sum / n as f64)
}

pub(super) fn per_symbol(ll: f64, len: usize) -> f64 {
    ll / len.max(1) as f64
}

/// Checks a gesture name: 1-64 bytes of ASCII letters, digits, '_', '-' and '.'.
pub fn check_name(name: &str) -> Result<(), BankError> {
    let ok = !name.is_empty()
        && name.len() <= MAX_NAME_LEN
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b"_-.".contains(&b));
    if ok {
        Ok(())
    } else {
        Err(BankError::BadName(name.into()))
    }
}
