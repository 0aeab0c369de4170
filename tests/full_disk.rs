//! A full disk under the bank: the bank directory on a 256 KiB tmpfs, gestures taught until
//! the journal cannot grow. Changes that could not be made durable get `storage_error` and
//! are not made; classification goes on; after the disk has room again and the server
//! restarts, every acknowledged change is there. Needs root (to mount a tmpfs); skips with a
//! message otherwise.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{gesture_request, letter_stream, Client, TestServer};
use serde_json::json;

/// A mounted tmpfs, unmounted on drop.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, size: &str) -> Option<Self> {
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at)
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Tmpfs(at.to_path_buf()))
    }

    fn resize(&self, size: &str) {
        let ok = Command::new("mount")
            .args(["-o", &format!("remount,size={size}")])
            .arg(&self.0)
            .status()
            .unwrap();
        assert!(ok.success(), "remount");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

const LETTERS: [&str; 14] = ["A", "B", "C", "D", "E", "F", "G", "I", "K", "L", "M", "U", "W", "Y"];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_refuses_changes_keeps_classifying_and_loses_nothing_acknowledged() {
    let dir = tempfile::tempdir().unwrap();
    let Some(fs) = Tmpfs::mount(dir.path(), "256k") else {
        common::skip("cannot mount a tmpfs here (needs root)");
        return;
    };
    let bank = dir.path().join("bank");
    let server = TestServer::start(&bank).await;
    let (mut c, _) = Client::connect(server.addr).await;
    let mut acknowledged = Vec::new();
    let mut refused = 0;
    // Each example keeps its raw readings (tens of kB in the journal): 256 KiB fills fast.
    for round in 0..20 {
        let letter = LETTERS[round % LETTERS.len()];
        let name = format!("{letter}{round}");
        let r = c
            .call(gesture_request("s", &letter_stream(letter, 1, round as u64, 0.0)), "g")
            .await;
        assert_eq!(r["type"], "ok", "classification goes on: {r}");
        let Some(qid) = r["qid"].as_str().map(String::from) else {
            continue;
        };
        let r = c.call(json!({"type":"new","qid":qid,"label":name}), "n").await;
        match r["type"].as_str() {
            Some("ok") => acknowledged.push(name),
            _ => {
                assert_eq!(r["code"], "storage_error", "{r}");
                assert_eq!(r["fatal"], false);
                refused += 1;
            }
        }
    }
    assert!(!acknowledged.is_empty(), "some changes fit");
    assert!(refused > 0, "the disk filled up");
    // The connection and classification still work.
    assert_eq!(c.call(json!({"type":"ping"}), "p").await["pong"], true);
    let stats = c.call(json!({"type":"stats"}), "st").await;
    assert!(stats["storage_errors"].as_u64().unwrap() >= refused, "{stats}");
    assert!(stats["storage_failed"].is_string(), "{stats}");
    server.stop().await;

    // Room again, and a restart: everything acknowledged is there, nothing refused is.
    fs.resize("64m");
    let server = TestServer::start(&bank).await;
    let (mut c, _) = Client::connect(server.addr).await;
    let list = c.call(json!({"type":"list"}), "l").await;
    let names = common::gesture_names(&list);
    assert_eq!(names, acknowledged, "{list}");
    println!(
        "{} acknowledged, {refused} refused with storage_error; all {} back after the restart",
        acknowledged.len(),
        names.len()
    );
    server.stop().await;
}

/// Free bytes of the file system holding `dir`, as `df` reports them.
fn available_bytes(dir: &Path) -> u64 {
    let out = Command::new("df")
        .args(["-B1", "--output=avail"])
        .arg(dir)
        .output()
        .unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    text.lines().nth(1).unwrap().trim().parse().unwrap()
}

/// `undo` with a label takes back and teaches the label in one journal record. With room
/// for a small record but not for the take's readings, nothing is changed: the gesture taken
/// back is still there after a restart, and the label was never taught.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_undo_whose_teaching_fails_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let Some(_fs) = Tmpfs::mount(dir.path(), "4m") else {
        common::skip("cannot mount a tmpfs here (needs root)");
        return;
    };
    let bank = dir.path().join("bank");
    let server = TestServer::start(&bank).await;
    let (mut c, _) = Client::connect(server.addr).await;
    let r = c.call(gesture_request("s", &letter_stream("A", 1, 1, 0.0)), "g").await;
    let qid = r["qid"].as_str().expect("an empty bank asks").to_string();
    let r = c.call(json!({"type":"new","qid":qid,"label":"A"}), "n").await;
    assert_eq!(r["type"], "ok", "{r}");

    // Leave one page free: enough for the take-back's record, not for the example's.
    let free = available_bytes(dir.path());
    std::fs::write(dir.path().join("filler"), vec![0u8; (free - 4096) as usize]).unwrap();
    let r = c
        .call(json!({"type":"undo","stream":"s","label":"B","new":true}), "u")
        .await;
    assert_eq!(r["type"], "error", "{r}");
    assert_eq!(r["code"], "storage_error", "{r}");
    let message = r["message"].as_str().unwrap();
    assert!(message.starts_with("not saved, so not changed"), "{message}");
    server.stop().await;

    std::fs::remove_file(dir.path().join("filler")).unwrap();
    let server = TestServer::start(&bank).await;
    let (mut c, _) = Client::connect(server.addr).await;
    let list = c.call(json!({"type":"list"}), "l").await;
    assert_eq!(
        common::gesture_names(&list),
        ["A"],
        "A still there, B never taught: {list}"
    );
    server.stop().await;
}
