//! `gestured codebook`: build the preprocessor's codebooks by LBG from recordings.

use std::path::PathBuf;

use anyhow::{bail, Context};
use gestured::core::encoder::Encoder;
use gestured::core::recording::Recording;
use gestured::core::vq::LbgOptions;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Data-set folders (CLASS__ID.csv) or JSON-lines recordings (from `collect --record`);
    /// repeat for several.
    #[arg(long, value_name = "PATH")]
    data: Vec<PathBuf>,
    /// Train on the built-in emulated glove corpus (14 letters, 4 performers, 8 takes each,
    /// seed 1): this is how the embedded default codebook is made.
    #[arg(long)]
    emulated: bool,
    #[command(flatten)]
    pub(super) configuration: super::preset::Choice,
    /// Codewords of the first stream's codebook (default: the configuration's).
    #[arg(long)]
    size: Option<usize>,
    /// Where to write the codebook file (JSON).
    #[arg(short, long)]
    output: PathBuf,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let mut config = a.configuration.load()?;
    if let Some(size) = a.size {
        config.preprocess.streams[0].codebook_size = size;
    }
    config.preprocess.check()?;
    let mut recordings: Vec<Recording> = Vec::new();
    if a.emulated {
        recordings.extend(gestured::glove::synth::corpus(4, 8, 1).into_iter().map(|(_, r)| r));
    }
    for path in &a.data {
        recordings.extend(super::recordings::load(path)?);
    }
    if recordings.is_empty() {
        bail!("no recordings: give --data PATH (a data-set folder or a .jsonl recording) or --emulated");
    }
    let refs: Vec<&Recording> = recordings.iter().collect();
    eprintln!(
        "training on {} recordings of {} channels",
        refs.len(),
        refs[0].channels()
    );
    // One LBG stage per doubling, from 1 codeword to each codebook's size.
    let stages: u64 = config
        .preprocess
        .codebook_specs(refs[0].channels())
        .into_iter()
        .map(|s| u64::from(s.codebook_size.max(1).next_power_of_two().trailing_zeros()) + 1)
        .sum();
    let bar = indicatif::ProgressBar::new(stages).with_style(
        indicatif::ProgressStyle::with_template("LBG [{bar:30}] {pos}/{len} stages, {elapsed}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    let (encoder, report) = Encoder::fit(&config.preprocess, &refs, &LbgOptions::default(), |stream, stage| {
        let line = format!(
            "stream {stream}: {:>4} codewords, distortion {:.5} ({} Lloyd iterations)",
            stage.size, stage.distortion, stage.iterations
        );
        // On a terminal the stages print above the bar; elsewhere the bar is hidden.
        if bar.is_hidden() {
            eprintln!("{line}");
        } else {
            bar.println(line);
        }
        bar.inc(1);
    })
    .context("codebook training failed")?;
    bar.finish_and_clear();
    let json = serde_json::to_string_pretty(&encoder)?;
    std::fs::write(&a.output, json + "\n").with_context(|| format!("cannot write {}", a.output.display()))?;
    eprintln!(
        "wrote {} ({} training vectors per stream)",
        a.output.display(),
        report.vectors
    );
    let fitted = [report.resample_hz; 2];
    if let Some(note) = super::preset::raised_rate_note(fitted, &config.preprocess, "recording") {
        eprintln!("{note}");
    }
    Ok(())
}
