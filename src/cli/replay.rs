//! `gestured replay`: send a recording (JSON lines, as `collect --record` writes) to a
//! recognizer, with its original timing or faster.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording.
    file: PathBuf,
    /// Recognizer address.
    #[arg(long, default_value = "127.0.0.1:7878")]
    server: String,
    /// Playback speed: 1 is real time (from the readings' t_ms), 0 as fast as possible.
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// Print what the recognizer sends back.
    #[arg(long)]
    show: bool,
}

/// The id of the ping that ends a replay.
const DONE: &str = "replay-done";

pub fn run(a: Args) -> anyhow::Result<()> {
    super::finite_non_negative("--speed", a.speed)?;
    let text = std::fs::read_to_string(&a.file).with_context(|| format!("cannot read {}", a.file.display()))?;
    // Every line is parsed before any is sent: a file that is bad at line 900 sends nothing,
    // rather than its first 899 lines.
    let lines = text
        .lines()
        .enumerate()
        .filter(|(_, line)| !line.trim().is_empty())
        .map(|(i, line)| {
            serde_json::from_str::<serde_json::Value>(line)
                .map(|v| (i, line, v["t_ms"].as_f64()))
                .with_context(|| format!("{}:{}: not JSON", a.file.display(), i + 1))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let runtime = tokio::runtime::Runtime::new()?;
    runtime.block_on(async move {
        let conn = tokio::net::TcpStream::connect(&a.server)
            .await
            .with_context(|| format!("cannot reach the recognizer at {}", a.server))?;
        let (read, mut write) = conn.into_split();
        let show = a.show;
        let printer = tokio::spawn(async move {
            let mut lines = BufReader::new(read).lines();
            while let Ok(Some(l)) = lines.next_line().await {
                if serde_json::from_str::<serde_json::Value>(&l).is_ok_and(|m| m["re"] == DONE) {
                    break;
                }
                if show {
                    println!("{l}");
                }
            }
        });
        let start = tokio::time::Instant::now();
        let mut first_t: Option<f64> = None;
        let mut sent = 0usize;
        for (i, line, t_ms) in lines {
            if a.speed > 0.0 {
                if let Some(t) = t_ms {
                    let t0 = *first_t.get_or_insert(t);
                    let wait_s = ((t - t0) / a.speed).max(0.0) / 1e3;
                    let due = Duration::try_from_secs_f64(wait_s)
                        .ok()
                        .and_then(|d| start.checked_add(d))
                        .with_context(|| {
                            format!(
                                "{}:{}: t_ms {t} is due {wait_s:.3e} s after the first reading at --speed {:?}: \
                                 too far to wait for",
                                a.file.display(),
                                i + 1,
                                a.speed
                            )
                        })?;
                    tokio::time::sleep_until(due).await;
                }
            }
            write.write_all(line.as_bytes()).await?;
            write.write_all(b"\n").await?;
            sent += 1;
        }
        // The recognizer replies in request order: the ping's reply comes after everything
        // the lines sent caused, so the printer has shown it all when it sees it.
        write
            .write_all(format!("{}\n", serde_json::json!({"type":"ping","id":DONE})).as_bytes())
            .await?;
        if tokio::time::timeout(Duration::from_secs(10), printer).await.is_err() {
            eprintln!("gestured replay: no reply from the recognizer within 10 s of the last line");
        }
        write.shutdown().await?;
        eprintln!("gestured replay: sent {sent} lines to {}", a.server);
        Ok(())
    })
}
