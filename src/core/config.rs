//! A complete recogniser configuration, and the named presets.

use serde::{Deserialize, Serialize};

use super::bank::{DecisionConfig, LearningConfig};
use super::dsp::Feature;
use super::features::{Normalization, PreprocessConfig, StreamSpec, Trim};
use super::hmm::TrainOptions;
use super::model::{ModelConfig, Smoothing, StateRule};

/// Everything that decides how gestures are encoded, modelled and judged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Config {
    /// Readings to symbols.
    pub preprocess: PreprocessConfig,
    /// Symbols to models.
    pub model: ModelConfig,
    /// Scores to decisions.
    pub decision: DecisionConfig,
    /// The bound on examples per gesture and the drift safeguard.
    #[serde(default)]
    pub learning: LearningConfig,
}

/// The named configurations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// Paper section 5 and Figure 3 (a): 128 symbols, 10 Hz, 4-point windows.
    PaperA,
    /// Paper Figure 3 (b): 64 symbols, 20 Hz, 8-point windows.
    PaperB,
    /// gestured's default, measured on the real data sets (docs/ACCURACY.md).
    Default,
    /// The default for sensors whose absolute level carries meaning (accelerometers, whose
    /// level is the direction of gravity): channels centred on the training mean, not on
    /// the gesture's own, with stronger smoothing early on.
    Absolute,
}

impl Preset {
    /// All presets, for listings.
    pub const ALL: [Preset; 4] = [Preset::PaperA, Preset::PaperB, Preset::Default, Preset::Absolute];

    /// The preset's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Preset::PaperA => "paper-a",
            Preset::PaperB => "paper-b",
            Preset::Default => "default",
            Preset::Absolute => "absolute",
        }
    }

    /// Looks a preset up by name ("paper" is paper-b, the paper's better setting).
    pub fn from_name(name: &str) -> Option<Preset> {
        match name {
            "paper" | "paper-b" => Some(Preset::PaperB),
            "paper-a" => Some(Preset::PaperA),
            "default" => Some(Preset::Default),
            "absolute" => Some(Preset::Absolute),
            _ => None,
        }
    }

    /// The configuration.
    pub fn config(self) -> Config {
        match self {
            Preset::PaperA => paper(128, 10.0, 4),
            Preset::PaperB => paper(64, 20.0, 8),
            Preset::Default => default_config(),
            Preset::Absolute => absolute(),
        }
    }
}

/// The paper's pipeline: raw channels (scaled, not centred), cubic resampling, Hamming-windowed power spectra of all channels
/// in one vector, one codebook, 5-state Bakis HMMs. The paper does not say how it kept
/// unseen symbols from zeroing a likelihood; a small Dirichlet prior does that here.
fn paper(symbols: usize, rate: f64, window: usize) -> Config {
    Config {
        preprocess: PreprocessConfig {
            resample_hz: rate,
            window,
            hop: (window / 2).max(1),
            normalization: Normalization::None,
            trim: None,
            min_frames: None,
            streams: vec![joint(Feature::Spectrum, symbols)],
        },
        model: ModelConfig {
            states: StateRule::Fixed { states: 5 },
            max_jump: 2,
            end_states: 0,
            pace: None,
            train: TrainOptions::default(),
            smoothing: Smoothing::OFF,
            restarts: 5,
        },
        decision: DecisionConfig::default(),
        learning: LearningConfig::default(),
    }
}

fn default_config() -> Config {
    Config {
        preprocess: PreprocessConfig {
            resample_hz: 30.0,
            window: 2,
            hop: 1,
            // One spread for all channels keeps a move's direction across channels, where
            // one per channel would blow small channels up (docs/ACCURACY.md has the figures).
            normalization: Normalization::TakeShared,
            // Models need not spend states on the rest before and after a gesture.
            trim: Some(Trim {
                fraction: 0.3,
                margin: 3,
            }),
            // Takes that last under 1.3 s are resampled faster, so that the median spans
            // 40 frames: a short take at 30 Hz has too few frames for a model's states.
            min_frames: Some(40),
            // Each channel's level and slope through a small codebook of its own, and the
            // slope and level of all channels together (the direction of the move, and
            // the posture): per-channel codebooks resolve each channel finely with few
            // parameters per state, which one or two examples can fill; the joint ones
            // judge whether a take is a known gesture at all (docs/ACCURACY.md).
            streams: vec![
                per_channel(Feature::Mean, 6),
                per_channel(Feature::Slope, 6),
                // Counted twice in ranking: the direction of a move tells gestures apart
                // best (docs/ACCURACY.md).
                StreamSpec {
                    rank_weight: 2,
                    ..joint(Feature::Slope, 64)
                },
                joint(Feature::Mean, 32),
            ],
        },
        model: ModelConfig {
            states: StateRule::PerFrames {
                frames_per_state: 2.5,
                min: 3,
                max: 40,
            },
            max_jump: 2,
            end_states: 2,
            // Paths keep within 0.35 × N states of the diagonal: a take is not explained by
            // racing through one part of a model and dwelling in another (docs/ACCURACY.md).
            pace: Some(0.35),
            train: TrainOptions {
                max_iterations: 20,
                tolerance: 1e-4,
                emission_prior: 0.01,
            },
            smoothing: Smoothing {
                weight: 0.5,
                decay: 0.5,
                width: 1.0,
            },
            restarts: 3,
        },
        // The unknown test listens to the joint codebooks only (`judges_fit`); its margin
        // trades taught gestures asked about against untaught ones acted on (`cargo bench
        // --bench unknown_margin`). Broad models pay 0.5 × their excess breadth per symbol
        // (`Bank::scores`), so that a model that explains everything does not win
        // everything (docs/ACCURACY.md).
        decision: DecisionConfig {
            unknown_margin: 1.5,
            breadth_penalty: 0.5,
            ..DecisionConfig::default()
        },
        learning: LearningConfig::default(),
    }
}

fn absolute() -> Config {
    let mut c = default_config();
    c.preprocess.normalization = Normalization::Global;
    c.preprocess.trim = None;
    c.preprocess.streams = vec![joint(Feature::Mean, 64), joint(Feature::Slope, 64)];
    c.model.train.max_iterations = 8;
    c.model.smoothing = Smoothing {
        weight: 1.0,
        decay: 1.0,
        width: 3.0,
    };
    c
}

/// A stream of one feature with one codebook over all channels.
fn joint(feature: Feature, codebook_size: usize) -> StreamSpec {
    StreamSpec {
        features: vec![feature],
        codebook_size,
        channels_per_codebook: None,
        judges_fit: true,
        rank_weight: 1,
    }
}

/// A feature through a codebook per channel, left out of the fit test (see
/// [`StreamSpec::judges_fit`]).
fn per_channel(feature: Feature, codebook_size: usize) -> StreamSpec {
    StreamSpec {
        channels_per_codebook: Some(1),
        judges_fit: false,
        ..joint(feature, codebook_size)
    }
}
