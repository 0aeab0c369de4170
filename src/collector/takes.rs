//! `collect --csv`: cuts the collector's stream into gestures with the core segmenter and
//! writes each as a take in the data-set layout.

use std::path::PathBuf;

use crate::core::recording::Recording;
use crate::core::segment::Segmenter;

/// Typical spread of a channel, for segmenting before any codebook is known: ten degrees
/// of a joint angle.
const CHANNEL_SCALE: f64 = 10.0;

/// Writes the gestures of one stream as `unlabelled__STREAM-N.csv`.
pub(super) struct TakeWriter {
    dir: PathBuf,
    stream: String,
    channels: Vec<String>,
    segmenter: Segmenter,
    written: usize,
}

impl TakeWriter {
    pub(super) fn new(dir: PathBuf, stream: &str, channels: Vec<String>) -> Self {
        if let Err(e) = std::fs::create_dir_all(&dir) {
            tracing::warn!(dir = %dir.display(), cause = %e, "cannot create the CSV folder");
        }
        let segmenter = Segmenter::new(Default::default(), &vec![CHANNEL_SCALE; channels.len()]);
        Self {
            dir,
            stream: stream.to_string(),
            channels,
            segmenter,
            written: 0,
        }
    }

    pub(super) fn push(&mut self, t_ms: f64, values: &[f64]) {
        if let Some(seg) = self.segmenter.push(t_ms, values) {
            self.write(seg.recording);
        }
    }

    /// The gesture under way ends here (an `end` in the input).
    pub(super) fn end(&mut self) {
        if let Some(seg) = self.segmenter.flush() {
            self.write(seg.recording);
        }
    }

    fn write(&mut self, recording: Recording) {
        // Times from the gesture's first reading, as the data-set layout has them.
        let t0 = recording.times()[0];
        let times = recording.times().iter().map(|t| t - t0).collect();
        let rec = Recording::new(recording.channels(), times, recording.values().to_vec())
            .expect("a shifted valid recording");
        let id = format!("{}-{:05}", self.stream, self.written);
        match crate::dataset::write_take(&self.dir, "unlabelled", &id, &self.channels, &rec) {
            Ok(path) => tracing::info!(path = %path.display(), readings = rec.len(), "gesture written"),
            Err(e) => tracing::warn!(cause = %e, "cannot write a gesture"),
        }
        self.written += 1;
    }
}
