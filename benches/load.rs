//! Load driver for `gestured serve`: N simulated gloves streaming 22-channel readings at
//! 100 Hz and M listening clients, against a `gestured serve` child process on loopback
//! (default settings, a fresh bank). Reports
//! readings ingested per second and the time from a gesture's end (the `end` line that
//! closes it) to its `classified` push at each client, p50 and p99.
//!
//! Each glove starts at a random moment in its first second, as independent people would;
//! `--lockstep 1` starts them all at once, so that gestures end together in bursts.
//!
//!     cargo bench --bench load -- [--gloves 200] [--clients 50] [--seconds 20]
//!                                 [--auto-learn 1] [--learn-cpu-pct P] [--lockstep 0]
//!                                 [--spotting 0]
//!
//! `--spotting 1` spots every stream (`serve --spotting`): a letter is then often named
//! before its last reading, so latency is from the last reading of the letter whose end is
//! nearest the push (negative when it came first), each letter timed once per client.
//!
//! `--sweep 1,10,100` runs once per glove count instead (each against a fresh server) and
//! draws latency and readings per second against the gloves into benches/figures.

mod common;

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::{arg, cpu_seconds, percentile, ServerChild};
use gestured::glove::hand::{Performer, LETTERS};
use gestured::glove::synth::{perform, Sampling};
use gestured::plot::{lines, Series};
use gestured::protocol::reading_line;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;

/// A letter and its readings: (t_ms from its start, joint angles).
type Take = (String, Vec<(f64, Vec<f64>)>);

/// One performance of every letter.
fn performances() -> Vec<Take> {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let who = Performer::random(&mut rng);
    LETTERS
        .iter()
        .map(|l| {
            let rec = perform(l, &who, Sampling::default(), &mut rng);
            (l.to_string(), rec.readings().map(|(t, v)| (t, v.to_vec())).collect())
        })
        .collect()
}

async fn call(
    w: &mut tokio::net::tcp::OwnedWriteHalf,
    r: &mut tokio::io::Lines<BufReader<tokio::net::tcp::OwnedReadHalf>>,
    mut m: Value,
    id: &str,
) -> Value {
    m["id"] = json!(id);
    w.write_all(format!("{m}\n").as_bytes()).await.unwrap();
    loop {
        let line = r.next_line().await.unwrap().unwrap();
        let v: Value = serde_json::from_str(&line).unwrap();
        if v["re"] == id {
            return v;
        }
    }
}

/// The string value of `"key":"..."` in a JSON line the server wrote (no escapes in it).
fn field<'a>(line: &'a str, key: &str) -> Option<&'a str> {
    let at = line.find(&format!("\"{key}\":\""))? + key.len() + 4;
    line[at..].split('"').next()
}

/// By stream, its latest letters, numbered, with when each one's last reading goes out.
type LetterEnds = HashMap<String, Vec<(usize, Instant)>>;

/// One run's settings.
#[derive(Clone, Copy)]
struct Load {
    gloves: usize,
    clients: usize,
    seconds: u64,
    auto_learn: bool,
    lockstep: bool,
    learn_cpu_pct: u64,
    spotting: bool,
}

/// What one run measured.
struct Outcome {
    gloves: usize,
    ingested_per_s: f64,
    p50_ms: f64,
    p99_ms: f64,
}

fn main() {
    let load = Load {
        gloves: arg("--gloves", 200) as usize,
        clients: arg("--clients", 50) as usize,
        seconds: arg("--seconds", 20),
        auto_learn: arg("--auto-learn", 1) != 0,
        lockstep: arg("--lockstep", 0) != 0,
        learn_cpu_pct: arg("--learn-cpu-pct", 0),
        spotting: arg("--spotting", 0) != 0,
    };
    let args: Vec<String> = std::env::args().collect();
    let Some(sweep) = args.iter().position(|a| a == "--sweep").and_then(|i| args.get(i + 1)) else {
        run(load);
        return;
    };
    let gloves: Vec<usize> = sweep
        .split(',')
        .map(|g| g.trim().parse().expect("--sweep takes glove counts, comma-separated"))
        .collect();
    let outcomes: Vec<Outcome> = gloves.iter().map(|&gloves| run(Load { gloves, ..load })).collect();
    draw_sweep(&outcomes, load.clients);
}

/// Draws a sweep's latency and throughput against the gloves, x on a log scale.
fn draw_sweep(outcomes: &[Outcome], clients: usize) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/figures");
    let x = |o: &Outcome| (o.gloves as f64).log10();
    let series = |name: &str, y: fn(&Outcome) -> f64| Series {
        name: name.into(),
        points: outcomes.iter().map(|o| (x(o), y(o))).collect(),
    };
    let title = format!("Gloves at 100 Hz, {clients} listening clients");
    let latency = [series("p50", |o| o.p50_ms), series("p99", |o| o.p99_ms)];
    let throughput = [
        series("offered", |o| o.gloves as f64 * 100.0),
        series("ingested", |o| o.ingested_per_s),
    ];
    for (file, y, s) in [
        (
            "scaling-gloves-latency.svg",
            "end to classified at a client, ms",
            &latency,
        ),
        ("scaling-gloves-readings.svg", "readings per second", &throughput),
    ] {
        if let Err(e) = lines(&dir.join(file), &title, "log10 gloves", y, s) {
            eprintln!("could not draw {file}: {e}");
        } else {
            println!("drew benches/figures/{file}");
        }
    }
}

/// Runs one load against a fresh server and prints what it measured.
fn run(load: Load) -> Outcome {
    let Load {
        gloves,
        clients,
        seconds,
        auto_learn,
        lockstep,
        learn_cpu_pct,
        spotting,
    } = load;
    let rt = common::runtime();
    let dir = tempfile::tempdir().unwrap();
    let max_connections = (gloves + clients + 16).to_string();
    // One stream per glove: the limits grow with them.
    let mut flags = vec!["--max-connections", &max_connections, "--max-streams", &max_connections];
    let learn_cpu = (learn_cpu_pct as f64 / 100.0).to_string();
    if learn_cpu_pct > 0 {
        flags.extend(["--learn-cpu", &learn_cpu]);
    }
    if !auto_learn {
        flags.push("--no-auto-learn");
    }
    if spotting {
        flags.push("--spotting");
    }
    let server = ServerChild::start(dir.path(), &flags);
    let pid = server.pid();
    let addr: std::net::SocketAddr = server.addr.parse().unwrap();
    let outcome = rt.block_on(async move {
        // Teach the 14 letters, one example each.
        let perf = Arc::new(performances());
        {
            let (r, mut w) = TcpStream::connect(addr).await.unwrap().into_split();
            let mut r = BufReader::new(r).lines();
            for (letter, readings) in perf.iter() {
                let t: Vec<f64> = readings.iter().map(|x| x.0).collect();
                let v: Vec<&Vec<f64>> = readings.iter().map(|x| &x.1).collect();
                let g = call(&mut w, &mut r, json!({"type":"gesture","t_ms":t,"values":v}), "g").await;
                if let Some(qid) = g["qid"].as_str() {
                    call(&mut w, &mut r, json!({"type":"new","qid":qid,"label":letter}), "n").await;
                }
            }
        }
        // When each stream's last gesture ended, by stream; and, for spotting, when each
        // stream's latest letters end (numbered), from their first reading on.
        let ends: Arc<Mutex<HashMap<String, Instant>>> = Arc::default();
        let letters: Arc<Mutex<LetterEnds>> = Arc::default();
        let latencies: Arc<Mutex<Vec<f64>>> = Arc::default();
        let mut listeners = Vec::new();
        for _ in 0..clients {
            let (ends, latencies) = (Arc::clone(&ends), Arc::clone(&latencies));
            let letters = Arc::clone(&letters);
            let s = TcpStream::connect(addr).await.unwrap();
            listeners.push(tokio::spawn(async move {
                let (r, mut w) = s.into_split();
                w.write_all(b"{\"type\":\"subscribe\",\"topics\":[\"classified\"]}\n").await.unwrap();
                let mut lines = BufReader::new(r).lines();
                // The end each stream's last latency was measured from: a gesture the
                // segmenter closed on stillness before its `end` line is not timed.
                let mut timed: HashMap<String, Instant> = HashMap::new();
                let mut timed_letters: HashMap<String, usize> = HashMap::new();
                while let Ok(Some(line)) = lines.next_line().await {
                    if !line.starts_with("{\"type\":\"classified\"") {
                        continue;
                    }
                    let now = Instant::now();
                    let Some(stream) = field(&line, "stream") else { continue };
                    if spotting {
                        let nearest = letters.lock().unwrap().get(stream).and_then(|l| {
                            l.iter().copied().min_by_key(|&(_, end)| {
                                if end > now { end - now } else { now - end }
                            })
                        });
                        let Some((n, end)) = nearest else { continue };
                        if timed_letters.get(stream).is_none_or(|&last| n > last) {
                            timed_letters.insert(stream.to_string(), n);
                            let ms = if now >= end {
                                (now - end).as_secs_f64() * 1e3
                            } else {
                                -(end - now).as_secs_f64() * 1e3
                            };
                            latencies.lock().unwrap().push(ms);
                        }
                        continue;
                    }
                    let Some(&end) = ends.lock().unwrap().get(stream) else { continue };
                    if timed.insert(stream.to_string(), end) != Some(end) {
                        latencies.lock().unwrap().push((now - end).as_secs_f64() * 1e3);
                    }
                }
            }));
        }
        let deadline = Instant::now() + Duration::from_secs(seconds);
        let mut drivers = Vec::new();
        let mut starts = ChaCha8Rng::seed_from_u64(5);
        for g in 0..gloves {
            let (perf, ends, letters) = (Arc::clone(&perf), Arc::clone(&ends), Arc::clone(&letters));
            let delay = if lockstep { 0 } else { starts.gen_range(0..1000u64) };
            drivers.push(tokio::spawn(async move {
                tokio::time::sleep(Duration::from_millis(delay)).await;
                let stream = format!("glove-{g}");
                let s = TcpStream::connect(addr).await.unwrap();
                let (r, mut w) = s.into_split();
                // Drain replies and pushes.
                tokio::spawn(async move {
                    let mut lines = BufReader::new(r).lines();
                    while let Ok(Some(_)) = lines.next_line().await {}
                });
                w.write_all(b"{\"type\":\"subscribe\",\"topics\":[]}\n").await.unwrap();
                let mut seq = 0u64;
                let mut tick = tokio::time::interval(Duration::from_millis(10));
                tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
                let t0 = Instant::now();
                let mut k = g;
                while Instant::now() < deadline {
                    let (_, readings) = &perf[k % perf.len()];
                    k += 1;
                    if spotting {
                        // Its last reading goes out some 10 ms a reading from now.
                        let end = Instant::now() + Duration::from_millis(10 * readings.len() as u64);
                        let mut all = letters.lock().unwrap();
                        let mine = all.entry(stream.clone()).or_default();
                        mine.push((k, end));
                        if mine.len() > 3 {
                            mine.remove(0);
                        }
                    }
                    for (_, v) in readings {
                        tick.tick().await;
                        seq += 1;
                        let t_ms = t0.elapsed().as_secs_f64() * 1e3;
                        // As the collector makes it, so that the driver takes little of the CPU
                        // it shares with the server.
                        let mut line = reading_line(&stream, seq, t_ms, v);
                        line.push('\n');
                        if w.write_all(line.as_bytes()).await.is_err() {
                            return seq;
                        }
                    }
                    ends.lock().unwrap().insert(stream.clone(), Instant::now());
                    let _ = w.write_all(format!("{{\"type\":\"end\",\"stream\":\"{stream}\"}}\n").as_bytes()).await;
                }
                seq
            }));
        }
        let started = Instant::now();
        let cpu_before = (cpu_seconds(pid), cpu_seconds(std::process::id()));
        let mut sent = 0u64;
        for d in drivers {
            sent += d.await.unwrap();
        }
        let elapsed = started.elapsed().as_secs_f64();
        let server_cpu = (cpu_seconds(pid) - cpu_before.0) / elapsed;
        let driver_cpu = (cpu_seconds(std::process::id()) - cpu_before.1) / elapsed;
        tokio::time::sleep(Duration::from_millis(500)).await;
        let stats = {
            let (r, mut w) = TcpStream::connect(addr).await.unwrap().into_split();
            let mut r = BufReader::new(r).lines();
            call(&mut w, &mut r, json!({"type":"stats"}), "s").await
        };
        let mut lat = latencies.lock().unwrap().clone();
        lat.sort_by(f64::total_cmp);
        println!(
            "{gloves} gloves at 100 Hz{}{}, {clients} listening clients, {elapsed:.1} s: sent {sent} readings, server ingested {} ({:.0}/s); {} gestures classified; latency {} → classified at a client over {} deliveries: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            if lockstep { " in lockstep" } else { "" },
            if spotting { ", spotting" } else { "" },
            stats["readings"],
            stats["readings"].as_f64().unwrap_or(0.0) / elapsed,
            stats["gestures"].as_u64().unwrap_or(0).saturating_sub(perf.len() as u64),
            if spotting { "letter's last reading" } else { "end" },
            lat.len(),
            percentile(&lat, 0.5),
            percentile(&lat, 0.99),
            lat.last().copied().unwrap_or(f64::NAN),
        );
        println!(
            "CPU: server {:.0}%, driver {:.0}% of one core; learned from recognitions {}, skipped {}",
            server_cpu * 100.0,
            driver_cpu * 100.0,
            stats["auto_learned"],
            stats["auto_skipped"]
        );
        for l in listeners {
            l.abort();
        }
        Outcome {
            gloves,
            ingested_per_s: stats["readings"].as_f64().unwrap_or(0.0) / elapsed,
            p50_ms: percentile(&lat, 0.5),
            p99_ms: percentile(&lat, 0.99),
        }
    });
    drop(server);
    outcome
}
