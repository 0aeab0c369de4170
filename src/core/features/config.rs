//! What the preprocessor is configured with, and the checks that it can work.

use serde::{Deserialize, Serialize};

use crate::core::dsp::Feature;
use crate::core::BadSetting;

/// How each channel is shifted before features are taken. Channels are always divided by
/// a per-channel scale fitted with the codebook, so that channels of different units weigh
/// alike.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Normalization {
    /// Subtract the training data's per-channel mean: absolute posture matters.
    Global,
    /// Subtract the gesture's first reading: only movement from where the gesture started
    /// matters, so the same gesture made from another starting posture looks the same.
    Start,
    /// Subtract nothing (the paper): a joint angle's size then survives the power
    /// spectrum, whose DC bin is the window mean squared.
    None,
    /// Normalise each channel over the whole gesture (its resampled frames): subtract the
    /// gesture's mean, and divide by its spread where that is larger than the fitted
    /// scale. A large or a small performance of the same move then looks the same, while
    /// a channel that barely moves is not blown up into noise (1-NN DTW's per-take
    /// z-normalisation does that). It needs the whole gesture, so windows are emitted when
    /// the gesture ends, not as it arrives.
    Take,
    /// As [`Normalization::Take`], but every channel is divided by one spread, the
    /// largest channel's (in units of its fitted scale, floored at
    /// [`SHARED_SPREAD_FLOOR`]): the channels keep their sizes relative to one another,
    /// so a move mostly along x with a little along y stays so, where `Take` would blow
    /// the y up to the x's size. The default.
    TakeShared,
}

impl Normalization {
    /// Whether the whole gesture is held and normalised at its end.
    pub fn holds_gesture(self) -> bool {
        matches!(self, Normalization::Take | Normalization::TakeShared)
    }
}

/// The floor of a channel's spread under [`Normalization::Take`], in units of the
/// channel's fitted scale (measured: 0.3 and 0.6 lose on NATOPS, which has channels
/// that barely move, and gain nothing elsewhere).
pub const TAKE_SPREAD_FLOOR: f64 = 1.0;

/// The floor of the one spread under [`Normalization::TakeShared`], in units of the
/// fitted scale of the channel it is taken from. Lower than [`TAKE_SPREAD_FLOOR`]: with
/// one spread a still channel is never blown up on its own, and the floor only keeps a
/// gesture that barely moves at all from being, so small and slow performances are sized
/// like the rest (measured against 1.0: CagliariMidAir3D +.02 to +.035 at k = 1 to 4, the
/// other sets within ±.01; 0.25 costs BasicMotions, whose resting class barely moves,
/// .03-.05; 0.75 gives back .009-.014 of CagliariMidAir3D's gain at k = 1 to 4).
pub const SHARED_SPREAD_FLOOR: f64 = 0.5;

/// The highest resampling rate a config may ask for, in Hz.
pub const MAX_RESAMPLE_HZ: f64 = 10_000.0;

/// The most frames [`PreprocessConfig::min_frames`] may ask for.
pub const MAX_MIN_FRAMES: usize = 10_000;

/// Trimming the still lead-in and tail of a gesture before it is normalised: a take from a
/// data set, or a segment with the segmenter's pre-roll, starts and ends at rest, and every
/// gesture's model would otherwise spend states on that rest. Relative to the gesture's own
/// motion, so it needs no threshold in the sensor's units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trim {
    /// A frame moves when its speed exceeds this fraction of the gesture's 90th-percentile
    /// frame speed. Speed is the root sum of squares of the channels' changes, each in
    /// units of the spread the normalisation divides it by (floored at
    /// [`TAKE_SPREAD_FLOOR`], or shared and floored at [`SHARED_SPREAD_FLOOR`] under
    /// [`Normalization::TakeShared`]), so a channel that barely moves adds no noise.
    pub fraction: f64,
    /// Still frames kept before the first moving frame and after the last.
    pub margin: usize,
}

/// One symbol stream: which features feed its codebook, and the codebook's size.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StreamSpec {
    /// Features concatenated into this stream's vectors.
    pub features: Vec<Feature>,
    /// Codewords K in this stream's codebook.
    pub codebook_size: usize,
    /// Channels per codebook: `None` quantises all channels together; `Some(g)` splits
    /// them into groups of g consecutive channels (the last may be smaller), each with a
    /// codebook of its own and a symbol stream of its own (paper section 8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channels_per_codebook: Option<usize>,
    /// Whether this stream's fit counts in the unknown decision (at least one stream's
    /// must; see [`crate::core::bank::FitStreams`]).
    #[serde(default = "crate::core::yes", skip_serializing_if = "crate::core::is_true")]
    pub judges_fit: bool,
    /// How many times gestures are ranked by this stream's emission probabilities (an
    /// exponent on them, 1 to [`MAX_RANK_WEIGHT`]). Training and the unknown decision
    /// count every stream once; see [`crate::core::bank::RankWeights`].
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub rank_weight: u32,
}

/// The largest [`StreamSpec::rank_weight`].
pub const MAX_RANK_WEIGHT: u32 = 8;

fn one() -> u32 {
    1
}

fn is_one(w: &u32) -> bool {
    *w == 1
}

/// Preprocessing parameters (the ones the paper tuned, and a few it did not have).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PreprocessConfig {
    /// Resampling rate of the cubic interpolator, in Hz.
    pub resample_hz: f64,
    /// Frames per analysis window W (the paper used 4-8).
    pub window: usize,
    /// Frames between the starts of consecutive windows.
    pub hop: usize,
    /// How channels are centred.
    pub normalization: Normalization,
    /// Trim each gesture's still ends (needs a normalisation that holds the whole gesture,
    /// [`Normalization::holds_gesture`]); `None`: keep every frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trim: Option<Trim>,
    /// Frames the median training recording must span. When a codebook is fitted,
    /// `resample_hz` is raised (never lowered) until it does, and the fitted encoder keeps
    /// the raised rate: a data set whose gestures take a fraction of a second, or whose
    /// time stamps are synthesised at a nominal rate, would otherwise give a handful of
    /// frames per gesture. `None`: the rate is used as given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_frames: Option<usize>,
    /// The symbol streams; more than one makes a multi-stream HMM.
    pub streams: Vec<StreamSpec>,
}

/// A preprocessing configuration that cannot work.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ConfigError {
    /// A parameter outside its range.
    #[error("invalid preprocessing config: {0}")]
    Setting(#[from] BadSetting),
    /// A trim without a normalisation that holds the whole gesture.
    #[error(
        "invalid preprocessing config: trim needs the take or take_shared normalization, which holds the whole gesture"
    )]
    TrimNeedsWholeGesture,
    /// No symbol streams.
    #[error("invalid preprocessing config: no symbol streams")]
    NoStreams,
    /// No stream judges the fit.
    #[error("invalid preprocessing config: no stream judges the fit (judges_fit)")]
    NoFitJudge,
    /// A stream with no features.
    #[error("invalid preprocessing config: stream {0} has no features")]
    NoFeatures(usize),
}

/// A parameter outside its range, `range`.
fn out_of_range(
    what: impl Into<String>,
    value: impl std::fmt::Display,
    range: impl std::fmt::Display,
) -> Result<(), ConfigError> {
    Err(BadSetting::new(what, format!("in {range}"), value).into())
}

impl PreprocessConfig {
    /// Checks every parameter's range.
    pub fn check(&self) -> Result<(), ConfigError> {
        if !(self.resample_hz.is_finite() && self.resample_hz > 0.0 && self.resample_hz <= MAX_RESAMPLE_HZ) {
            return out_of_range("resample_hz", self.resample_hz, format!("(0, {MAX_RESAMPLE_HZ}]"));
        }
        if !(1..=256).contains(&self.window) {
            return out_of_range("window", self.window, "1..=256");
        }
        if !(1..=self.window).contains(&self.hop) {
            return out_of_range("hop", self.hop, "1..=window");
        }
        if let Some(t) = self.trim {
            if !self.normalization.holds_gesture() {
                return Err(ConfigError::TrimNeedsWholeGesture);
            }
            if !(t.fraction.is_finite() && (0.0..1.0).contains(&t.fraction)) {
                return out_of_range("trim fraction", t.fraction, "[0, 1)");
            }
        }
        if let Some(f) = self.min_frames.filter(|f| !(2..=MAX_MIN_FRAMES).contains(f)) {
            return out_of_range("min_frames", f, format!("2..={MAX_MIN_FRAMES}"));
        }
        if self.streams.is_empty() {
            return Err(ConfigError::NoStreams);
        }
        if !self.streams.iter().any(|s| s.judges_fit) {
            return Err(ConfigError::NoFitJudge);
        }
        for (i, s) in self.streams.iter().enumerate() {
            if s.features.is_empty() {
                return Err(ConfigError::NoFeatures(i));
            }
            if s.channels_per_codebook == Some(0) {
                return out_of_range(format!("stream {i} channels_per_codebook"), 0, "1 and up");
            }
            if !(1..=crate::core::vq::MAX_CODEBOOK).contains(&s.codebook_size) {
                return out_of_range(
                    format!("stream {i} codebook size"),
                    s.codebook_size,
                    format!("1..={}", crate::core::vq::MAX_CODEBOOK),
                );
            }
            if !(1..=MAX_RANK_WEIGHT).contains(&s.rank_weight) {
                return out_of_range(
                    format!("stream {i} rank_weight"),
                    s.rank_weight,
                    format!("1..={MAX_RANK_WEIGHT}"),
                );
            }
        }
        Ok(())
    }

    /// The resampling rate for training recordings whose median lasts `median_ms`:
    /// `resample_hz`, raised so that the median spans `min_frames` frames (at most to the
    /// highest rate [`Self::check`] allows).
    pub fn rate_for(&self, median_ms: f64) -> f64 {
        match self.min_frames {
            Some(frames) if median_ms > 0.0 => {
                let needed = (frames - 1) as f64 * 1000.0 / median_ms;
                self.resample_hz.max(needed.min(MAX_RESAMPLE_HZ))
            }
            _ => self.resample_hz,
        }
    }

    /// Channels per codebook of a stream spec, for `channels` channels.
    fn group(spec: &StreamSpec, channels: usize) -> usize {
        spec.channels_per_codebook.unwrap_or(channels).clamp(1, channels)
    }

    /// Per codebook, in order, the stream spec it comes from.
    pub fn codebook_specs(&self, channels: usize) -> Vec<&StreamSpec> {
        self.streams
            .iter()
            .flat_map(|s| std::iter::repeat_n(s, channels.div_ceil(Self::group(s, channels))))
            .collect()
    }

    /// For each codebook, the positions in a window's feature vector that feed it. The
    /// vector holds the streams' blocks in order; a block holds its features in order,
    /// each as `width` values per channel, channel by channel.
    pub fn codebook_inputs(&self, channels: usize) -> Vec<Vec<usize>> {
        let mut inputs = Vec::new();
        let mut block = 0;
        for s in &self.streams {
            let group = Self::group(s, channels);
            for first in (0..channels).step_by(group) {
                let mut at = block;
                let mut idx = Vec::new();
                for f in &s.features {
                    let w = f.width(self.window);
                    for ch in first..(first + group).min(channels) {
                        idx.extend(at + ch * w..at + (ch + 1) * w);
                    }
                    at += w * channels;
                }
                inputs.push(idx);
            }
            block += s
                .features
                .iter()
                .map(|f| f.width(self.window) * channels)
                .sum::<usize>();
        }
        inputs
    }
}
