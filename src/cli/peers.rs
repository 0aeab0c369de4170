//! `gestured peers`: the fixed HMM workload of ../shared/peers, timed the way the peers
//! (GRT, hmmlearn) were, for side-by-side figures (tools/peer/run.sh runs both).

use std::path::PathBuf;

use anyhow::Context;
use gestured::eval::peers;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The workload file written by ../shared/peers/gen_workload.py.
    #[arg(long)]
    workload: PathBuf,
    /// Training sequences per class, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,5,20")]
    k: Vec<usize>,
    /// Timed repetitions of every fit and score (medians are reported).
    #[arg(long, default_value_t = 20)]
    rounds: usize,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&a.workload).with_context(|| format!("cannot read {}", a.workload.display()))?;
    let w = peers::parse(&text).map_err(|e| anyhow::anyhow!("{}: {e}", a.workload.display()))?;
    let report = peers::run(&w, &a.k, a.rounds);
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!(
        "fit one class model, {} Baum-Welch updates (median µs), and held-out accuracy:",
        peers::UPDATES
    );
    for f in &report.fit {
        println!("  k = {:>2}: {:>9.1} µs   accuracy {:.3}", f.k, f.fit_us, f.accuracy);
    }
    println!("score one sequence against every model (median µs):");
    for s in &report.score {
        println!("  {:>3} models: {:>7.2} µs", s.models, s.score_us);
    }
    Ok(())
}
