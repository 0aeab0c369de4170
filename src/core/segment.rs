//! Splitting a continuous stream of readings into gestures (paper section 6).
//!
//! A gesture starts when the hand moves and ends when it has been still for a while. Speed
//! is the RMS over channels of each channel's rate of change divided by that channel's
//! scale, so channels in different units count alike. An optional acceleration threshold
//! also cuts a gesture where the hand speeds up sharply again after slowing, for gestures
//! that run into each other without a pause.

use serde::{Deserialize, Serialize};

use super::recording::Recording;

/// Segmenter parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SegmenterConfig {
    /// Moving when the scaled speed exceeds this, in scale units per second.
    pub speed_threshold: f64,
    /// A gesture ends after this long below the speed threshold, in ms.
    pub still_ms: f64,
    /// Cut where speed rises faster than this (scale units per s²) out of a local minimum;
    /// `None` turns it off.
    pub accel_threshold: Option<f64>,
    /// Gestures shorter than this (ms, first to last moving reading) are dropped as noise.
    pub min_ms: f64,
    /// Gestures are cut at this length (ms), so that buffering stays bounded.
    pub max_ms: f64,
    /// The most readings one gesture may hold, whatever the rate.
    pub max_readings: usize,
}

impl Default for SegmenterConfig {
    fn default() -> Self {
        Self {
            speed_threshold: 0.5,
            still_ms: 300.0,
            accel_threshold: None,
            min_ms: 150.0,
            max_ms: 10_000.0,
            max_readings: 4096,
        }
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

/// A reading-by-reading segmenter for one stream.
#[derive(Clone, Debug)]
pub struct Segmenter {
    config: SegmenterConfig,
    /// (C) per-channel scales.
    inv_scale: Vec<f64>,
    previous: Option<(f64, Vec<f64>)>,
    previous_speed: f64,
    /// Speed two readings back, to spot a local minimum.
    before_previous_speed: f64,
    current: Option<Recording>,
    /// Readings of `current` up to the last moving one; the still tail after it is trimmed.
    moving_len: usize,
    last_moving_t: f64,
    dropped_short: u64,
}

impl Segmenter {
    /// A segmenter for readings with per-channel `scale`s (typical spread of each channel).
    ///
    /// # Panics
    /// If there are no channels or a scale is not positive.
    pub fn new(config: SegmenterConfig, scale: &[f64]) -> Self {
        assert!(
            !scale.is_empty() && scale.iter().all(|&s| s > 0.0),
            "scales must be positive"
        );
        Self {
            config,
            inv_scale: scale.iter().map(|s| 1.0 / s).collect(),
            previous: None,
            previous_speed: 0.0,
            before_previous_speed: 0.0,
            current: None,
            moving_len: 0,
            last_moving_t: 0.0,
            dropped_short: 0,
        }
    }

    /// Gestures dropped for being shorter than `min_ms`.
    pub fn dropped_short(&self) -> u64 {
        self.dropped_short
    }

    /// Whether a gesture is under way.
    pub fn in_gesture(&self) -> bool {
        self.current.is_some()
    }

    /// Feeds one reading; returns a gesture if this reading finished one. Readings whose time
    /// does not increase are ignored.
    ///
    /// # Panics
    /// If `values` does not have the segmenter's channel count.
    pub fn push(&mut self, t_ms: f64, values: &[f64]) -> Option<Segment> {
        assert_eq!(values.len(), self.inv_scale.len(), "wrong channel count");
        let Some((pt, pv)) = &self.previous else {
            self.previous = Some((t_ms, values.to_vec()));
            return None;
        };
        let dt = t_ms - pt;
        if dt.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        let c = values.len() as f64;
        let speed = (values
            .iter()
            .zip(pv)
            .zip(&self.inv_scale)
            .map(|((v, p), s)| ((v - p) * s).powi(2))
            .sum::<f64>()
            / c)
            .sqrt()
            / (dt / 1000.0);
        let accel = (speed - self.previous_speed) / (dt / 1000.0);
        let was_minimum = self.previous_speed < self.before_previous_speed;
        let previous = self.previous.take().expect("previous reading");
        let moving = speed > self.config.speed_threshold;
        let mut finished = None;

        if let Some(rec) = &mut self.current {
            let cut_by_accel = self
                .config
                .accel_threshold
                .is_some_and(|a| moving && was_minimum && accel > a && rec.duration_ms() >= self.config.min_ms);
            if cut_by_accel {
                finished = self.close(SegmentEnd::Acceleration);
                // The new gesture starts from the reading at the minimum.
                self.open(previous.0, &previous.1);
            } else {
                let rec = self.current.as_mut().expect("open gesture");
                rec.push(t_ms, values);
                if moving {
                    self.moving_len = rec.len();
                    self.last_moving_t = t_ms;
                }
                let too_long = rec.duration_ms() >= self.config.max_ms || rec.len() >= self.config.max_readings;
                if t_ms - self.last_moving_t >= self.config.still_ms {
                    finished = self.close(SegmentEnd::Still);
                } else if too_long {
                    finished = self.close(SegmentEnd::MaxLength);
                }
            }
        } else if moving {
            self.open(previous.0, &previous.1);
            let rec = self.current.as_mut().expect("open gesture");
            rec.push(t_ms, values);
            self.moving_len = rec.len();
            self.last_moving_t = t_ms;
        }
        self.before_previous_speed = self.previous_speed;
        self.previous_speed = speed;
        self.previous = Some((t_ms, values.to_vec()));
        finished
    }

    /// Ends the gesture under way, if any (the stream stopped).
    pub fn flush(&mut self) -> Option<Segment> {
        self.previous = None;
        self.close(SegmentEnd::Flush)
    }

    fn open(&mut self, t_ms: f64, values: &[f64]) {
        let mut rec = Recording::empty(values.len());
        rec.push(t_ms, values);
        self.current = Some(rec);
        self.moving_len = 1;
        self.last_moving_t = t_ms;
    }

    fn close(&mut self, end: SegmentEnd) -> Option<Segment> {
        let rec = self.current.take()?;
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
        if recording.duration_ms() < self.config.min_ms {
            self.dropped_short += 1;
            return None;
        }
        Some(Segment { recording, end })
    }
}
