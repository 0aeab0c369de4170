//! Replays every transcript in proto/examples: the client's lines (NAME.jsonl, which can be
//! piped into nc as they are) against a fresh server, and the server's messages checked in
//! order against NAME.expect.jsonl, where each expected object must be contained in a
//! message (fields it names must be equal; objects and arrays compare the same way).

mod common;

use std::path::PathBuf;

use common::{Client, TestServer};
use serde_json::Value;

/// Whether `want` is contained in `got`: every field of an object, every element of an
/// array (same length), and equal scalars; `null` also matches a missing field.
fn contains(got: &Value, want: &Value) -> bool {
    match (got, want) {
        (Value::Object(g), Value::Object(w)) => w.iter().all(|(k, wv)| match g.get(k) {
            Some(gv) => contains(gv, wv),
            None => wv.is_null(),
        }),
        (Value::Array(g), Value::Array(w)) => g.len() == w.len() && g.iter().zip(w).all(|(a, b)| contains(a, b)),
        _ => got == want,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_transcript_replays() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("proto/examples");
    let mut replayed = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let Some(stem) = name.strip_suffix(".jsonl").filter(|s| !s.ends_with(".expect")) else {
            continue;
        };
        let expect: Vec<Value> = std::fs::read_to_string(dir.join(format!("{stem}.expect.jsonl")))
            .unwrap()
            .lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        let bank = tempfile::tempdir().unwrap();
        let server = TestServer::start(bank.path()).await;
        let (mut c, hello) = Client::connect(server.addr).await;
        let mut pending = std::collections::VecDeque::from(vec![hello]);
        c.send_raw(&std::fs::read(&path).unwrap()).await;
        for (i, want) in expect.iter().enumerate() {
            loop {
                let got = match pending.pop_front() {
                    Some(m) => m,
                    None => c
                        .recv()
                        .await
                        .unwrap_or_else(|| panic!("{stem}: expectation {i} never came: {want}")),
                };
                if contains(&got, want) {
                    break;
                }
            }
        }
        server.stop().await;
        replayed += 1;
    }
    assert!(replayed >= 2, "transcripts in proto/examples");
}

/// `teach.jsonl` names the queries an empty bank numbers, so its hello requires one: piped
/// at a used bank, the connection gets `bank_not_empty` and is closed, and nothing it sent
/// after the hello changes the bank.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_teaching_transcript_refuses_a_used_bank() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let transcript =
        std::fs::read(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("proto/examples/teach.jsonl")).unwrap();
    let bank = tempfile::tempdir().unwrap();
    let server = TestServer::start(bank.path()).await;
    let (mut c, _) = Client::connect(server.addr).await;
    c.send_raw(&transcript).await;
    let before = c.reply("l2").await;
    assert_eq!(common::gesture_names(&before), ["halt"], "{before}");

    let mut again = tokio::net::TcpStream::connect(server.addr).await.unwrap();
    // The server may close before it has read every line; what it sent is still whole.
    let _ = again.write_all(&transcript).await;
    let mut got = String::new();
    tokio::time::timeout(std::time::Duration::from_secs(20), again.read_to_string(&mut got))
        .await
        .expect("the server closes the connection")
        .unwrap();
    let lines: Vec<Value> = got.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 2, "the server's hello, the refusal, nothing else: {got}");
    assert_eq!(lines[1]["code"], "bank_not_empty", "{got}");
    assert_eq!(lines[1]["re"], "h1", "{got}");
    assert_eq!(lines[1]["fatal"], true, "{got}");

    let after = c.call(serde_json::json!({"type":"list"}), "l").await;
    assert_eq!(
        after["gestures"], before["gestures"],
        "the refused lines changed the bank"
    );
    server.stop().await;
}
