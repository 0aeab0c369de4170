//! The `gestured` binary: one command with subcommands. Each subcommand lives in
//! `cli/`, parses its flags into library types and calls the library.

mod cli;

use std::process::ExitCode;

fn main() -> ExitCode {
    let raw: Vec<std::ffi::OsString> = std::env::args_os().collect();
    let mut command = <cli::Cli as clap::CommandFactory>::command();
    let settings = cli::settings::named(&raw);
    let mut configuration = None;
    if let Some(file) = &settings {
        (command, configuration) = match cli::settings::apply(command, std::path::Path::new(file)) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("gestured: error: {e:#}");
                return ExitCode::FAILURE;
            }
        };
    }
    let parsed = command
        .try_get_matches_from(raw)
        .and_then(|m| <cli::Cli as clap::FromArgMatches>::from_arg_matches(&m));
    let args = match parsed {
        Ok(a) => a,
        Err(e) => {
            let _ = e.print();
            if let (Some(file), true) = (&settings, e.use_stderr()) {
                // The value clap names may have come from the file, not the command line.
                eprintln!(
                    "(defaults include the settings of {}, keyed by long flag names)",
                    file.to_string_lossy()
                );
            }
            return ExitCode::from(u8::try_from(e.exit_code()).unwrap_or(2));
        }
    };
    match cli::run(args, configuration) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("gestured: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
