//! The `gestured` binary: one command with subcommands. Each subcommand lives in
//! `cli/`, parses its flags into library types and calls the library.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("gestured: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
