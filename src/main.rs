//! The `gestured` binary: one command with subcommands. Each subcommand lives in
//! `cli/`, parses its flags into library types and calls the library.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = match cli::settings::expand(std::env::args_os().collect()) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("gestured: error: {e:#}");
            return ExitCode::FAILURE;
        }
    };
    let args = cli::Cli::parse_from(args);
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("gestured: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
