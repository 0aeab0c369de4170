//! Command-line interface: flags and subcommands.

mod client;
mod codebook;
mod collect;
mod continual;
mod demo;
mod emulate;
mod eval;
mod peers;
mod preset;
mod recordings;
mod replay;
mod serve;
pub mod settings;
mod through_server;
mod tune;

use clap::{Parser, Subcommand};

#[cfg(test)]
pub(crate) use self::Cli as TestCli;

/// gestured: online, interactive learning of gestures with discrete HMMs.
#[derive(Debug, Parser)]
#[command(
    name = "gestured",
    version,
    about,
    after_help = "Research commands (`gestured help COMMAND` for each):\n  continual  a bank left learning from its own recognitions, some wrong\n  peers      gestured's HMM on the peers' fixed workload, for tools/peer\n  tune       search the preprocessing parameters on a recorded data set"
)]
pub struct Cli {
    /// Log format on stderr: text or json. Levels follow RUST_LOG (default: info).
    #[arg(long, global = true, default_value = "text", value_parser = ["text", "json"])]
    log_format: String,
    /// Settings file (TOML): a section per command, as [serve] and [collect], whose keys
    /// are its long flag names (still-ms = 400), and the recognizer's configuration in the
    /// sections `gestured config` prints; flags on the command line win.
    #[arg(long, global = true, value_name = "FILE.toml")]
    settings: Option<std::path::PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The whole system in one process, learning the 14 letters live: recognizer, emulated
    /// glove, collector and an auto-labelling client.
    Demo(demo::Args),
    /// Run the recognizer service: one JSON object per line over TCP.
    Serve(Box<serve::Args>),
    /// Build a codebook file by LBG from recordings (the offline half of the preprocessor).
    Codebook(codebook::Args),
    /// Run the few-shot evaluation protocol on a recorded data set, beside 1-NN DTW.
    Eval(eval::Args),
    /// Leave a bank learning from its own recognitions on a recorded data set, some of them
    /// wrong, and follow its accuracy with and without its safeguards.
    #[command(hide = true)]
    Continual(continual::Args),
    /// Time gestured's HMM on the peers' fixed workload (../shared/peers), for tools/peer.
    #[command(hide = true)]
    Peers(peers::Args),
    /// Search the preprocessing parameters by the few-shot protocol on a recorded data set
    /// and write the best configuration (for serve and eval --config).
    #[command(hide = true)]
    Tune(tune::Args),
    /// Print a preset configuration as TOML (a starting point for --settings and --config
    /// files).
    Config(preset::Args),
    /// Emulate a CyberGlove on a pseudo-terminal, performing the paper's 14 letters.
    ///
    /// Letters are performed once a reader (`gestured collect`) has asked the glove for
    /// data. Commands on stdin, one JSON object per line: {"perform":"A"} performs a letter,
    /// {"pause":500} keeps still 500 ms, {"unplug":2000} pulls the cable for 2 s (the pty
    /// goes away and comes back), {"garbage":[1,2,3]} sends those bytes as they are. Events
    /// (the pty's path, each letter performed and done) are printed as JSON lines.
    Emulate(emulate::Args),
    /// Read a CyberGlove over RS-232 and stream its readings to the recognizer.
    Collect(collect::Args),
    /// Send a recording made by `collect --record` to a recognizer.
    Replay(replay::Args),
    /// The interactive labelling client: see classifications and queries, answer them.
    Client(client::Args),
}

impl Command {
    /// The configuration choice of a command that takes one.
    fn configuration(&mut self) -> Option<&mut preset::Choice> {
        match self {
            Command::Serve(a) => Some(&mut a.configuration),
            Command::Eval(a) => Some(&mut a.configuration),
            Command::Codebook(a) => Some(&mut a.configuration),
            Command::Continual(a) => Some(&mut a.configuration),
            Command::Tune(a) => Some(&mut a.configuration),
            _ => None,
        }
    }

    /// Whether it only reads files and writes reports: no sockets, no serial port.
    fn is_offline(&self) -> bool {
        matches!(
            self,
            Command::Eval(_)
                | Command::Continual(_)
                | Command::Peers(_)
                | Command::Tune(_)
                | Command::Codebook(_)
                | Command::Config(_)
        )
    }
}

/// Lets a closed stdout (`gestured eval ... | head`) end the process as it ends any Unix
/// filter, instead of a panic in `println!`. Only for offline subcommands: Rust ignores
/// SIGPIPE so that a write to a socket whose peer left is an error the server and
/// collector handle, not their death.
fn end_quietly_on_closed_pipe() {
    #[cfg(unix)]
    // SAFETY: restoring a signal's default disposition has no preconditions; no handler
    // of ours is installed for it.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// Refuses a flag's value that is not a finite number of 0 or more: a NaN passes every
/// `clamp` and fails every comparison, and an infinity reaches timers that panic on it.
fn finite_non_negative(flag: &str, value: f64) -> anyhow::Result<()> {
    if !(value.is_finite() && value >= 0.0) {
        anyhow::bail!("{flag} must be a finite number, 0 or more (got {value})");
    }
    Ok(())
}

/// Runs the chosen subcommand, with the configuration sections of the `--settings` file.
pub fn run(mut cli: Cli, configuration: Option<preset::Overlay>) -> anyhow::Result<()> {
    init_logging(&cli.log_format);
    if let Some(choice) = cli.command.configuration() {
        choice.settings = configuration.map(Box::new);
    }
    if cli.command.is_offline() {
        end_quietly_on_closed_pipe();
    }
    match cli.command {
        Command::Demo(a) => demo::run(a),
        Command::Serve(a) => serve::run(*a),
        Command::Eval(a) => eval::run(a),
        Command::Continual(a) => continual::run(a),
        Command::Peers(a) => peers::run(a),
        Command::Tune(a) => tune::run(a),
        Command::Codebook(a) => codebook::run(a),
        Command::Config(a) => preset::run(a),
        Command::Emulate(a) => emulate::run(a),
        Command::Collect(a) => collect::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Client(a) => client::run(a),
    }
}

fn init_logging(format: &str) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    use std::io::IsTerminal;
    // Colours only for a person's terminal: escape codes in a log file are noise.
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr);
    if format == "json" {
        builder.json().init();
    } else {
        builder.init();
    }
}

/// Resolves on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}
