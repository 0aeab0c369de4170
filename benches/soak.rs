//! Soak: a `gestured serve` child process under emulated gloves performing the 14 letters
//! and labelling clients answering every query (confirm, correct or new, from the truth),
//! with now and then an undo, for as long as you like. Every 10 s it samples the server's
//! resident memory and open files from /proc and its counters, and at the end says whether
//! either grew after the warm-up.
//!
//!     cargo bench --bench soak -- [--minutes 30] [--gloves 20] [--labellers 3]

mod common;

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::{arg, footprint, ServerChild};
use gestured::glove::hand::{Performer, LETTERS};
use gestured::glove::synth::{perform, Sampling};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;

type Readings = Vec<(f64, Vec<f64>)>;

/// Performances of every letter by a few performers: (letter, readings from t = 0).
fn pool() -> Vec<(String, Readings)> {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let performers: Vec<Performer> = (0..4).map(|_| Performer::random(&mut rng)).collect();
    let mut out = Vec::new();
    for who in &performers {
        for l in LETTERS {
            for _ in 0..3 {
                let rec = perform(l, who, Sampling::default(), &mut rng);
                out.push((l.to_string(), rec.readings().map(|(t, v)| (t, v.to_vec())).collect()));
            }
        }
    }
    out
}

async fn glove(
    addr: String,
    name: String,
    pool: Arc<Vec<(String, Readings)>>,
    truth: Arc<Mutex<HashMap<String, String>>>,
    seed: u64,
) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let s = TcpStream::connect(&addr).await.unwrap();
    let (r, mut w) = s.into_split();
    // Drain whatever the server pushes to this connection.
    tokio::spawn(async move {
        let mut lines = BufReader::new(r).lines();
        while let Ok(Some(_)) = lines.next_line().await {}
    });
    w.write_all(b"{\"type\":\"subscribe\",\"topics\":[]}\n").await.unwrap();
    let (mut seq, mut t) = (0u64, 0.0f64);
    loop {
        let (letter, readings) = &pool[rng.gen_range(0..pool.len())];
        truth.lock().unwrap().insert(name.clone(), letter.clone());
        let last = readings.last().unwrap().1.clone();
        let still: Readings = (1..=80)
            .map(|i| (readings.last().unwrap().0 + i as f64 * 10.0, last.clone()))
            .collect();
        let t0 = t;
        for chunk in readings.iter().chain(&still).collect::<Vec<_>>().chunks(10) {
            let items: Vec<Value> = chunk
                .iter()
                .map(|(dt, v)| {
                    seq += 1;
                    t = t0 + dt;
                    json!({"seq": seq, "t_ms": t, "values": v})
                })
                .collect();
            let line = json!({"type":"readings","stream":name,"items":items}).to_string() + "\n";
            if w.write_all(line.as_bytes()).await.is_err() {
                return;
            }
            // Real time: 10 readings at 100 Hz.
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        t += 10.0;
    }
}

async fn labeller(addr: String, truth: Arc<Mutex<HashMap<String, String>>>, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let s = TcpStream::connect(&addr).await.unwrap();
    let (r, mut w) = s.into_split();
    let mut lines = BufReader::new(r).lines();
    w.write_all(b"{\"type\":\"subscribe\",\"topics\":[\"query\",\"bank\"]}\n")
        .await
        .unwrap();
    let mut known: std::collections::HashSet<String> = Default::default();
    while let Ok(Some(line)) = lines.next_line().await {
        let m: Value = serde_json::from_str(&line).unwrap_or(Value::Null);
        if m["type"] == "ok" {
            if let Some(g) = m["gesture"].as_str() {
                known.insert(g.to_string());
            }
            continue;
        }
        if m["type"] != "query" {
            continue;
        }
        let stream = m["stream"].as_str().unwrap_or("").to_string();
        let Some(letter) = truth.lock().unwrap().get(&stream).cloned() else {
            continue;
        };
        let qid = m["qid"].clone();
        let answer = if m["best"] == letter.as_str() {
            json!({"type":"confirm","qid":qid})
        } else if known.contains(&letter) {
            json!({"type":"correct","qid":qid,"label":letter})
        } else {
            json!({"type":"new","qid":qid,"label":letter})
        };
        let _ = w.write_all(format!("{answer}\n").as_bytes()).await;
        if rng.gen_bool(0.02) {
            let _ = w.write_all(b"{\"type\":\"undo\"}\n").await;
        }
    }
}

fn main() {
    let minutes = arg("--minutes", 30);
    let gloves = arg("--gloves", 20);
    let labellers = arg("--labellers", 3);
    let dir = tempfile::tempdir().unwrap();
    let server = ServerChild::start(dir.path(), &["--snapshot-every", "50"]);
    let (pid, addr) = (server.pid(), server.addr.clone());
    let rt = common::runtime();
    let samples = rt.block_on(async move {
        let pool = Arc::new(pool());
        let truth: Arc<Mutex<HashMap<String, String>>> = Arc::default();
        for i in 0..labellers {
            tokio::spawn(labeller(addr.clone(), Arc::clone(&truth), 100 + i));
        }
        for i in 0..gloves {
            tokio::spawn(glove(
                addr.clone(),
                format!("glove-{i}"),
                Arc::clone(&pool),
                Arc::clone(&truth),
                i,
            ));
        }
        let s = TcpStream::connect(&addr).await.unwrap();
        let (r, mut w) = s.into_split();
        let mut r = BufReader::new(r).lines();
        w.write_all(b"{\"type\":\"subscribe\",\"topics\":[]}\n").await.unwrap();
        let start = Instant::now();
        let mut samples = Vec::new();
        println!(
            "{:>6}  {:>8}  {:>5}  {:>9}  {:>8}  {:>9}  {:>6}",
            "min", "RSS MB", "fds", "gestures", "learned", "evicted", "undone"
        );
        while start.elapsed() < Duration::from_secs(minutes * 60) {
            tokio::time::sleep(Duration::from_secs(10)).await;
            w.write_all(b"{\"type\":\"stats\",\"id\":\"s\"}\n").await.unwrap();
            let stats = loop {
                let line = r.next_line().await.unwrap().unwrap();
                let v: Value = serde_json::from_str(&line).unwrap();
                if v["re"] == "s" {
                    break v;
                }
            };
            let (rss, fds) = footprint(pid);
            let min = start.elapsed().as_secs_f64() / 60.0;
            println!(
                "{min:>6.1}  {rss:>8.1}  {fds:>5}  {:>9}  {:>8}  {:>9}  {:>6}",
                stats["gestures"], stats["learned"], stats["evicted"], stats["undone"]
            );
            samples.push((min, rss, fds));
        }
        samples
    });
    drop(server);
    // Warm-up: the bank fills to its bound on examples first; compare the second half.
    let half = &samples[samples.len() / 2..];
    let (first, last) = (half.first().unwrap(), half.last().unwrap());
    let max_rss = half.iter().map(|s| s.1).fold(0.0, f64::max);
    println!(
        "second half: RSS {:.1} -> {:.1} MB (max {max_rss:.1}), open files {} -> {}",
        first.1, last.1, first.2, last.2
    );
    let grew = last.1 > first.1 * 1.2 + 5.0 || last.2 > first.2 + 5;
    println!(
        "{}",
        if grew {
            "GROWTH: see the samples above"
        } else {
            "no growth"
        }
    );
    std::process::exit(i32::from(grew));
}
