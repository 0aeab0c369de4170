//! `gestured eval --through-server`: the few-shot protocol measured as a user meets it. Each
//! split gets a `gestured serve` process of its own, with an empty bank and no codebook;
//! its takes are streamed as readings of a declared device between start and end, the
//! training takes taught by answering the queries they raise (or, where the server was
//! certain, by undo with the label, as a user corrects one), and the test takes counted
//! by what the `classified` pushes say.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use gestured::core::bank::confidence;
use gestured::core::config::Config;
use gestured::core::recording::Recording;
use gestured::dataset::Dataset;
use gestured::eval::{EvalError, Split, SplitResult};
use gestured::protocol::reply::{CodebookInfo, Ended, Started, Taught, Undone};
use gestured::protocol::{Device, Message, ReadingItem, Request, Role};
use gestured::remote::{Client, Hello};

/// How long any one answer from the server may take.
const REPLY_TIMEOUT: Duration = Duration::from_secs(60);
/// Readings per `readings` line.
const BATCH: usize = 50;
const STREAM: &str = "eval";

fn err(e: impl std::fmt::Display) -> EvalError {
    EvalError::Pipeline(format!("through the server: {e}"))
}

/// A `gestured serve` process on a bank directory of its own, both gone when dropped.
struct Served {
    child: Child,
    dir: PathBuf,
    addr: String,
}

impl Served {
    fn start(config: &Path, split: &Split) -> Result<Self, EvalError> {
        let dir = std::env::temp_dir().join(format!(
            "gestured-through-server-{}-{}-{}",
            std::process::id(),
            split.repeat,
            split.k
        ));
        let _ = std::fs::remove_dir_all(&dir);
        let exe = std::env::current_exe().map_err(err)?;
        let mut child = Command::new(exe)
            .args([
                "serve",
                "--listen",
                "127.0.0.1:0",
                "--no-auto-learn",
                "--no-batch-retrain",
            ])
            .args(["--query-ttl-s", "86400", "--config"])
            .arg(config)
            .arg("--bank")
            .arg(&dir)
            .env("RUST_LOG", "error")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(err)?;
        let mut lines = BufReader::new(child.stderr.take().expect("piped")).lines();
        let addr = loop {
            match lines.next() {
                Some(Ok(line)) => match line.strip_prefix("gestured: listening on ") {
                    Some(a) => break a.trim().to_string(),
                    None => continue,
                },
                _ => {
                    let _ = child.kill();
                    return Err(err("the server stopped before it listened"));
                }
            }
        };
        std::thread::spawn(move || lines.for_each(drop));
        Ok(Self { child, dir, addr })
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// The client's connection, and the readings it streams.
struct Conn {
    client: Client,
    seq: u64,
}

impl Conn {
    async fn call<R: serde::de::DeserializeOwned>(&mut self, r: Request) -> Result<R, EvalError> {
        self.client.call(r).await.map_err(err)
    }

    /// Streams `take` between start and end; the push classifying it.
    async fn perform(&mut self, take: &Recording, t0: f64) -> Result<Message, EvalError> {
        let stream = STREAM.to_string();
        let _: Started = self
            .call(Request::Start {
                stream: stream.clone(),
                seq: None,
            })
            .await?;
        let seq = &mut self.seq;
        let items: Vec<ReadingItem> = take
            .readings()
            .map(|(t, v)| {
                *seq += 1;
                ReadingItem {
                    seq: *seq,
                    t_ms: t0 + t,
                    values: v.to_vec(),
                }
            })
            .collect();
        for chunk in items.chunks(BATCH) {
            let readings = Request::Readings {
                stream: stream.clone(),
                items: chunk.to_vec(),
            };
            self.client.send(&readings).await.map_err(err)?;
        }
        let _: Ended = self.call(Request::End { stream, seq: None }).await?;
        self.client
            .wait(|m| matches!(m, Message::Classified { .. }))
            .await
            .map_err(err)
    }
}

/// Runs one split through a server of its own, configured by the file `config`.
pub fn run_split(data: &Dataset, config: &Path, split: &Split) -> Result<SplitResult, EvalError> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(err)?;
    runtime.block_on(run_split_on(data, config, split))
}

async fn run_split_on(data: &Dataset, config: &Path, split: &Split) -> Result<SplitResult, EvalError> {
    let t_start = Instant::now();
    let served = Served::start(config, split)?;
    let client = Client::connect(served.addr.as_str()).await.map_err(err)?;
    let mut c = Conn {
        client: client.with_timeout(REPLY_TIMEOUT),
        seq: 0,
    };
    let device = Device {
        name: data.name.clone(),
        channels: data.channels.clone(),
        units: None,
        rate_hz: None,
    };
    let hello = Hello::new(Role::Collector)
        .name(STREAM)
        .session("eval")
        .device(device)
        .require_empty_bank();
    c.client.hello(hello).await.map_err(err)?;
    let mut t0 = 0.0;
    let mut advance = |take: &Recording| {
        let at = t0;
        t0 += take.span_ms() + 1000.0;
        at
    };
    // Round robin over the classes, as `gestured eval` teaches.
    let label = |c: usize| format!("c{c}");
    for round in 0..split.k {
        for (class, takes) in split.train.iter().enumerate() {
            let take = &data.takes[takes[round]].recording;
            let m = c.perform(take, advance(take)).await?;
            let Message::Classified { qid, .. } = m else {
                unreachable!("classified")
            };
            let (new, label) = (round == 0, label(class));
            let r = match qid {
                Some(qid) if new => Request::New {
                    qid,
                    label,
                    action: None,
                },
                Some(qid) => Request::Correct { qid, label },
                None => Request::Undo {
                    stream: Some(STREAM.into()),
                    label: Some(label),
                    new,
                    action: None,
                },
            };
            match r {
                Request::Undo { .. } => c.call::<Undone>(r).await.map(drop)?,
                answer => c.call::<Taught>(answer).await.map(drop)?,
            };
        }
    }
    let taught = split.k * split.train.len();
    // The codebook is fitted again once the stream is idle; wait for the fit on them all.
    let deadline = Instant::now() + REPLY_TIMEOUT;
    let resample_hz = loop {
        let info: CodebookInfo = c.call(Request::Codebook {}).await?;
        if info.fitted_on == Some(taught) {
            break info.resample_hz;
        }
        if Instant::now() > deadline {
            return Err(err(format!(
                "the codebook was not fitted on the {taught} examples: {info:?}"
            )));
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let train_s = t_start.elapsed().as_secs_f64();
    let t_test = Instant::now();
    let classes = split.test.len();
    let (mut correct, mut tested, mut vs) = (0, 0, Vec::new());
    let mut confusion = vec![vec![0; classes]; classes];
    for (class, takes) in split.test.iter().enumerate() {
        for &i in takes {
            let take = &data.takes[i].recording;
            let Message::Classified {
                gesture, candidates, ..
            } = c.perform(take, advance(take)).await?
            else {
                unreachable!("classified")
            };
            let got = gesture
                .as_deref()
                .and_then(|g| g.strip_prefix('c'))
                .and_then(|n| n.parse::<usize>().ok());
            tested += 1;
            if let Some(got) = got.filter(|&g| g < classes) {
                confusion[class][got] += 1;
                correct += usize::from(got == class);
            }
            // V against the true class, from the five best the push carries.
            let scores: Vec<f64> = candidates.iter().map(|c| c.score).collect();
            vs.push(match candidates.iter().position(|c| c.gesture == label(class)) {
                Some(at) => confidence(&scores, at),
                None => f64::INFINITY,
            });
        }
    }
    Ok(SplitResult {
        repeat: split.repeat,
        k: split.k,
        tested,
        correct,
        v: vs,
        confusion,
        dtw_correct: None,
        resample_hz,
        codebook_s: 0.0,
        train_s,
        score_s: t_test.elapsed().as_secs_f64(),
    })
}

/// Writes `config` where the servers can read it; removed when dropped.
pub struct ConfigFile(pub PathBuf);

impl ConfigFile {
    pub fn write(config: &Config) -> anyhow::Result<Self> {
        let path = std::env::temp_dir().join(format!("gestured-through-server-{}.json", std::process::id()));
        std::fs::write(&path, serde_json::to_vec(config)?)?;
        Ok(Self(path))
    }
}

impl Drop for ConfigFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}
