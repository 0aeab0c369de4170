//! The recognition core: pure computation, no I/O, no logging, no async.
//!
//! Data flows through it in this order (paper Figures 1 and 2):
//!
//! - [`segment`]: a stream of readings → gestures.
//! - [`resample`], [`dsp`], [`features`]: a gesture's readings → feature vectors.
//! - [`vq`]: feature vectors → symbols, and LBG codebook training.
//! - [`encoder`]: the fitted preprocessor (all of the above, saved as one codebook file).
//! - [`hmm`]: discrete Bakis HMMs, forward, Viterbi, Baum-Welch.
//! - [`model`]: how a gesture's HMM is shaped, trained and smoothed.
//! - [`bank`]: the gesture bank, confidence V and the act-or-ask decision.
//! - [`refit`]: a codebook a bank fits from its own examples, for a device with none.
//! - [`spot`]: finding gestures in a continuous stream, with no stillness between them.
//! - [`config`]: complete configurations and named presets.

pub mod bank;
pub mod config;
pub mod dsp;
pub mod encoder;
pub mod features;
pub mod hmm;
pub mod model;
pub mod recording;
pub mod refit;
pub mod resample;
pub mod segment;
pub mod spot;
pub mod vq;

/// A setting outside what it may be: the checks of every configuration in the core say
/// which, what it must be, and what it was.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{setting} must be {must} (got {got})")]
pub struct BadSetting {
    /// The setting (with its stream, for a stream's).
    pub setting: String,
    /// What it may be.
    pub must: String,
    /// What it was.
    pub got: String,
}

impl BadSetting {
    /// `setting` must be `must`; it was `got`.
    pub fn new(setting: impl Into<String>, must: impl Into<String>, got: impl std::fmt::Display) -> Self {
        Self {
            setting: setting.into(),
            must: must.into(),
            got: got.to_string(),
        }
    }
}

/// Serde default of a flag that was on before files stored it.
pub(crate) fn yes() -> bool {
    true
}

/// Serde's skip test for a flag that is on (the default).
pub(crate) fn is_true(b: &bool) -> bool {
    *b
}
