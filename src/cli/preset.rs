//! `gestured config`: print a preset, and load configurations for other commands.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use gestured::core::config::{Config, Preset};
use gestured::core::features::PreprocessConfig;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Preset to print: default, absolute, paper (= paper-b), paper-a, paper-b.
    #[arg(long, default_value = "default")]
    preset: String,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let config = load(&a.preset, None)?;
    println!("{}", serde_json::to_string_pretty(&config)?);
    Ok(())
}

/// `--preset` and `--config`, for every command that takes a configuration.
#[derive(Debug, clap::Args)]
pub struct Choice {
    /// Configuration preset: default, absolute, paper (= paper-b), paper-a.
    #[arg(long, default_value = "default")]
    pub preset: String,
    /// A configuration file (JSON, as printed by `gestured config` or written by `gestured
    /// tune`); overrides --preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

impl Choice {
    /// The configuration chosen.
    pub fn load(&self) -> anyhow::Result<Config> {
        load(&self.preset, self.config.as_ref())
    }
}

/// The configuration from a JSON file if given, else from a preset.
pub fn load(preset: &str, file: Option<&PathBuf>) -> anyhow::Result<Config> {
    if let Some(path) = file {
        return from_file(path);
    }
    match Preset::from_name(preset) {
        Some(p) => Ok(p.config()),
        None => bail!(
            "unknown preset {preset:?}; choose one of: {}",
            Preset::ALL.map(Preset::name).join(", ")
        ),
    }
}

fn from_file(path: &Path) -> anyhow::Result<Config> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let invalid = || format!("{} is not a valid configuration", path.display());
    let config: Config = serde_json::from_str(&text).with_context(invalid)?;
    config.preprocess.check().with_context(invalid)?;
    config.model.check().with_context(invalid)?;
    config
        .learning
        .check()
        .map_err(anyhow::Error::msg)
        .with_context(invalid)?;
    Ok(config)
}

/// A word for the user where codebooks were fitted at a rate above the configured one (see
/// `min_frames`): `fitted` is the lowest and highest, `what` names the recordings.
pub fn raised_rate_note(fitted: [f64; 2], config: &PreprocessConfig, what: &str) -> Option<String> {
    let [lo, hi] = fitted;
    // To the millihertz, and no more: a rate raised by a hair must not print as the
    // configured one.
    let hz = |r: f64| (r * 1000.0).round() / 1000.0;
    let rates = if lo == hi {
        format!("{}", hz(hi))
    } else {
        format!("{}-{}", hz(lo), hz(hi))
    };
    (hi > config.resample_hz).then(|| {
        format!(
            "resampled at {rates} Hz, not {} Hz: the median {what} spans fewer than {} frames at that rate",
            config.resample_hz,
            config.min_frames.unwrap_or(0)
        )
    })
}
