//! Forwarding a recognised gesture's action, one line, to a robot controller over TCP.
//!
//! Each target has its own task, connection and bounded queue, so that a target that
//! accepts and never reads holds up only its own actions. A command is delivered when all
//! of its line has been written to a connection whose peer had not closed it; one that
//! cannot be within [`DEADLINE`] of its recognition is dropped and reported, never sent late.

use std::collections::HashMap;
use std::time::Duration;

use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;
use tokio::sync::mpsc;
use tokio::task::JoinSet;
use tokio::time::Instant;

/// The most time from a recognition to its command's last byte written.
pub const DEADLINE: Duration = Duration::from_secs(2);
/// Commands waiting for one target; one more is reported as not delivered.
pub const QUEUE: usize = 64;

/// An action to forward to a robot endpoint.
#[derive(Clone, Debug)]
pub struct ActionLine {
    /// Where to ("host:port"); `None` for the configured default.
    pub target: Option<String>,
    /// The line to send, without newline.
    pub line: String,
    /// The gesture recognised.
    pub gesture: String,
    /// The stream it was recognised on.
    pub stream: String,
    /// When it was recognised.
    pub at: Instant,
}

/// How an action ended.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The action.
    pub action: ActionLine,
    /// The target it went to, if it had one.
    pub target: Option<String>,
    /// `Err` with the reason when it was not delivered.
    pub result: Result<(), String>,
}

/// Where actions may go: the default endpoint and the targets the operator allowed.
#[derive(Clone, Debug, Default)]
pub struct Targets {
    /// Where actions that name no target go.
    pub default: Option<String>,
    /// Targets an action may name, exactly as written (the default is always allowed).
    pub allowed: Vec<String>,
}

impl Targets {
    /// Where an action naming `target` (or none) goes: it, or the default endpoint.
    pub fn resolve(&self, target: Option<&str>) -> Option<String> {
        target.map(String::from).or_else(|| self.default.clone())
    }

    /// Whether an action may name `target`.
    pub fn allows(&self, target: &str) -> bool {
        self.default.as_deref() == Some(target) || self.allowed.iter().any(|t| t == target)
    }
}

/// Routes each action to its target's task until `rx` closes; every action's outcome is
/// given to `report`. An action with no target, on a server with no default endpoint, is
/// for the clients alone (its `action` push).
pub async fn forward(
    targets: Targets,
    mut rx: mpsc::Receiver<ActionLine>,
    report: impl Fn(Outcome) + Clone + Send + 'static,
) {
    let mut queues: HashMap<String, mpsc::Sender<ActionLine>> = HashMap::new();
    // Aborted with this task: no target's task outlives the server.
    let mut tasks = JoinSet::new();
    while let Some(action) = rx.recv().await {
        // The recognizer sends only actions that have somewhere to go.
        let Some(target) = targets.resolve(action.target.as_deref()) else {
            continue;
        };
        if !targets.allows(&target) {
            report(Outcome {
                action,
                target: Some(target),
                result: Err("the target is not among the server's --action-target endpoints".into()),
            });
            continue;
        }
        let queue = queues.entry(target.clone()).or_insert_with(|| {
            let (tx, rx) = mpsc::channel(QUEUE);
            tasks.spawn(deliver(target.clone(), rx, report.clone()));
            tx
        });
        if let Err(e) = queue.try_send(action) {
            let action = match e {
                mpsc::error::TrySendError::Full(a) | mpsc::error::TrySendError::Closed(a) => a,
            };
            report(Outcome {
                action,
                target: Some(target),
                result: Err(format!("{QUEUE} commands already wait for this target")),
            });
        }
        while tasks.try_join_next().is_some() {}
    }
}

/// Sends one target's commands in order over one connection, reconnecting when it breaks.
async fn deliver(target: String, mut rx: mpsc::Receiver<ActionLine>, report: impl Fn(Outcome)) {
    let mut conn: Option<TcpStream> = None;
    while let Some(action) = rx.recv().await {
        let result = send(&target, &mut conn, &action).await;
        match &result {
            Ok(()) => tracing::info!(%target, line = %action.line, "action sent"),
            Err(why) => tracing::warn!(%target, line = %action.line, %why, "action not delivered"),
        }
        report(Outcome {
            action,
            target: Some(target.clone()),
            result,
        });
    }
}

/// Writes one command, on the open connection if its peer has not closed it, else (or if
/// the write fails) on a new one, all before the action's deadline.
async fn send(target: &str, conn: &mut Option<TcpStream>, action: &ActionLine) -> Result<(), String> {
    let deadline = action.at + DEADLINE;
    let mut line = action.line.clone();
    line.push('\n');
    let mut last_error = String::new();
    for _attempt in 0..2 {
        if conn.as_ref().is_some_and(|c| !open(c)) {
            *conn = None;
        }
        if conn.is_none() {
            match tokio::time::timeout_at(deadline, TcpStream::connect(target)).await {
                Ok(Ok(c)) => {
                    let _ = c.set_nodelay(true);
                    *conn = Some(c);
                }
                Ok(Err(e)) => return Err(format!("cannot connect: {e}")),
                Err(_) => {
                    return Err(format!(
                        "not connected within {} s of the recognition",
                        DEADLINE.as_secs_f64()
                    ))
                }
            }
        }
        let c = conn.as_mut().expect("connected");
        match tokio::time::timeout_at(deadline, c.write_all(line.as_bytes())).await {
            Ok(Ok(())) => return Ok(()),
            Ok(Err(e)) => last_error = format!("write failed: {e}"),
            Err(_) => {
                // Part of the line may be written: this connection cannot carry another.
                *conn = None;
                return Err(format!(
                    "the target did not take the command within {} s of the recognition",
                    DEADLINE.as_secs_f64()
                ));
            }
        }
        *conn = None;
    }
    Err(last_error)
}

/// Whether a connection's peer has not closed it, as far as this side has heard: a
/// restarted listener's old connection is closed, and a write on it would seem to succeed.
fn open(conn: &TcpStream) -> bool {
    let mut byte = [0u8; 64];
    loop {
        match conn.try_read(&mut byte) {
            // Whatever the target says is not for us; read on until nothing is waiting.
            Ok(n) if n > 0 => continue,
            Ok(_) => return false,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return true,
            Err(_) => return false,
        }
    }
}
