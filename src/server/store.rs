//! The bank on disk: snapshots plus a journal of every change since, each change fsynced
//! before it is acknowledged (changes nobody waits on are fsynced a moment later by a
//! thread of the store's; see [`Durability`]).
//!
//! ```text
//! DIR/snapshot-GGGGGGGG.json   the bank as of generation G (written to .tmp, fsynced,
//!                              renamed, directory fsynced)
//! DIR/journal-GGGGGGGG.log     changes after snapshot G: records [len u32 LE][crc32 u32 LE][json]
//! DIR/lock                     held (an OS file lock) by the one server using the bank; its pid
//! ```
//!
//! A snapshot is a header line (its generation, codebook, the number of the last change it
//! holds, and the CRC-32 and length of the rest) and then the bank as JSON. Every journal
//! record carries its change's number (`"n"`), so a record that a snapshot holds already,
//! or one written twice, is skipped on replay rather than applied again.
//!
//! Loading takes the newest snapshot that reads, then replays every journal from its
//! generation on. A damaged last record (torn by a crash while it was written, so never
//! acknowledged) is cut off; a damaged record with good ones after it is corruption and
//! loading stops with an error naming the file and offset. Two generations are kept, so a
//! damaged newest snapshot falls back to the one before. After a failed write or fsync the
//! store refuses further changes (fsync is not retried: the kernel may have dropped the
//! dirty pages).

use std::fs::{self, File, OpenOptions};
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Arc, Mutex};

use serde::{Deserialize, Serialize};

use crate::core::bank::{Bank, Op};

/// Errors from the store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// A file could not be read, written or synced.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        error: io::Error,
    },
    /// A journal is damaged before its end.
    #[error("{path}: damaged record at byte {offset} with good records after it; refusing to start (move the file away to start from the snapshot)")]
    Corrupt {
        /// The journal.
        path: PathBuf,
        /// Offset of the bad record.
        offset: u64,
    },
    /// A snapshot or record does not decode, or does not apply to the bank.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The bank was made with another codebook.
    #[error("the bank in {0} was built with another codebook (fingerprint {1:016x}, this one is {2:016x}); use the codebook it was built with or another --bank")]
    OtherCodebook(PathBuf, u64, u64),
    /// An earlier write failed; the store takes no more changes.
    #[error("storage failed earlier ({0}); changes are refused until restart")]
    Failed(String),
    /// Another process holds the bank.
    #[error("the bank in {} is in use by another gestured{}; stop it or use another --bank", dir.display(), pid.map(|p| format!(" (process {p})")).unwrap_or_default())]
    Locked {
        /// The bank directory.
        dir: PathBuf,
        /// The process holding it, as it wrote in the lock file.
        pid: Option<u32>,
    },
    /// One change's record would be larger than a journal record may be; nothing was written.
    #[error("the change's record is {bytes} bytes, more than the {max} a journal record may hold")]
    TooLarge {
        /// The record's size.
        bytes: usize,
        /// The most a record may hold.
        max: usize,
    },
}

/// A snapshot written before snapshots had a header: one JSON object, no checksum.
#[derive(Deserialize)]
struct UncheckedSnapshot {
    codebook: u64,
    bank: Bank,
}

/// A snapshot's first line: what the bank after it is, and how to check it.
#[derive(Debug, Serialize, Deserialize)]
struct SnapshotHeader {
    generation: u64,
    codebook: u64,
    /// The number of the last change the bank holds.
    changes: u64,
    /// Length and CRC-32 of the bank's JSON after the header line.
    len: u64,
    crc32: u32,
}

/// A snapshot as read: its codebook, the bank and the number of its last change.
fn read_snapshot(bytes: &[u8]) -> Result<(u64, Bank, u64), String> {
    let Some(eol) = memchr::memchr(b'\n', bytes) else {
        // Compact JSON has no newline: a snapshot from before headers.
        let s: UncheckedSnapshot = serde_json::from_slice(bytes).map_err(|e| e.to_string())?;
        return Ok((s.codebook, s.bank, 0));
    };
    let header: SnapshotHeader = serde_json::from_slice(&bytes[..eol]).map_err(|e| format!("header: {e}"))?;
    let body = &bytes[eol + 1..];
    if body.len() as u64 != header.len {
        return Err(format!("{} bytes after the header, not {}", body.len(), header.len));
    }
    if crc32fast::hash(body) != header.crc32 {
        return Err("checksum does not match".into());
    }
    let bank = serde_json::from_slice(body).map_err(|e| e.to_string())?;
    Ok((header.codebook, bank, header.changes))
}

/// What loading found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoadReport {
    /// Generation of the snapshot loaded (0: none).
    pub generation: u64,
    /// Journal records replayed.
    pub replayed: usize,
    /// Bytes cut from a torn journal tail.
    pub truncated_bytes: u64,
    /// Snapshots skipped because they did not read.
    pub bad_snapshots: Vec<String>,
    /// Journal records skipped because the bank held their change already (a record
    /// written twice, or one the snapshot holds).
    pub skipped: usize,
    /// Temporary snapshot files, left by a server killed while writing one, removed.
    pub removed_temporary: usize,
}

/// The bank's directory, open for appending changes.
#[derive(Debug)]
pub struct Store {
    dir: PathBuf,
    generation: u64,
    codebook: u64,
    journal: Arc<File>,
    /// Fsyncs records appended with [`Durability::Soon`].
    syncer: Syncer,
    since_snapshot: usize,
    snapshot_every: usize,
    /// Bytes in the current journal, and in the last snapshot: a snapshot is written only
    /// once the journal has grown to the snapshot's size, so that a bank whose examples
    /// carry their raw readings (megabytes) is not rewritten every few changes. Writes stay
    /// within twice the journal's, and a restart replays at most a snapshot's worth.
    journal_bytes: u64,
    snapshot_bytes: u64,
    failed: Option<String>,
    /// A snapshot being written in the background: its size when done.
    writing: Option<std::thread::JoinHandle<Result<u64, StoreError>>>,
    /// The number of the last change recorded.
    changes: u64,
    /// Held for the store's life: one server per bank.
    _lock: File,
}

const HEADER: usize = 8;
/// Largest record payload, in bytes: refused when written, and taken for damage when read.
pub const MAX_RECORD: usize = 64 << 20;

pub(super) fn io_err(path: &Path) -> impl FnOnce(io::Error) -> StoreError + '_ {
    move |error| StoreError::Io {
        path: path.to_path_buf(),
        error,
    }
}

fn snapshot_path(dir: &Path, g: u64) -> PathBuf {
    dir.join(format!("snapshot-{g:08}.json"))
}

fn journal_path(dir: &Path, g: u64) -> PathBuf {
    dir.join(format!("journal-{g:08}.log"))
}

fn generations(dir: &Path, prefix: &str) -> Result<Vec<u64>, StoreError> {
    let mut out: Vec<u64> = fs::read_dir(dir)
        .map_err(io_err(dir))?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let rest = name.strip_prefix(prefix)?;
            let digits = rest.split('.').next()?;
            (rest.ends_with(".json") || rest.ends_with(".log")).then(|| digits.parse().ok())?
        })
        .collect();
    out.sort_unstable();
    Ok(out)
}

fn sync_dir(dir: &Path) -> Result<(), StoreError> {
    File::open(dir).and_then(|d| d.sync_all()).map_err(io_err(dir))
}

/// One change as JSON, not yet numbered: encoded where it is made (the trainer's thread,
/// say), numbered and framed by the store when it is appended.
#[derive(Clone, Debug)]
pub struct Change(Vec<u8>);

impl Change {
    /// Encodes a change.
    pub fn new(op: &Op) -> Self {
        Self(serde_json::to_vec(op).expect("ops serialise"))
    }
}

/// One journal record as read.
#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    /// The change's number; `None` in records written before changes were numbered.
    pub n: Option<u64>,
    /// The change.
    pub op: Op,
}

/// The payload of record `n`: the change's JSON with `"n"` as its first field.
fn payload(n: Option<u64>, change: &Change) -> Vec<u8> {
    let json = &change.0;
    match n {
        None => json.clone(),
        Some(n) => {
            let mut out = Vec::with_capacity(json.len() + 24);
            out.extend_from_slice(format!("{{\"n\":{n},").as_bytes());
            // An op is a JSON object with at least its tag: `{"op":...}`.
            out.extend_from_slice(&json[1..]);
            out
        }
    }
}

/// Frames one journal record: `[len u32 LE][crc32 u32 LE][payload]`.
pub fn encode_record(n: Option<u64>, change: &Change) -> Vec<u8> {
    let payload = payload(n, change);
    let mut out = Vec::with_capacity(HEADER + payload.len());
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    out
}

/// The records of a journal's bytes, and where the good prefix ends. A bad record at the end
/// is a torn tail (`Ok`, with the good length); one followed by a good record is
/// corruption (`Err(offset)`).
pub fn decode_journal(bytes: &[u8]) -> Result<(Vec<Entry>, usize), u64> {
    let mut ops = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        match read_record(&bytes[at..]) {
            Some((op, len)) => {
                ops.push(op);
                at += len;
            }
            None => {
                // Is anything after this point a good record? Then this is not a torn tail.
                if (at + 1..bytes.len()).any(|start| read_record(&bytes[start..]).is_some()) {
                    return Err(at as u64);
                }
                return Ok((ops, at));
            }
        }
    }
    Ok((ops, at))
}

fn read_record(bytes: &[u8]) -> Option<(Entry, usize)> {
    #[derive(Deserialize)]
    struct Number {
        #[serde(default)]
        n: Option<u64>,
    }
    if bytes.len() < HEADER {
        return None;
    }
    let len = u32::from_le_bytes(bytes[0..4].try_into().ok()?) as usize;
    let crc = u32::from_le_bytes(bytes[4..8].try_into().ok()?);
    if len == 0 || len > MAX_RECORD || bytes.len() < HEADER + len {
        return None;
    }
    let payload = &bytes[HEADER..HEADER + len];
    if crc32fast::hash(payload) != crc {
        return None;
    }
    // Ops ignore the number's field, and the number ignores the op's.
    let op = serde_json::from_slice(payload).ok()?;
    let n = serde_json::from_slice::<Number>(payload).ok()?.n;
    Some((Entry { n, op }, HEADER + len))
}

/// Takes the bank directory's lock, or says who holds it, and writes this process's id in it.
fn lock(dir: &Path) -> Result<File, StoreError> {
    let path = dir.join("lock");
    let mut file = OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(&path)
        .map_err(io_err(&path))?;
    match file.try_lock() {
        Ok(()) => {}
        Err(fs::TryLockError::WouldBlock) => {
            let mut text = String::new();
            let _ = file.read_to_string(&mut text);
            return Err(StoreError::Locked {
                dir: dir.to_path_buf(),
                pid: text.trim().parse().ok(),
            });
        }
        Err(fs::TryLockError::Error(e)) => return Err(io_err(&path)(e)),
    }
    file.set_len(0)
        .and_then(|_| writeln!(file, "{}", std::process::id()))
        .map_err(io_err(&path))?;
    Ok(file)
}

/// Removes the temporary files of snapshots that a killed server did not finish.
fn remove_temporary(dir: &Path) -> Result<usize, StoreError> {
    let mut removed = 0;
    for e in fs::read_dir(dir).map_err(io_err(dir))?.filter_map(|e| e.ok()) {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with("snapshot-") && name.ends_with(".json.tmp") {
            fs::remove_file(e.path()).map_err(io_err(&e.path()))?;
            removed += 1;
        }
    }
    Ok(removed)
}

impl Store {
    /// Opens (creating if needed) the bank directory and loads the bank. `empty` makes the
    /// bank to start from when there is no snapshot; `codebook` fingerprints the encoder the
    /// bank must have been built with.
    pub fn open(
        dir: &Path,
        codebook: u64,
        snapshot_every: usize,
        empty: impl FnOnce() -> Bank,
        attach: impl Fn(&mut Bank),
    ) -> Result<(Self, Bank, LoadReport), StoreError> {
        fs::create_dir_all(dir).map_err(io_err(dir))?;
        let lock = lock(dir)?;
        let mut report = LoadReport {
            removed_temporary: remove_temporary(dir)?,
            ..LoadReport::default()
        };
        let snapshots = generations(dir, "snapshot-")?;
        let mut loaded = None;
        for &g in snapshots.iter().rev() {
            let path = snapshot_path(dir, g);
            match fs::read(&path)
                .map_err(|e| e.to_string())
                .and_then(|b| read_snapshot(&b))
            {
                Ok((their_codebook, bank, changes)) => {
                    if their_codebook != codebook {
                        return Err(StoreError::OtherCodebook(dir.to_path_buf(), their_codebook, codebook));
                    }
                    loaded = Some((g, bank, changes, fs::metadata(&path).map_or(0, |m| m.len())));
                    break;
                }
                Err(e) => report.bad_snapshots.push(format!("{}: {e}", path.display())),
            }
        }
        let (start, mut bank, mut changes, snapshot_bytes) = match loaded {
            Some(loaded) => loaded,
            None => {
                // With no readable snapshot, a journal that starts later than generation 0
                // cannot be replayed onto an empty bank.
                if let Some(bad) = report.bad_snapshots.first() {
                    return Err(StoreError::Invalid {
                        path: dir.to_path_buf(),
                        message: format!("no snapshot reads ({bad})"),
                    });
                }
                (0, empty(), 0, 0)
            }
        };
        attach(&mut bank);
        report.generation = start;
        let journals: Vec<u64> = generations(dir, "journal-")?
            .into_iter()
            .filter(|&g| g >= start)
            .collect();
        let last = journals.last().copied().unwrap_or(start);
        for &g in &journals {
            let path = journal_path(dir, g);
            let mut bytes = Vec::new();
            File::open(&path)
                .and_then(|mut f| f.read_to_end(&mut bytes))
                .map_err(io_err(&path))?;
            let (ops, good) = decode_journal(&bytes).map_err(|offset| StoreError::Corrupt {
                path: path.clone(),
                offset,
            })?;
            if good < bytes.len() {
                if g != last {
                    return Err(StoreError::Corrupt {
                        path,
                        offset: good as u64,
                    });
                }
                report.truncated_bytes = (bytes.len() - good) as u64;
                let f = OpenOptions::new().write(true).open(&path).map_err(io_err(&path))?;
                f.set_len(good as u64)
                    .and_then(|_| f.sync_all())
                    .map_err(io_err(&path))?;
            }
            for (i, entry) in ops.into_iter().enumerate() {
                if let Some(n) = entry.n {
                    if n <= changes {
                        report.skipped += 1;
                        continue;
                    }
                    changes = n;
                }
                entry.op.apply(&mut bank).map_err(|e| StoreError::Invalid {
                    path: path.clone(),
                    message: format!("record {i} does not apply: {e}"),
                })?;
                report.replayed += 1;
            }
        }
        let path = journal_path(dir, last);
        let journal = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io_err(&path))?;
        sync_dir(dir)?;
        let journal_bytes = journal.metadata().map_or(0, |m| m.len());
        let store = Store {
            dir: dir.to_path_buf(),
            generation: last,
            codebook,
            journal: Arc::new(journal),
            syncer: Syncer::spawn().map_err(io_err(dir))?,
            since_snapshot: report.replayed,
            snapshot_every: snapshot_every.max(1),
            journal_bytes,
            snapshot_bytes,
            failed: None,
            writing: None,
            changes,
            _lock: lock,
        };
        Ok((store, bank, report))
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The fingerprint of the codebook the bank is built with.
    pub fn codebook(&self) -> u64 {
        self.codebook
    }

    /// Writes `bank`, now built with the codebook of fingerprint `codebook`, as the next
    /// generation's snapshot (see [`Self::snapshot`]); the store goes on with that codebook
    /// only once the snapshot is on disk.
    pub fn snapshot_with_codebook(&mut self, bank: &Bank, codebook: u64) -> Result<(), StoreError> {
        self.reap_snapshot(true);
        let next = self.rotate()?;
        let bytes = write_snapshot(&self.dir, next, codebook, self.changes, bank)?;
        self.codebook = codebook;
        self.snapshot_bytes = bytes;
        Ok(())
    }

    /// The current generation.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Why an earlier write or fsync failed, if one did.
    pub fn failed(&self) -> Option<String> {
        self.failed.clone().or_else(|| self.syncer.failed())
    }

    /// Appends a change and fsyncs it. Only after this returns `Ok` may the change be
    /// applied and acknowledged.
    pub fn append(&mut self, op: &Op) -> Result<(), StoreError> {
        self.append_change(&Change::new(op), Durability::Now)
    }

    /// Numbers and appends a change; with [`Durability::Now`], fsynced before it returns.
    /// A change too large for one record is refused, and the store goes on.
    pub fn append_change(&mut self, change: &Change, durability: Durability) -> Result<(), StoreError> {
        if let Some(f) = self.failed() {
            return Err(StoreError::Failed(f));
        }
        let n = self.changes + 1;
        let record = encode_record(Some(n), change);
        if record.len() - HEADER > MAX_RECORD {
            return Err(StoreError::TooLarge {
                bytes: record.len() - HEADER,
                max: MAX_RECORD,
            });
        }
        let path = journal_path(&self.dir, self.generation);
        let mut journal = &*self.journal;
        let result = journal.write_all(&record).and_then(|_| match durability {
            Durability::Now => journal.sync_data(),
            Durability::Soon => {
                self.syncer.sync(&self.journal);
                Ok(())
            }
        });
        if let Err(e) = result {
            self.failed = Some(e.to_string());
            return Err(io_err(&path)(e));
        }
        self.changes = n;
        self.since_snapshot += 1;
        self.journal_bytes += record.len() as u64;
        Ok(())
    }

    /// Whether enough changes have accumulated for a new snapshot: `snapshot_every` of them,
    /// and a journal as large as the last snapshot; never while one is being written.
    pub fn wants_snapshot(&mut self) -> bool {
        self.reap_snapshot(false);
        self.writing.is_none()
            && self.since_snapshot >= self.snapshot_every
            && self.journal_bytes >= self.snapshot_bytes
            && self.failed().is_none()
    }

    /// Writes `bank` as the next generation's snapshot, starts its journal, and removes the
    /// generations before the previous one. Waits for a snapshot being written first.
    pub fn snapshot(&mut self, bank: &Bank) -> Result<(), StoreError> {
        self.snapshot_with_codebook(bank, self.codebook)
    }

    /// Like [`Self::snapshot`], but serialises and writes on a thread of its own, so that
    /// the caller goes on: a bank that keeps its examples' readings is megabytes, some 100 ms
    /// to write. Changes go to the new generation's journal at once; until the snapshot is
    /// on disk, loading replays the previous generation's journal and then this one, which
    /// gives the same bank. Does nothing while an earlier snapshot is still being written.
    pub fn snapshot_in_background(&mut self, bank: Bank) -> Result<(), StoreError> {
        self.reap_snapshot(false);
        if self.writing.is_some() {
            return Ok(());
        }
        let next = self.rotate()?;
        let (dir, codebook, changes) = (self.dir.clone(), self.codebook, self.changes);
        let thread = std::thread::Builder::new()
            .name("snapshot".into())
            .spawn(move || {
                super::priority::lower_this_thread();
                write_snapshot(&dir, next, codebook, changes, &bank)
            })
            .map_err(io_err(&self.dir))?;
        self.writing = Some(thread);
        Ok(())
    }

    /// Collects a background snapshot that has finished (or, with `wait`, waits for it).
    fn reap_snapshot(&mut self, wait: bool) {
        let Some(thread) = self.writing.take_if(|t| wait || t.is_finished()) else {
            return;
        };
        match thread.join() {
            Ok(Ok(bytes)) => self.snapshot_bytes = bytes,
            // The journals still hold every change: the next snapshot tries again.
            Ok(Err(e)) => tracing::error!(cause = %e, "snapshot failed; the journal still holds every change"),
            Err(_) => tracing::error!("the snapshot thread panicked; the journal still holds every change"),
        }
    }

    /// Starts the next generation's journal and makes it the one appended to.
    fn rotate(&mut self) -> Result<u64, StoreError> {
        if let Some(f) = self.failed() {
            return Err(StoreError::Failed(f));
        }
        // What this journal holds is on disk before the next one takes changes.
        if let Err(e) = self.journal.sync_data() {
            self.failed = Some(e.to_string());
            return Err(io_err(&journal_path(&self.dir, self.generation))(e));
        }
        let next = self.generation + 1;
        let jpath = journal_path(&self.dir, next);
        let journal = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&jpath)
            .map_err(io_err(&jpath))?;
        sync_dir(&self.dir)?;
        self.journal = Arc::new(journal);
        self.generation = next;
        self.since_snapshot = 0;
        self.journal_bytes = 0;
        Ok(next)
    }
}

impl Drop for Store {
    fn drop(&mut self) {
        // A snapshot being written finishes before the directory is let go.
        self.reap_snapshot(true);
    }
}

/// How soon an appended change must be on disk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Durability {
    /// Before the append returns: the change is about to be acknowledged.
    Now,
    /// Within a moment, fsynced by a thread of the store's (and by the next `Now` append,
    /// which covers every record before it): for changes nobody is waiting on, such as an
    /// example learned from a recognition. A killed process loses none of them (they are
    /// written); a power cut can lose the last few.
    Soon,
}

/// The thread that fsyncs journals after [`Durability::Soon`] appends, many appends to one
/// fsync when they come faster than the disk syncs.
#[derive(Debug)]
struct Syncer {
    files: Option<mpsc::Sender<Arc<File>>>,
    failed: Arc<Mutex<Option<String>>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Syncer {
    fn spawn() -> io::Result<Self> {
        let (files, rx) = mpsc::channel::<Arc<File>>();
        let failed: Arc<Mutex<Option<String>>> = Arc::default();
        let report = Arc::clone(&failed);
        let thread = std::thread::Builder::new().name("journal-sync".into()).spawn(move || {
            while let Ok(mut file) = rx.recv() {
                // Take every request queued meanwhile: one fsync covers them all.
                for next in rx.try_iter() {
                    if !Arc::ptr_eq(&next, &file) {
                        sync_or_report(&file, &report);
                    }
                    file = next;
                }
                sync_or_report(&file, &report);
            }
        })?;
        Ok(Self {
            files: Some(files),
            failed,
            thread: Some(thread),
        })
    }

    /// Asks for `file` to be fsynced.
    fn sync(&self, file: &Arc<File>) {
        if let Some(tx) = &self.files {
            let _ = tx.send(Arc::clone(file));
        }
    }

    fn failed(&self) -> Option<String> {
        self.failed.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}

fn sync_or_report(file: &File, failed: &Mutex<Option<String>>) {
    if let Err(e) = file.sync_data() {
        tracing::error!(cause = %e, "journal fsync failed; changes are refused from now on");
        failed
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get_or_insert(e.to_string());
    }
}

impl Drop for Syncer {
    fn drop(&mut self) {
        self.files = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Writes generation `g`'s snapshot, holding changes up to number `changes` (to a temporary
/// file, fsynced, renamed, directory fsynced), then removes what it makes unneeded: every
/// generation before the newest older snapshot, which stays to fall back on. Returns the
/// snapshot's size.
fn write_snapshot(dir: &Path, g: u64, codebook: u64, changes: u64, bank: &Bank) -> Result<u64, StoreError> {
    let path = snapshot_path(dir, g);
    let bank = serde_json::to_vec(bank).expect("banks serialise");
    let header = SnapshotHeader {
        generation: g,
        codebook,
        changes,
        len: bank.len() as u64,
        crc32: crc32fast::hash(&bank),
    };
    let mut body = serde_json::to_vec(&header).expect("headers serialise");
    body.push(b'\n');
    body.extend_from_slice(&bank);
    write_durably(dir, &path, &body)?;
    let fallback = generations(dir, "snapshot-")?.into_iter().filter(|&s| s < g).max();
    if let Some(keep) = fallback {
        for s in generations(dir, "snapshot-")?.into_iter().filter(|&s| s < keep) {
            let _ = fs::remove_file(snapshot_path(dir, s));
        }
        for j in generations(dir, "journal-")?.into_iter().filter(|&j| j < keep) {
            let _ = fs::remove_file(journal_path(dir, j));
        }
    }
    Ok(body.len() as u64)
}

/// Writes `bytes` as `path` in `dir` so that a crash leaves the old file or the new one,
/// never part of it: to a temporary file, fsynced, renamed, directory fsynced.
pub(super) fn write_durably(dir: &Path, path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let tmp = path.with_extension("json.tmp");
    let written = File::create(&tmp)
        .and_then(|mut f| f.write_all(bytes).and_then(|_| f.sync_all()))
        .and_then(|_| fs::rename(&tmp, path));
    if let Err(e) = written {
        let _ = fs::remove_file(&tmp);
        return Err(io_err(path)(e));
    }
    sync_dir(dir)
}

/// A 64-bit FNV-1a fingerprint of bytes (of a codebook file, say).
pub fn fingerprint(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}
