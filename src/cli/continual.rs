//! `gestured continual`: a bank left running and learning from its own recognitions, with
//! and without its safeguards (the drift safeguard, the admission gate), on a recorded data set.

use std::path::PathBuf;

use anyhow::Context;
use gestured::eval::continual::{self, Options};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Data-set folder (CLASS__ID.csv files), e.g. ../shared/data/UWaveGestureLibrary.
    #[arg(long)]
    data: PathBuf,
    /// Takes per class taught before the stream.
    #[arg(long, default_value_t = Options::default().initial)]
    initial: usize,
    /// Held-out takes per class, scored along the way.
    #[arg(long, default_value_t = Options::default().test_per_class)]
    test_per_class: usize,
    /// Fraction of certain recognitions made wrong on purpose.
    #[arg(long, default_value_t = Options::default().wrong)]
    wrong: f64,
    /// Score the held-out takes after every this many streamed gestures.
    #[arg(long, default_value_t = Options::default().every)]
    every: usize,
    /// Seed of the shuffles and of the wrong recognitions.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Learn the other certain recognitions under the label the recogniser gave, its own
    /// mistakes included (as in use), not under the true one. With --wrong 0: the bank
    /// exactly as it would run.
    #[arg(long)]
    natural: bool,
    #[command(flatten)]
    pub(super) configuration: super::preset::Choice,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Also draw accuracy over the stream (.svg or .png).
    #[arg(long, value_name = "FILE")]
    plot: Vec<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let config = a.configuration.load()?;
    let data = super::recordings::load_data_set(&a.data)?;
    let options = Options {
        initial: a.initial,
        test_per_class: a.test_per_class,
        wrong: a.wrong,
        every: a.every,
        seed: a.seed,
        natural: a.natural,
    };
    let report = continual::run(&data, &config, &options)?;
    for path in &a.plot {
        let series: Vec<gestured::plot::Series> = report
            .arms
            .iter()
            .map(|arm| gestured::plot::Series {
                name: arm.arm.name.to_string(),
                points: report
                    .at
                    .iter()
                    .zip(&arm.accuracy)
                    .map(|(&x, &y)| (x as f64, y))
                    .collect(),
            })
            .collect();
        let title = format!(
            "{}: held-out accuracy while learning, {:.0}% of certain recognitions wrong",
            report.dataset,
            100.0 * a.wrong
        );
        gestured::plot::lines(path, &title, "gestures streamed", "accuracy", &series)
            .with_context(|| format!("cannot write {}", path.display()))?;
        eprintln!("gestured: wrote {}", path.display());
    }
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!(
        "{}: {} classes, {} taught per class, {} streamed, {:.0}% of certain recognitions made wrong",
        report.dataset,
        report.classes,
        a.initial,
        report.streamed,
        100.0 * a.wrong
    );
    print!("{:>9}", "streamed");
    for arm in &report.arms {
        print!("  {:>19}", arm.arm.name);
    }
    println!();
    for (p, at) in report.at.iter().enumerate() {
        print!("{at:>9}");
        for arm in &report.arms {
            print!("  {:>19.3}", arm.accuracy[p]);
        }
        println!();
    }
    for arm in &report.arms {
        println!(
            "{}: {} certain recognitions offered as examples ({} wrong; the recogniser had {} wrong), {} refused by the gate ({} of them wrong), {} queries answered, {} drift resets",
            arm.arm.name,
            arm.auto_offered,
            arm.auto_wrong,
            arm.natural_wrong,
            arm.refused,
            arm.refused_wrong,
            arm.answered,
            arm.drift_resets
        );
        let per: Vec<String> = arm.answered_per_interval.iter().map(usize::to_string).collect();
        println!("  queries between scoring points: {}", per.join(", "));
    }
    Ok(())
}
