//! The bank on disk: torn and corrupted journals and snapshots behave as proto/PROTOCOL.md
//! says (a torn tail is cut off, damage in the middle refuses to start, a damaged newest
//! snapshot falls back to the one before).

mod common;

use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::child::ServerChild;

use gestured::core::bank::Op;
use gestured::core::bank::{Action, Bank, DecisionConfig, Example, Origin};
use gestured::core::config::Preset;
use gestured::core::hmm::Observations;
use gestured::server::store::{encode_record, Change, Durability, Store, StoreError, MAX_RECORD};

fn empty() -> Bank {
    Bank::new(Preset::PaperB.config().model, DecisionConfig::default(), &[16], &[]).unwrap()
}

fn open(dir: &Path, every: usize) -> Result<(Store, Bank), StoreError> {
    Store::open(dir, 42, every, empty, |_| {}).map(|(s, b, _)| (s, b))
}

/// Learns gesture `name` in `bank` and journals it.
fn learn(store: &mut Store, bank: &mut Bank, name: &str, symbols: Vec<u16>) {
    let example = Example::new(Observations::single(symbols), None, Origin::Named, 0);
    let update = bank.prepare_learn(name, example).unwrap();
    let op = Op::Learn {
        gesture: name.into(),
        trained: Box::new(update.trained),
    };
    op.check(bank).unwrap();
    store.append(&op).unwrap();
    op.apply(bank).unwrap();
}

fn journal(dir: &Path) -> PathBuf {
    let mut j: Vec<PathBuf> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("journal-"))
        .collect();
    j.sort();
    j.pop().unwrap()
}

fn names(b: &Bank) -> Vec<String> {
    b.gestures().iter().map(|g| g.name.clone()).collect()
}

/// A bank of three gestures, journaled (no snapshot yet).
fn three(dir: &Path) -> Bank {
    let (mut store, mut bank) = open(dir, 1000).unwrap();
    learn(&mut store, &mut bank, "a", vec![0, 1, 2, 3, 4]);
    learn(&mut store, &mut bank, "b", vec![5, 6, 7, 8]);
    learn(&mut store, &mut bank, "c", vec![9, 10, 11, 12, 13]);
    bank
}

/// The bank of `three` with a byte flipped in the middle of its journal.
fn three_damaged(dir: &Path) {
    three(dir);
    let path = journal(dir);
    let mut bytes = fs::read(&path).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x20;
    fs::write(&path, &bytes).unwrap();
}

#[test]
fn a_journal_replays_to_the_same_bank() {
    let dir = tempfile::tempdir().unwrap();
    let bank = three(dir.path());
    let (_, again) = open(dir.path(), 1000).unwrap();
    assert_eq!(again.gestures(), bank.gestures());
}

#[test]
fn a_torn_last_record_is_cut_off_at_every_byte() {
    let dir = tempfile::tempdir().unwrap();
    three(dir.path());
    let path = journal(dir.path());
    let full = fs::read(&path).unwrap();
    // Find where the last record starts by replaying two gestures' worth.
    let two = tempfile::tempdir().unwrap();
    {
        let (mut store, mut bank) = open(two.path(), 1000).unwrap();
        learn(&mut store, &mut bank, "a", vec![0, 1, 2, 3, 4]);
        learn(&mut store, &mut bank, "b", vec![5, 6, 7, 8]);
    }
    let start = fs::read(journal(two.path())).unwrap().len();
    assert!(start < full.len());
    for cut in start..full.len() {
        let d = tempfile::tempdir().unwrap();
        let j = d.path().join(path.file_name().unwrap());
        fs::write(&j, &full[..cut]).unwrap();
        let (_, bank) = open(d.path(), 1000).unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
        assert_eq!(names(&bank), vec!["a", "b"], "cut at {cut}");
        assert_eq!(fs::metadata(&j).unwrap().len() as usize, start, "torn tail truncated");
    }
}

#[test]
fn damage_in_the_middle_refuses_to_start() {
    let dir = tempfile::tempdir().unwrap();
    three_damaged(dir.path());
    match open(dir.path(), 1000) {
        Err(StoreError::Corrupt { offset, .. }) => assert!(offset > 0),
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("a damaged journal loaded"),
    }
}

#[test]
fn snapshots_keep_a_generation_to_fall_back_on() {
    let dir = tempfile::tempdir().unwrap();
    let (mut store, mut bank) = open(dir.path(), 2).unwrap();
    let letters = ["a", "b", "c", "d", "e"];
    for (i, name) in letters.iter().enumerate() {
        learn(&mut store, &mut bank, name, vec![i as u16, i as u16 + 1, i as u16 + 2]);
        if store.wants_snapshot() {
            store.snapshot(&bank).unwrap();
        }
    }
    let op = Op::SetAction {
        gesture: "a".into(),
        action: Some(Action {
            command: "stop".into(),
            target: None,
        }),
    };
    store.append(&op).unwrap();
    op.apply(&mut bank).unwrap();
    assert_eq!(store.generation(), 2);
    drop(store);
    let (_, again) = open(dir.path(), 2).unwrap();
    assert_eq!(again.gestures(), bank.gestures());
    // Damage the newest snapshot: the one before, plus both journals, gives the same bank.
    let newest = dir.path().join("snapshot-00000002.json");
    let mut b = fs::read(&newest).unwrap();
    b.truncate(b.len() / 2);
    fs::write(&newest, b).unwrap();
    let (_, fallback) = open(dir.path(), 2).unwrap();
    assert_eq!(fallback.gestures(), bank.gestures());
    // Only two generations are kept.
    let snaps = fs::read_dir(dir.path())
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("snapshot-")
        })
        .count();
    assert_eq!(snaps, 2);
}

#[test]
fn snapshots_written_in_the_background_lose_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (mut store, mut bank) = open(dir.path(), 2).unwrap();
    // Twelve changes at least, and on until a second snapshot has begun: the snapshot
    // thread runs at low priority, and on a busy machine the first may still be writing
    // after twelve (a snapshot does not begin while one is being written).
    let mut i = 0u16;
    while i < 12 || (store.generation() < 2 && i < 2000) {
        let s = i % 14;
        learn(&mut store, &mut bank, &format!("g{i}"), vec![s, s + 1, s + 2]);
        if store.wants_snapshot() {
            store.snapshot_in_background(bank.clone()).unwrap();
        }
        i += 1;
    }
    assert!(store.generation() >= 2, "snapshots were started");
    drop(store);
    let (_, again) = open(dir.path(), 2).unwrap();
    assert_eq!(again.gestures(), bank.gestures());
    // A crash before the newest snapshot reached the disk leaves the journal it started and
    // the generation before: the same bank loads.
    let mut snaps: Vec<PathBuf> = fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("snapshot-"))
        .collect();
    snaps.sort();
    fs::remove_file(snaps.pop().unwrap()).unwrap();
    let (_, before_snapshot) = open(dir.path(), 2).unwrap();
    assert_eq!(before_snapshot.gestures(), bank.gestures());
}

#[test]
fn changes_synced_later_are_in_the_journal_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let (mut store, mut bank) = open(dir.path(), 1000).unwrap();
    for (i, name) in ["a", "b", "c"].iter().enumerate() {
        let i = i as u16;
        let example = Example::new(Observations::single(vec![i, i + 1, i + 2]), None, Origin::Auto, 0);
        let op = Op::Learn {
            gesture: name.to_string(),
            trained: Box::new(bank.prepare_learn(name, example).unwrap().trained),
        };
        store.append_change(&Change::new(&op), Durability::Soon).unwrap();
        op.apply(&mut bank).unwrap();
    }
    // Another process reading now (as after a SIGKILL) finds them all: the files as they
    // are on disk, in a directory of their own, since this store holds the bank's lock.
    let copy = tempfile::tempdir().unwrap();
    for e in fs::read_dir(dir.path()).unwrap() {
        let e = e.unwrap();
        fs::copy(e.path(), copy.path().join(e.file_name())).unwrap();
    }
    let again = Store::open(copy.path(), 42, 1000, empty, |_| {}).unwrap().1;
    assert_eq!(again.gestures(), bank.gestures());
    drop(store);
}

#[test]
fn another_codebook_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (mut store, mut bank) = open(dir.path(), 1).unwrap();
    learn(&mut store, &mut bank, "a", vec![1, 2, 3]);
    store.snapshot(&bank).unwrap();
    drop(store);
    let err = Store::open(dir.path(), 43, 1, empty, |_| {}).unwrap_err();
    assert!(matches!(err, StoreError::OtherCodebook(..)), "{err}");
}

#[test]
fn changes_that_would_not_apply_are_refused_before_they_are_written() {
    let dir = tempfile::tempdir().unwrap();
    let bank = three(dir.path());
    let bad = Op::Rename {
        from: "a".into(),
        to: "b".into(),
    };
    assert!(bad.check(&bank).is_err());
    assert!(Op::Delete { gesture: "zz".into() }.check(&bank).is_err());
}

/// The bank of `three` with one more gesture's action set: a journal whose records each
/// hold a number.
fn set_action(store: &mut Store, bank: &mut Bank, gesture: &str, command: String) -> Result<(), StoreError> {
    let op = Op::SetAction {
        gesture: gesture.into(),
        action: Some(Action { command, target: None }),
    };
    op.check(bank).unwrap();
    store.append(&op)?;
    op.apply(bank).unwrap();
    Ok(())
}

#[test]
fn a_record_written_twice_is_applied_once() {
    let dir = tempfile::tempdir().unwrap();
    let bank = three(dir.path());
    let path = journal(dir.path());
    let bytes = fs::read(&path).unwrap();
    // The last record again, as a retried write after a crash could leave it.
    let (entries, _) = gestured::server::store::decode_journal(&bytes).unwrap();
    let last = entries.last().unwrap();
    assert_eq!(last.n, Some(3), "records carry their change's number");
    let again = encode_record(last.n, &Change::new(&last.op));
    let mut doubled = bytes.clone();
    doubled.extend_from_slice(&again);
    fs::write(&path, &doubled).unwrap();
    let (_, loaded, report) = Store::open(dir.path(), 42, 1000, empty, |_| {}).unwrap();
    assert_eq!(report.skipped, 1, "{report:?}");
    assert_eq!(loaded.gestures(), bank.gestures());
    let c = loaded.get("c").unwrap();
    assert_eq!(c.examples.len(), 1, "the example was learned once");
}

#[test]
fn a_changed_digit_in_a_snapshot_is_found_and_the_one_before_loads() {
    let dir = tempfile::tempdir().unwrap();
    let (mut store, mut bank) = open(dir.path(), 1).unwrap();
    learn(&mut store, &mut bank, "a", vec![0, 1, 2]);
    store.snapshot(&bank).unwrap();
    learn(&mut store, &mut bank, "b", vec![3, 4, 5]);
    store.snapshot(&bank).unwrap();
    drop(store);
    let newest = dir.path().join("snapshot-00000002.json");
    let mut b = fs::read(&newest).unwrap();
    // A digit in the bank's JSON (after the header line), changed to another digit: still
    // JSON, still a bank, but not the one written.
    let body = memchr_newline(&b) + 1;
    let at = (body..b.len())
        .rev()
        .find(|&i| b[i].is_ascii_digit() && b[i] != b'9')
        .unwrap();
    b[at] += 1;
    fs::write(&newest, &b).unwrap();
    let (_, loaded, report) = Store::open(dir.path(), 42, 1, empty, |_| {}).unwrap();
    assert_eq!(report.bad_snapshots.len(), 1, "{report:?}");
    assert!(report.bad_snapshots[0].contains("checksum"), "{report:?}");
    assert_eq!(report.generation, 1, "fell back to the generation before");
    assert_eq!(loaded.gestures(), bank.gestures());
}

fn memchr_newline(b: &[u8]) -> usize {
    b.iter().position(|&c| c == b'\n').expect("a header line")
}

#[test]
fn temporary_snapshots_left_by_a_kill_are_removed_at_start() {
    let dir = tempfile::tempdir().unwrap();
    three(dir.path());
    let tmp = dir.path().join("snapshot-00000001.json.tmp");
    fs::write(&tmp, vec![b'{'; 4096]).unwrap();
    let (_, bank, report) = Store::open(dir.path(), 42, 1000, empty, |_| {}).unwrap();
    assert_eq!(report.removed_temporary, 1);
    assert!(!tmp.exists());
    assert_eq!(names(&bank), vec!["a", "b", "c"]);
}

#[test]
fn a_second_store_on_one_bank_is_refused_naming_the_first() {
    let dir = tempfile::tempdir().unwrap();
    let (store, _) = open(dir.path(), 1000).unwrap();
    match open(dir.path(), 1000) {
        Err(StoreError::Locked { pid, .. }) => assert_eq!(pid, Some(std::process::id())),
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("two stores opened one bank"),
    }
    drop(store);
    open(dir.path(), 1000).expect("free again once the first is gone");
}

#[test]
fn a_record_at_the_limit_is_written_and_read_one_past_it_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    three(dir.path());
    let (mut store, mut bank) = open(dir.path(), 1000).unwrap();
    // The payload of change 4 with a one-byte command, then padded to the limit exactly.
    let probe = Op::SetAction {
        gesture: "a".into(),
        action: Some(Action {
            command: "x".into(),
            target: None,
        }),
    };
    let base = encode_record(Some(4), &Change::new(&probe)).len() - 8;
    let at_limit = "x".repeat(1 + MAX_RECORD - base);
    let past = format!("{at_limit}x");
    match set_action(&mut store, &mut bank, "b", past) {
        Err(StoreError::TooLarge { bytes, max }) => assert_eq!((bytes, max), (MAX_RECORD + 1, MAX_RECORD)),
        other => panic!("one byte past the limit: {other:?}"),
    }
    // Refused, not failed: the store takes the next change, which fits exactly.
    set_action(&mut store, &mut bank, "a", at_limit.clone()).unwrap();
    set_action(&mut store, &mut bank, "c", "after".into()).unwrap();
    drop(store);
    let (_, loaded) = open(dir.path(), 1000).unwrap();
    assert_eq!(
        loaded.get("a").unwrap().action.as_ref().unwrap().command.len(),
        at_limit.len()
    );
    assert!(
        loaded.get("b").unwrap().action.is_none(),
        "the refused change is not there"
    );
    assert_eq!(loaded.get("c").unwrap().action.as_ref().unwrap().command, "after");
}

/// `gestured serve` on `bank` run to its end (at most 20 s): its exit status and stderr.
fn serve_until_exit(bank: &Path) -> (std::process::ExitStatus, String) {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args(["serve", "--listen", "127.0.0.1:0", "--bank"])
        .arg(bank)
        .env("RUST_LOG", "error")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if started.elapsed() > Duration::from_secs(20) {
            let _ = child.kill();
            panic!("the second server kept running");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    (status, err)
}

#[test]
fn a_second_server_on_one_bank_exits_naming_the_first() {
    let dir = tempfile::tempdir().unwrap();
    let first = ServerChild::start(dir.path(), &[]);
    let (status, err) = serve_until_exit(dir.path());
    assert!(!status.success(), "{err}");
    assert!(!err.contains("listening"), "it must not listen: {err}");
    assert!(
        err.contains("in use") && err.contains(&format!("process {}", first.pid())),
        "{err}"
    );
}

#[test]
fn a_server_whose_bank_does_not_load_never_listens() {
    let dir = tempfile::tempdir().unwrap();
    three_damaged(dir.path());
    let (status, err) = serve_until_exit(dir.path());
    assert!(!status.success(), "{err}");
    assert!(!err.contains("listening"), "it listened before loading: {err}");
    assert!(err.contains("damaged record"), "{err}");
}
