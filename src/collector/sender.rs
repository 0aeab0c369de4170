//! The sender: drains the buffer to the recognizer over TCP, says hello (with the device)
//! on every connection, resends the last second after a reconnect, and stops for good when
//! the recognizer refuses the hello for a reason that retrying cannot mend.

use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;
use tokio::sync::Notify;
use tokio::time::Instant;

use crate::protocol::{ErrorCode, Message, Role};
use crate::remote::Hello;

use super::{CollectorConfig, Item, Shared};

/// The id of the collector's hello, so that its refusal can be told from others.
const HELLO_ID: &str = "hello";

/// Error codes in reply to the hello that another connection would get again.
const FATAL: [ErrorCode; 5] = [
    ErrorCode::WrongChannels,
    ErrorCode::Unauthorized,
    ErrorCode::UnsupportedProto,
    ErrorCode::BadValue,
    ErrorCode::BadField,
];

fn wall_ms() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64() * 1e3)
}

/// Whether `line` refuses the hello for good, and if so the server's words.
fn refusal(line: &str) -> Option<String> {
    match serde_json::from_str(line).ok()? {
        Message::Error {
            code,
            message,
            re: Some(re),
            ..
        } if re == HELLO_ID && FATAL.contains(&code) => Some(format!("{code}: {message}")),
        _ => None,
    }
}

pub(super) async fn send_loop(config: &CollectorConfig, shared: &Shared, session: &str) -> anyhow::Result<()> {
    let mut record = match &config.record {
        Some(p) => Some(std::fs::File::create(p).map_err(|e| anyhow::anyhow!("cannot write {}: {e}", p.display()))?),
        None => None,
    };
    // The hello declares the device, so nothing is sent before the source knows it; a
    // source that ends before it does has nothing to send.
    let device = loop {
        let notified = shared.wake.notified();
        {
            let q = shared.queue.lock().expect("queue");
            if let Some(d) = &q.device {
                break d.clone();
            }
            if q.exhausted {
                return Ok(());
            }
        }
        notified.await;
    };
    let mut backoff = Duration::from_millis(100);
    let mut warned = false;
    loop {
        let conn = match TcpStream::connect(&config.server).await {
            Ok(c) => c,
            Err(e) => {
                if !warned {
                    tracing::warn!(server = %config.server, cause = %e, "cannot reach the recognizer; buffering and retrying");
                    warned = true;
                }
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(2));
                continue;
            }
        };
        warned = false;
        backoff = Duration::from_millis(100);
        let _ = conn.set_nodelay(true);
        let (read, mut write) = conn.into_split();
        // Read (and log) what the server says; notice when it goes away, or refuses us.
        let closed = Arc::new(Notify::new());
        let refused: Arc<Mutex<Option<String>>> = Arc::default();
        // In a JoinSet, as the source: aborted however this future ends.
        let mut reader = tokio::task::JoinSet::new();
        {
            let (closed, refused) = (Arc::clone(&closed), Arc::clone(&refused));
            reader.spawn(async move {
                let mut lines = BufReader::new(read).lines();
                while let Ok(Some(line)) = lines.next_line().await {
                    if let Some(why) = refusal(&line) {
                        *refused.lock().expect("refusal") = Some(why);
                        break;
                    }
                    if line.contains("\"type\":\"error\"") {
                        tracing::warn!(reply = %line, "the recognizer refused something");
                    }
                }
                closed.notify_one();
            });
        }
        let mut hello = Hello::new(Role::Collector)
            .name(config.stream.clone())
            .session(session)
            .device(device.clone())
            .wall_ms(wall_ms());
        if let Some(t) = &config.token {
            hello = hello.token(t.clone());
        }
        let hello = hello.request().line_with_id(Some(HELLO_ID.into()));
        let mut resend: Vec<String> = {
            let mut q = shared.queue.lock().expect("queue");
            q.stats.server_connects += 1;
            q.recent.iter().map(|(_, l)| l.clone()).collect()
        };
        resend.insert(0, hello);
        let mut ok = write_lines(&mut write, &resend, record.as_mut()).await;
        tracing::info!(server = %config.server, resent = resend.len() - 1, "connected to the recognizer");
        while ok && refused.lock().expect("refusal").is_none() {
            let notified = shared.wake.notified();
            let (batch, finished): (Vec<Item>, bool) = {
                let q = shared.queue.lock().expect("queue");
                let batch: Vec<Item> = q.pending.iter().take(200).cloned().collect();
                (batch, q.exhausted && q.pending.is_empty())
            };
            if batch.is_empty() {
                if finished {
                    shared.queue.lock().expect("queue").done = true;
                    return finish(write, reader, &refused).await;
                }
                tokio::select! {
                    _ = notified => continue,
                    _ = closed.notified() => break,
                }
            }
            let lines: Vec<String> = batch.iter().map(|i| i.line.clone()).collect();
            ok = write_lines(&mut write, &lines, record.as_mut()).await;
            if ok && mark_sent(config, shared, batch) {
                return finish(write, reader, &refused).await;
            }
        }
        reader.abort_all();
        if let Some(why) = refused.lock().expect("refusal").take() {
            anyhow::bail!("the recognizer at {} refused this collector: {why}", config.server);
        }
        tracing::warn!(server = %config.server, "lost the recognizer; buffering and reconnecting");
    }
}

/// Takes a written batch off the buffer; whether the collector has sent all it was to.
fn mark_sent(config: &CollectorConfig, shared: &Shared, batch: Vec<Item>) -> bool {
    let mut q = shared.queue.lock().expect("queue");
    let now = Instant::now();
    for item in batch {
        match q.pending.front().map(|i| i.seq) {
            Some(s) if s == item.seq => {
                q.pending.pop_front();
            }
            // The buffer overflowed while this batch was being written and dropped it from
            // the front: it was delivered, not dropped.
            Some(s) if item.seq < s => q.stats.dropped -= u64::from(item.reading),
            None => q.stats.dropped -= u64::from(item.reading),
            Some(_) => continue,
        }
        q.stats.sent += u64::from(item.reading);
        q.recent.push_back((now, item.line));
    }
    while q.recent.front().is_some_and(|(t, _)| now - *t > Duration::from_secs(1)) {
        q.recent.pop_front();
    }
    q.stats.buffered = q.pending.len() as u64;
    if config.max_readings > 0 && q.stats.sent >= config.max_readings {
        q.done = true;
    }
    q.done
}

/// Closes the connection once all is sent, giving the recognizer a moment to answer (a
/// refusal of the hello is still an error).
async fn finish(
    mut write: tokio::net::tcp::OwnedWriteHalf,
    mut reader: tokio::task::JoinSet<()>,
    refused: &Mutex<Option<String>>,
) -> anyhow::Result<()> {
    let _ = write.shutdown().await;
    let _ = tokio::time::timeout(Duration::from_secs(2), reader.join_next()).await;
    match refused.lock().expect("refusal").take() {
        Some(why) => anyhow::bail!("the recognizer refused this collector: {why}"),
        None => Ok(()),
    }
}

async fn write_lines(
    write: &mut tokio::net::tcp::OwnedWriteHalf,
    lines: &[String],
    record: Option<&mut std::fs::File>,
) -> bool {
    let mut out = String::new();
    for l in lines {
        out.push_str(l);
        out.push('\n');
    }
    if let Some(f) = record {
        let _ = std::io::Write::write_all(f, out.as_bytes());
    }
    write.write_all(out.as_bytes()).await.is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_lasting_refusal_of_the_hello_stops_the_collector() {
        let wrong =
            r#"{"type":"error","re":"hello","code":"wrong_channels","message":"device \"phone\" has 3 channels"}"#;
        assert_eq!(
            refusal(wrong).as_deref(),
            Some("wrong_channels: device \"phone\" has 3 channels")
        );
        // A busy server may take it next time; another request's refusal is not the hello's.
        assert!(refusal(r#"{"type":"error","re":"hello","code":"server_busy","message":""}"#).is_none());
        assert!(refusal(r#"{"type":"error","re":"x","code":"wrong_channels","message":""}"#).is_none());
        assert!(refusal(r#"{"type":"ok","re":"hello"}"#).is_none());
        assert!(refusal("not json").is_none());
    }
}
