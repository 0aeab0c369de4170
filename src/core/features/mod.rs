//! The preprocessor up to the quantiser, as a streaming filter: readings in, one feature
//! vector out per analysis window (paper Figure 1 (c)-(f)).
//!
//! reading → per-channel normalisation → cubic resampling → ring of the last W frames →
//! every `hop` frames, the window's features. Under [`Normalization::Take`] and
//! [`Normalization::TakeShared`] the resampled frames wait for the gesture's end, are
//! normalised over the whole gesture, and only then go through the windows.

mod config;

pub use config::{
    ConfigError, Normalization, PreprocessConfig, StreamSpec, Trim, MAX_MIN_FRAMES, MAX_RANK_WEIGHT, MAX_RESAMPLE_HZ,
    SHARED_SPREAD_FLOOR, TAKE_SPREAD_FLOOR,
};

use super::dsp::{Feature, WindowFeatures};
use super::resample::Resampler;

/// Streaming feature extraction for one gesture at a time.
#[derive(Clone, Debug)]
pub struct FeatureStream {
    channels: usize,
    normalization: Normalization,
    trim: Option<Trim>,
    /// (C) offsets for [`Normalization::Global`].
    offset: Vec<f64>,
    /// (C) inverse scales.
    inv_scale: Vec<f64>,
    /// First reading of the gesture, for [`Normalization::Start`].
    start: Option<Vec<f64>>,
    /// (frames, C) the gesture's resampled frames so far, for [`Normalization::holds_gesture`]: as
    /// long as the gesture, which the segmenter bounds.
    take: Vec<f64>,
    normalized: Vec<f64>,
    resampler: Resampler,
    windows: Windower,
}

/// Cuts resampled frames into overlapping windows and computes their features.
#[derive(Clone, Debug)]
struct Windower {
    window: usize,
    hop: usize,
    channels: usize,
    /// Features of all streams, in order.
    features: Vec<Feature>,
    window_features: WindowFeatures,
    /// (W, C) ring of the last W frames; `head` is the oldest.
    ring: Vec<f64>,
    head: usize,
    frames: u64,
    emitted: u64,
    out: Vec<f64>,
}

impl FeatureStream {
    /// A feature stream for `config` with the fitted channel offset and scale.
    ///
    /// # Panics
    /// If the config is invalid or the offset and scale do not have C positive entries.
    pub fn new(config: &PreprocessConfig, offset: &[f64], scale: &[f64]) -> Self {
        config.check().expect("valid config");
        let channels = scale.len();
        assert!(
            channels > 0 && offset.len() == channels,
            "offset and scale must have C entries"
        );
        assert!(scale.iter().all(|&s| s > 0.0), "scales must be positive");
        Self {
            channels,
            normalization: config.normalization,
            trim: config.trim,
            offset: offset.to_vec(),
            inv_scale: scale.iter().map(|s| 1.0 / s).collect(),
            start: None,
            take: Vec::new(),
            normalized: vec![0.0; channels],
            resampler: Resampler::new(config.resample_hz, channels),
            windows: Windower {
                window: config.window,
                hop: config.hop,
                channels,
                features: config.streams.iter().flat_map(|s| s.features.iter().copied()).collect(),
                window_features: WindowFeatures::new(config.window, channels),
                ring: vec![0.0; config.window * channels],
                head: 0,
                frames: 0,
                emitted: 0,
                out: Vec::new(),
            },
        }
    }

    /// Channels per reading.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Readings dropped because their time did not increase.
    pub fn out_of_order(&self) -> u64 {
        self.resampler.out_of_order()
    }

    /// Feeds one reading; calls `emit` with the feature vector of every window it completes.
    ///
    /// # Panics
    /// If `values` does not have C entries.
    pub fn push(&mut self, t_ms: f64, values: &[f64], mut emit: impl FnMut(&[f64])) {
        assert_eq!(values.len(), self.channels, "wrong channel count");
        let offset: &[f64] = match self.normalization {
            Normalization::Global | Normalization::None | Normalization::Take | Normalization::TakeShared => {
                &self.offset
            }
            Normalization::Start => self.start.get_or_insert_with(|| values.to_vec()),
        };
        for (((n, v), o), s) in self.normalized.iter_mut().zip(values).zip(offset).zip(&self.inv_scale) {
            *n = (v - o) * s;
        }
        let (windows, take) = (&mut self.windows, &mut self.take);
        if self.normalization.holds_gesture() {
            self.resampler
                .push(t_ms, &self.normalized, |frame| take.extend_from_slice(frame));
        } else {
            self.resampler
                .push(t_ms, &self.normalized, |frame| windows.push_frame(frame, &mut emit));
        }
    }

    /// Ends the gesture and gets ready for the next. A gesture shorter than one window is
    /// padded with its last frame, so that every gesture gives at least one vector.
    pub fn finish(&mut self, mut emit: impl FnMut(&[f64])) {
        let (windows, take) = (&mut self.windows, &mut self.take);
        if self.normalization.holds_gesture() {
            self.resampler.finish(|frame| take.extend_from_slice(frame));
            let shared = self.normalization == Normalization::TakeShared;
            if let Some(trim) = self.trim {
                trim_still_ends(take, self.channels, trim, shared);
            }
            normalize_over_gesture(take, self.channels, shared);
            take.chunks_exact(self.channels)
                .for_each(|frame| windows.push_frame(frame, &mut emit));
            take.clear();
        } else {
            self.resampler.finish(|frame| windows.push_frame(frame, &mut emit));
        }
        windows.finish(&mut emit);
        self.start = None;
    }
}

/// The spread each channel of (frames, C) `frames` is divided by over the whole gesture,
/// and each channel's mean. The spread is the channel's standard deviation floored at
/// [`TAKE_SPREAD_FLOOR`], or with `shared` the largest channel's floored at
/// [`SHARED_SPREAD_FLOOR`], for every channel.
fn gesture_spreads(frames: &[f64], channels: usize, shared: bool) -> (Vec<f64>, Vec<f64>) {
    let (mut spread, mean) = channel_moments(frames, channels);
    if shared {
        let largest = spread.iter().copied().fold(SHARED_SPREAD_FLOOR, f64::max);
        spread.fill(largest);
    } else {
        spread.iter_mut().for_each(|s| *s = s.max(TAKE_SPREAD_FLOOR));
    }
    (spread, mean)
}

/// Each channel's standard deviation over (frames, C) `frames`, and their mean.
fn channel_moments(frames: &[f64], channels: usize) -> (Vec<f64>, Vec<f64>) {
    let n = (frames.len() / channels).max(1) as f64;
    (0..channels)
        .map(|c| {
            let column = || frames.iter().skip(c).step_by(channels);
            let mean = column().sum::<f64>() / n;
            let var = column().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
            (var.sqrt(), mean)
        })
        .unzip()
}

/// Drops the still frames before the gesture's first moving frame and after its last,
/// but for `trim.margin` on each side (see [`Trim`]). A gesture that would keep 3 frames
/// or fewer is left whole.
fn trim_still_ends(frames: &mut Vec<f64>, channels: usize, trim: Trim, shared: bool) {
    let n = frames.len() / channels;
    if n < 4 {
        return;
    }
    let (spread, _) = gesture_spreads(frames, channels, shared);
    let inv: Vec<f64> = spread.iter().map(|s| 1.0 / s).collect();
    // speed[t]: from frame t to t + 1.
    let speed: Vec<f64> = frames
        .chunks_exact(channels)
        .zip(frames.chunks_exact(channels).skip(1))
        .map(|(a, b)| {
            a.iter()
                .zip(b)
                .zip(&inv)
                .map(|((x, y), s)| ((y - x) * s).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    let mut sorted = speed.clone();
    sorted.sort_by(f64::total_cmp);
    let threshold = trim.fraction * sorted[sorted.len() * 9 / 10];
    let (Some(first), Some(last)) = (
        speed.iter().position(|&s| s > threshold),
        speed.iter().rposition(|&s| s > threshold),
    ) else {
        return;
    };
    let from = first.saturating_sub(trim.margin);
    let to = (last + 1 + trim.margin).min(n - 1);
    if to <= from + 2 {
        return;
    }
    frames.truncate((to + 1) * channels);
    frames.drain(..from * channels);
}

/// Normalises each channel of (frames, C) `frames` in place: centred on its mean and
/// divided by its spread from [`gesture_spreads`].
fn normalize_over_gesture(frames: &mut [f64], channels: usize, shared: bool) {
    let (spread, mean) = gesture_spreads(frames, channels, shared);
    for c in 0..channels {
        let inv = 1.0 / spread[c];
        frames
            .iter_mut()
            .skip(c)
            .step_by(channels)
            .for_each(|x| *x = (*x - mean[c]) * inv);
    }
}

impl Windower {
    fn push_frame(&mut self, frame: &[f64], emit: &mut impl FnMut(&[f64])) {
        let c = self.channels;
        self.ring[self.head * c..(self.head + 1) * c].copy_from_slice(frame);
        self.head = (self.head + 1) % self.window;
        self.frames += 1;
        let w = self.window as u64;
        if self.frames >= w && (self.frames - w).is_multiple_of(self.hop as u64) {
            let (newer, older) = self.ring.split_at(self.head * c);
            self.out.clear();
            self.window_features
                .extract((older, newer), &self.features, &mut self.out);
            self.emitted += 1;
            emit(&self.out);
        }
    }

    fn finish(&mut self, emit: &mut impl FnMut(&[f64])) {
        if self.emitted == 0 && self.frames > 0 {
            let c = self.channels;
            let newest = (self.head + self.window - 1) % self.window;
            let last = self.ring[newest * c..(newest + 1) * c].to_vec();
            while self.emitted == 0 {
                self.push_frame(&last, emit);
            }
        }
        self.frames = 0;
        self.emitted = 0;
        self.head = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two channels, frame t at clamp(t - 9, 0, 21): still until frame 9, moving one step a
    /// frame to frame 30, still after.
    fn ramp(frames: usize) -> Vec<f64> {
        (0..frames)
            .flat_map(|t| {
                let x = (t as f64 - 9.0).clamp(0.0, 21.0);
                [x, -2.0 * x]
            })
            .collect()
    }

    fn trim(frames: &mut Vec<f64>, margin: usize, shared: bool) {
        let trim = Trim { fraction: 0.3, margin };
        trim_still_ends(frames, 2, trim, shared);
    }

    #[test]
    fn trimming_keeps_the_moving_frames_and_the_margin() {
        // The two channels move alike in units of their own spread, and one moves twice
        // the other's in units of a shared one: the same frames move either way.
        for shared in [false, true] {
            let mut f = ramp(40);
            trim(&mut f, 3, shared);
            // The first step is from frame 9 to 10 and the last from 29 to 30: frames
            // 9..=30, and 3 on each side.
            assert_eq!(f, ramp(40)[6 * 2..34 * 2].to_vec());
            let mut f = ramp(40);
            trim(&mut f, 0, shared);
            assert_eq!(f, ramp(40)[9 * 2..31 * 2].to_vec());
        }
    }

    #[test]
    fn a_still_or_tiny_gesture_is_left_whole() {
        for shared in [false, true] {
            let mut still = vec![1.0; 2 * 20];
            trim(&mut still, 0, shared);
            assert_eq!(still.len(), 40);
            let mut tiny = ramp(40)[9 * 2..12 * 2].to_vec();
            trim(&mut tiny, 0, shared);
            assert_eq!(tiny.len(), 6);
        }
    }

    /// Channel x = 0, 2, 4 has spread √(8/3) ≈ 1.633, above the floor of 1; channel
    /// y = 0, 0.5, 1 has 0.408, below it.
    fn two_channels() -> Vec<f64> {
        vec![0.0, 0.0, 2.0, 0.5, 4.0, 1.0]
    }

    fn assert_close(got: &[f64], want: &[f64]) {
        assert_eq!(got.len(), want.len());
        assert!(
            got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-12),
            "{got:?} != {want:?}"
        );
    }

    #[test]
    fn each_channel_is_divided_by_its_own_floored_spread() {
        let mut f = two_channels();
        normalize_over_gesture(&mut f, 2, false);
        let x = 2.0 / (8.0f64 / 3.0).sqrt();
        let want = [-x, -0.5, 0.0, 0.0, x, 0.5];
        assert_close(&f, &want);
    }

    #[test]
    fn files_name_both_whole_gesture_normalisations() {
        // Codebook and bank files written before the shared spread say "take" and keep
        // meaning one spread per channel.
        let parse = |s: &str| serde_json::from_str::<Normalization>(s).unwrap();
        assert_eq!(parse("\"take\""), Normalization::Take);
        assert_eq!(parse("\"take_shared\""), Normalization::TakeShared);
        assert_eq!(
            serde_json::to_string(&Normalization::TakeShared).unwrap(),
            "\"take_shared\""
        );
        assert!(Normalization::Take.holds_gesture() && Normalization::TakeShared.holds_gesture());
        assert!(!Normalization::Global.holds_gesture() && !Normalization::Start.holds_gesture());
    }

    #[test]
    fn a_shared_spread_keeps_the_channels_relative_sizes() {
        let mut f = two_channels();
        normalize_over_gesture(&mut f, 2, true);
        let s = (8.0f64 / 3.0).sqrt();
        let want = [-2.0 / s, -0.5 / s, 0.0, 0.0, 2.0 / s, 0.5 / s];
        assert_close(&f, &want);
        // Channels that all barely move share the floor.
        let mut f = vec![0.0, 0.0, 0.2, 0.1, 0.4, 0.2];
        normalize_over_gesture(&mut f, 2, true);
        let want = [-0.2, -0.1, 0.0, 0.0, 0.2, 0.1].map(|x| x / SHARED_SPREAD_FLOOR);
        assert_close(&f, &want);
        // A spread under the per-channel floor but over the shared one still sizes the
        // gesture: ±a has spread a·√(2/3), here 0.8.
        let a = 0.8 * 1.5f64.sqrt();
        let mut f = vec![-a, 0.0, 0.0, 0.0, a, 0.0];
        normalize_over_gesture(&mut f, 2, true);
        let x = 1.5f64.sqrt();
        assert_close(&f, &[-x, 0.0, 0.0, 0.0, x, 0.0]);
    }

    #[test]
    fn the_rate_is_raised_only_for_recordings_too_short_for_min_frames() {
        let mut c = crate::core::config::Preset::Default.config().preprocess;
        c.resample_hz = 30.0;
        c.min_frames = Some(11);
        // 10 intervals in 200 ms: 50 Hz.
        assert_eq!(c.rate_for(200.0), 50.0);
        // 1 s already spans 31 frames at 30 Hz.
        assert_eq!(c.rate_for(1000.0), 30.0);
        // A single reading, and a tiny take whose rate would pass the limit.
        assert_eq!(c.rate_for(0.0), 30.0);
        assert_eq!(c.rate_for(0.01), MAX_RESAMPLE_HZ);
        c.min_frames = None;
        assert_eq!(c.rate_for(200.0), 30.0);
        c.min_frames = Some(1);
        assert!(matches!(c.check(), Err(ConfigError::Setting(s)) if s.setting == "min_frames" && s.got == "1"));
    }

    #[test]
    fn trimming_needs_the_take_normalization() {
        let mut c = crate::core::config::Preset::Default.config().preprocess;
        assert!(c.check().is_ok());
        c.normalization = Normalization::Global;
        assert_eq!(c.check(), Err(ConfigError::TrimNeedsWholeGesture));
        c.normalization = Normalization::Take;
        assert!(c.check().is_ok());
        c.trim = Some(Trim {
            fraction: 1.0,
            margin: 0,
        });
        assert!(c.check().is_err());
    }
}
