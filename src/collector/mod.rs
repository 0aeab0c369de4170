//! `gestured collect`: the device host's side (paper section 6, Figure 2). A source reads a
//! device (a CyberGlove over RS-232, or readings another program writes to stdin), stamps
//! each reading and hands it to a bounded buffer; the sender drains the buffer to the
//! recognizer, reconnecting with backoff and counting everything it could not send.
//!
//! A reading leaves the buffer only once written to a live connection, and the last second
//! of sent lines is resent after a reconnect (the server drops the duplicates by `seq`), so a
//! dropped connection loses nothing within the buffer bound.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use tokio::sync::Notify;
use tokio::time::Instant;

use crate::protocol::Device;

mod glove;
mod lines;
mod sender;
mod takes;

pub use glove::GloveSource;
pub use lines::{LineFormat, LinesSource};

/// Where readings come from.
#[derive(Clone, Debug)]
pub enum Source {
    /// A CyberGlove on a serial port.
    Glove(GloveSource),
    /// Readings as text lines on stdin (CSV or JSON lines).
    Lines(LinesSource),
}

/// Collector settings.
#[derive(Clone, Debug)]
pub struct CollectorConfig {
    /// The device.
    pub source: Source,
    /// Recognizer address, host:port.
    pub server: String,
    /// Stream name.
    pub stream: String,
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
    /// Defaults for a source and a server.
    pub fn new(source: Source, server: String) -> Self {
        Self {
            source,
            server,
            stream: "glove-1".into(),
            buffer: 60_000,
            token: None,
            record: None,
            csv: None,
            max_readings: 0,
        }
    }

    /// Defaults for a glove on `port`.
    pub fn glove(port: PathBuf, server: String) -> Self {
        Self::new(Source::Glove(GloveSource::new(port)), server)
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
    /// Truncated or garbled records (or input lines) skipped.
    pub bad_records: u64,
    /// Error records from the glove (sampling too fast, glove unplugged).
    pub glove_errors: u64,
    /// Times the serial port was (re)opened.
    pub port_opens: u64,
    /// Times the server connection was (re)made.
    pub server_connects: u64,
}

/// A line for the server: a reading, or the `end` of a gesture after the reading `seq`.
#[derive(Clone, Debug)]
struct Item {
    seq: u64,
    line: String,
    reading: bool,
}

/// What the source and the sender share.
struct Shared {
    queue: Mutex<Queue>,
    /// The source has queued something, found its device, or finished.
    wake: Notify,
}

#[derive(Default)]
struct Queue {
    /// Lines not yet sent, oldest first.
    pending: VecDeque<Item>,
    /// Recently sent, for resending after a reconnect.
    recent: VecDeque<(Instant, String)>,
    /// The device, once the source knows it (the glove answered, the header was read): the
    /// sender declares it in its hello, so it waits for it before connecting.
    device: Option<Device>,
    stats: CollectorStats,
    /// The source has no more readings (its input ended).
    exhausted: bool,
    /// Everything that will be sent has been.
    done: bool,
}

impl Shared {
    fn set_device(&self, device: Device) {
        self.queue.lock().expect("queue").device = Some(device);
        self.wake.notify_one();
    }

    /// Buffers new lines (dropping the oldest readings beyond the bound) and adds the
    /// source's new counts of bad and error records.
    fn enqueue(&self, buffer: usize, items: Vec<Item>, new_bad: u64, new_errors: u64) {
        let mut q = self.queue.lock().expect("queue");
        q.stats.bad_records += new_bad;
        q.stats.glove_errors += new_errors;
        for item in items {
            if item.reading {
                q.stats.taken += 1;
            }
            if q.pending.len() >= buffer {
                if let Some(old) = q.pending.pop_front() {
                    q.stats.dropped += u64::from(old.reading);
                }
            }
            q.pending.push_back(item);
        }
        q.stats.buffered = q.pending.len() as u64;
        drop(q);
        self.wake.notify_one();
    }

    /// The source has nothing more: the sender stops once the buffer is empty.
    fn exhaust(&self) {
        self.queue.lock().expect("queue").exhausted = true;
        self.wake.notify_one();
    }
}

/// Runs the collector until `max_readings` (if set) have been sent, or its input ends, or
/// forever. Returns the final counts; an error if the recognizer refused the device or the
/// token.
pub async fn run(config: CollectorConfig) -> anyhow::Result<CollectorStats> {
    let shared = Arc::new(Shared {
        queue: Mutex::new(Queue::default()),
        wake: Notify::new(),
    });
    // In a JoinSet, which aborts it when dropped: should this future be cancelled, the
    // source must not go on reading the device on its own.
    let mut source = tokio::task::JoinSet::new();
    match &config.source {
        Source::Glove(g) => source.spawn(glove::read(g.clone(), config.clone(), Arc::clone(&shared))),
        Source::Lines(l) => source.spawn(lines::read(l.clone(), config.clone(), Arc::clone(&shared))),
    };
    // Names this run in every hello: the recognizer tells a reconnection (same run, whose
    // resent readings are duplicates) from a restart (seq and clock begin again).
    let session = format!("{:016x}", rand::random::<u64>());
    let sent = sender::send_loop(&config, &shared, &session).await;
    source.abort_all();
    sent?;
    let stats = shared.queue.lock().expect("queue").stats;
    Ok(stats)
}
