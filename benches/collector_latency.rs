//! Latency the collector adds: from a record's terminator written on a real pty to the
//! reading's line arriving on a loopback TCP socket, p50 and p99, with `gestured collect`
//! as a child process, as it runs on a serial host.
//!
//!     cargo bench --bench collector_latency -- [--records 5000] [--rate 1000] [--relay 1]
//!
//! `--relay 1` puts a bare relay in the collector's place, a thread doing blocking reads of
//! the pty and one socket write per record: the floor that the pty, the scheduler and
//! loopback TCP set on this machine, for comparison.
//!
//! The glove side is minimal: it answers `?S` and then writes one 22-sensor record every
//! 1/rate s, noting when each terminator was written.

mod common;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::{arg, percentile};
use gestured::glove::protocol::{encode_record, Record};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt};
use tokio_serial::SerialPort;

/// Reads the pty with blocking reads and writes a `{"seq":N}` line per record terminator.
fn bare_relay(path: &str, addr: &str, records: usize) {
    use std::io::{Read, Write};
    let mut pty = std::fs::File::open(path).unwrap();
    let mut out = std::net::TcpStream::connect(addr).unwrap();
    out.set_nodelay(true).unwrap();
    let (mut buf, mut seq) = ([0u8; 4096], 0usize);
    while seq < records {
        let n = pty.read(&mut buf).unwrap();
        for _ in buf[..n].iter().filter(|&&b| b == 0) {
            seq += 1;
            out.write_all(format!("{{\"seq\":{seq}}}\n").as_bytes()).unwrap();
        }
    }
}

fn main() {
    let records = arg("--records", 5000) as usize;
    let rate = arg("--rate", 1000) as f64;
    let relay = arg("--relay", 0) != 0;
    let rt = common::runtime();
    rt.block_on(async move {
        let (mut master, slave) = tokio_serial::SerialStream::pair().unwrap();
        let path = slave.name().unwrap();
        let sink = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = sink.local_addr().unwrap().to_string();
        let written: Arc<Mutex<Vec<Instant>>> = Arc::default();
        let arrived: Arc<Mutex<Vec<(u64, Instant)>>> = Arc::default();
        {
            let arrived = Arc::clone(&arrived);
            tokio::spawn(async move {
                let (conn, _) = sink.accept().await.unwrap();
                let mut lines = tokio::io::BufReader::new(conn).lines();
                while let Ok(Some(line)) = lines.next_line().await {
                    let now = Instant::now();
                    if let Some(i) = line.find("\"seq\":") {
                        let seq: u64 = line[i + 6..].split(|c: char| !c.is_ascii_digit()).next().unwrap().parse().unwrap();
                        arrived.lock().unwrap().push((seq, now));
                    }
                }
            });
        }
        let mut collector = if relay {
            std::thread::spawn(move || bare_relay(&path, &addr, records));
            None
        } else {
            let child = tokio::process::Command::new(env!("CARGO_BIN_EXE_gestured"))
                .args(["collect", "--port", &path, "--server", &addr])
                .args(["--max-readings", &records.to_string(), "--rate", &rate.to_string()])
                .env("RUST_LOG", "error")
                .kill_on_drop(true)
                .spawn()
                .expect("start gestured collect");
            Some(child)
        };
        // The glove: answer ?S, wait for S, then stream (the relay asks nothing).
        let mut buf = [0u8; 64];
        let mut seen = Vec::new();
        while collector.is_some() {
            let n = master.read(&mut buf).await.unwrap();
            seen.extend_from_slice(&buf[..n]);
            if let Some(i) = seen.windows(2).position(|w| w == b"?S") {
                master.write_all(&[b'?', b'S', 22, 0]).await.unwrap();
                seen.drain(..i + 2);
            }
            if seen.contains(&b'S') {
                break;
            }
        }
        let record = encode_record(&Record {
            head: b'S',
            values: (1..=22).collect(),
            timestamp: None,
            status: None,
        });
        let period = Duration::from_secs_f64(1.0 / rate);
        let mut next = Instant::now();
        for _ in 0..records + 50 {
            next += period;
            tokio::time::sleep_until(next.into()).await;
            written.lock().unwrap().push(Instant::now());
            master.write_all(&record).await.unwrap();
        }
        if let Some(c) = collector.as_mut() {
            let status = c.wait().await.unwrap();
            assert!(status.success(), "gestured collect failed: {status}");
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
        let written = written.lock().unwrap().clone();
        let mut lat: Vec<f64> = arrived
            .lock()
            .unwrap()
            .iter()
            .filter_map(|(seq, t)| written.get(*seq as usize - 1).map(|w| t.duration_since(*w).as_secs_f64() * 1e6))
            .collect();
        lat.sort_by(f64::total_cmp);
        let p = |q: f64| percentile(&lat, q);
        println!(
            "{}{} records at {rate} Hz over a pty, {} delivered: terminator written -> line received on TCP: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
            if relay { "bare relay: " } else { "" },
            records,
            lat.len(),
            p(0.5),
            p(0.99),
            lat.last().unwrap(),
        );
        drop(slave);
    });
}
