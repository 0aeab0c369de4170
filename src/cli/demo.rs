//! `gestured demo`: the whole system learning the 14 letters live.

use std::path::PathBuf;

use gestured::demo::{self, DemoConfig};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Rounds of the 14 letters (each in a new random order).
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// Seed of the letter order and of the performer.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Stillness between letters, ms.
    #[arg(long, default_value_t = 700.0)]
    pause_ms: f64,
    /// Keep the learned bank in this folder (default: a temporary one, removed at the end).
    #[arg(long)]
    bank: Option<PathBuf>,
    /// Then switch spotting on and perform the letters back to back, with no pause.
    #[arg(long)]
    continuous: bool,
    /// With --continuous: rounds of the 14 letters performed back to back.
    #[arg(long, default_value_t = 2)]
    fluid_rounds: usize,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    if a.rounds == 0 {
        anyhow::bail!("--rounds must be at least 1");
    }
    super::finite_non_negative("--pause-ms", a.pause_ms)?;
    let runtime = tokio::runtime::Runtime::new()?;
    runtime.block_on(async move {
        let config = DemoConfig {
            rounds: a.rounds,
            seed: a.seed,
            pause_ms: a.pause_ms,
            bank: a.bank,
            fluid_rounds: if a.continuous { a.fluid_rounds } else { 0 },
        };
        tokio::select! {
            r = demo::run(config) => r.map(|_| ()),
            _ = super::shutdown_signal() => Ok(()),
        }
    })
}
