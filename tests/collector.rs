//! The collector against the emulated glove over a real pseudo-terminal (tokio-serial on
//! both ends), streaming to a real TCP listener that plays the recognizer.

mod common;

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use gestured::collector::{self, CollectorConfig, GloveSource, Source};
use gestured::emulator::{self, Command, EmulatorConfig};
use serde_json::Value;
use tokio::io::AsyncBufReadExt;
use tokio::net::TcpListener;
use tokio::sync::mpsc;

/// Readings the sink received: (seq, t_ms, values).
type Got = Arc<Mutex<Vec<(u64, f64, usize)>>>;

/// A recognizer stand-in: accepts connections one after another and records readings. The
/// first connection is dropped after `drop_after` readings (if set), to play a restart.
async fn sink(drop_after: Option<usize>) -> (String, Got) {
    sink_on(TcpListener::bind("127.0.0.1:0").await.unwrap(), drop_after)
}

fn sink_on(listener: TcpListener, drop_after: Option<usize>) -> (String, Got) {
    let addr = listener.local_addr().unwrap().to_string();
    let got: Got = Arc::default();
    let g = Arc::clone(&got);
    tokio::spawn(async move {
        let mut first = true;
        loop {
            let Ok((conn, _)) = listener.accept().await else { return };
            let mut lines = tokio::io::BufReader::new(conn).lines();
            let mut n = 0;
            while let Ok(Some(line)) = lines.next_line().await {
                let v: Value = serde_json::from_str(&line).unwrap();
                if v["type"] == "reading" {
                    let values = v["values"].as_array().unwrap().len();
                    g.lock()
                        .unwrap()
                        .push((v["seq"].as_u64().unwrap(), v["t_ms"].as_f64().unwrap(), values));
                    n += 1;
                    if first && drop_after == Some(n) {
                        break; // the "server" goes away
                    }
                }
            }
            if first && drop_after.is_some() {
                // Stay away a while, as a restarting server would.
                first = false;
                drop(lines);
                tokio::time::sleep(Duration::from_millis(400)).await;
            }
        }
    });
    (addr, got)
}

fn link(dir: &tempfile::TempDir) -> PathBuf {
    dir.path().join("glove")
}

async fn start_emulator(link: PathBuf, script: &[&str]) -> mpsc::Sender<Command> {
    let (tx, rx) = mpsc::channel(8);
    let (out, mut events) = mpsc::unbounded_channel();
    let config = EmulatorConfig {
        link: Some(link.clone()),
        script: script.iter().map(|s| s.to_string()).collect(),
        pause_ms: 300.0,
        ..EmulatorConfig::default()
    };
    tokio::spawn(emulator::run(config, rx, out));
    tokio::spawn(async move { while events.recv().await.is_some() {} });
    while !link.exists() {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    tx
}

/// Runs a collector on the glove at `link` until it has sent `readings` to `addr`.
async fn collect(link: PathBuf, addr: String, readings: u64) -> collector::CollectorStats {
    let mut config = CollectorConfig::glove(link, addr);
    config.max_readings = readings;
    tokio::time::timeout(Duration::from_secs(20), collector::run(config))
        .await
        .expect("the collector finishes")
        .unwrap()
}

/// Asserts that the first 300 readings the sink got came 10 ms apart on average, as every
/// record of a 100 Hz glove does.
fn assert_100_hz(got: &Got) {
    let times: Vec<f64> = got.lock().unwrap().iter().map(|r| r.1).collect();
    let mean_dt = (times[299] - times[0]) / 299.0;
    assert!((mean_dt - 10.0).abs() < 2.0, "mean period {mean_dt} ms for 100 Hz");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn readings_arrive_complete_in_order_and_on_time() {
    let dir = tempfile::tempdir().unwrap();
    let _emu = start_emulator(link(&dir), &["A", "L"]).await;
    let (addr, got) = sink(None).await;
    let stats = collect(link(&dir), addr, 300).await;
    assert_eq!(stats.sent, 300);
    assert_eq!(stats.taken, stats.sent + stats.buffered + stats.dropped, "{stats:?}");
    assert_eq!(stats.dropped, 0);
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert_100_hz(&got);
    let got = got.lock().unwrap().clone();
    assert!(got.len() >= 300);
    let seqs: Vec<u64> = got.iter().map(|r| r.0).collect();
    assert_eq!(
        seqs[..300],
        (1..=300).collect::<Vec<_>>()[..],
        "every reading, in order"
    );
    assert!(got.iter().all(|r| r.2 == 22), "22 joint angles each");
    assert!(got.windows(2).all(|w| w[1].1 > w[0].1), "timestamps strictly increase");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_and_an_unplugged_glove_are_survived() {
    let dir = tempfile::tempdir().unwrap();
    let emu = start_emulator(link(&dir), &[]).await;
    let (addr, got) = sink(None).await;
    let mut config = CollectorConfig::glove(link(&dir), addr);
    config.max_readings = 400;
    let run = tokio::spawn(collector::run(config));
    tokio::time::sleep(Duration::from_millis(800)).await;
    // A burst of garbage, a truncated record and an 'e g' error record.
    let mut junk = vec![0x55u8; 50];
    junk.extend_from_slice(&[0, b'S', 1, 2, 3, 0, b'S', 9, 9, b'e', b'g', 0]);
    emu.send(Command::Garbage(junk)).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    // Pull the cable for half a second.
    emu.send(Command::Unplug(500.0)).await.unwrap();
    let stats = tokio::time::timeout(Duration::from_secs(30), run)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    assert!(stats.bad_records >= 2, "{stats:?}");
    assert!(stats.glove_errors >= 1, "{stats:?}");
    assert!(stats.port_opens >= 2, "reopened after the unplug: {stats:?}");
    assert_eq!(stats.sent, 400);
    let seqs: Vec<u64> = got.lock().unwrap().iter().map(|r| r.0).collect();
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "no reading lost between the collector and the sink"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cancelled_collector_leaves_the_glove_to_the_next() {
    let dir = tempfile::tempdir().unwrap();
    let _emu = start_emulator(link(&dir), &[]).await;
    let (addr, got) = sink(None).await;
    let first = tokio::spawn(collector::run(CollectorConfig::glove(link(&dir), addr)));
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    while got.lock().unwrap().len() < 50 {
        assert!(
            tokio::time::Instant::now() < deadline,
            "the first collector sent nothing"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    first.abort();
    assert!(first.await.unwrap_err().is_cancelled());
    // A reader left behind would share the port's bytes with the next collector's.
    let (addr, got) = sink(None).await;
    let stats = collect(link(&dir), addr, 300).await;
    assert_eq!((stats.sent, stats.bad_records), (300, 0), "{stats:?}");
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert_100_hz(&got);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_restart_loses_no_reading_within_the_buffer() {
    let dir = tempfile::tempdir().unwrap();
    let _emu = start_emulator(link(&dir), &["B"]).await;
    let (addr, got) = sink(Some(100)).await;
    let mut config = CollectorConfig::glove(link(&dir), addr);
    config.max_readings = 250;
    let stats = tokio::time::timeout(Duration::from_secs(30), collector::run(config))
        .await
        .unwrap()
        .unwrap();
    assert!(stats.server_connects >= 2, "{stats:?}");
    assert_eq!(stats.dropped, 0);
    tokio::time::sleep(Duration::from_millis(100)).await;
    let mut seqs: Vec<u64> = got.lock().unwrap().iter().map(|r| r.0).collect();
    // Resent readings arrive twice (the server drops them by seq); none is missing.
    seqs.sort_unstable();
    seqs.dedup();
    let max = *seqs.last().unwrap();
    assert!(max >= 250);
    assert_eq!(
        seqs,
        (1..=max).collect::<Vec<_>>(),
        "a reading was lost across the restart"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn readings_past_the_buffer_are_dropped_oldest_first_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let _emu = start_emulator(link(&dir), &["C", "D"]).await;
    // A port with no server behind it yet.
    let addr = TcpListener::bind("127.0.0.1:0").await.unwrap().local_addr().unwrap();
    let mut config = CollectorConfig::glove(link(&dir), addr.to_string());
    config.buffer = 50;
    config.max_readings = 150;
    let run = tokio::spawn(collector::run(config));
    // About 100 readings are taken while nobody listens: half of them cannot be kept.
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let (_, got) = sink_on(TcpListener::bind(addr).await.unwrap(), None);
    let stats = tokio::time::timeout(Duration::from_secs(30), run)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    assert!(stats.dropped > 0, "{stats:?}");
    assert_eq!(stats.taken, stats.sent + stats.buffered + stats.dropped, "{stats:?}");
    tokio::time::sleep(Duration::from_millis(100)).await;
    let seqs: Vec<u64> = got.lock().unwrap().iter().map(|r| r.0).collect();
    // What was dropped is the oldest: the server gets an unbroken run of the newest.
    let first = seqs[0];
    assert_eq!(first, stats.dropped + 1, "the oldest went first: {stats:?}");
    assert_eq!(seqs, (first..first + seqs.len() as u64).collect::<Vec<_>>());
    assert_eq!(seqs.len() as u64, stats.sent, "every reading sent arrived once");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn recordings_and_csv_takes_can_be_replayed_and_read() {
    let dir = tempfile::tempdir().unwrap();
    let _emu = start_emulator(link(&dir), &["L", "Y"]).await;
    let (addr, _) = sink(None).await;
    let record = dir.path().join("session.jsonl");
    let csv = dir.path().join("takes");
    let mut config = CollectorConfig::glove(link(&dir), addr);
    config.max_readings = 450;
    config.record = Some(record.clone());
    config.csv = Some(csv.clone());
    tokio::time::timeout(Duration::from_secs(20), collector::run(config))
        .await
        .unwrap()
        .unwrap();
    // The CSV folder is a data set in the shared layout.
    let takes = gestured::dataset::load(&csv).expect("the written takes load");
    assert!(!takes.takes.is_empty());
    assert_eq!(takes.channels.len(), 22);
    // The recording is the lines sent: it splits into gestures for the codebook tool, and
    // replays into a real recognizer.
    let text = std::fs::read_to_string(&record).unwrap();
    assert!(text.lines().next().unwrap().contains("\"type\":\"hello\""));
    assert!(!gestured::dataset::parse_jsonl(&text).unwrap().is_empty());
    let bank = tempfile::tempdir().unwrap();
    let server = common::TestServer::start(bank.path()).await;
    let out = tokio::process::Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args(["replay", "--speed", "0", "--show", "--server", &server.addr.to_string()])
        .arg(&record)
        .output()
        .await
        .unwrap();
    assert!(out.status.success());
    // It waits for the recognizer's replies to all it sent, so the last gesture's push is
    // shown too.
    let shown = String::from_utf8_lossy(&out.stdout);
    assert!(shown.contains("\"type\":\"classified\""), "{shown}");
    assert!(
        !shown.contains("replay-done"),
        "its own ping's reply is not shown: {shown}"
    );
    // The recognizer saw every reading and cut the gestures out of them.
    let conn = tokio::net::TcpStream::connect(server.addr).await.unwrap();
    let (r, mut w) = conn.into_split();
    use tokio::io::AsyncWriteExt;
    w.write_all(b"{\"type\":\"stats\",\"id\":\"s\"}\n").await.unwrap();
    let mut lines = tokio::io::BufReader::new(r).lines();
    let stats = loop {
        let v: Value = serde_json::from_str(&lines.next_line().await.unwrap().unwrap()).unwrap();
        if v["re"] == "s" {
            break v;
        }
    };
    assert_eq!(stats["readings"], 450, "{stats}");
    assert!(stats["gestures"].as_u64().unwrap() >= 1, "{stats}");
    server.stop().await;
}

/// Polled (`G`) records sample the hand as streamed ones do, and the letters they see
/// start and end are announced: the demo's labeller learns what was performed from them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_polled_glove_announces_the_letters_it_performs() {
    let dir = tempfile::tempdir().unwrap();
    let (_tx, rx) = mpsc::channel(8);
    let (out, mut events) = mpsc::unbounded_channel::<String>();
    let config = EmulatorConfig {
        link: Some(link(&dir)),
        script: vec!["A".into(), "L".into()],
        pause_ms: 300.0,
        ..EmulatorConfig::default()
    };
    tokio::spawn(emulator::run(config, rx, out));
    while !link(&dir).exists() {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let (addr, _got) = sink(None).await;
    let glove = GloveSource {
        poll: true,
        ..GloveSource::new(link(&dir))
    };
    let config = CollectorConfig::new(Source::Glove(glove), addr);
    tokio::spawn(collector::run(config));
    let mut performed = Vec::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    while performed.len() < 2 {
        let e = tokio::time::timeout_at(deadline, events.recv())
            .await
            .expect("both letters announced within 20 s")
            .expect("the emulator runs");
        let v: serde_json::Value = serde_json::from_str(&e).unwrap();
        if v["event"] == "perform" {
            performed.push(v["letter"].as_str().unwrap().to_string());
        }
    }
    assert_eq!(performed, ["A", "L"]);
}
