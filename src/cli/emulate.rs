//! `gestured emulate`: a CyberGlove that performs the paper's 14 letters.

use std::path::PathBuf;

use anyhow::Context;
use gestured::glove::hand::SENSOR_NAMES;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Instead of emulating a glove, write a synthetic data set (CLASS__ID.csv, as in
    /// ../shared/data) of every letter to this folder, and exit.
    #[arg(long, value_name = "DIR")]
    write_dataset: Option<PathBuf>,
    /// Performers in the data set, each with their own posture, size and tempo.
    #[arg(long, default_value_t = 4)]
    performers: usize,
    /// Takes of each letter per performer.
    #[arg(long, default_value_t = 8)]
    takes: usize,
    /// Seed of all variation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let Some(dir) = a.write_dataset else {
        anyhow::bail!("the serial emulator is not built yet; use --write-dataset DIR");
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let channels: Vec<String> = SENSOR_NAMES.iter().map(|s| s.to_string()).collect();
    let corpus = gestured::glove::synth::corpus(a.performers, a.takes, a.seed);
    let mut counts = std::collections::HashMap::new();
    for (letter, rec) in &corpus {
        let n = counts.entry(letter.clone()).or_insert(0usize);
        gestured::dataset::write_take(&dir, letter, &format!("take{:03}", *n), &channels, rec)?;
        *n += 1;
    }
    let info = serde_json::json!({
        "name": "EmulatedCyberGlove14",
        "n_channels": channels.len(),
        "channels": channels,
        "source": "gestured emulate --write-dataset (synthetic hand, src/glove/hand.rs)",
        "sample_rate_hz": 100.0,
        "timestamps": "synthesised with ±1 ms jitter",
        "performers": a.performers,
        "takes_per_performer": a.takes,
        "seed": a.seed,
    });
    std::fs::write(dir.join("INFO.json"), serde_json::to_string_pretty(&info)?)?;
    eprintln!(
        "wrote {} takes of {} letters to {}",
        corpus.len(),
        counts.len(),
        dir.display()
    );
    Ok(())
}
