//! The floor under the server's cost per reading. N gloves each write a `reading` line
//! every 10 ms over loopback TCP, the hand held still (so that no gesture is segmented and
//! every reading takes the per-reading path only), first to `gestured serve` with a fresh
//! bank, then to a bare tokio server that does the least a server must: read the socket,
//! find the newlines and hand each line to a thread over a bounded channel, as the
//! server's connections hand their events to the recognizer. Both run as child processes
//! with tokio's default multi-thread runtime; the figure is each one's CPU per reading.
//!
//!     cargo bench --bench io_floor -- [--gloves 200] [--seconds 10]

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{arg, cpu_seconds, KillOnDrop, ServerChild};
use gestured::protocol::reading_line;
use serde_json::Value;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{TcpListener, TcpStream};

/// Set in the environment of the child that is to be the bare server.
const BARE: &str = "GESTURED_IO_FLOOR_BARE";

fn main() {
    if std::env::var_os(BARE).is_some() {
        bare_server();
        return;
    }
    let gloves = arg("--gloves", 200) as usize;
    let seconds = arg("--seconds", 10);
    let dir = tempfile::tempdir().unwrap();
    let max_connections = (gloves + 16).to_string();
    let server = ServerChild::start(
        dir.path(),
        &["--max-connections", &max_connections, "--max-streams", &max_connections],
    );
    let ours = drive(server.socket_addr(), server.pid(), gloves, seconds);
    let ingested = stats_readings(server.socket_addr());
    drop(server);
    let (bare, bare_addr) = start_bare();
    let floor = drive(bare_addr, bare.0.id(), gloves, seconds);
    drop(bare);
    println!(
        "{gloves} gloves at 100 Hz for {seconds} s, the hand still: gestured serve {:.2} µs of CPU per reading \
         ({} readings in the window; {} sent in all, {ingested} ingested); bare tokio server {:.2} µs ({} in the \
         window; {} sent in all); ratio {:.2}",
        ours.cpu_us,
        ours.in_window,
        ours.sent,
        floor.cpu_us,
        floor.in_window,
        floor.sent,
        ours.cpu_us / floor.cpu_us
    );
    let least = ours.cpu_s.min(floor.cpu_s);
    if least < 1.0 {
        println!(
            "warning: a server used only {least:.2} s of CPU in the window; the kernel counts it in ticks of \
             10 ms, so the figures above are coarse (use more gloves or seconds)"
        );
    }
}

/// What one drive measured.
struct Drive {
    /// The server's CPU per reading, µs, over a window that starts once every glove is
    /// streaming.
    cpu_us: f64,
    /// The server's CPU in that window, s.
    cpu_s: f64,
    /// Readings sent in that window.
    in_window: u64,
    /// Readings sent in all.
    sent: u64,
}

/// Streams still readings from `gloves` connections.
fn drive(addr: std::net::SocketAddr, pid: u32, gloves: usize, seconds: u64) -> Drive {
    let rt = common::runtime();
    rt.block_on(async move {
        let warm = Instant::now() + Duration::from_secs(2);
        let end = warm + Duration::from_secs(seconds);
        let mut tasks = Vec::new();
        for g in 0..gloves {
            tasks.push(tokio::spawn(async move {
                let mut s = TcpStream::connect(addr).await.unwrap();
                s.write_all(b"{\"type\":\"subscribe\",\"topics\":[]}\n").await.unwrap();
                let (mut r, mut w) = s.into_split();
                tokio::spawn(async move {
                    let mut sink = [0u8; 4096];
                    while matches!(r.read(&mut sink).await, Ok(n) if n > 0) {}
                });
                let stream = format!("glove-{g}");
                let values: Vec<f64> = (0..22).map(|c| 10.0 + c as f64).collect();
                let mut tick = tokio::time::interval(Duration::from_millis(10));
                tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
                let (t0, mut seq, mut in_window) = (Instant::now(), 0u64, 0u64);
                loop {
                    let now = tick.tick().await.into_std();
                    if now >= end {
                        return (in_window, seq);
                    }
                    seq += 1;
                    let mut line = reading_line(&stream, seq, t0.elapsed().as_secs_f64() * 1e3, &values);
                    line.push('\n');
                    if w.write_all(line.as_bytes()).await.is_err() {
                        return (in_window, seq);
                    }
                    in_window += u64::from(now >= warm);
                }
            }));
        }
        tokio::time::sleep_until(warm.into()).await;
        let cpu0 = cpu_seconds(pid);
        tokio::time::sleep_until(end.into()).await;
        let cpu = cpu_seconds(pid) - cpu0;
        let (mut in_window, mut sent) = (0, 0);
        for t in tasks {
            let (w, s) = t.await.unwrap();
            in_window += w;
            sent += s;
        }
        Drive {
            cpu_us: cpu * 1e6 / in_window.max(1) as f64,
            cpu_s: cpu,
            in_window,
            sent,
        }
    })
}

/// The readings `gestured serve` counted, from `stats`.
fn stats_readings(addr: std::net::SocketAddr) -> u64 {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async move {
        tokio::time::sleep(Duration::from_millis(300)).await;
        let (r, mut w) = TcpStream::connect(addr).await.unwrap().into_split();
        w.write_all(b"{\"type\":\"stats\",\"id\":\"s\"}\n").await.unwrap();
        let mut lines = BufReader::new(r).lines();
        while let Ok(Some(l)) = lines.next_line().await {
            let v: Value = serde_json::from_str(&l).unwrap();
            if v["re"] == "s" {
                return v["readings"].as_u64().unwrap_or(0);
            }
        }
        0
    })
}

/// This program again, as the bare server; returns it (killed when dropped, even if the
/// drive panics) and the address it listens on.
fn start_bare() -> (KillOnDrop, std::net::SocketAddr) {
    use std::io::BufRead;
    let mut child = Command::new(std::env::current_exe().unwrap())
        .env(BARE, "1")
        .stdout(Stdio::piped())
        .spawn()
        .expect("start the bare server");
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .strip_prefix("listening on ")
        .expect("the bare server's address");
    (KillOnDrop(child), addr.parse().unwrap())
}

/// Reads lines from every connection and hands each, copied, to one thread over a
/// bounded channel: the least a line server does.
fn bare_server() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Vec<u8>>(1024);
    std::thread::spawn(move || {
        let mut bytes = 0usize;
        while let Some(line) = rx.blocking_recv() {
            bytes += line.len();
        }
        std::hint::black_box(bytes);
    });
    rt.block_on(async move {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        println!("listening on {}", listener.local_addr().unwrap());
        loop {
            let Ok((mut socket, _)) = listener.accept().await else {
                continue;
            };
            let tx = tx.clone();
            tokio::spawn(async move {
                let mut buf = vec![0u8; 16 * 1024];
                let mut pending = Vec::new();
                loop {
                    let n = match socket.read(&mut buf).await {
                        Ok(0) | Err(_) => return,
                        Ok(n) => n,
                    };
                    pending.extend_from_slice(&buf[..n]);
                    let mut start = 0;
                    while let Some(i) = memchr::memchr(b'\n', &pending[start..]) {
                        if tx.send(pending[start..start + i].to_vec()).await.is_err() {
                            return;
                        }
                        start += i + 1;
                    }
                    pending.drain(..start);
                }
            });
        }
    });
}
