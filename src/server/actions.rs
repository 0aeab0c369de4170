//! Forwarding a recognised gesture's action, one line, to a robot controller over TCP.

use std::collections::HashMap;
use std::time::Duration;

use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;
use tokio::sync::mpsc;

use super::recognizer::ActionLine;

const CONNECT_TIMEOUT: Duration = Duration::from_secs(2);

/// Sends each action's line to its target (or `default`), keeping one connection per
/// target and reconnecting once when a write fails. An action with nowhere to go is only
/// pushed to clients.
pub async fn forward(default: Option<String>, mut rx: mpsc::Receiver<ActionLine>) {
    let mut conns: HashMap<String, TcpStream> = HashMap::new();
    while let Some(action) = rx.recv().await {
        let Some(target) = action.target.or_else(|| default.clone()) else {
            continue;
        };
        let mut line = action.line.replace('\n', " ");
        line.push('\n');
        let mut sent = false;
        for _attempt in 0..2 {
            if !conns.contains_key(&target) {
                match tokio::time::timeout(CONNECT_TIMEOUT, TcpStream::connect(&target)).await {
                    Ok(Ok(s)) => {
                        conns.insert(target.clone(), s);
                    }
                    Ok(Err(e)) => {
                        tracing::warn!(%target, cause = %e, "cannot reach the action endpoint");
                        break;
                    }
                    Err(_) => {
                        tracing::warn!(%target, "timed out connecting to the action endpoint");
                        break;
                    }
                }
            }
            let conn = conns.get_mut(&target).expect("connected");
            if conn.write_all(line.as_bytes()).await.is_ok() {
                sent = true;
                break;
            }
            conns.remove(&target);
        }
        if sent {
            tracing::info!(%target, line = line.trim_end(), "action sent");
        } else {
            tracing::warn!(%target, line = line.trim_end(), "action not delivered");
        }
    }
}
