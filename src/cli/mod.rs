//! Command-line interface: flags and subcommands.

mod emulate;
mod eval;
mod preset;

use clap::{Parser, Subcommand};

/// gestured: online, interactive learning of gestures with discrete HMMs.
#[derive(Debug, Parser)]
#[command(name = "gestured", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the few-shot evaluation protocol on a recorded data set, beside 1-NN DTW.
    Eval(eval::Args),
    /// Print a preset configuration as JSON (a starting point for --config files).
    Config(preset::Args),
    /// Emulate a CyberGlove performing the paper's 14 letters.
    Emulate(emulate::Args),
}

/// Runs the chosen subcommand.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Eval(a) => eval::run(a),
        Command::Config(a) => preset::run(a),
        Command::Emulate(a) => emulate::run(a),
    }
}
