//! `gestured client`: an interactive terminal client for the labelling loop. It shows each
//! classification and query as it arrives and answers with a short line; it reconnects
//! when the server goes away.
//!
//! The command language is parsed by [`parse`], which knows nothing of sockets.

use std::time::Duration;

use serde_json::{json, Value};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;

/// The help text.
pub const HELP: &str = "\
answers, to the newest open query (or to qN, said first: `q18 n wave`):
  y | <enter>           confirm the guess
  1..5                  pick candidate N
  c NAME                correct: it was the known gesture NAME
  n NAME [COMMAND...]   new gesture NAME, optionally with an action command
  queries               the open queries, with their streams
the bank:
  list [FROM]           the gestures (100 at a time, from number FROM)
  show NAME             one gesture and its examples
  rename OLD NEW        rename a gesture
  delete NAME           delete a gesture
  bind NAME COMMAND...  bind an action (a command line sent to the robot endpoint)
  unbind NAME           remove the action
  retrain NAME          batch-retrain from random starts, keep it if better
learning from recognitions (on the only stream, or on @STREAM, said first):
  undo [NAME]           the last recognition was wrong (it was NAME): take it back
  undo new NAME [COMMAND...]
                        it was a gesture not taught yet: take it back, name it NAME
  forget NAME ID        remove example ID (from show) of gesture NAME
  auto on|off [NAME]    learn from certain recognitions, for the bank or gesture NAME
how gestures are cut (for every stream, or for @STREAM, said first; kept by the server):
  spotting on|off|default
                        on: find taught gestures with no pause between them; off: at
                        stillness; default: as the server (or its command line) says
  spotting              how each stream is cut now
  stats | codebook | ping
  {...}                 any JSON request, as is
  help | quit";

/// An open query, as the client knows it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Query {
    /// Its id.
    pub qid: String,
    /// The stream the gesture came from.
    pub stream: String,
    /// Its candidates, best first.
    pub candidates: Vec<String>,
    /// Its guess, the gesture a confirmation adds to.
    pub guess: Option<String>,
}

/// What the client knows of the server: the open queries, oldest first, and the streams
/// it has seen recognitions on.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Seen {
    /// Open queries, oldest first.
    pub queries: Vec<Query>,
    /// Streams recognitions came from, lately.
    pub streams: Vec<String>,
}

/// The prefix of an answer's request id: its reply says which query it closed.
const ANSWER_ID: &str = "answer:";

impl Seen {
    /// Follows a push or reply from the server.
    pub fn follow(&mut self, m: &Value) {
        match m["type"].as_str() {
            Some("query") => {
                let Some(qid) = m["qid"].as_str() else { return };
                self.queries.push(Query {
                    qid: qid.to_string(),
                    stream: m["stream"].as_str().unwrap_or("?").to_string(),
                    candidates: m["candidates"]
                        .as_array()
                        .map(|c| {
                            c.iter()
                                .filter_map(|c| c["gesture"].as_str().map(String::from))
                                .collect()
                        })
                        .unwrap_or_default(),
                    guess: m["best"].as_str().map(String::from),
                });
            }
            Some("classified") => {
                if let Some(stream) = m["stream"].as_str() {
                    if !self.streams.iter().any(|s| s == stream) {
                        self.streams.push(stream.to_string());
                    }
                }
            }
            Some("bank") => self.bank_changed(m),
            _ => {}
        }
        // The reply to an answer closes its query, whatever it says: answered now, before,
        // or expired.
        if let Some(qid) = m["re"].as_str().and_then(|re| re.strip_prefix(ANSWER_ID)) {
            self.queries.retain(|q| q.qid != qid);
        }
    }

    /// Forgets everything (the connection was lost: the server's state may have moved on).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Follows a `bank` push: a renamed gesture keeps its place among the candidates under
    /// its new name, a deleted one leaves them (and is no guess any more), as the server
    /// has it.
    pub fn bank_changed(&mut self, m: &Value) {
        let (Some(event), Some(gesture)) = (m["event"].as_str(), m["gesture"].as_str()) else {
            return;
        };
        for q in &mut self.queries {
            match (event, m["to"].as_str()) {
                ("renamed", Some(to)) => {
                    for name in q.candidates.iter_mut().chain(q.guess.as_mut()) {
                        if name == gesture {
                            *name = to.to_string();
                        }
                    }
                }
                ("deleted", _) => {
                    q.candidates.retain(|c| c != gesture);
                    if q.guess.as_deref() == Some(gesture) {
                        q.guess = None;
                    }
                }
                _ => {}
            }
        }
    }

    /// The open queries, a line each, newest last.
    pub fn list(&self) -> String {
        if self.queries.is_empty() {
            return "no open query".into();
        }
        self.queries
            .iter()
            .map(|q| {
                format!(
                    "  {:<6} from {:<16} guess {:<12} candidates {}",
                    q.qid,
                    q.stream,
                    q.guess.as_deref().unwrap_or("none"),
                    q.candidates.join(", ")
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

/// What a typed line means.
#[derive(Clone, Debug, PartialEq)]
pub enum Input {
    /// Send this request.
    Send(Value),
    /// Print this, from what the client knows.
    Say(String),
    /// Print the help.
    Help,
    /// Leave.
    Quit,
}

/// Whether a word names a query (`q18`).
fn is_qid(word: &str) -> bool {
    word.strip_prefix('q')
        .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
}

/// Parses one typed line against what the client has seen.
pub fn parse(line: &str, seen: &Seen) -> Result<Input, String> {
    let line = line.trim();
    if line.starts_with('{') {
        return serde_json::from_str(line)
            .map(Input::Send)
            .map_err(|e| format!("not JSON: {e}"));
    }
    let mut words: Vec<&str> = line.split_whitespace().collect();
    // An answer to a named query, or an undo on a named stream.
    let named_query = words.first().copied().filter(|w| is_qid(w));
    let named_stream = words
        .first()
        .and_then(|w| w.strip_prefix('@'))
        .filter(|s| !s.is_empty());
    if named_query.is_some() || named_stream.is_some() {
        words.remove(0);
    }
    let query = || -> Result<&Query, String> {
        match named_query {
            Some(qid) => seen
                .queries
                .iter()
                .find(|q| q.qid == qid)
                .ok_or_else(|| format!("{qid} is not open (type queries for the open ones)")),
            None => seen.queries.last().ok_or_else(|| "no open query to answer".to_string()),
        }
    };
    let answer = |mut request: Value, q: &Query| {
        request["qid"] = json!(q.qid);
        request["id"] = json!(format!("{ANSWER_ID}{}", q.qid));
        request
    };
    let rest = |from: usize| words[from..].join(" ");
    let need = |n: usize, usage: &str| {
        if words.len() < n {
            Err(format!("usage: {usage}"))
        } else {
            Ok(())
        }
    };
    let request = match words.first().copied().unwrap_or("") {
        "" | "y" | "yes" => {
            let q = query()?;
            if q.guess.is_none() {
                return Err(format!("{} has no guess to confirm: answer with n NAME", q.qid));
            }
            answer(json!({"type":"confirm"}), q)
        }
        n if n.len() == 1 && n.as_bytes()[0].is_ascii_digit() => {
            let q = query()?;
            let i = n.parse::<usize>().unwrap_or(0);
            let name = q
                .candidates
                .get(i.wrapping_sub(1))
                .ok_or_else(|| format!("{} has no candidate {n}", q.qid))?;
            answer(json!({"type":"correct","label":name}), q)
        }
        "c" | "correct" => {
            need(2, "c NAME")?;
            answer(json!({"type":"correct","label":words[1]}), query()?)
        }
        "n" | "new" => {
            need(2, "n NAME [COMMAND...]")?;
            let mut m = json!({"type":"new","label":words[1]});
            if words.len() > 2 {
                m["action"] = json!({"command": rest(2)});
            }
            answer(m, query()?)
        }
        "queries" => return Ok(Input::Say(seen.list())),
        "list" | "l" => match words.get(1) {
            None => json!({"type":"list"}),
            Some(from) => {
                let offset: usize = from.parse().map_err(|_| format!("{from:?} is not a gesture number"))?;
                json!({"type":"list","offset":offset})
            }
        },
        "show" => {
            need(2, "show NAME")?;
            json!({"type":"show","gesture":words[1]})
        }
        "rename" => {
            need(3, "rename OLD NEW")?;
            json!({"type":"rename","from":words[1],"to":words[2]})
        }
        "delete" => {
            need(2, "delete NAME")?;
            json!({"type":"delete","gesture":words[1]})
        }
        "bind" => {
            need(3, "bind NAME COMMAND...")?;
            json!({"type":"bind","gesture":words[1],"action":{"command":rest(2)}})
        }
        "unbind" => {
            need(2, "unbind NAME")?;
            json!({"type":"unbind","gesture":words[1]})
        }
        "retrain" => {
            need(2, "retrain NAME")?;
            json!({"type":"retrain","gesture":words[1]})
        }
        "undo" | "u" => {
            let mut m = match words.get(1..) {
                Some(["new", label, ..]) => {
                    let mut m = json!({"type":"undo","label":label,"new":true});
                    if words.len() > 3 {
                        m["action"] = json!({"command": rest(3)});
                    }
                    m
                }
                Some([label, ..]) => json!({"type":"undo","label":label}),
                _ => json!({"type":"undo"}),
            };
            match (named_stream, seen.streams.as_slice()) {
                (Some(stream), _) => m["stream"] = json!(stream),
                (None, [_, _, ..]) => {
                    return Err(format!(
                        "recognitions came from {}: say which stream, as undo @STREAM ...",
                        seen.streams.join(", ")
                    ))
                }
                (None, _) => {}
            }
            m
        }
        "forget" => {
            need(3, "forget NAME ID")?;
            let id: u64 = words[2]
                .parse()
                .map_err(|_| format!("{:?} is not an example id", words[2]))?;
            json!({"type":"remove_example","gesture":words[1],"example":id})
        }
        "auto" => {
            need(2, "auto on|off [NAME]")?;
            let on = match words[1] {
                "on" => true,
                "off" => false,
                other => return Err(format!("auto {other:?}: say on or off")),
            };
            match words.get(2) {
                Some(name) => json!({"type":"auto_learn","gesture":name,"on":on}),
                None => json!({"type":"auto_learn","on":on}),
            }
        }
        "spotting" => {
            let mut m = json!({"type":"segmentation"});
            match words.get(1).copied() {
                Some("on") => m["mode"] = json!("spotting"),
                Some("off") => m["mode"] = json!("stillness"),
                Some("default") => m["mode"] = json!("default"),
                Some(other) => return Err(format!("spotting {other:?}: say on, off or default")),
                None => {}
            }
            if let Some(stream) = named_stream {
                m["stream"] = json!(stream);
            }
            m
        }
        "stats" => json!({"type":"stats"}),
        "codebook" => json!({"type":"codebook"}),
        "ping" => json!({"type":"ping"}),
        "help" | "h" | "?" => return Ok(Input::Help),
        "quit" | "q" | "exit" => return Ok(Input::Quit),
        other => return Err(format!("unknown command {other:?}; type help")),
    };
    Ok(Input::Send(request))
}

/// One line for a person, for a message from the server.
pub fn render(m: &Value) -> String {
    let cands = |m: &Value| -> String {
        m["candidates"]
            .as_array()
            .map(|c| {
                c.iter()
                    .enumerate()
                    .map(|(i, c)| {
                        // The score, which candidates are ranked by (the log-likelihood
                        // less a broad model's penalty), so that the list reads in order.
                        let score = c["score"].as_f64().or_else(|| c["log_likelihood"].as_f64());
                        format!(
                            "{}={} ({:.1})",
                            i + 1,
                            c["gesture"].as_str().unwrap_or("?"),
                            score.unwrap_or(f64::NAN)
                        )
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            })
            .unwrap_or_default()
    };
    // V is log10 of the others' likelihood over the best's: -1 and below is sure.
    let v = |m: &Value| {
        m["v"]
            .as_f64()
            .map_or("-".into(), |v| format!("{v:.2}, sure at -1 and below"))
    };
    match m["type"].as_str().unwrap_or("") {
        "classified" => format!(
            "[{}] {} {} (V {}){}",
            m["stream"].as_str().unwrap_or("?"),
            m["decision"].as_str().unwrap_or("?"),
            m["gesture"].as_str().unwrap_or("-"),
            v(m),
            if m["decision"] == "certain" {
                String::new()
            } else {
                format!("  candidates: {}", cands(m))
            }
        ),
        "query" => match m["best"].as_str() {
            Some(best) => format!(
                "? {} {}: {} — best guess {best}. Answer: y (confirm), 1-5, c NAME, n NAME [command]",
                m["qid"].as_str().unwrap_or("?"),
                m["reason"].as_str().unwrap_or("?"),
                m["stream"].as_str().unwrap_or("?"),
            ),
            None => format!(
                "? {} {}: {} — no guess. Answer: n NAME [command] (a new gesture), c NAME (a known one)",
                m["qid"].as_str().unwrap_or("?"),
                m["reason"].as_str().unwrap_or("?"),
                m["stream"].as_str().unwrap_or("?"),
            ),
        },
        "learned" => format!(
            "learned {} ({} examples{}, {:.2} ms, example {} {}){}",
            m["gesture"].as_str().unwrap_or("?"),
            m["examples"],
            if m["created"] == true { ", new" } else { "" },
            m["train_ms"].as_f64().unwrap_or(0.0),
            m["example"],
            m["origin"].as_str().unwrap_or("?"),
            if m["origin"] == "auto" { " — wrong? type undo [NAME] or undo new NAME" } else { "" }
        ),
        "drift" => format!(
            "drift: {} dropped {} auto-added examples (user examples' fit {:.2} -> {:.2} nats/symbol); retrained from the user's",
            m["gesture"].as_str().unwrap_or("?"),
            m["dropped"],
            m["reference"].as_f64().unwrap_or(f64::NAN),
            m["fit"].as_f64().unwrap_or(f64::NAN)
        ),
        "action" => format!(
            "action {} -> {}",
            m["gesture"].as_str().unwrap_or("?"),
            m["action"]["command"].as_str().unwrap_or("")
        ),
        "bank" => format!(
            "bank: {} {}{}",
            m["event"].as_str().unwrap_or("?"),
            m["gesture"].as_str().unwrap_or("?"),
            m["to"].as_str().map(|t| format!(" -> {t}")).unwrap_or_default()
        ),
        "error" => format!(
            "error {}: {}",
            m["code"].as_str().unwrap_or("?"),
            m["message"].as_str().unwrap_or("")
        ),
        "hello" => format!(
            "connected to gestured {} ({} gestures, {} channels)",
            m["version"].as_str().unwrap_or("?"),
            m["gestures"],
            m["channels"]
        ),
        "ok" => {
            if let Some(g) = m["gestures"].as_array() {
                if g.is_empty() {
                    return "no gestures yet".into();
                }
                let mut lines: Vec<String> = g
                    .iter()
                    .map(|g| {
                        format!(
                            "  {:<16} {:>3} examples {:>3} states  {}",
                            g["name"].as_str().unwrap_or("?"),
                            g["examples"],
                            g["states"],
                            g["action"]["command"].as_str().unwrap_or("")
                        )
                    })
                    .collect();
                if let Some(next) = m["next"].as_u64() {
                    lines.push(format!("  ... {} in all; `list {next}` for the next ones", m["total"]));
                }
                return lines.join("\n");
            }
            if m["examples"].is_array() && m["gesture"].is_string() {
                return render_show(m);
            }
            if m["uptime_s"].is_number() {
                return render_stats(m);
            }
            if m["command_line"].is_string() {
                return render_segmentation(m);
            }
            if let (Some(gesture), Some(examples)) = (m["gesture"].as_str(), m["examples"].as_u64()) {
                if m["created"].is_boolean() {
                    // The reply to an answer: the learned push said it too; this says it was ours.
                    return format!(
                        "ok: {gesture} taught, {examples} examples{}",
                        if m["created"] == true { " (new)" } else { "" }
                    );
                }
            }
            let mut d = m.clone();
            if let Some(o) = d.as_object_mut() {
                o.remove("type");
                o.remove("re");
            }
            format!("ok {d}")
        }
        _ => m.to_string(),
    }
}

/// The reply to `segmentation`: the mode of the stream asked about, the server's, and the
/// streams with one of their own.
fn render_segmentation(m: &Value) -> String {
    let mode = |v: &Value| v.as_str().unwrap_or("?").to_string();
    let mut out = match m["stream"].as_str() {
        Some(stream) => format!("{stream}: {}; ", mode(&m["mode"])),
        None => String::new(),
    };
    out.push_str(&format!("server: {}", mode(&m["server"])));
    if m["server"] != m["command_line"] {
        out.push_str(&format!(
            " (set by a client; the command line says {})",
            mode(&m["command_line"])
        ));
    }
    if let Some(own) = m["streams"].as_object().filter(|o| !o.is_empty()) {
        let list: Vec<String> = own.iter().map(|(s, v)| format!("{s} {}", mode(v))).collect();
        out.push_str(&format!("; streams of their own: {}", list.join(", ")));
    }
    out
}

/// How long ago an epoch-milliseconds time was, for a person.
fn ago(ms: Option<u64>) -> String {
    let Some(ms) = ms else { return "?".into() };
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64);
    let s = now.saturating_sub(ms) / 1000;
    match s {
        0..=59 => format!("{s} s ago"),
        60..=3599 => format!("{} min ago", s / 60),
        3600..=86_399 => format!("{} h ago", s / 3600),
        _ => format!("{} days ago", s / 86_400),
    }
}

/// A `show` reply: the gesture, then a line per example.
fn render_show(m: &Value) -> String {
    let mut lines = vec![format!(
        "{}: {} states, {} examples, action {}, learns from recognitions: {}",
        m["gesture"].as_str().unwrap_or("?"),
        m["states"],
        m["examples_total"]
            .as_u64()
            .unwrap_or(m["examples"].as_array().map_or(0, |e| e.len() as u64)),
        m["action"]["command"].as_str().unwrap_or("none"),
        if m["auto_learn"] == false { "no" } else { "yes" },
    )];
    for e in m["examples"].as_array().into_iter().flatten() {
        lines.push(format!(
            "  example {:<5} {:<10} {:>4} symbols {:>5} readings  added {}",
            e["id"],
            e["origin"].as_str().unwrap_or("?"),
            e["symbols"],
            e["readings"].as_u64().map_or("-".into(), |r| r.to_string()),
            ago(e["added_ms"].as_u64())
        ));
    }
    if let Some(next) = m["next"].as_u64() {
        lines.push(format!(
            "  ... more from example {next}: {{\"type\":\"show\",\"gesture\":\"{}\",\"offset\":{next}}}",
            m["gesture"].as_str().unwrap_or("")
        ));
    }
    lines.join("\n")
}

/// A `stats` reply: the counters a person looks at, a line each.
fn render_stats(m: &Value) -> String {
    let n = |k: &str| m[k].as_u64().unwrap_or(0);
    [
        format!(
            "up {:.0} s; {} clients, {} collectors, {} streams",
            m["uptime_s"].as_f64().unwrap_or(0.0),
            n("clients"),
            n("collectors"),
            n("streams")
        ),
        format!(
            "gestures known {}; classified {}: {} certain, {} ambiguous, {} unknown",
            n("gestures_known"),
            n("gestures"),
            n("certain"),
            n("ambiguous"),
            n("unknown")
        ),
        format!(
            "queries open {}, answered {}, expired {}; undone {}",
            n("queries_open"),
            n("answered"),
            n("expired"),
            n("undone")
        ),
        format!(
            "examples learned {} ({} from recognitions, {} refused by the gate, {} evicted, {} drift resets)",
            n("learned"),
            n("auto_learned"),
            n("auto_refused"),
            n("evicted"),
            n("drift_resets")
        ),
        format!(
            "actions {}: {} delivered, {} failed",
            n("actions"),
            n("actions_delivered"),
            n("actions_failed")
        ),
        format!(
            "readings {} ({} refused, {} duplicates, {} missing)",
            n("readings"),
            n("readings_refused"),
            n("readings_duplicate"),
            n("readings_missing")
        ),
        format!(
            "storage errors {}{}",
            n("storage_errors"),
            m["storage_failed"]
                .as_str()
                .map_or(String::new(), |e| format!(" (storage failed: {e})"))
        ),
    ]
    .join("\n")
}

/// The id of the ping sent at the end of input: the server replies in request order, so
/// its reply comes after those of every command typed (or piped) before.
const LAST_PING: &str = "gestured-client-end-of-input";

/// How long the client waits, at the end of its input, for the replies still to come.
const DRAIN_FOR: Duration = Duration::from_secs(10);

/// How many times in a row a client with piped input tries to reach the server before it
/// gives up (some 6 s): a script must not hang on a server that is not there.
const PIPED_ATTEMPTS: u32 = 5;

/// Prints a line; `false` once stdout is closed (`gestured client | head`), when the client
/// ends quietly rather than panic.
fn say(line: &str) -> bool {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    writeln!(out, "{line}").and_then(|_| out.flush()).is_ok()
}

/// Runs the client on stdin and stdout until `quit`, or end of input and the replies to
/// what was sent before it.
pub async fn run(server: String, token: Option<String>) -> anyhow::Result<()> {
    use std::io::IsTerminal;
    let piped = !std::io::stdin().is_terminal();
    let mut stdin = BufReader::new(tokio::io::stdin()).lines();
    let mut seen = Seen::default();
    // Set at the end of input: (when to give up waiting).
    let mut draining: Option<tokio::time::Instant> = None;
    let mut backoff = Duration::from_millis(200);
    let mut attempts = 0;
    'reconnect: loop {
        let conn = match TcpStream::connect(&server).await {
            Ok(c) => c,
            Err(e) => {
                attempts += 1;
                if piped && attempts >= PIPED_ATTEMPTS {
                    anyhow::bail!("cannot reach gestured at {server} ({e}); gave up after {attempts} tries");
                }
                if attempts == 1 {
                    eprintln!("cannot reach gestured at {server} ({e}); retrying (is `gestured serve` running there?)");
                }
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(5));
                continue;
            }
        };
        attempts = 0;
        backoff = Duration::from_millis(200);
        let (read, mut write) = conn.into_split();
        let mut lines = BufReader::new(read).lines();
        if let Some(t) = &token {
            let hello = json!({"type":"hello","proto":1,"role":"client","name":"gestured client","token":t});
            write.write_all(format!("{hello}\n").as_bytes()).await?;
        }
        loop {
            tokio::select! {
                line = lines.next_line() => {
                    let Ok(Some(line)) = line else {
                        if draining.is_some() {
                            // The replies went with the connection; there is nothing to wait for.
                            return Ok(());
                        }
                        eprintln!("lost the server; reconnecting");
                        seen.reset();
                        continue 'reconnect;
                    };
                    let Ok(m) = serde_json::from_str::<Value>(&line) else { continue };
                    if m["re"] == LAST_PING {
                        return Ok(());
                    }
                    seen.follow(&m);
                    if !say(&render(&m)) {
                        return Ok(());
                    }
                }
                _ = tokio::time::sleep_until(draining.unwrap_or_else(tokio::time::Instant::now)), if draining.is_some() => {
                    eprintln!("no reply from the server within {} s of the end of input", DRAIN_FOR.as_secs());
                    return Ok(());
                }
                input = stdin.next_line(), if draining.is_none() => {
                    let Ok(Some(input)) = input else {
                        let ping = json!({"type":"ping","id":LAST_PING});
                        if write.write_all(format!("{ping}\n").as_bytes()).await.is_err() {
                            return Ok(());
                        }
                        draining = Some(tokio::time::Instant::now() + DRAIN_FOR);
                        continue;
                    };
                    let said = match parse(&input, &seen) {
                        Ok(Input::Send(req)) => {
                            if write.write_all(format!("{req}\n").as_bytes()).await.is_err() {
                                eprintln!("lost the server; reconnecting");
                                continue 'reconnect;
                            }
                            true
                        }
                        Ok(Input::Say(text)) => say(&text),
                        Ok(Input::Help) => say(HELP),
                        Ok(Input::Quit) => return Ok(()),
                        Err(e) => say(&e),
                    };
                    if !said {
                        return Ok(());
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn query(qid: &str, stream: &str, guess: Option<&str>) -> Query {
        Query {
            qid: qid.into(),
            stream: stream.into(),
            candidates: vec!["A".into(), "B".into()],
            guess: guess.map(String::from),
        }
    }

    fn q() -> Seen {
        Seen {
            queries: vec![query("q3", "glove-1", Some("A"))],
            streams: vec!["glove-1".into()],
        }
    }

    fn send(line: &str, seen: &Seen) -> Value {
        match parse(line, seen).unwrap() {
            Input::Send(v) => v,
            other => panic!("{other:?}"),
        }
    }

    fn answer(mut v: Value, qid: &str) -> Value {
        v["qid"] = json!(qid);
        v["id"] = json!(format!("answer:{qid}"));
        v
    }

    #[test]
    fn answers_go_to_the_newest_query_or_the_one_named() {
        assert_eq!(send("", &q()), answer(json!({"type":"confirm"}), "q3"));
        assert_eq!(send("y", &q()), answer(json!({"type":"confirm"}), "q3"));
        assert_eq!(send("2", &q()), answer(json!({"type":"correct","label":"B"}), "q3"));
        assert_eq!(send("c B", &q()), answer(json!({"type":"correct","label":"B"}), "q3"));
        assert_eq!(
            send("n halt STOP arm 1", &q()),
            answer(
                json!({"type":"new","label":"halt","action":{"command":"STOP arm 1"}}),
                "q3"
            )
        );
        assert!(parse("3", &q()).is_err());
        assert!(parse("n", &q()).is_err());
        // Two open: the newest by default, any by its qid.
        let mut two = q();
        two.queries.push(query("q4", "glove-2", None));
        assert_eq!(send("n wave", &two), answer(json!({"type":"new","label":"wave"}), "q4"));
        assert_eq!(
            send("q3 n circle", &two),
            answer(json!({"type":"new","label":"circle"}), "q3")
        );
        assert_eq!(send("q3 y", &two), answer(json!({"type":"confirm"}), "q3"));
        assert!(parse("q9 y", &two).unwrap_err().contains("q9 is not open"));
        let Input::Say(list) = parse("queries", &two).unwrap() else {
            panic!()
        };
        assert!(
            list.contains("q3") && list.contains("glove-1") && list.contains("q4") && list.contains("glove-2"),
            "{list}"
        );
        // With no query open, every answer says so, not what the query lacks.
        let none = Seen::default();
        for answer in ["y", "", "1", "c B", "n halt"] {
            assert_eq!(
                parse(answer, &none),
                Err("no open query to answer".into()),
                "{answer:?}"
            );
        }
        assert!(parse("y", &two).unwrap_err().contains("no guess to confirm"));
    }

    #[test]
    fn replies_to_answers_close_their_queries() {
        let mut seen = Seen::default();
        seen.follow(&json!({"type":"query","qid":"q1","stream":"s","best":"A","candidates":[{"gesture":"A"}]}));
        seen.follow(&json!({"type":"query","qid":"q2","stream":"t","best":null,"candidates":[]}));
        assert_eq!(seen.queries.len(), 2);
        seen.follow(&json!({"type":"error","code":"already_answered","re":"answer:q1"}));
        assert_eq!(seen.queries.iter().map(|q| q.qid.as_str()).collect::<Vec<_>>(), ["q2"]);
        seen.follow(&json!({"type":"ok","re":"answer:q2","gesture":"x"}));
        assert!(seen.queries.is_empty());
    }

    #[test]
    fn the_open_queries_follow_renames_and_deletes() {
        let mut l = q();
        l.bank_changed(&json!({"type":"bank","event":"renamed","gesture":"A","to":"Z"}));
        let q3 = &l.queries[0];
        assert_eq!(
            (q3.candidates.clone(), q3.guess.clone()),
            (vec!["Z".to_string(), "B".into()], Some("Z".into()))
        );
        assert_eq!(send("1", &l), answer(json!({"type":"correct","label":"Z"}), "q3"));
        l.bank_changed(&json!({"type":"bank","event":"deleted","gesture":"Z"}));
        let q3 = &l.queries[0];
        assert_eq!((q3.candidates.clone(), q3.guess.clone()), (vec!["B".to_string()], None));
        assert!(parse("y", &l).unwrap_err().contains("no guess"));
        l.bank_changed(&json!({"type":"bank","event":"bound","gesture":"B"}));
        assert_eq!(l.queries[0].candidates, ["B"]);
    }

    #[test]
    fn undo_names_its_stream_when_several_are_live() {
        let one = q();
        assert_eq!(send("undo", &one), json!({"type":"undo"}));
        let mut two = q();
        two.streams.push("glove-2".into());
        assert!(parse("undo", &two).unwrap_err().contains("glove-1, glove-2"));
        assert_eq!(send("@glove-2 undo", &two), json!({"type":"undo","stream":"glove-2"}));
        assert_eq!(
            send("@glove-1 undo new wave", &two),
            json!({"type":"undo","label":"wave","new":true,"stream":"glove-1"})
        );
    }

    #[test]
    fn bank_commands() {
        let none = Seen::default();
        assert_eq!(send("rename a b", &none), json!({"type":"rename","from":"a","to":"b"}));
        assert_eq!(
            send("bind a go home", &none),
            json!({"type":"bind","gesture":"a","action":{"command":"go home"}})
        );
        assert_eq!(send("{\"type\":\"ping\"}", &none), json!({"type":"ping"}));
        assert_eq!(send("undo", &none), json!({"type":"undo"}));
        assert_eq!(send("undo go", &none), json!({"type":"undo","label":"go"}));
        assert_eq!(send("undo new", &none), json!({"type":"undo","label":"new"}));
        assert_eq!(
            send("undo new wave", &none),
            json!({"type":"undo","label":"wave","new":true})
        );
        assert_eq!(
            send("undo new wave WAVE arm1", &none),
            json!({"type":"undo","label":"wave","new":true,"action":{"command":"WAVE arm1"}})
        );
        assert_eq!(
            send("forget go 7", &none),
            json!({"type":"remove_example","gesture":"go","example":7})
        );
        assert!(parse("forget go seven", &none).is_err());
        assert_eq!(send("auto off", &none), json!({"type":"auto_learn","on":false}));
        assert_eq!(
            send("auto on go", &none),
            json!({"type":"auto_learn","gesture":"go","on":true})
        );
        assert!(parse("auto maybe", &none).is_err());
        assert_eq!(send("spotting", &none), json!({"type":"segmentation"}));
        assert_eq!(
            send("@glove-2 spotting on", &none),
            json!({"type":"segmentation","mode":"spotting","stream":"glove-2"})
        );
        assert_eq!(
            send("spotting off", &none),
            json!({"type":"segmentation","mode":"stillness"})
        );
        assert_eq!(
            send("spotting default", &none),
            json!({"type":"segmentation","mode":"default"})
        );
        assert!(parse("spotting maybe", &none).is_err());
        assert_eq!(parse("quit", &none), Ok(Input::Quit));
        assert!(parse("fly", &none).is_err());
    }

    #[test]
    fn renders_queries_readably() {
        let m = json!({"type":"query","qid":"q1","stream":"g","reason":"ambiguous","best":"A","candidates":[]});
        assert!(render(&m).contains("q1 ambiguous"));
        let unguessed = json!({"type":"query","qid":"q2","stream":"g","reason":"unknown","best":null,"candidates":[]});
        let line = render(&unguessed);
        assert!(line.contains("no guess") && !line.contains("confirm"), "{line}");
        // Candidates in the order they are ranked, by score.
        let c = json!({"type":"classified","stream":"g","decision":"ambiguous","gesture":"A","v":-0.4,
            "candidates":[{"gesture":"A","log_likelihood":-3062.2,"score":-3000.0},{"gesture":"L","log_likelihood":-3012.0,"score":-3020.0}]});
        let line = render(&c);
        assert!(line.contains("1=A (-3000.0), 2=L (-3020.0)"), "{line}");
        assert!(line.contains("sure at -1"), "{line}");
        let taught = json!({"type":"ok","re":"answer:q2","gesture":"first","examples":1,"created":true,"train_ms":0.4,"example":1,"stream":"g"});
        assert_eq!(render(&taught), "ok: first taught, 1 examples (new)");
        let seg = json!({"type":"ok","re":"x","server":"spotting","command_line":"stillness",
            "streams":{"phone":"stillness"},"stream":"glove","mode":"spotting"});
        assert_eq!(
            render(&seg),
            "glove: spotting; server: spotting (set by a client; the command line says stillness); streams of their own: phone stillness"
        );
    }
}
