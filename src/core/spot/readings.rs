//! The spotter behind a streaming preprocessor: readings in, spotted gestures out, with
//! their start and end in the stream's own time.

use std::sync::Arc;

use super::{Spot, Spotter};
use crate::core::encoder::{Encoder, Preprocessor};

/// Why a preprocessor cannot feed a spotter.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SpotError {
    /// The normalisation waits for a gesture's end, which a continuous stream never has.
    #[error("the codebook normalises over whole gestures ({0:?}); spotting needs one that works as readings arrive")]
    HoldsGesture(crate::core::features::Normalization),
    /// The codebook's alphabet is not the models'.
    #[error("the codebook's alphabet {codebook:?} is not the models' {models:?}")]
    Alphabet {
        /// The codebook's.
        codebook: Vec<usize>,
        /// The models'.
        models: Vec<usize>,
    },
}

/// A spotted gesture in stream time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimedSpot {
    /// Index into the spotter's targets.
    pub gesture: usize,
    /// Time of the first frame of its first window, ms.
    pub start_ms: f64,
    /// Time of the last frame of its last window, ms.
    pub end_ms: f64,
    /// Nats by which it beat the threshold model.
    pub margin: f64,
}

/// Spots gestures in a stream of readings.
#[derive(Clone, Debug)]
pub struct ReadingSpotter {
    pre: Preprocessor,
    spotter: Spotter,
    /// Time of the stream's first reading.
    t0: Option<f64>,
    period_ms: f64,
    window: u64,
    hop: u64,
}

impl ReadingSpotter {
    /// A spotter reading through `encoder`, which must work as readings arrive and share
    /// the spotter's alphabet.
    pub fn new(encoder: &Arc<Encoder>, spotter: Spotter) -> Result<Self, SpotError> {
        let config = encoder.config();
        if config.normalization.holds_gesture() {
            return Err(SpotError::HoldsGesture(config.normalization));
        }
        if encoder.alphabet() != spotter.alphabet() {
            return Err(SpotError::Alphabet {
                codebook: encoder.alphabet(),
                models: spotter.alphabet().to_vec(),
            });
        }
        Ok(Self {
            pre: encoder.preprocessor(),
            period_ms: 1000.0 / config.resample_hz,
            window: config.window as u64,
            hop: config.hop as u64,
            spotter,
            t0: None,
        })
    }

    /// Feeds one reading; returns the gestures it lets the spotter report.
    ///
    /// # Panics
    /// If `values` does not have the codebook's channel count.
    pub fn push(&mut self, t_ms: f64, values: &[f64]) -> Vec<TimedSpot> {
        self.t0.get_or_insert(t_ms);
        let mut spots = Vec::new();
        let spotter = &mut self.spotter;
        self.pre.push(t_ms, values, |step| spots.extend(spotter.push(step)));
        spots.into_iter().map(|s| self.timed(s)).collect()
    }

    /// Ends the stream: reports the candidate still waiting, if any.
    pub fn finish(&mut self) -> Option<TimedSpot> {
        let spot = self.spotter.finish()?;
        Some(self.timed(spot))
    }

    fn timed(&self, s: Spot) -> TimedSpot {
        let t0 = self.t0.unwrap_or(0.0);
        let frame_ms = |frame: u64| t0 + frame as f64 * self.period_ms;
        TimedSpot {
            gesture: s.gesture,
            start_ms: frame_ms(s.start * self.hop),
            end_ms: frame_ms(s.end * self.hop + self.window - 1),
            margin: s.margin,
        }
    }
}
