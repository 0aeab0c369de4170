//! A recorded gesture: timestamped multichannel readings.

use serde::{Deserialize, Serialize};

/// Errors in a recording's shape or values.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RecordingError {
    /// Values do not split into readings of the stated channel count.
    #[error("{values} values do not split into {times} readings of {channels} channels")]
    Shape {
        /// Channels per reading.
        channels: usize,
        /// Number of timestamps.
        times: usize,
        /// Number of values.
        values: usize,
    },
    /// A time or value that is NaN or infinite.
    #[error("reading {0} has a non-finite time or value")]
    NotFinite(usize),
}

/// Readings of one gesture, time-major: reading i is `values[i*C..(i+1)*C]` at `t_ms[i]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RecordingFile", into = "RecordingFile")]
pub struct Recording {
    channels: usize,
    t_ms: Vec<f64>,
    values: Vec<f64>,
}

#[derive(Serialize, Deserialize)]
struct RecordingFile {
    channels: usize,
    t_ms: Vec<f64>,
    values: Vec<f64>,
}

impl From<Recording> for RecordingFile {
    fn from(r: Recording) -> Self {
        RecordingFile {
            channels: r.channels,
            t_ms: r.t_ms,
            values: r.values,
        }
    }
}

impl TryFrom<RecordingFile> for Recording {
    type Error = RecordingError;
    fn try_from(f: RecordingFile) -> Result<Self, RecordingError> {
        Recording::new(f.channels, f.t_ms, f.values)
    }
}

impl Recording {
    /// Checks and wraps readings.
    pub fn new(channels: usize, t_ms: Vec<f64>, values: Vec<f64>) -> Result<Self, RecordingError> {
        if channels == 0 || values.len() != t_ms.len() * channels {
            return Err(RecordingError::Shape {
                channels,
                times: t_ms.len(),
                values: values.len(),
            });
        }
        if let Some(i) = (0..t_ms.len())
            .find(|&i| !t_ms[i].is_finite() || values[i * channels..(i + 1) * channels].iter().any(|v| !v.is_finite()))
        {
            return Err(RecordingError::NotFinite(i));
        }
        Ok(Self { channels, t_ms, values })
    }

    /// An empty recording of `channels` channels.
    pub fn empty(channels: usize) -> Self {
        Self {
            channels: channels.max(1),
            t_ms: Vec::new(),
            values: Vec::new(),
        }
    }

    /// Appends one reading.
    ///
    /// # Panics
    /// If `values` does not have C entries.
    pub fn push(&mut self, t_ms: f64, values: &[f64]) {
        assert_eq!(values.len(), self.channels, "wrong channel count");
        self.t_ms.push(t_ms);
        self.values.extend_from_slice(values);
    }

    /// Channels per reading C.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Number of readings.
    pub fn len(&self) -> usize {
        self.t_ms.len()
    }

    /// True when there are no readings.
    pub fn is_empty(&self) -> bool {
        self.t_ms.is_empty()
    }

    /// Reading times in milliseconds.
    pub fn times(&self) -> &[f64] {
        &self.t_ms
    }

    /// All values, time-major.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// Reading i as (time, values).
    pub fn reading(&self, i: usize) -> (f64, &[f64]) {
        (self.t_ms[i], &self.values[i * self.channels..(i + 1) * self.channels])
    }

    /// Iterates over (time, values).
    pub fn readings(&self) -> impl Iterator<Item = (f64, &[f64])> + '_ {
        self.t_ms.iter().copied().zip(self.values.chunks_exact(self.channels))
    }

    /// The readings timed from `from_ms` to `to_ms`, both included, of a recording whose
    /// time never goes back.
    pub fn between(&self, from_ms: f64, to_ms: f64) -> Recording {
        let a = self.t_ms.partition_point(|&t| t < from_ms);
        let b = self.t_ms.partition_point(|&t| t <= to_ms).max(a);
        Recording {
            channels: self.channels,
            t_ms: self.t_ms[a..b].to_vec(),
            values: self.values[a * self.channels..b * self.channels].to_vec(),
        }
    }

    /// Duration from first to last reading, in milliseconds.
    pub fn duration_ms(&self) -> f64 {
        match (self.t_ms.first(), self.t_ms.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }

    /// Time from the first reading to the latest, in milliseconds: what resampling covers
    /// (it drops readings that go back in time), and so what it costs. The same as
    /// [`Self::duration_ms`] when time never goes back, but a pass over the readings.
    pub fn span_ms(&self) -> f64 {
        let latest = self.t_ms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        self.t_ms.first().map_or(0.0, |first| latest - first)
    }
}
