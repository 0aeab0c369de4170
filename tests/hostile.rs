//! Hostile and slow clients against a `gestured serve` child process, whose memory and open
//! files are read from /proc: a 100 MB line with no newline, a flood of hellos with wrong
//! tokens, and 1,000 connections of which 100 never read while pushes flow. The figures are
//! printed (`cargo test --release --test hostile -- --nocapture`) and RELIABILITY.md quotes
//! them.

mod common;

use std::net::SocketAddr;

use common::child::ServerChild;
use common::proc::footprint;
use common::{gesture_request, letter_stream, Client};
use serde_json::{json, Value};
use tokio::io::AsyncWriteExt;

const TOKEN: &str = "hostile-test-token";

fn start(bank: &std::path::Path) -> ServerChild {
    ServerChild::start(bank, &["--max-connections", "1200", "--token", TOKEN])
}

async fn authed(addr: SocketAddr) -> Client {
    let (mut c, _) = Client::connect(addr).await;
    let r = c.call(json!({"type":"hello","proto":1,"token":TOKEN}), "h").await;
    assert_eq!(r["type"], "ok", "{r}");
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hostile_clients_leave_memory_bounded_and_the_others_served_in_order() {
    if !std::path::Path::new("/proc/self/status").exists() {
        eprintln!("skipped: needs /proc to read the server's memory");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path());
    let pid = server.child.id();
    let mut user = authed(server.socket_addr()).await;
    let (rss0, fds0) = footprint(pid);
    println!("at start: {rss0:.1} MB resident, {fds0} open files");

    // 1. A 100 MB line with no newline: one line_too_long, nothing buffered, then service.
    let mut big = authed(server.socket_addr()).await;
    let chunk = vec![b'x'; 1 << 20];
    for _ in 0..100 {
        big.send_raw(&chunk).await;
    }
    let (rss_line, _) = footprint(pid);
    big.send_raw(b"\n").await;
    let r = big.recv_type("error").await;
    assert_eq!(r["code"], "line_too_long", "{r}");
    let pong = big.call(json!({"type":"ping"}), "p").await;
    assert_eq!(pong["pong"], true);
    println!("after a 100 MB line: {rss_line:.1} MB resident");
    assert!(
        rss_line - rss0 < 32.0,
        "the server buffered the long line: {rss0:.1} -> {rss_line:.1} MB"
    );

    // 2. 500 hellos with wrong tokens, 50 at a time: each refused and closed.
    let addr = server.socket_addr();
    for _ in 0..10 {
        let batch: Vec<_> = (0..50)
            .map(|i| {
                tokio::spawn(async move {
                    let (mut c, _) = Client::connect(addr).await;
                    c.send(json!({"type":"hello","proto":1,"token":format!("guess-{i}")}))
                        .await;
                    let r = c.recv_type("error").await;
                    assert_eq!(r["code"], "unauthorized", "{r}");
                    assert!(c.recv().await.is_none(), "closed after a wrong token");
                })
            })
            .collect();
        for t in batch {
            t.await.unwrap();
        }
    }
    assert_eq!(user.call(json!({"type":"ping"}), "p2").await["pong"], true);

    // 3. 1,000 connections: 900 read every push, 100 never read at all.
    let mut sleepers = Vec::new();
    for _ in 0..100 {
        sleepers.push(tokio::net::TcpStream::connect(addr).await.unwrap());
    }
    for s in &mut sleepers {
        s.write_all(format!("{}\n", json!({"type":"hello","proto":1,"token":TOKEN})).as_bytes())
            .await
            .unwrap();
    }
    const GESTURES: usize = 300;
    // Each gesture pushes `classified` and `query` to everyone: 2 pushes per gesture.
    let pushes = 2 * GESTURES;
    let mut readers = Vec::new();
    for _ in 0..900 {
        let c = authed(addr).await;
        readers.push(tokio::spawn(async move {
            let mut c = c;
            let mut last = 0u64;
            let mut seen = 0usize;
            while seen < pushes {
                let m = c.recv().await.expect("a reader gets every push");
                if let Some(seq) = m["seq"].as_u64() {
                    assert!(
                        seq == last + 1 || last == 0,
                        "pushes in order, no gap: {last} then {seq}"
                    );
                    last = seq;
                    seen += 1;
                }
            }
            seen
        }));
    }
    let (rss_conn, fds_conn) = footprint(pid);
    println!("with 1,002 connections open: {rss_conn:.1} MB resident, {fds_conn} open files");
    let take = letter_stream("W", 3, 1, 0.0);
    for i in 0..GESTURES {
        let r = user.call(gesture_request("hostile", &take), &format!("g{i}")).await;
        assert_eq!(r["type"], "ok", "{r}");
    }
    for r in readers {
        assert_eq!(r.await.unwrap(), pushes);
    }
    let (rss_end, fds_end) = footprint(pid);
    println!(
        "after {GESTURES} gestures ({} pushes to each of 1,001 clients): {rss_end:.1} MB resident, {fds_end} open files",
        pushes
    );
    // The sleepers hold at most their kernel buffers and 1 MiB each of queued pushes.
    assert!(rss_end < rss0 + 150.0, "memory grew from {rss0:.1} to {rss_end:.1} MB");
    // Whoever is still connected is still served.
    assert_eq!(user.call(json!({"type":"ping"}), "p3").await["pong"], true);
    drop(sleepers);
    let mut r = user.call(json!({"type":"stats"}), "s").await;
    let clients = r["clients"].take();
    println!(
        "stats after the sleepers left: clients {clients}, slow consumers {}",
        r["slow_consumers"]
    );
    let _: Value = r;
}
