//! `gestured emulate`: a CyberGlove that performs the paper's 14 letters.

use std::path::PathBuf;

use anyhow::Context;
use gestured::glove::hand::SENSOR_NAMES;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Keep a symlink at this path pointing at the pty (it survives unplugs).
    #[arg(long)]
    link: Option<PathBuf>,
    /// Letters to perform, in order, e.g. A,B,C (any of A B C D E F G I K L M U W Y).
    #[arg(long, value_delimiter = ',')]
    script: Vec<String>,
    /// Then perform this many random letters.
    #[arg(long, default_value_t = 0)]
    random: usize,
    /// Stillness between letters, ms.
    #[arg(long, default_value_t = 1000.0)]
    pause_ms: f64,
    /// Perform the letters back to back, with no pause between them, and after about one
    /// in five random ones a movement that is no letter (for `serve --spotting`).
    #[arg(long, conflicts_with = "pause_ms")]
    fluid: bool,
    /// Instead of emulating a glove, write the script and random letters performed fluidly
    /// as one continuous recording to this CSV file, and what was performed when to the
    /// same path with `.truth.json`, and exit.
    #[arg(long, value_name = "FILE")]
    write_stream: Option<PathBuf>,
    /// Exit once the script is done and stdin is closed.
    #[arg(long)]
    exit_when_done: bool,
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
    if let Some(path) = &a.write_stream {
        return write_stream(&a, path);
    }
    let Some(dir) = a.write_dataset else {
        return emulate(a);
    };
    if a.performers == 0 || a.takes == 0 {
        anyhow::bail!("--performers and --takes must be at least 1: the data set would be empty");
    }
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

/// `--write-stream`: a fluid performance as a recording, with its truth.
fn write_stream(a: &Args, path: &std::path::Path) -> anyhow::Result<()> {
    use gestured::glove::hand::{Performer, LETTERS};
    use rand::{Rng, SeedableRng};
    for letter in &a.script {
        gestured::emulator::check_letter(letter).map_err(|e| anyhow::anyhow!("--script: {e}"))?;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed);
    let who = Performer::random(&mut rng);
    let mut letters: Vec<&str> = a.script.iter().map(String::as_str).collect();
    letters.extend((0..a.random).map(|_| LETTERS[rng.gen_range(0..LETTERS.len())]));
    if letters.is_empty() {
        anyhow::bail!("--write-stream needs letters: give --script or --random");
    }
    let sampling = gestured::glove::synth::Sampling::default();
    let every = gestured::emulator::NO_LETTER_EVERY;
    let (recording, performed) = gestured::glove::synth::fluid(&letters, every, &who, sampling, &mut rng);
    let channels: Vec<String> = SENSOR_NAMES.iter().map(|s| s.to_string()).collect();
    gestured::dataset::write_csv(path, &channels, &recording)?;
    let truth = path.with_extension("truth.json");
    std::fs::write(&truth, serde_json::to_string_pretty(&performed)?)
        .with_context(|| format!("cannot write {}", truth.display()))?;
    eprintln!(
        "wrote {} readings of {} movements to {} and what they were to {}",
        recording.len(),
        performed.len(),
        path.display(),
        truth.display()
    );
    Ok(())
}

fn emulate(a: Args) -> anyhow::Result<()> {
    use gestured::emulator::{self, Command, EmulatorConfig};
    Command::Pause(a.pause_ms)
        .check()
        .map_err(|e| anyhow::anyhow!("--pause-ms: {e}"))?;
    // The whole script before anything is performed, so that a bad letter stops it at once.
    for letter in &a.script {
        emulator::check_letter(letter).map_err(|e| anyhow::anyhow!("--script: {e}"))?;
    }
    let config = EmulatorConfig {
        link: a.link,
        script: a.script,
        random: a.random,
        seed: a.seed,
        pause_ms: a.pause_ms,
        exit_when_done: a.exit_when_done,
        fluid: a.fluid,
        ..EmulatorConfig::default()
    };
    let runtime = tokio::runtime::Runtime::new()?;
    runtime.block_on(async move {
        let (cmd_tx, cmd_rx) = tokio::sync::mpsc::channel(64);
        let (out_tx, mut out_rx) = tokio::sync::mpsc::unbounded_channel::<String>();
        std::thread::spawn(move || {
            use std::io::BufRead;
            for line in std::io::stdin().lock().lines() {
                let Ok(line) = line else { break };
                if line.trim().is_empty() {
                    continue;
                }
                match serde_json::from_str::<Command>(&line)
                    .map_err(|e| e.to_string())
                    .and_then(|c| c.check().map(|()| c).map_err(|e| e.to_string()))
                {
                    Ok(c) => {
                        if cmd_tx.blocking_send(c).is_err() {
                            break;
                        }
                    }
                    Err(e) => eprintln!("gestured emulate: ignoring {line:?}: {e}"),
                }
            }
        });
        let printer = tokio::spawn(async move {
            while let Some(line) = out_rx.recv().await {
                println!("{line}");
            }
        });
        tokio::select! {
            r = emulator::run(config, cmd_rx, out_tx) => r?,
            _ = super::shutdown_signal() => {}
        }
        printer.abort();
        Ok(())
    })
}
