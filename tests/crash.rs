//! A server child process under a stream of new gestures, killed with SIGKILL at random
//! moments: after every restart each acknowledged gesture is there, exactly once, and the
//! bank loads; the same for a bank that fits its own codebook, killed while it refits too.
//! Rounds: GESTURED_CRASH_ROUNDS (default 6; docs/RELIABILITY.md's 200 were
//! `GESTURED_CRASH_ROUNDS=200 cargo test --release --test crash`).

mod common;

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::path::Path;
use std::time::Duration;

use common::child::ServerChild;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};

fn start(bank: &Path) -> ServerChild {
    ServerChild::start(bank, &[])
}

fn rpc(stream: &mut TcpStream, reader: &mut BufReader<TcpStream>, msg: Value, id: &str) -> Option<Value> {
    let mut m = msg;
    m["id"] = json!(id);
    stream.write_all(format!("{m}\n").as_bytes()).ok()?;
    loop {
        let mut line = String::new();
        if reader.read_line(&mut line).ok()? == 0 {
            return None;
        }
        let v: Value = serde_json::from_str(&line).ok()?;
        if v["re"] == id {
            return Some(v);
        }
    }
}

/// A made-up gesture on `channels` channels: from rest to a random shape and back.
fn random_gesture(rng: &mut ChaCha8Rng, channels: usize) -> (Vec<f64>, Vec<Vec<f64>>) {
    let target: Vec<f64> = (0..channels).map(|_| rng.gen_range(0.0..90.0)).collect();
    let (mut t, mut v) = (Vec::new(), Vec::new());
    for i in 0..120 {
        let x = (i as f64 / 119.0 * std::f64::consts::PI).sin();
        t.push(i as f64 * 10.0);
        v.push(target.iter().map(|a| 10.0 + a * x).collect());
    }
    (t, v)
}

fn list(addr: &str) -> Vec<String> {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut r = BufReader::new(s.try_clone().unwrap());
    let reply = rpc(&mut s, &mut r, json!({"type":"list"}), "list").expect("list");
    reply["gestures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g["name"].as_str().unwrap().to_string())
        .collect()
}

#[test]
fn sigkill_loses_nothing_acknowledged() {
    kill_while_teaching(None);
}

/// A 3-channel device declared to the empty bank: it fits its own codebook as gestures are
/// taught (at once for the first, then off the recognizer's thread), so kills also land in
/// fits and in the snapshots that go on with them.
#[test]
fn sigkill_during_codebook_fits_loses_nothing_acknowledged() {
    kill_while_teaching(Some(3));
}

fn kill_while_teaching(device: Option<usize>) {
    let channels = device.unwrap_or(22);
    let rounds: usize = std::env::var("GESTURED_CRASH_ROUNDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(6);
    let dir = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut acked: Vec<String> = Vec::new();
    let mut next = 0usize;
    for round in 0..rounds {
        let mut server = start(dir.path());
        let names = list(&server.addr);
        let mut sorted = names.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), names.len(), "round {round}: a gesture is duplicated");
        for a in &acked {
            assert!(names.contains(a), "round {round}: acknowledged gesture {a} is missing");
        }
        // Teach gestures until a random moment, then kill without warning.
        let kill_after = Duration::from_millis(rng.gen_range(50..400));
        let addr = server.addr.clone();
        let teach_seed = rng.gen::<u64>();
        let first = next;
        let teacher = std::thread::spawn(move || {
            let mut rng = ChaCha8Rng::seed_from_u64(teach_seed);
            let mut done = Vec::new();
            let Ok(mut s) = TcpStream::connect(&addr) else {
                return done;
            };
            s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
            let mut r = BufReader::new(s.try_clone().unwrap());
            if let Some(n) = device {
                let names: Vec<String> = (0..n).map(|c| format!("c{c}")).collect();
                let hello = json!({"type":"hello","proto":1,"device":{"name":"dev","channels":names}});
                match rpc(&mut s, &mut r, hello, "h") {
                    Some(ok) if ok["type"] == "ok" => {}
                    Some(other) => panic!("the device was refused: {other}"),
                    None => return done,
                }
            }
            for i in first.. {
                let (t, v) = random_gesture(&mut rng, channels);
                let Some(reply) = rpc(&mut s, &mut r, json!({"type":"gesture","t_ms":t,"values":v}), "g") else {
                    break;
                };
                let Some(qid) = reply["qid"].as_str().map(String::from) else {
                    continue;
                };
                let name = format!("g{i}");
                match rpc(&mut s, &mut r, json!({"type":"new","qid":qid,"label":name}), "n") {
                    Some(ok) if ok["type"] == "ok" => done.push(name),
                    Some(other) => panic!("unexpected reply {other}"),
                    None => break,
                }
            }
            done
        });
        std::thread::sleep(kill_after);
        server.child.kill().unwrap(); // SIGKILL
        server.child.wait().unwrap();
        let done = teacher.join().unwrap();
        next += done.len() + 1000;
        acked.extend(done);
    }
    let mut server = start(dir.path());
    let names = list(&server.addr);
    for a in &acked {
        assert!(names.contains(a), "acknowledged gesture {a} is missing at the end");
    }
    if device.is_some() {
        let mut s = TcpStream::connect(&server.addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let mut r = BufReader::new(s.try_clone().unwrap());
        let info = rpc(&mut s, &mut r, json!({"type":"codebook"}), "c").expect("codebook");
        assert_eq!(info["channels"], 3, "the bank's own codebook is loaded: {info}");
        assert!(info["fitted_on"].as_u64() > Some(0), "{info}");
    }
    server.child.kill().unwrap();
    let _ = server.child.wait();
    eprintln!("{rounds} kills, {} acknowledged gestures, all present", acked.len());
    assert!(!acked.is_empty(), "the test taught nothing");
}
