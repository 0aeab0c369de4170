//! The `gestured` binary: one command with subcommands. Each subcommand lives in
//! `cli/`, parses its flags into library types and calls the library.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let raw: Vec<std::ffi::OsString> = std::env::args_os().collect();
    let settings = raw
        .iter()
        .position(|a| a == "--settings")
        .and_then(|i| raw.get(i + 1))
        .map(|f| f.to_string_lossy().into_owned());
    let args = match cli::settings::expand(raw) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("gestured: error: {e:#}");
            return ExitCode::FAILURE;
        }
    };
    let args = match cli::Cli::try_parse_from(args) {
        Ok(a) => a,
        Err(e) => {
            let _ = e.print();
            if let (Some(file), true) = (&settings, e.use_stderr()) {
                // The flag clap names may have come from the file, not the command line.
                eprintln!("(the flags include those from the settings file {file}, whose keys are long flag names)");
            }
            return ExitCode::from(u8::try_from(e.exit_code()).unwrap_or(2));
        }
    };
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("gestured: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
