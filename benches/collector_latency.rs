//! Latency the collector adds: from a record's terminator written on a real pty to the
//! reading's line arriving on a loopback TCP socket, p50 and p99.
//!
//!     cargo bench --bench collector_latency -- [--records 5000] [--rate 1000]
//!
//! The glove side is minimal: it answers `?S` and then writes one 22-sensor record every
//! 1/rate s, noting when each terminator was written.

mod common;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::{arg, percentile};
use gestured::collector::{self, CollectorConfig};
use gestured::glove::protocol::{encode_record, Record};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt};
use tokio_serial::SerialPort;

fn main() {
    let records = arg("--records", 5000) as usize;
    let rate = arg("--rate", 1000) as f64;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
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
        let mut config = CollectorConfig::new(path.into(), addr);
        config.max_readings = records as u64;
        config.rate_hz = rate;
        let collector = tokio::spawn(collector::run(config));
        // The glove: answer ?S, wait for S, then stream.
        let mut buf = [0u8; 64];
        let mut seen = Vec::new();
        loop {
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
            master.write_all(&record).await.unwrap();
            written.lock().unwrap().push(Instant::now());
        }
        let stats = collector.await.unwrap().unwrap();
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
            "{} records at {rate} Hz over a pty, {} delivered: terminator written -> line received on TCP: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs (dropped {})",
            records,
            lat.len(),
            p(0.5),
            p(0.99),
            lat.last().unwrap(),
            stats.dropped
        );
        drop(slave);
    });
}
