//! `gestured eval`: the few-shot protocol on a recorded data set.

use std::path::PathBuf;

use anyhow::Context;
use gestured::eval::Protocol;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Data-set folder (CLASS__ID.csv files), e.g. ../shared/data/NATOPS.
    #[arg(long)]
    data: PathBuf,
    /// Training takes per class, comma-separated [default: 1,2,4,8, less those the
    /// smallest class has too few takes for].
    #[arg(long, value_delimiter = ',')]
    examples: Option<Vec<usize>>,
    /// Test takes per class, at most.
    #[arg(long, default_value_t = 20)]
    test_per_class: usize,
    /// Repeats with different random splits.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Seed of the splits.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    pub(super) configuration: super::preset::Choice,
    /// Skip the DTW baseline.
    #[arg(long)]
    no_dtw: bool,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Run the paper's experiment instead (section 7, Figure 3): one example per gesture,
    /// then one more at a time up to this many, mean V and error on held-out takes after
    /// each, for incremental and for batch training. Uses --preset (try paper-a, paper-b).
    #[arg(long, value_name = "MAX_EXAMPLES")]
    curve: Option<usize>,
    /// Write the splits, encoded by each split's own codebook, with gestured's accuracy and
    /// fit and score times on each, as JSON for tools/peer (single-stream presets only).
    #[arg(long, value_name = "FILE")]
    export_splits: Option<PathBuf>,
    /// Write which takes each split trains and tests on (named CLASS__ID, as the files
    /// are), as JSON, and stop: for evaluating another tool on exactly these splits
    /// (tools/study does).
    #[arg(long, value_name = "FILE")]
    write_splits: Option<PathBuf>,
    /// Spot gestures in continuous streams instead: each split's test takes joined with
    /// no stillness, one class left untaught (its takes must be rejected); reports F1,
    /// latency and the isolated accuracy of the same split, beside SPRING subsequence DTW.
    #[arg(long)]
    continuous: bool,
    /// Measure through real servers instead: each split streams its takes to a `gestured
    /// serve` process of its own (empty bank, no codebook: it fits its own) as readings of
    /// a declared device, teaches the training takes by answering its queries, and counts
    /// what it says of the test takes. No DTW.
    #[arg(long)]
    through_server: bool,
    /// With --curve: also draw mean V against examples seen (.svg or .png; repeatable).
    #[arg(long, value_name = "FILE")]
    plot: Vec<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let config = a.configuration.load()?;
    let data = super::recordings::load_data_set(&a.data)?;
    if let Some(max) = a.curve {
        if max == 0 {
            anyhow::bail!("--curve needs at least 1 example per gesture");
        }
        return curve(&a, &config, &data, max);
    }
    let protocol = Protocol {
        ks: examples(&a, &data),
        test_per_class: a.test_per_class,
        repeats: a.repeats,
        seed: a.seed,
        dtw: !a.no_dtw,
        ..Protocol::default()
    };
    if let Some(path) = &a.write_splits {
        let splits = gestured::eval::splits(&data, &protocol)?;
        let named: Vec<_> = splits.iter().map(|s| s.named(&data)).collect();
        return write_splits(
            path,
            &serde_json::json!({"dataset": data.name, "seed": a.seed, "splits": named}),
        );
    }
    if let Some(path) = &a.export_splits {
        return write_splits(path, &gestured::eval::peers::export_splits(&data, &config, &protocol)?);
    }
    if a.continuous {
        return continuous(&a, &config, &data, &protocol);
    }
    let bar = indicatif::ProgressBar::new(0).with_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} splits, {elapsed}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_message(data.name.clone());
    let progress = |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    };
    let report = if a.through_server {
        let file = super::through_server::ConfigFile::write(&config)?;
        let protocol = Protocol { dtw: false, ..protocol };
        gestured::eval::evaluate_each(
            &data,
            &protocol,
            |s| super::through_server::run_split(&data, &file.0, s),
            progress,
        )?
    } else {
        gestured::eval::evaluate_with_progress(&data, &config, &protocol, progress)?
    };
    bar.finish_and_clear();
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!(
        "{}: {} classes, {} takes",
        report.dataset,
        report.classes,
        data.takes.len()
    );
    println!(
        "{:>3}  {:>8}  {:>8}  {:>7}  {:>7}  {:>8}",
        "k", "accuracy", "error", "mean V", "V<0", "DTW acc"
    );
    for r in &report.results {
        let dtw = r.dtw_accuracy.map_or("-".to_string(), |d| format!("{d:.3}"));
        println!(
            "{:>3}  {:>8.3}  {:>8.3}  {:>7.2}  {:>7.3}  {:>8}",
            r.k, r.accuracy, r.error_rate, r.mean_v, r.frac_v_negative, dtw
        );
    }
    if let Some(note) = super::preset::raised_rate_note(report.resample_hz, &config.preprocess, "training take") {
        println!("{note}");
    }
    let t = &report.timing;
    println!(
        "time: {:.1} s total; codebooks {:.2} s, training {:.2} s, scoring {:.2} s (summed over splits)",
        t.total_s, t.codebook_s, t.train_s, t.score_s
    );
    Ok(())
}

fn continuous(
    a: &Args,
    config: &gestured::core::config::Config,
    data: &gestured::dataset::Dataset,
    protocol: &Protocol,
) -> anyhow::Result<()> {
    let report = gestured::eval::continuous::evaluate(data, config, protocol)?;
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!("{}: spotting in continuous streams", report.dataset);
    println!(
        "{:>3}  {:>6}  {:>9}  {:>6}  {:>8}  {:>8}  {:>8}  {:>7}  {:>7}",
        "k", "F1", "precision", "recall", "p50 ms", "p95 ms", "isolated", "DTW F1", "DTW p50"
    );
    let opt = |x: Option<f64>, digits: usize| x.map_or("-".to_string(), |x| format!("{x:.digits$}"));
    for r in &report.results {
        println!(
            "{:>3}  {:>6.3}  {:>9.3}  {:>6.3}  {:>8.0}  {:>8.0}  {:>8.3}  {:>7}  {:>7}",
            r.k,
            r.f1,
            r.precision,
            r.recall,
            r.latency_ms_p50,
            r.latency_ms_p95,
            r.accuracy,
            opt(r.dtw_f1, 3),
            opt(r.dtw_latency_ms_p50, 0)
        );
    }
    let (takes, untaught) = report
        .results
        .iter()
        .fold((0, 0), |(t, u), r| (t + r.takes, u + r.untaught));
    println!(
        "{takes} taught and {untaught} untaught takes in the streams; {:.1} s",
        report.total_s
    );
    Ok(())
}

/// Writes a document of splits (its `splits` array) for a tool outside gestured, and says
/// how many on stderr.
fn write_splits(path: &std::path::Path, doc: &serde_json::Value) -> anyhow::Result<()> {
    std::fs::write(path, serde_json::to_string(doc)?).with_context(|| format!("cannot write {}", path.display()))?;
    eprintln!(
        "wrote {} splits to {}",
        doc["splits"].as_array().map_or(0, Vec::len),
        path.display()
    );
    Ok(())
}

/// The ks asked for; by default those of the protocol that every class has a test take
/// beside (a k asked for by name that some class cannot afford stops the run).
fn examples(a: &Args, data: &gestured::dataset::Dataset) -> Vec<usize> {
    if let Some(ks) = &a.examples {
        return ks.clone();
    }
    let all = Protocol::default().ks;
    let Some((class, takes)) = gestured::eval::smallest_class(data) else {
        return all;
    };
    let (fit, skipped): (Vec<usize>, Vec<usize>) = all.iter().partition(|&&k| k < takes);
    if !skipped.is_empty() && !fit.is_empty() {
        let list: Vec<String> = skipped.iter().map(usize::to_string).collect();
        eprintln!(
            "gestured: k = {} left out: class {class} has {takes} takes, and each k needs one more for testing",
            list.join(", ")
        );
        return fit;
    }
    all
}

/// `--curve`: the paper's learning curve, as a table or JSON.
fn curve(
    a: &Args,
    config: &gestured::core::config::Config,
    data: &gestured::dataset::Dataset,
    max: usize,
) -> anyhow::Result<()> {
    let points = gestured::eval::curve::curve(data, config, max, a.test_per_class, a.seed)?;
    for path in &a.plot {
        let line = |name: &str, v: &dyn Fn(&gestured::eval::curve::CurvePoint) -> f64| gestured::plot::Series {
            name: name.to_string(),
            points: points.iter().map(|p| (p.examples as f64, v(p))).collect(),
        };
        let figure = [
            gestured::plot::Panel {
                y_label: "mean V (lower is surer)".into(),
                series: vec![
                    line("incremental Baum-Welch", &|p| p.mean_v),
                    line("batch, random starts", &|p| p.batch_mean_v),
                ],
            },
            gestured::plot::Panel {
                y_label: "error rate".into(),
                series: vec![
                    line("incremental Baum-Welch", &|p| p.error_rate),
                    line("batch, random starts", &|p| p.batch_error_rate),
                ],
            },
        ];
        let title = format!(
            "{}, preset {}: held-out takes as each gesture learns",
            data.name, a.configuration.preset
        );
        gestured::plot::panels(path, &title, "examples per gesture", &figure)
            .with_context(|| format!("cannot write {}", path.display()))?;
        eprintln!("gestured: wrote {}", path.display());
    }
    if a.json {
        println!(
            "{}",
            serde_json::json!({"dataset": data.name, "preset": a.configuration.preset, "curve": points})
        );
        return Ok(());
    }
    println!(
        "{} ({} classes), preset {}: mean V and error on held-out takes",
        data.name,
        data.classes().len(),
        a.configuration.preset
    );
    println!(
        "{:>8}  {:>10}  {:>8}  {:>10}  {:>8}",
        "examples", "V (incr.)", "error", "V (batch)", "error"
    );
    for p in &points {
        println!(
            "{:>8}  {:>10.2}  {:>7.1}%  {:>10.2}  {:>7.1}%",
            p.examples,
            p.mean_v,
            100.0 * p.error_rate,
            p.batch_mean_v,
            100.0 * p.batch_error_rate
        );
    }
    Ok(())
}
