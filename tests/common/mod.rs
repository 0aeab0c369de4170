//! Helpers for tests that talk to a real server over real sockets.
#![allow(dead_code)]

pub mod child;
pub mod proc;

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use gestured::core::config::Preset;
use gestured::core::recording::Recording;
use gestured::glove::hand::Performer;
use gestured::glove::synth::{perform, Sampling};
use gestured::server::{self, ServerConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// Whether this is a CI run (the CI variable set), where a test may not skip.
pub fn under_ci() -> bool {
    std::env::var_os("CI").is_some_and(|v| !v.is_empty())
}

/// Skips the calling test, saying why on stderr, or fails it under CI.
pub fn skip(why: &str) {
    assert!(!under_ci(), "cannot skip under CI: {why}");
    eprintln!("skipped: {why}");
}

/// The recorded data set `name` in ../shared/data, or None, saying so, where it is absent
/// (tests on the real recordings skip then; under CI they fail).
pub fn shared_data(name: &str) -> Option<gestured::dataset::Dataset> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data").join(name);
    if !dir.is_dir() {
        skip(&format!("{} is absent", dir.display()));
        return None;
    }
    Some(gestured::dataset::load(&dir).expect("data set loads"))
}

/// A server running in this process on a port-0 listener.
pub struct TestServer {
    pub addr: SocketAddr,
    /// The web page's address, when started with one.
    pub http: Option<SocketAddr>,
    stop: Option<oneshot::Sender<()>>,
    task: Option<JoinHandle<anyhow::Result<gestured::core::bank::Bank>>>,
}

impl TestServer {
    pub async fn start(bank: &Path) -> Self {
        Self::start_with(ServerConfig::new(bank.to_path_buf())).await
    }

    pub async fn start_with(config: ServerConfig) -> Self {
        Self::start_on("127.0.0.1:0", config).await
    }

    /// On a given address (to restart on the same port).
    pub async fn start_on(addr: &str, mut config: ServerConfig) -> Self {
        // Background retraining would make models change between a test's steps.
        config.recognizer.idle_retrain_after = Duration::from_secs(3600);
        Self::start_exact(addr, config).await
    }

    /// With exactly this configuration (idle retraining as it says).
    pub async fn start_exact(addr: &str, config: ServerConfig) -> Self {
        Self::start_full(addr, None, config).await
    }

    /// With the web page too, on a port of its own.
    pub async fn start_web(mut config: ServerConfig) -> Self {
        config.recognizer.idle_retrain_after = Duration::from_secs(3600);
        Self::start_full("127.0.0.1:0", Some("127.0.0.1:0"), config).await
    }

    /// On these addresses, with the web page where `http` says.
    pub async fn start_full(addr: &str, http: Option<&str>, config: ServerConfig) -> Self {
        let listener = TcpListener::bind(addr).await.unwrap();
        let addr = listener.local_addr().unwrap();
        let web = match http {
            Some(h) => Some(TcpListener::bind(h).await.unwrap()),
            None => None,
        };
        let http = web.as_ref().map(|w| w.local_addr().unwrap());
        let (tx, rx) = oneshot::channel();
        let encoder = Arc::new(gestured::assets::default_encoder());
        let model = Preset::Default.config();
        let task = tokio::spawn(async move {
            let mut loaded = server::Server::load(encoder, &model, config)?;
            if let Some(web) = web {
                loaded = loaded.with_http(web);
            }
            loaded
                .serve(listener, async {
                    let _ = rx.await;
                })
                .await
        });
        Self {
            addr,
            http,
            stop: Some(tx),
            task: Some(task),
        }
    }

    /// Stops the server gracefully and returns its bank.
    pub async fn stop(mut self) -> gestured::core::bank::Bank {
        let _ = self.stop.take().unwrap().send(());
        self.task.take().unwrap().await.unwrap().unwrap()
    }
}

/// A line-protocol client.
pub struct Client {
    reader: BufReader<OwnedReadHalf>,
    writer: OwnedWriteHalf,
    /// Messages read while looking for another, oldest first.
    backlog: std::collections::VecDeque<Value>,
}

pub const TIMEOUT: Duration = Duration::from_secs(10);

impl Client {
    /// Connects and reads the server's hello.
    pub async fn connect(addr: SocketAddr) -> (Self, Value) {
        let s = TcpStream::connect(addr).await.unwrap();
        let (r, w) = s.into_split();
        let mut c = Self {
            reader: BufReader::new(r),
            writer: w,
            backlog: Default::default(),
        };
        let hello = c.recv().await.expect("hello");
        assert_eq!(hello["type"], "hello", "{hello}");
        (c, hello)
    }

    /// Connects as the collector of `stream`, past its hello.
    pub async fn collector(addr: SocketAddr, stream: &str) -> Self {
        let (mut c, _) = Self::connect(addr).await;
        let r = c
            .call(json!({"type":"hello","proto":1,"role":"collector","name":stream}), "h")
            .await;
        assert_eq!(r["type"], "ok", "{r}");
        c
    }

    pub async fn send_raw(&mut self, bytes: &[u8]) {
        self.writer.write_all(bytes).await.unwrap();
    }

    pub async fn send(&mut self, v: Value) {
        let mut line = v.to_string();
        line.push('\n');
        self.writer.write_all(line.as_bytes()).await.unwrap();
    }

    /// The next message, or `None` on EOF or timeout.
    pub async fn recv(&mut self) -> Option<Value> {
        if let Some(m) = self.backlog.pop_front() {
            return Some(m);
        }
        self.read().await
    }

    async fn read(&mut self) -> Option<Value> {
        let mut line = String::new();
        match tokio::time::timeout(TIMEOUT, self.reader.read_line(&mut line)).await {
            Ok(Ok(0)) | Err(_) | Ok(Err(_)) => None,
            Ok(Ok(_)) => Some(serde_json::from_str(&line).unwrap_or_else(|e| panic!("bad line {line:?}: {e}"))),
        }
    }

    /// The first message matching `want`, keeping the others for later.
    async fn find(&mut self, what: &str, want: impl Fn(&Value) -> bool) -> Value {
        if let Some(i) = self.backlog.iter().position(&want) {
            return self.backlog.remove(i).unwrap();
        }
        loop {
            let m = self.read().await.unwrap_or_else(|| panic!("no {what}"));
            if want(&m) {
                return m;
            }
            self.backlog.push_back(m);
        }
    }

    /// Messages read while looking for others and not taken yet, oldest first.
    pub fn pending(&self) -> &std::collections::VecDeque<Value> {
        &self.backlog
    }

    /// The next message of type `t`, keeping others for later.
    pub async fn recv_type(&mut self, t: &str) -> Value {
        self.find(&format!("{t} message"), |m| m["type"] == t).await
    }

    /// The reply to request `id`, keeping pushes for later.
    pub async fn reply(&mut self, id: &str) -> Value {
        self.find(&format!("reply to {id}"), |m| m["re"] == id).await
    }

    /// Sends a request with an id and waits for its reply.
    pub async fn call(&mut self, mut v: Value, id: &str) -> Value {
        v["id"] = json!(id);
        self.send(v).await;
        self.reply(id).await
    }
}

/// One performance of `letter` padded with rest, as (t_ms, values) from `t0`.
pub fn letter_stream(letter: &str, performer_seed: u64, take_seed: u64, t0: f64) -> Vec<(f64, Vec<f64>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(performer_seed);
    let who = Performer::random(&mut rng);
    let mut rng = ChaCha8Rng::seed_from_u64(take_seed);
    let rec: Recording = perform(letter, &who, Sampling::default(), &mut rng);
    let mut out: Vec<(f64, Vec<f64>)> = rec.readings().map(|(t, v)| (t0 + t, v.to_vec())).collect();
    // 900 ms of stillness after it, so the segmenter ends the gesture.
    let (last_t, last_v) = out.last().cloned().unwrap();
    for i in 1..=90 {
        out.push((last_t + i as f64 * 10.0, last_v.clone()));
    }
    out
}

/// Sends readings in batches of 50.
pub async fn send_readings(c: &mut Client, stream: &str, readings: &[(f64, Vec<f64>)], seq0: u64) -> u64 {
    let mut seq = seq0;
    for chunk in readings.chunks(50) {
        let items: Vec<Value> = chunk
            .iter()
            .map(|(t, v)| {
                seq += 1;
                json!({ "seq": seq, "t_ms": t, "values": v })
            })
            .collect();
        c.send(json!({ "type": "readings", "stream": stream, "items": items }))
            .await;
    }
    seq
}

/// A `gesture` request carrying these readings.
pub fn gesture_request(stream: &str, readings: &[(f64, Vec<f64>)]) -> Value {
    let t: Vec<f64> = readings.iter().map(|r| r.0).collect();
    let v: Vec<&Vec<f64>> = readings.iter().map(|r| &r.1).collect();
    json!({"type":"gesture","stream":stream,"t_ms":t,"values":v})
}

/// The gesture names in a `list` reply.
pub fn gesture_names(list: &Value) -> Vec<String> {
    list["gestures"]
        .as_array()
        .unwrap_or_else(|| panic!("a list reply: {list}"))
        .iter()
        .map(|g| g["name"].as_str().unwrap().to_string())
        .collect()
}
