//! `gestured tune`: search the preprocessing parameters by the few-shot protocol on a
//! recorded data set, resumably, and write the best configuration.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use gestured::eval::tune::{self, Grid, Row};
use gestured::eval::Protocol;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Data-set folder (CLASS__ID.csv files), e.g. ../shared/data/NATOPS.
    #[arg(long)]
    data: PathBuf,
    /// What to try, e.g. "rate=20,30 window=2,4 hop=1,2 codebook=0.5,1 states=2.5,4"
    /// (codebook: a factor on every codebook's size); parameters not named keep the base's
    /// value. Default: that example (32 combinations).
    #[arg(long)]
    grid: Option<String>,
    #[command(flatten)]
    pub(super) configuration: super::preset::Choice,
    /// Training takes per class, comma-separated: a combination scores the mean accuracy.
    #[arg(long, value_delimiter = ',', default_value = "2,4")]
    examples: Vec<usize>,
    /// Test takes per class, at most.
    #[arg(long, default_value_t = 10)]
    test_per_class: usize,
    /// Repeats with different random splits.
    #[arg(long, default_value_t = 2)]
    repeats: usize,
    /// Seed of the splits.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where to write the best configuration, JSON if it ends in .json, else TOML (serve and
    /// eval take it with --config).
    #[arg(short, long, default_value = "tuned.json")]
    output: PathBuf,
    /// Progress file: each finished combination is appended, and a rerun skips them
    /// (default: OUTPUT with .progress.jsonl).
    #[arg(long)]
    state: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let chosen = a.configuration.load_described()?;
    let base = &chosen.config;
    let grid = match &a.grid {
        Some(spec) => Grid::parse(spec).map_err(|e| anyhow::anyhow!("--grid: {e}"))?,
        None => Grid::around_default(),
    };
    let data = super::recordings::load_data_set(&a.data)?;
    let protocol = Protocol {
        ks: a.examples.clone(),
        test_per_class: a.test_per_class,
        repeats: a.repeats,
        seed: a.seed,
        dtw: false,
        ..Protocol::default()
    };
    let candidates = grid.candidates(base);
    if candidates.is_empty() {
        bail!("the grid has no valid combination (is every hop longer than every window?)");
    }
    // A protocol the data set cannot run fails here, before a progress file is started
    // that would then hold a corrected run to the failed one's header.
    gestured::eval::splits(&data, &protocol)?;
    let state = a
        .state
        .clone()
        .unwrap_or_else(|| a.output.with_extension("progress.jsonl"));
    // The header ties a progress file to one search: resuming another would mix scores.
    let header = serde_json::json!({
        "tune": 1,
        "data": data.name,
        "base": serde_json::to_value(base)?,
        "examples": a.examples,
        "test_per_class": a.test_per_class,
        "repeats": a.repeats,
        "seed": a.seed,
    });
    let mut rows = resume(&state, &header)?;
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&state)
        .with_context(|| format!("cannot write {}", state.display()))?;
    if rows.is_none() {
        writeln!(file, "{header}")?;
    }
    let mut rows = rows.take().unwrap_or_default();
    let todo: Vec<_> = candidates
        .iter()
        .filter(|c| !rows.iter().any(|r| r.key == c.key))
        .collect();
    if todo.len() < candidates.len() {
        eprintln!(
            "resuming from {}: {} of {} combinations done",
            state.display(),
            candidates.len() - todo.len(),
            candidates.len()
        );
    }
    let bar = indicatif::ProgressBar::new(candidates.len() as u64).with_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} combinations, {elapsed}, eta {eta}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_message(data.name.clone());
    bar.set_position((candidates.len() - todo.len()) as u64);
    for c in todo {
        let row = tune::score(&data, c, &protocol)?;
        writeln!(file, "{}", serde_json::to_string(&row)?)?;
        file.sync_data()?;
        rows.push(row);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let keys: Vec<&str> = candidates.iter().map(|c| c.key.as_str()).collect();
    let ranked = tune::ranked(rows.into_iter().filter(|r| keys.contains(&r.key.as_str())).collect());
    println!(
        "{}: {} combinations, accuracy = mean over k = {:?}, {} repeats",
        data.name,
        ranked.len(),
        a.examples,
        a.repeats
    );
    println!(
        "{:>4}  {:>8}  {:>24}  {:>7}  combination",
        "rank", "accuracy", "per k", "seconds"
    );
    for (i, r) in ranked.iter().enumerate() {
        let per_k: Vec<String> = r.per_k.iter().map(|x| format!("{x:.3}")).collect();
        println!(
            "{:>4}  {:>8.3}  {:>24}  {:>7.1}  {}",
            i + 1,
            r.accuracy,
            per_k.join(" "),
            r.seconds,
            r.key
        );
    }
    let best = &ranked[0];
    let config = &candidates
        .iter()
        .find(|c| c.key == best.key)
        .expect("ranked from candidates")
        .config;
    let json = a.output.extension().is_some_and(|e| e == "json");
    std::fs::write(&a.output, super::preset::render(config, chosen.base, json)?)
        .with_context(|| format!("cannot write {}", a.output.display()))?;
    println!("best: {} -> {}", best.key, a.output.display());
    Ok(())
}

/// The rows of a progress file made by the same search; `None` when there is none yet.
fn resume(path: &Path, header: &serde_json::Value) -> anyhow::Result<Option<Vec<Row>>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let Some(first) = lines.next() else { return Ok(None) };
    let found: serde_json::Value =
        serde_json::from_str(first).with_context(|| format!("{} is not a tune progress file", path.display()))?;
    if &found != header {
        bail!(
            "{} is from another search (data, base, protocol); remove it or pass --state",
            path.display()
        );
    }
    // A line cut short by an interruption is dropped: that combination runs again.
    Ok(Some(lines.filter_map(|l| serde_json::from_str(l).ok()).collect()))
}
