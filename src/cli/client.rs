//! `gestured client`: the interactive labelling client.

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Recognizer address.
    #[arg(long, default_value = "127.0.0.1:7878")]
    server: String,
    /// Token for the server's hello, when it asks for one.
    #[arg(long, env = "GESTURED_TOKEN", hide_env_values = true)]
    token: Option<String>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    use std::io::Write;
    // Not println!: with stdout closed (`gestured client | head -0`) it would panic.
    let _ = writeln!(std::io::stdout(), "gestured client: type help for commands");
    let runtime = tokio::runtime::Runtime::new()?;
    runtime.block_on(gestured::client::run(a.server, a.token))
}
