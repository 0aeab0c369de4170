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
