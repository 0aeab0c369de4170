//! The whole preprocessor: readings to symbols (paper Figure 1), with everything fitted
//! from training data (channel scales, feature normalisation, codebooks) kept together so
//! that it is saved and loaded as one file: the "codebook file".

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::features::{ConfigError, FeatureStream, Normalization, PreprocessConfig};
use super::hmm::{Observations, Symbol};
use super::recording::Recording;
use super::vq::{train_lbg, Codebook, LbgOptions, LbgStage, Scaler, VqError};

/// Format tag of a codebook file.
pub const ENCODER_FORMAT: &str = "gestured-codebook";
/// Current version of the codebook file format.
pub const ENCODER_VERSION: u32 = 1;

/// Errors from fitting or loading an encoder.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EncoderError {
    /// The preprocessing config is out of range.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Codebook training or validation failed.
    #[error(transparent)]
    Vq(#[from] VqError),
    /// Recordings with different channel counts, or none.
    #[error("{0}")]
    Data(String),
    /// A file of another format or version, or with inconsistent parts.
    #[error("bad codebook file: {0}")]
    File(String),
}

/// One stream's fitted normalisation and codebook.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StreamCoder {
    /// Feature normalisation fitted with the codebook.
    pub scaler: Scaler,
    /// The stream's codebook.
    pub codebook: Codebook,
    /// LBG's distortion at each codebook size.
    pub stages: Vec<LbgStage>,
}

impl StreamCoder {
    /// Mean squared distance of a training vector to its codeword.
    pub fn distortion(&self) -> f64 {
        self.stages.last().map_or(0.0, |s| s.distortion)
    }
}

/// A fitted preprocessor: turns a gesture's readings into a symbol sequence.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "EncoderFile", into = "EncoderFile")]
pub struct Encoder {
    config: PreprocessConfig,
    channels: usize,
    /// (C) channel offsets for global normalisation.
    offset: Vec<f64>,
    /// (C) channel scales.
    scale: Vec<f64>,
    streams: Vec<StreamCoder>,
    /// Per stream, the window-feature positions its codebook quantises (derived).
    inputs: Vec<Vec<usize>>,
    /// Per stream, (K, K) squared distances between codewords (derived, not stored).
    distances: Vec<Vec<f64>>,
}

#[derive(Serialize, Deserialize)]
struct EncoderFile {
    format: String,
    version: u32,
    config: PreprocessConfig,
    channels: usize,
    offset: Vec<f64>,
    scale: Vec<f64>,
    streams: Vec<StreamCoder>,
}

impl From<Encoder> for EncoderFile {
    fn from(e: Encoder) -> Self {
        EncoderFile {
            format: ENCODER_FORMAT.into(),
            version: ENCODER_VERSION,
            config: e.config,
            channels: e.channels,
            offset: e.offset,
            scale: e.scale,
            streams: e.streams,
        }
    }
}

impl TryFrom<EncoderFile> for Encoder {
    type Error = EncoderError;
    fn try_from(f: EncoderFile) -> Result<Self, EncoderError> {
        if f.format != ENCODER_FORMAT {
            return Err(EncoderError::File(format!(
                "format is {:?}, not {ENCODER_FORMAT:?}",
                f.format
            )));
        }
        if f.version != ENCODER_VERSION {
            return Err(EncoderError::File(format!(
                "version {} is not supported (this build reads {ENCODER_VERSION})",
                f.version
            )));
        }
        Encoder::assemble(f.config, f.channels, f.offset, f.scale, f.streams)
    }
}

/// What fitting an encoder measured.
#[derive(Clone, Debug, PartialEq)]
pub struct FitReport {
    /// Training vectors per stream.
    pub vectors: usize,
    /// The resampling rate fitted (raised above the config's for short recordings; see
    /// [`PreprocessConfig::min_frames`]).
    pub resample_hz: f64,
}

/// The median of the recordings' durations (the upper median for an even count).
fn median_duration_ms(recordings: &[&Recording]) -> f64 {
    let mut d: Vec<f64> = recordings.iter().map(|r| r.duration_ms()).collect();
    d.sort_by(f64::total_cmp);
    d.get(d.len() / 2).copied().unwrap_or(0.0)
}

impl Encoder {
    fn assemble(
        config: PreprocessConfig,
        channels: usize,
        offset: Vec<f64>,
        scale: Vec<f64>,
        streams: Vec<StreamCoder>,
    ) -> Result<Self, EncoderError> {
        config.check()?;
        let bad = |s: String| Err(EncoderError::File(s));
        if channels == 0 || offset.len() != channels || scale.len() != channels {
            return bad(format!("channel offset and scale must have {channels} entries"));
        }
        if offset.iter().chain(&scale).any(|x| !x.is_finite()) || scale.iter().any(|&s| s <= 0.0) {
            return bad("channel scales must be finite and positive".into());
        }
        let inputs = config.codebook_inputs(channels);
        if streams.len() != inputs.len() {
            return bad(format!(
                "{} codebooks where the config makes {}",
                streams.len(),
                inputs.len()
            ));
        }
        for (i, (coder, dim)) in streams.iter().zip(inputs.iter().map(Vec::len)).enumerate() {
            coder.scaler.check(dim)?;
            if coder.codebook.dim() != dim {
                return bad(format!(
                    "stream {i}: codebook dimension {} != {dim}",
                    coder.codebook.dim()
                ));
            }
        }
        let distances = streams.iter().map(|s| s.codebook.distances2()).collect();
        Ok(Self {
            config,
            channels,
            offset,
            scale,
            streams,
            inputs,
            distances,
        })
    }

    /// Fits channel scales, feature normalisation and one LBG codebook per stream from
    /// training recordings. `progress(stream, stage)` follows LBG.
    pub fn fit(
        config: &PreprocessConfig,
        recordings: &[&Recording],
        lbg: &LbgOptions,
        mut progress: impl FnMut(usize, &LbgStage),
    ) -> Result<(Self, FitReport), EncoderError> {
        config.check()?;
        let channels = match recordings.first() {
            Some(r) => r.channels(),
            None => return Err(EncoderError::Data("no training recordings".into())),
        };
        if let Some(r) = recordings.iter().find(|r| r.channels() != channels) {
            return Err(EncoderError::Data(format!(
                "recordings have {} and {channels} channels",
                r.channels()
            )));
        }
        let config = &PreprocessConfig {
            resample_hz: config.rate_for(median_duration_ms(recordings)),
            ..config.clone()
        };
        let (offset, scale) = channel_stats(config.normalization, recordings, channels);
        let inputs = config.codebook_inputs(channels);
        let mut features = FeatureStream::new(config, &offset, &scale);
        let mut per_stream: Vec<Vec<f64>> = vec![Vec::new(); inputs.len()];
        let mut collect = |v: &[f64]| {
            for (idx, out) in inputs.iter().zip(per_stream.iter_mut()) {
                out.extend(idx.iter().map(|&i| v[i]));
            }
        };
        for r in recordings {
            for (t, v) in r.readings() {
                features.push(t, v, &mut collect);
            }
            features.finish(&mut collect);
        }
        let vectors = per_stream[0].len() / inputs[0].len();
        let sizes = config
            .codebook_specs(channels)
            .into_iter()
            .map(|spec| spec.codebook_size);
        let mut streams = Vec::new();
        for (i, ((mut data, idx), size)) in per_stream.into_iter().zip(&inputs).zip(sizes).enumerate() {
            let dim = idx.len();
            let scaler = Scaler::fit(&data, dim)?;
            data.chunks_exact_mut(dim).for_each(|v| scaler.apply(v));
            let opts = LbgOptions { size, ..*lbg };
            let (codebook, stages) = train_lbg(&data, dim, &opts, |s| progress(i, s))?;
            streams.push(StreamCoder {
                scaler,
                codebook,
                stages,
            });
        }
        let encoder = Self::assemble(config.clone(), channels, offset, scale, streams)?;
        Ok((
            encoder,
            FitReport {
                vectors,
                resample_hz: config.resample_hz,
            },
        ))
    }

    /// The preprocessing parameters.
    pub fn config(&self) -> &PreprocessConfig {
        &self.config
    }

    /// Channels per reading this encoder expects.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Per-channel scale fitted from the training data (the segmenter uses it too).
    pub fn channel_scale(&self) -> &[f64] {
        &self.scale
    }

    /// Alphabet size of each stream.
    pub fn alphabet(&self) -> Vec<usize> {
        self.streams.iter().map(|s| s.codebook.len()).collect()
    }

    /// The fitted streams.
    pub fn streams(&self) -> &[StreamCoder] {
        &self.streams
    }

    /// (K, K) squared distances between the codewords of one stream.
    pub fn codeword_distances(&self, stream: usize) -> &[f64] {
        &self.distances[stream]
    }

    /// [`Self::codeword_distances`] of every stream.
    pub fn all_codeword_distances(&self) -> Vec<&[f64]> {
        self.distances.iter().map(Vec::as_slice).collect()
    }

    /// The streams whose spec judges the fit, or none when all do.
    pub fn fit_streams(&self) -> Vec<usize> {
        let specs = self.config.codebook_specs(self.channels);
        if specs.iter().all(|s| s.judges_fit) {
            return Vec::new();
        }
        (0..specs.len()).filter(|&i| specs[i].judges_fit).collect()
    }

    /// Each stream's rank weight (its spec's), or none when every weight is 1.
    pub fn rank_weights(&self) -> Vec<u32> {
        let specs = self.config.codebook_specs(self.channels);
        if specs.iter().all(|s| s.rank_weight == 1) {
            return Vec::new();
        }
        specs.iter().map(|s| s.rank_weight).collect()
    }

    /// A streaming preprocessor.
    pub fn preprocessor(self: &Arc<Self>) -> Preprocessor {
        Preprocessor {
            features: FeatureStream::new(&self.config, &self.offset, &self.scale),
            encoder: Arc::clone(self),
            scratch: Vec::new(),
            step: vec![0; self.streams.len()],
        }
    }

    /// Encodes a whole recording.
    ///
    /// # Panics
    /// If the recording's channel count differs from the encoder's.
    pub fn encode(self: &Arc<Self>, recording: &Recording) -> Observations {
        let mut p = self.preprocessor();
        p.encode(recording)
    }

    fn quantize(&self, features: &[f64], scratch: &mut Vec<f64>, step: &mut [Symbol]) {
        for ((coder, idx), sym) in self.streams.iter().zip(&self.inputs).zip(step.iter_mut()) {
            scratch.clear();
            scratch.extend(idx.iter().map(|&i| features[i]));
            coder.scaler.apply(scratch);
            *sym = coder.codebook.quantize(scratch).0;
        }
    }
}

/// Per-channel offset and scale: the training mean (zero for [`Normalization::None`]) and
/// standard deviation, or for [`Normalization::Start`] the spread of readings around their
/// gesture's first reading.
fn channel_stats(normalization: Normalization, recordings: &[&Recording], channels: usize) -> (Vec<f64>, Vec<f64>) {
    let mut sum = vec![0.0; channels];
    let mut count = 0usize;
    for r in recordings {
        for (_, v) in r.readings() {
            sum.iter_mut().zip(v).for_each(|(s, x)| *s += x);
            count += 1;
        }
    }
    let mean: Vec<f64> = sum.iter().map(|s| s / count.max(1) as f64).collect();
    let mut sq = vec![0.0; channels];
    for r in recordings {
        let first = r.readings().next().map(|(_, v)| v.to_vec());
        for (_, v) in r.readings() {
            let centre: &[f64] = match normalization {
                Normalization::Global | Normalization::None | Normalization::Take | Normalization::TakeShared => &mean,
                Normalization::Start => first.as_deref().unwrap_or(&mean),
            };
            for ((q, x), c) in sq.iter_mut().zip(v).zip(centre) {
                *q += (x - c) * (x - c);
            }
        }
    }
    let scale = sq
        .iter()
        .map(|q| {
            let s = (q / count.max(1) as f64).sqrt();
            if s > 1e-12 && s.is_finite() {
                s
            } else {
                1.0
            }
        })
        .collect();
    let offset = match normalization {
        Normalization::None => vec![0.0; channels],
        _ => mean,
    };
    (offset, scale)
}

/// A streaming preprocessor: feed readings, get symbols as soon as each window is complete.
#[derive(Clone, Debug)]
pub struct Preprocessor {
    encoder: Arc<Encoder>,
    features: FeatureStream,
    scratch: Vec<f64>,
    step: Vec<Symbol>,
}

impl Preprocessor {
    /// Feeds one reading; calls `emit` with the symbols (one per stream) of each window it
    /// completes.
    ///
    /// # Panics
    /// If `values` does not have the encoder's channel count.
    pub fn push(&mut self, t_ms: f64, values: &[f64], mut emit: impl FnMut(&[Symbol])) {
        let (encoder, scratch, step) = (&self.encoder, &mut self.scratch, &mut self.step);
        self.features.push(t_ms, values, |f| {
            encoder.quantize(f, scratch, step);
            emit(step);
        });
    }

    /// Ends the gesture; emits the symbols of its last windows.
    pub fn finish(&mut self, mut emit: impl FnMut(&[Symbol])) {
        let (encoder, scratch, step) = (&self.encoder, &mut self.scratch, &mut self.step);
        self.features.finish(|f| {
            encoder.quantize(f, scratch, step);
            emit(step);
        });
    }

    /// Encodes a whole recording, leaving the preprocessor ready for the next.
    pub fn encode(&mut self, recording: &Recording) -> Observations {
        let streams = self.step.len();
        let mut symbols = Vec::new();
        for (t, v) in recording.readings() {
            self.push(t, v, |s| symbols.extend_from_slice(s));
        }
        self.finish(|s| symbols.extend_from_slice(s));
        Observations::new(streams, symbols).expect("whole steps")
    }
}
