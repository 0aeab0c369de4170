//! Splitting a continuous stream of readings into gestures (paper section 6).
//!
//! A gesture starts when the hand moves and ends when it has been still for a while. Speed
//! is the RMS over channels of each channel's rate of change divided by that channel's
//! scale, so channels in different units count alike. Readings are first smoothed
//! (exponential moving average) and speed is taken across a short window rather than
//! between neighbouring readings, so that sensor noise at a high sampling rate does not look
//! like motion. A gesture keeps the readings of that window from before motion was
//! detected. An optional acceleration threshold also cuts a gesture where the hand speeds
//! up sharply again after slowing, for gestures that run into each other without a pause.
//!
//! The motion threshold is fixed, or taken from the stream's own noise level
//! (`noise_factor`): a sensor in other units, or noisier than the one the threshold was
//! set for, is still when it is still.
//!
//! Memory is bounded: the window by `MAX_HISTORY` readings, a gesture by `max_readings`.

mod history;
mod noise;

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::recording::Recording;
use super::BadSetting;
use history::History;
use noise::NoiseFloor;

/// Most readings kept for the speed window.
const MAX_HISTORY: usize = 256;

/// Segmenter parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SegmenterConfig {
    /// Moving when the scaled speed exceeds this, in scale units per second (unless
    /// `noise_factor` is set).
    pub speed_threshold: f64,
    /// Moving when the speed exceeds this many times the stream's noise level (how fast it
    /// seems to move in its stiller seconds, `noise.rs`), but never below
    /// `min_speed_threshold`. No gesture starts before the stream's first second has been
    /// measured (a fixed threshold in unknown units would cut its noise into gestures).
    /// `None`: `speed_threshold`, fixed.
    #[serde(default)]
    pub noise_factor: Option<f64>,
    /// The lowest threshold `noise_factor` may give, scale units per second: a sensor that
    /// repeats its readings exactly when still would otherwise make any change motion.
    #[serde(default = "default_min_speed")]
    pub min_speed_threshold: f64,
    /// A gesture ends after this long below the speed threshold, in ms.
    pub still_ms: f64,
    /// Time constant of the smoothing before speed is measured, ms (0: none).
    pub smooth_ms: f64,
    /// Speed is measured across this much time, ms.
    pub speed_window_ms: f64,
    /// Cut where speed rises faster than this (scale units per s²) out of a local minimum;
    /// `None` turns it off.
    pub accel_threshold: Option<f64>,
    /// Gestures shorter than this (ms) are dropped as noise.
    pub min_ms: f64,
    /// Gestures are cut at this length (ms), so that buffering stays bounded.
    pub max_ms: f64,
    /// The most readings one gesture may hold, whatever the rate.
    pub max_readings: usize,
}

fn default_min_speed() -> f64 {
    0.25
}

impl Default for SegmenterConfig {
    fn default() -> Self {
        Self {
            speed_threshold: 1.0,
            noise_factor: None,
            min_speed_threshold: default_min_speed(),
            still_ms: 500.0,
            smooth_ms: 40.0,
            speed_window_ms: 100.0,
            accel_threshold: None,
            min_ms: 150.0,
            max_ms: 10_000.0,
            max_readings: 4096,
        }
    }
}

impl SegmenterConfig {
    /// Checks ranges: times finite and not negative, thresholds finite and positive, and
    /// room for a gesture between `min_ms` and `max_ms`. A NaN would otherwise make every
    /// comparison false, and a gesture never start or never end.
    pub fn check(&self) -> Result<(), BadSetting> {
        let times = [
            ("still_ms", self.still_ms),
            ("smooth_ms", self.smooth_ms),
            ("min_ms", self.min_ms),
        ];
        if let Some((name, v)) = times.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            return Err(BadSetting::new(*name, "a finite number of ms, 0 or more", v));
        }
        let positive = [
            ("speed_threshold", self.speed_threshold),
            ("speed_window_ms", self.speed_window_ms),
            ("accel_threshold", self.accel_threshold.unwrap_or(1.0)),
            ("noise_factor", self.noise_factor.unwrap_or(1.0)),
            ("min_speed_threshold", self.min_speed_threshold),
        ];
        if let Some((name, v)) = positive.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            return Err(BadSetting::new(*name, "a finite number above 0", v));
        }
        if !(self.max_ms.is_finite() && self.max_ms > self.min_ms) {
            return Err(BadSetting::new(
                "max_ms",
                format!("finite and above min_ms ({})", self.min_ms),
                self.max_ms,
            ));
        }
        if self.max_readings == 0 {
            return Err(BadSetting::new("max_readings", "at least 1", 0));
        }
        Ok(())
    }
}

/// Why a gesture ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SegmentEnd {
    /// The hand was still for `still_ms`.
    Still,
    /// The acceleration threshold cut it.
    Acceleration,
    /// It reached `max_ms` or `max_readings`.
    MaxLength,
    /// The stream was flushed.
    Flush,
}

/// A finished gesture.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    /// Its readings, from the last still reading before it moved to its last moving one.
    pub recording: Recording,
    /// Why it ended.
    pub end: SegmentEnd,
}

/// Per-channel scales (the typical spread of each channel), held as their inverses and
/// shared: every stream of one kind of glove has the same, and one copy stays in cache
/// where each of hundreds of segmenters' own would be fetched cold at every reading.
#[derive(Clone, Debug)]
pub struct ChannelScales {
    inverse: Arc<[f64]>,
}

impl ChannelScales {
    /// Scales of `scale`, one per channel.
    ///
    /// # Panics
    /// If there are no channels or a scale is not positive.
    pub fn new(scale: &[f64]) -> Self {
        assert!(
            !scale.is_empty() && scale.iter().all(|&s| s > 0.0),
            "scales must be positive"
        );
        Self {
            inverse: scale.iter().map(|s| 1.0 / s).collect(),
        }
    }

    /// Channels per reading.
    pub fn channels(&self) -> usize {
        self.inverse.len()
    }
}

/// A reading-by-reading segmenter for one stream.
#[derive(Clone, Debug)]
pub struct Segmenter {
    config: SegmenterConfig,
    scales: ChannelScales,
    /// Recent readings, spanning at least the speed window.
    history: History,
    /// The slowest moment (time, speed) since the hand last moved above the threshold,
    /// while a gesture is under way: where an acceleration cut would fall.
    dip: Option<(f64, f64)>,
    current: Option<Recording>,
    /// Readings of `current` up to the last moving one; the still tail after it is trimmed.
    moving_len: usize,
    last_moving_t: f64,
    dropped_short: u64,
    /// A gesture was begun by [`Segmenter::begin`]: it takes every reading, still or not,
    /// until [`Segmenter::flush`] (or its length limit) ends it.
    held: bool,
    noise: NoiseFloor,
}

impl Segmenter {
    /// A segmenter for readings with per-channel `scale`s (typical spread of each channel).
    ///
    /// # Panics
    /// If there are no channels or a scale is not positive.
    pub fn new(config: SegmenterConfig, scale: &[f64]) -> Self {
        Self::with_scales(config, ChannelScales::new(scale))
    }

    /// A segmenter sharing `scales` with others.
    pub fn with_scales(config: SegmenterConfig, scales: ChannelScales) -> Self {
        Self {
            config,
            // One more than kept between readings: the newest joins before the oldest leaves.
            history: History::new(scales.channels(), MAX_HISTORY + 1),
            scales,
            dip: None,
            current: None,
            moving_len: 0,
            last_moving_t: 0.0,
            dropped_short: 0,
            held: false,
            noise: NoiseFloor::default(),
        }
    }

    /// The speed above which the stream is moving now, scale units per second; infinite
    /// while a threshold taken from the noise waits for the stream's first second.
    pub fn speed_threshold(&self) -> f64 {
        match (self.config.noise_factor, self.noise.level()) {
            (None, _) => self.config.speed_threshold,
            (Some(f), Some(level)) => (f * level).max(self.config.min_speed_threshold),
            (Some(_), None) => f64::INFINITY,
        }
    }

    /// The stream's noise level (see [`SegmenterConfig::noise_factor`]), once measured.
    pub fn noise_level(&self) -> Option<f64> {
        self.noise.level()
    }

    /// Gestures dropped for being shorter than `min_ms`.
    pub fn dropped_short(&self) -> u64 {
        self.dropped_short
    }

    /// Whether a gesture is under way.
    pub fn in_gesture(&self) -> bool {
        self.current.is_some()
    }

    /// Readings held for the gesture under way.
    pub fn held(&self) -> usize {
        self.current.as_ref().map_or(0, Recording::len)
    }

    /// Drops the gesture under way, if any; the stream goes on from its next reading.
    pub fn drop_gesture(&mut self) {
        self.current = None;
        self.dip = None;
        self.held = false;
    }

    /// Begins a gesture at the next reading, whatever the hand does (a push-to-talk
    /// button, for a device that is never still): it takes every reading until
    /// [`Segmenter::flush`] ends it, or it reaches `max_ms` or `max_readings`. A gesture
    /// under way is ended first, and returned.
    pub fn begin(&mut self) -> Option<Segment> {
        let finished = self.close(SegmentEnd::Flush);
        self.current = Some(Recording::empty(self.scales.channels()));
        self.moving_len = 0;
        self.held = true;
        finished
    }

    /// Whether a gesture begun by [`Segmenter::begin`] is under way.
    pub fn is_held(&self) -> bool {
        self.held
    }

    /// Feeds one reading; returns a gesture if this reading finished one. Readings whose time
    /// does not increase are ignored.
    ///
    /// # Panics
    /// If `values` does not have the segmenter's channel count.
    pub fn push(&mut self, t_ms: f64, values: &[f64]) -> Option<Segment> {
        assert_eq!(values.len(), self.scales.channels(), "wrong channel count");
        self.history.prefetch();
        let held = self.history.len();
        if held == 0 {
            self.history.push(t_ms, values, 1.0);
            if self.held {
                self.current.as_mut().expect("a held gesture").push(t_ms, values);
            }
            return None;
        }
        let dt = t_ms - self.history.time(held - 1);
        if dt.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        let alpha = if self.config.smooth_ms > 0.0 {
            dt / (self.config.smooth_ms + dt)
        } else {
            1.0
        };
        // Speed across the window: against the newest reading at least a window old (or
        // the oldest there is), found before this one joins (the history holds at most
        // MAX_HISTORY readings between readings, so joining drops none of them). Times
        // increase, and the history starts at most a reading before the window: a step
        // or two from the oldest.
        let window_start = t_ms - self.config.speed_window_ms;
        let mut base = 0;
        while base + 1 < held && self.history.time(base + 1) <= window_start {
            base += 1;
        }
        let span = (t_ms - self.history.time(base)) / 1000.0;
        let distance = self
            .history
            .push_measuring(t_ms, values, alpha, base, &self.scales.inverse);
        let speed = (distance / values.len() as f64).sqrt() / span;
        let newest = self.history.len() - 1;
        if self.config.noise_factor.is_some() {
            self.noise.observe(t_ms, speed);
        }
        let moving = speed > self.speed_threshold();
        let mut finished = None;

        if self.held {
            let rec = self.current.as_mut().expect("a held gesture");
            rec.push(t_ms, values);
            self.moving_len = rec.len();
            self.last_moving_t = t_ms;
            if rec.duration_ms() >= self.config.max_ms || rec.len() >= self.config.max_readings {
                finished = self.close(SegmentEnd::MaxLength);
            }
        } else if let Some(rec) = &self.current {
            if !moving && self.dip.is_none_or(|(_, s)| speed < s) {
                self.dip = Some((t_ms, speed));
            }
            // The hand nearly stopped and is now speeding up sharply: a new gesture began at
            // the slowest moment.
            let cut_at = match (self.config.accel_threshold, self.dip) {
                (Some(a), Some((dip_t, dip_speed))) if moving => {
                    let rate = (speed - dip_speed) / ((t_ms - dip_t).max(1e-3) / 1000.0);
                    let long_enough = dip_t - rec.times()[0] - self.config.speed_window_ms >= self.config.min_ms;
                    (rate > a && long_enough).then_some(dip_t)
                }
                _ => None,
            };
            if moving {
                self.dip = None;
            }
            if let Some(dip_t) = cut_at {
                let rec = self.current.take().expect("open gesture");
                let split = rec.times().partition_point(|&t| t <= dip_t);
                let c = rec.channels();
                let head = Recording::new(c, rec.times()[..split].to_vec(), rec.values()[..split * c].to_vec())
                    .expect("prefix of a valid recording");
                self.current = Some(head);
                self.moving_len = split;
                finished = self.close(SegmentEnd::Acceleration);
                self.open(recording(c, rec.readings().skip(split.saturating_sub(1))));
            }
            let rec = self.current.as_mut().expect("open gesture");
            rec.push(t_ms, values);
            if moving {
                self.moving_len = rec.len();
                self.last_moving_t = t_ms;
            }
            let too_long = rec.duration_ms() >= self.config.max_ms || rec.len() >= self.config.max_readings;
            if finished.is_none() {
                if t_ms - self.last_moving_t >= self.config.still_ms {
                    finished = self.close(SegmentEnd::Still);
                } else if too_long {
                    finished = self.close(SegmentEnd::MaxLength);
                }
            }
        } else if moving {
            // Start from the window's readings (this one included): motion began before it
            // was detected.
            let history = &self.history;
            let pre = (base..=newest).map(|i| (history.time(i), history.raw(i)));
            self.open(recording(values.len(), pre));
        }
        // Keep just enough history for the window (and never more than MAX_HISTORY).
        while self.history.len() > MAX_HISTORY
            || (self.history.len() > 2 && self.history.time(1) <= t_ms - self.config.speed_window_ms)
        {
            self.history.pop_front();
        }
        finished
    }

    /// Ends the gesture under way, if any (the stream stopped).
    pub fn flush(&mut self) -> Option<Segment> {
        self.history.clear();
        self.close(SegmentEnd::Flush)
    }

    /// Starts a gesture with `rec`'s readings, all taken as moving.
    fn open(&mut self, rec: Recording) {
        self.moving_len = rec.len();
        self.last_moving_t = rec.times().last().copied().unwrap_or(0.0);
        self.current = Some(rec);
    }

    fn close(&mut self, end: SegmentEnd) -> Option<Segment> {
        self.dip = None;
        // A held gesture has no pre-roll and no still tail: it is exactly what was asked.
        let held = std::mem::take(&mut self.held);
        let rec = self.current.take()?;
        if held {
            if rec.is_empty() || rec.duration_ms() < self.config.min_ms {
                self.dropped_short += u64::from(!rec.is_empty());
                return None;
            }
            return Some(Segment { recording: rec, end });
        }
        // Speed is measured across a window and on smoothed readings, so it stays above the
        // threshold for about half a window plus the smoothing lag after the hand stops.
        let last = self.last_moving_t - self.config.speed_window_ms / 2.0 - self.config.smooth_ms;
        self.moving_len = rec.times().partition_point(|&t| t <= last).max(1).min(self.moving_len);
        let keep = if end == SegmentEnd::Still {
            self.moving_len
        } else {
            rec.len()
        };
        let recording = if keep < rec.len() {
            let c = rec.channels();
            Recording::new(c, rec.times()[..keep].to_vec(), rec.values()[..keep * c].to_vec())
                .expect("prefix of a valid recording")
        } else {
            rec
        };
        // The pre-roll (one speed window) does not count towards the minimum length.
        if recording.duration_ms() - self.config.speed_window_ms < self.config.min_ms {
            self.dropped_short += 1;
            return None;
        }
        Some(Segment { recording, end })
    }
}

/// A recording of `channels` channels holding `readings`.
fn recording<'a>(channels: usize, readings: impl Iterator<Item = (f64, &'a [f64])>) -> Recording {
    let mut rec = Recording::empty(channels);
    for (t, v) in readings {
        rec.push(t, v);
    }
    rec
}
