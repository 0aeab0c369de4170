//! `gestured collect`: the serial host's side (paper section 6, Figure 2). Reads a
//! CyberGlove over RS-232 with tokio-serial, stamps each record when its terminator
//! arrives (monotonic clock), converts it to joint angles and streams it to the recognizer,
//! reconnecting to both with backoff and counting everything it could not send.
//!
//! Two tasks: the glove reader pushes readings into a bounded buffer; the sender drains it
//! to the server. A reading leaves the buffer only once written to a live connection, and
//! the last second of sent readings is resent after a reconnect (the server drops the
//! duplicates by `seq`), so a dropped connection loses nothing within the buffer bound.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde_json::json;

use crate::protocol::reading_line;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;
use tokio::sync::Notify;
use tokio::time::Instant;

use crate::glove::protocol::{Calibration, Frame, RecordParser, STOP};

/// Collector settings.
#[derive(Clone, Debug)]
pub struct CollectorConfig {
    /// Serial device, e.g. /dev/ttyUSB0 (or an emulator's pty).
    pub port: PathBuf,
    /// Line speed.
    pub baud: u32,
    /// Recognizer address, host:port.
    pub server: String,
    /// Stream name.
    pub stream: String,
    /// Samples per second asked of the glove.
    pub rate_hz: f64,
    /// Poll with `G` at the rate instead of streaming with `S`.
    pub poll: bool,
    /// Raw bytes to angles; `None` for the default.
    pub calibration: Option<Calibration>,
    /// Readings held while the server is unreachable; older ones are dropped (and counted)
    /// beyond it.
    pub buffer: usize,
    /// Token for the server's hello.
    pub token: Option<String>,
    /// Also write every line sent to this file (JSON lines).
    pub record: Option<PathBuf>,
    /// Also cut the stream into gestures and write each as `unlabelled__STREAM-N.csv` here,
    /// in the data-set layout (for `gestured codebook` and `gestured eval`).
    pub csv: Option<PathBuf>,
    /// Stop after this many readings (0: never), for tests and scripts.
    pub max_readings: u64,
}

impl CollectorConfig {
    /// Defaults for a port and a server.
    pub fn new(port: PathBuf, server: String) -> Self {
        Self {
            port,
            baud: 115_200,
            server,
            stream: "glove-1".into(),
            rate_hz: 100.0,
            poll: false,
            calibration: None,
            buffer: 60_000,
            token: None,
            record: None,
            csv: None,
            max_readings: 0,
        }
    }
}

/// Counts that must add up: every reading taken is sent, still buffered, or dropped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct CollectorStats {
    /// Readings made from good records.
    pub taken: u64,
    /// Readings written to the server (first time).
    pub sent: u64,
    /// Readings dropped because the buffer was full.
    pub dropped: u64,
    /// Readings waiting in the buffer.
    pub buffered: u64,
    /// Truncated or garbled records skipped.
    pub bad_records: u64,
    /// Error records from the glove (sampling too fast, glove unplugged).
    pub glove_errors: u64,
    /// Times the serial port was (re)opened.
    pub port_opens: u64,
    /// Times the server connection was (re)made.
    pub server_connects: u64,
}

struct Shared {
    queue: Mutex<Queue>,
    wake: Notify,
}

#[derive(Default)]
struct Queue {
    /// Readings not yet sent, oldest first, as lines.
    pending: VecDeque<(u64, String)>,
    /// Recently sent, for resending after a reconnect.
    recent: VecDeque<(Instant, String)>,
    stats: CollectorStats,
    done: bool,
}

fn wall_ms() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64() * 1e3)
}

/// Runs the collector until `max_readings` (if set) have been sent, or forever. Returns the
/// final counts.
pub async fn run(config: CollectorConfig) -> anyhow::Result<CollectorStats> {
    let shared = Arc::new(Shared {
        queue: Mutex::new(Queue::default()),
        wake: Notify::new(),
    });
    // In a JoinSet, which aborts it when dropped: should this future be cancelled, the
    // reader must not go on reading the port on its own.
    let mut reader = tokio::task::JoinSet::new();
    reader.spawn(read_glove(config.clone(), Arc::clone(&shared)));
    // Names this run in every hello: the recognizer tells a reconnection (same run, whose
    // resent readings are duplicates) from a restart (seq and clock begin again).
    let session = format!("{:016x}", rand::random::<u64>());
    let sender = send_loop(&config, &shared, &session).await;
    reader.abort_all();
    sender?;
    let stats = shared.queue.lock().expect("queue").stats;
    Ok(stats)
}

/// Opens the port as a glove needs it: 8N1, raw, no flow control.
fn open_port(config: &CollectorConfig) -> tokio_serial::Result<tokio_serial::SerialStream> {
    use tokio_serial::SerialPortBuilderExt;
    tokio_serial::new(config.port.to_string_lossy(), config.baud)
        .data_bits(tokio_serial::DataBits::Eight)
        .parity(tokio_serial::Parity::None)
        .stop_bits(tokio_serial::StopBits::One)
        .flow_control(tokio_serial::FlowControl::None)
        .timeout(Duration::from_millis(500))
        .open_native_async()
}

/// Asks the glove for its sensor count (`?S`); 18 or 22.
async fn query_sensors(port: &mut tokio_serial::SerialStream) -> anyhow::Result<usize> {
    port.write_all(&[STOP]).await?;
    tokio::time::sleep(Duration::from_millis(30)).await;
    // Drop whatever was streaming before.
    let mut junk = [0u8; 4096];
    while let Ok(Ok(n)) = tokio::time::timeout(Duration::from_millis(30), port.read(&mut junk)).await {
        if n == 0 {
            break;
        }
    }
    port.write_all(b"?S").await?;
    let mut reply = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(2);
    let mut byte = [0u8; 1];
    while Instant::now() < deadline {
        match tokio::time::timeout(Duration::from_millis(200), port.read(&mut byte)).await {
            Ok(Ok(1)) => {
                if byte[0] == 0 {
                    if let [.., b'?', b'S', n] = reply[..] {
                        return Ok(n as usize);
                    }
                    reply.clear();
                } else {
                    reply.push(byte[0]);
                }
            }
            Ok(Ok(_)) => anyhow::bail!("the port closed"),
            Ok(Err(e)) => return Err(e.into()),
            Err(_) => {}
        }
    }
    anyhow::bail!("no answer to ?S within 2 s: is a CyberGlove on this port?")
}

/// Sample period command: T w1 w2 with period = w1·w2 / 115200 s.
fn period_command(rate_hz: f64) -> [u8; 5] {
    let ticks = (115_200.0 / rate_hz.clamp(1.0, 1000.0)).round() as u32;
    let (w1, w2) = if ticks <= u16::MAX as u32 {
        (ticks as u16, 1u16)
    } else {
        ((ticks / 100) as u16, 100u16)
    };
    let a = w1.to_be_bytes();
    let b = w2.to_be_bytes();
    [b'T', a[0], a[1], b[0], b[1]]
}

/// The time of a record that arrived `behind` records before the last one of a read that
/// returned at `now_ms`: one sample period earlier for each, but always after `last_ms`, the
/// previous reading's time, so that times strictly increase.
fn stamp(now_ms: f64, behind: usize, period_ms: f64, last_ms: f64) -> f64 {
    (now_ms - behind as f64 * period_ms).max(last_ms + 0.01)
}

async fn read_glove(config: CollectorConfig, shared: Arc<Shared>) {
    let clock = Instant::now();
    let mut seq = 0u64;
    let mut last_t = f64::NEG_INFINITY;
    let mut backoff = Duration::from_millis(100);
    let mut angles = Vec::new();
    // The angles of the records of one read, one after another.
    let mut read_angles: Vec<f64> = Vec::new();
    let period_ms = 1e3 / config.rate_hz.clamp(1.0, 1000.0);
    loop {
        let mut port = match open_port(&config) {
            Ok(p) => p,
            Err(e) => {
                tracing::warn!(port = %config.port.display(), cause = %e, "cannot open the glove's port; retrying");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(2));
                continue;
            }
        };
        shared.queue.lock().expect("queue").stats.port_opens += 1;
        let sensors = match query_sensors(&mut port).await {
            Ok(n) if n == 18 || n == 22 => n,
            Ok(n) => {
                tracing::warn!(sensors = n, "the glove reports an unusual sensor count; using it");
                n.max(1)
            }
            Err(e) => {
                tracing::warn!(port = %config.port.display(), cause = %e, "glove not answering; retrying");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(2));
                continue;
            }
        };
        backoff = Duration::from_millis(100);
        let calibration = config
            .calibration
            .clone()
            .unwrap_or_else(|| Calibration::default_for(sensors));
        if let Err(e) = calibration.check(sensors) {
            tracing::error!(cause = %e, "calibration does not fit this glove");
            return;
        }
        let mut init = period_command(config.rate_hz).to_vec();
        if !config.poll {
            init.push(b'S');
        }
        if port.write_all(&init).await.is_err() {
            continue;
        }
        tracing::info!(port = %config.port.display(), sensors, rate_hz = config.rate_hz, "glove streaming");
        let mut parser = RecordParser::new(sensors, false, false);
        let mut csv = config
            .csv
            .as_ref()
            .map(|dir| CsvWriter::new(dir.clone(), &config.stream, sensors));
        let mut buf = [0u8; 4096];
        let mut poll = tokio::time::interval(Duration::from_secs_f64(1.0 / config.rate_hz.clamp(1.0, 1000.0)));
        let mut counted = parser.stats();
        let cause = loop {
            tokio::select! {
                read = port.read(&mut buf) => match read {
                    Ok(0) => break "end of file".to_string(),
                    Ok(n) => {
                        // Stamped when the read returned: the last record's terminator has just
                        // arrived. Several records in one read mean this host was late to read
                        // them (the glove samples on its own clock), so the earlier ones are
                        // put back one sample period apart; never before the previous reading.
                        let now = clock.elapsed().as_secs_f64() * 1e3;
                        read_angles.clear();
                        parser.push(&buf[..n], |frame| {
                            if let Frame::Record(r) = frame {
                                calibration.angles(&r.values, &mut angles);
                                read_angles.extend_from_slice(&angles);
                            }
                        });
                        let records = read_angles.len() / sensors;
                        let mut lines = Vec::with_capacity(records);
                        for (i, angles) in read_angles.chunks_exact(sensors).enumerate() {
                            seq += 1;
                            let t_ms = stamp(now, records - 1 - i, period_ms, last_t);
                            last_t = t_ms;
                            if let Some(w) = csv.as_mut() {
                                w.push(t_ms, angles);
                            }
                            lines.push((seq, reading_line(&config.stream, seq, t_ms, angles)));
                        }
                        let now_stats = parser.stats();
                        enqueue(&config, &shared, lines, now_stats.bad - counted.bad, now_stats.glove_errors - counted.glove_errors);
                        counted = now_stats;
                    }
                    Err(e) => break e.to_string(),
                },
                _ = poll.tick(), if config.poll => {
                    if port.write_all(b"G").await.is_err() {
                        break "write failed".to_string();
                    }
                }
            }
        };
        tracing::warn!(port = %config.port.display(), %cause, "the glove went away (unplugged?); reopening");
        tokio::time::sleep(backoff).await;
    }
}

/// Cuts the collector's stream into gestures with the core segmenter and writes each one
/// as a CSV take.
struct CsvWriter {
    dir: PathBuf,
    stream: String,
    channels: Vec<String>,
    segmenter: crate::core::segment::Segmenter,
    written: usize,
}

/// Typical spread of a joint angle, degrees, for segmenting before any codebook is known.
const JOINT_SCALE_DEG: f64 = 10.0;

impl CsvWriter {
    fn new(dir: PathBuf, stream: &str, sensors: usize) -> Self {
        let names = crate::glove::hand::SENSOR_NAMES;
        let channels = (0..sensors)
            .map(|i| {
                if sensors == names.len() {
                    names[i].to_string()
                } else {
                    format!("s{i}")
                }
            })
            .collect();
        if let Err(e) = std::fs::create_dir_all(&dir) {
            tracing::warn!(dir = %dir.display(), cause = %e, "cannot create the CSV folder");
        }
        Self {
            dir,
            stream: stream.to_string(),
            channels,
            segmenter: crate::core::segment::Segmenter::new(Default::default(), &vec![JOINT_SCALE_DEG; sensors]),
            written: 0,
        }
    }

    fn push(&mut self, t_ms: f64, angles: &[f64]) {
        let Some(seg) = self.segmenter.push(t_ms, angles) else {
            return;
        };
        // Times from the gesture's first reading, as the data-set layout has them.
        let t0 = seg.recording.times()[0];
        let times = seg.recording.times().iter().map(|t| t - t0).collect();
        let rec =
            crate::core::recording::Recording::new(seg.recording.channels(), times, seg.recording.values().to_vec())
                .expect("a shifted valid recording");
        let id = format!("{}-{:05}", self.stream, self.written);
        match crate::dataset::write_take(&self.dir, "unlabelled", &id, &self.channels, &rec) {
            Ok(path) => tracing::info!(path = %path.display(), readings = rec.len(), "gesture written"),
            Err(e) => tracing::warn!(cause = %e, "cannot write a gesture"),
        }
        self.written += 1;
    }
}

/// Buffers new readings (dropping the oldest beyond the bound) and adds the parser's new
/// counts of bad and error records.
fn enqueue(config: &CollectorConfig, shared: &Shared, lines: Vec<(u64, String)>, new_bad: u64, new_errors: u64) {
    let mut q = shared.queue.lock().expect("queue");
    q.stats.bad_records += new_bad;
    q.stats.glove_errors += new_errors;
    for l in lines {
        q.stats.taken += 1;
        if q.pending.len() >= config.buffer {
            q.pending.pop_front();
            q.stats.dropped += 1;
        }
        q.pending.push_back(l);
    }
    q.stats.buffered = q.pending.len() as u64;
    drop(q);
    shared.wake.notify_one();
}

async fn send_loop(config: &CollectorConfig, shared: &Shared, session: &str) -> anyhow::Result<()> {
    let mut record = match &config.record {
        Some(p) => Some(std::fs::File::create(p).map_err(|e| anyhow::anyhow!("cannot write {}: {e}", p.display()))?),
        None => None,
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
        // Read (and log) what the server says; notice when it goes away.
        let closed = Arc::new(Notify::new());
        // In a JoinSet, as the glove's reader: aborted however this future ends.
        let mut reader = tokio::task::JoinSet::new();
        {
            let closed = Arc::clone(&closed);
            reader.spawn(async move {
                let mut lines = BufReader::new(read).lines();
                while let Ok(Some(line)) = lines.next_line().await {
                    if line.contains("\"type\":\"error\"") {
                        tracing::warn!(reply = %line, "the recognizer refused something");
                    }
                }
                closed.notify_one();
            });
        }
        let hello = json!({"type":"hello","proto":1,"role":"collector","name":config.stream,"token":config.token,"wall_ms":wall_ms(),"session":session}).to_string();
        let mut resend: Vec<String> = {
            let mut q = shared.queue.lock().expect("queue");
            q.stats.server_connects += 1;
            q.recent.iter().map(|(_, l)| l.clone()).collect()
        };
        resend.insert(0, hello);
        let mut ok = write_lines(&mut write, &resend, record.as_mut()).await;
        tracing::info!(server = %config.server, resent = resend.len() - 1, "connected to the recognizer");
        while ok {
            let batch: Vec<(u64, String)> = {
                let q = shared.queue.lock().expect("queue");
                q.pending.iter().take(200).cloned().collect()
            };
            if batch.is_empty() {
                tokio::select! {
                    _ = shared.wake.notified() => continue,
                    _ = closed.notified() => break,
                }
            }
            let lines: Vec<String> = batch.iter().map(|(_, l)| l.clone()).collect();
            ok = write_lines(&mut write, &lines, record.as_mut()).await;
            if ok {
                let done = {
                    let mut q = shared.queue.lock().expect("queue");
                    let now = Instant::now();
                    for (seq, line) in batch {
                        match q.pending.front().map(|(s, _)| *s) {
                            Some(s) if s == seq => {
                                q.pending.pop_front();
                            }
                            // The buffer overflowed while this batch was being written and
                            // dropped it from the front: it was delivered, not dropped.
                            Some(s) if seq < s => q.stats.dropped -= 1,
                            None => q.stats.dropped -= 1,
                            Some(_) => continue,
                        }
                        q.stats.sent += 1;
                        q.recent.push_back((now, line));
                    }
                    while q.recent.front().is_some_and(|(t, _)| now - *t > Duration::from_secs(1)) {
                        q.recent.pop_front();
                    }
                    q.stats.buffered = q.pending.len() as u64;
                    if config.max_readings > 0 && q.stats.sent >= config.max_readings {
                        q.done = true;
                    }
                    q.done
                };
                if done {
                    let _ = write.shutdown().await;
                    let _ = tokio::time::timeout(Duration::from_secs(2), reader.join_next()).await;
                    return Ok(());
                }
            }
        }
        reader.abort_all();
        tracing::warn!(server = %config.server, "lost the recognizer; buffering and reconnecting");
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
    fn period_words_give_the_rate() {
        let t = period_command(100.0);
        let w1 = u16::from_be_bytes([t[1], t[2]]) as f64;
        let w2 = u16::from_be_bytes([t[3], t[4]]) as f64;
        assert!((w1 * w2 / 115_200.0 - 0.01).abs() < 1e-4);
        let t = period_command(1.0);
        let w1 = u16::from_be_bytes([t[1], t[2]]) as f64;
        let w2 = u16::from_be_bytes([t[3], t[4]]) as f64;
        assert!((w1 * w2 / 115_200.0 - 1.0).abs() < 1e-3);
    }

    #[test]
    fn records_read_together_are_put_back_a_period_apart_after_the_last_reading() {
        let times = |last: f64| -> Vec<f64> {
            let mut last = last;
            (0..3)
                .map(|i| {
                    last = stamp(100.0, 2 - i, 10.0, last);
                    last
                })
                .collect()
        };
        assert_eq!(times(50.0), [80.0, 90.0, 100.0]);
        // A previous reading later than the spacing allows: just after it, in order.
        let t = times(95.0);
        assert!(
            (t[0] - 95.01).abs() < 1e-9 && (t[1] - 95.02).abs() < 1e-9 && t[2] == 100.0,
            "{t:?}"
        );
        // A record alone is stamped when it arrived.
        assert_eq!(stamp(100.0, 0, 10.0, 99.0), 100.0);
    }
}
