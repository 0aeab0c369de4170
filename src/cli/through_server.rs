//! `gestured eval --through-server`: the few-shot protocol measured as a user meets it. Each
//! split gets a `gestured serve` process of its own, with an empty bank and no codebook;
//! its takes are streamed as readings of a declared device between start and end, the
//! training takes taught by answering the queries they raise (or, where the server was
//! certain, by undo with the label, as a user corrects one), and the test takes counted
//! by what the `classified` pushes say.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use gestured::core::bank::confidence;
use gestured::core::config::Config;
use gestured::core::recording::Recording;
use gestured::dataset::Dataset;
use gestured::eval::{EvalError, Split, SplitResult};
use gestured::protocol::{Device, Message, ReadingItem, Request, Role};
use serde_json::Value;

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

/// A connection to the server, speaking its protocol in its types.
struct Conn {
    reader: BufReader<TcpStream>,
    writer: TcpStream,
    next_id: u64,
    /// Pushes read while waiting for a reply.
    pushes: VecDeque<Message>,
}

impl Conn {
    fn connect(addr: &str) -> Result<Self, EvalError> {
        let stream = TcpStream::connect(addr).map_err(err)?;
        stream.set_read_timeout(Some(REPLY_TIMEOUT)).map_err(err)?;
        stream.set_nodelay(true).map_err(err)?;
        let mut c = Self {
            reader: BufReader::new(stream.try_clone().map_err(err)?),
            writer: stream,
            next_id: 1,
            pushes: VecDeque::new(),
        };
        match c.read()? {
            Message::Hello { .. } => Ok(c),
            other => Err(err(format!("the server's first message was {other:?}"))),
        }
    }

    fn read(&mut self) -> Result<Message, EvalError> {
        let mut line = String::new();
        match self.reader.read_line(&mut line) {
            Ok(0) => Err(err("the server closed the connection")),
            Ok(_) => serde_json::from_str(&line).map_err(|e| err(format!("{e} in {line:?}"))),
            Err(e) => Err(err(e)),
        }
    }

    /// Sends `r` with an id; the id.
    fn send(&mut self, r: &Request) -> Result<u64, EvalError> {
        let id = self.next_id;
        self.next_id += 1;
        let mut v = serde_json::to_value(r).expect("requests serialise");
        v["id"] = Value::from(id);
        let mut line = v.to_string();
        line.push('\n');
        self.writer.write_all(line.as_bytes()).map_err(err)?;
        Ok(id)
    }

    /// The first message `want` takes, from the pushes kept or as read; pushes read
    /// meanwhile are kept for later.
    fn wait(&mut self, want: impl Fn(&Message) -> bool) -> Result<Message, EvalError> {
        if let Some(i) = self.pushes.iter().position(&want) {
            return Ok(self.pushes.remove(i).expect("found"));
        }
        loop {
            match self.read()? {
                m if want(&m) => return Ok(m),
                m if m.topic().is_some() => self.pushes.push_back(m),
                _ => {}
            }
        }
    }

    /// The details of the reply to request `id`; an error reply is an error.
    fn reply(&mut self, id: u64) -> Result<serde_json::Map<String, Value>, EvalError> {
        let re = Some(Value::from(id));
        match self.wait(|m| matches!(m, Message::Ok { re: r, .. } | Message::Error { re: r, .. } if *r == re))? {
            Message::Ok { detail, .. } => Ok(detail),
            Message::Error { code, message, .. } => Err(err(format!("{code:?}: {message}"))),
            _ => unreachable!("a reply"),
        }
    }

    fn call(&mut self, r: &Request) -> Result<serde_json::Map<String, Value>, EvalError> {
        let id = self.send(r)?;
        self.reply(id)
    }

    /// The next `classified` push.
    fn classified(&mut self) -> Result<Message, EvalError> {
        self.wait(|m| matches!(m, Message::Classified { .. }))
    }

    /// Streams `take` between start and end, from reading `seq` on; the push classifying it.
    fn perform(&mut self, take: &Recording, seq: &mut u64, t0: f64) -> Result<Message, EvalError> {
        let stream = STREAM.to_string();
        self.call(&Request::Start {
            stream: stream.clone(),
            seq: None,
        })?;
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
            self.send(&Request::Readings {
                stream: stream.clone(),
                items: chunk.to_vec(),
            })?;
        }
        self.call(&Request::End { stream, seq: None })?;
        self.classified()
    }
}

/// Runs one split through a server of its own, configured by the file `config`.
pub fn run_split(data: &Dataset, config: &Path, split: &Split) -> Result<SplitResult, EvalError> {
    let t_start = Instant::now();
    let served = Served::start(config, split)?;
    let mut c = Conn::connect(&served.addr)?;
    let device = Device {
        name: data.name.clone(),
        channels: data.channels.clone(),
        units: None,
        rate_hz: None,
    };
    c.call(&Request::Hello {
        proto: gestured::protocol::PROTO_VERSION,
        role: Role::Collector,
        name: Some(STREAM.into()),
        token: None,
        wall_ms: None,
        session: Some("eval".into()),
        device: Some(device),
        require_empty_bank: true,
        _server: None,
    })?;
    let (mut seq, mut t0) = (0u64, 0.0);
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
            let m = c.perform(take, &mut seq, advance(take))?;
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
            c.call(&r)?;
        }
    }
    let taught = split.k * split.train.len();
    // The codebook is fitted again once the stream is idle; wait for the fit on them all.
    let deadline = Instant::now() + REPLY_TIMEOUT;
    let mut resample_hz = 0.0;
    loop {
        let info = c.call(&Request::Codebook {})?;
        resample_hz = info.get("resample_hz").and_then(Value::as_f64).unwrap_or(resample_hz);
        if info.get("fitted_on").and_then(Value::as_u64) == Some(taught as u64) {
            break;
        }
        if Instant::now() > deadline {
            return Err(err(format!(
                "the codebook was not fitted on the {taught} examples: {info:?}"
            )));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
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
            } = c.perform(take, &mut seq, advance(take))?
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
