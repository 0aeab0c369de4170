//! `gestured client`: an interactive terminal client for the labelling loop. It shows each
//! classification and query as it arrives and answers with a short line; it reconnects
//! when the server goes away.
//!
//! The command language is parsed by [`parse`], which knows nothing of sockets.

use std::collections::HashMap;
use std::time::Duration;

use serde::de::DeserializeOwned;
use serde_json::Value;
use tokio::io::{AsyncBufReadExt, BufReader};

use crate::core::bank::{Action, Segmentation};
use crate::protocol::reply::{Listing, Segmentations, Shown, Stats, Taught};
use crate::protocol::{CandidateMsg, Message, Request, Role, SegmentationChoice};
use crate::remote::{Client, ClientError, Hello};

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
    pub fn follow(&mut self, m: &Message) {
        match m {
            Message::Query {
                qid,
                stream,
                best,
                candidates,
                ..
            } => self.queries.push(Query {
                qid: qid.clone(),
                stream: stream.clone(),
                candidates: candidates.iter().map(|c| c.gesture.clone()).collect(),
                guess: best.clone(),
            }),
            Message::Classified { stream, .. } if !self.streams.contains(stream) => self.streams.push(stream.clone()),
            Message::Bank { event, gesture, to, .. } => self.bank_changed(event, gesture, to.as_deref()),
            // The reply to an answer closes its query, whatever it says: answered now,
            // before, or expired.
            Message::Ok { re: Some(re), .. } | Message::Error { re: Some(re), .. } => {
                if let Some(qid) = re.as_str().and_then(|re| re.strip_prefix(ANSWER_ID)) {
                    self.queries.retain(|q| q.qid != qid);
                }
            }
            _ => {}
        }
    }

    /// Forgets everything (the connection was lost: the server's state may have moved on).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Follows a `bank` push: a renamed gesture keeps its place among the candidates under
    /// its new name, a deleted one leaves them (and is no guess any more), as the server
    /// has it.
    pub fn bank_changed(&mut self, event: &str, gesture: &str, to: Option<&str>) {
        for q in &mut self.queries {
            match (event, to) {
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
    /// Send this request; an answer's id names its query, so that its reply closes it
    /// (other requests get an id when sent).
    Send {
        /// The request.
        request: Box<Request>,
        /// Its id, for an answer.
        id: Option<String>,
    },
    /// Send this JSON request as typed.
    Raw(Value),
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
            .map(Input::Raw)
            .map_err(|e| format!("not JSON: {e}"));
    }
    let mut words: Vec<&str> = line.split_whitespace().collect();
    // An answer to a named query, or an undo on a named stream.
    let named_query = words.first().copied().filter(|w| is_qid(w));
    let named_stream = words
        .first()
        .and_then(|w| w.strip_prefix('@'))
        .filter(|s| !s.is_empty())
        .map(String::from);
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
    // An answer's id names its query, so that the reply closes it.
    let answer = |qid: &str, request: Request| {
        Ok(Input::Send {
            request: Box::new(request),
            id: Some(format!("{ANSWER_ID}{qid}")),
        })
    };
    let rest = |from: usize| words[from..].join(" ");
    let command = |from: usize| {
        (words.len() > from).then(|| Action {
            command: rest(from),
            target: None,
        })
    };
    let need = |n: usize, usage: &str| {
        if words.len() < n {
            Err(format!("usage: {usage}"))
        } else {
            Ok(())
        }
    };
    let word = |i: usize| words[i].to_string();
    let request = match words.first().copied().unwrap_or("") {
        "" | "y" | "yes" => {
            let q = query()?;
            if q.guess.is_none() {
                return Err(format!("{} has no guess to confirm: answer with n NAME", q.qid));
            }
            return answer(&q.qid, Request::Confirm { qid: q.qid.clone() });
        }
        n if n.len() == 1 && n.as_bytes()[0].is_ascii_digit() => {
            let q = query()?;
            let i = n.parse::<usize>().unwrap_or(0);
            let name = q
                .candidates
                .get(i.wrapping_sub(1))
                .ok_or_else(|| format!("{} has no candidate {n}", q.qid))?;
            let label = name.clone();
            return answer(
                &q.qid,
                Request::Correct {
                    qid: q.qid.clone(),
                    label,
                },
            );
        }
        "c" | "correct" => {
            need(2, "c NAME")?;
            let qid = query()?.qid.clone();
            return answer(
                &qid,
                Request::Correct {
                    qid: qid.clone(),
                    label: word(1),
                },
            );
        }
        "n" | "new" => {
            need(2, "n NAME [COMMAND...]")?;
            let qid = query()?.qid.clone();
            let new = Request::New {
                qid: qid.clone(),
                label: word(1),
                action: command(2),
            };
            return answer(&qid, new);
        }
        "queries" => return Ok(Input::Say(seen.list())),
        "list" | "l" => match words.get(1) {
            None => Request::List { offset: 0, limit: None },
            Some(from) => Request::List {
                offset: from.parse().map_err(|_| format!("{from:?} is not a gesture number"))?,
                limit: None,
            },
        },
        "show" => {
            need(2, "show NAME")?;
            Request::Show {
                gesture: word(1),
                offset: 0,
                limit: None,
            }
        }
        "rename" => {
            need(3, "rename OLD NEW")?;
            Request::Rename {
                from: word(1),
                to: word(2),
            }
        }
        "delete" => {
            need(2, "delete NAME")?;
            Request::Delete { gesture: word(1) }
        }
        "bind" => {
            need(3, "bind NAME COMMAND...")?;
            Request::Bind {
                gesture: word(1),
                action: command(2).expect("needed"),
            }
        }
        "unbind" => {
            need(2, "unbind NAME")?;
            Request::Unbind { gesture: word(1) }
        }
        "retrain" => {
            need(2, "retrain NAME")?;
            Request::Retrain { gesture: word(1) }
        }
        "undo" | "u" => {
            let (label, new, action) = match words.get(1..) {
                Some(["new", label, ..]) => (Some(label.to_string()), true, command(3)),
                Some([label, ..]) => (Some(label.to_string()), false, None),
                _ => (None, false, None),
            };
            if named_stream.is_none() && seen.streams.len() > 1 {
                return Err(format!(
                    "recognitions came from {}: say which stream, as undo @STREAM ...",
                    seen.streams.join(", ")
                ));
            }
            Request::Undo {
                stream: named_stream,
                label,
                new,
                action,
            }
        }
        "forget" => {
            need(3, "forget NAME ID")?;
            let example: u64 = words[2]
                .parse()
                .map_err(|_| format!("{:?} is not an example id", words[2]))?;
            Request::RemoveExample {
                gesture: word(1),
                example,
            }
        }
        "auto" => {
            need(2, "auto on|off [NAME]")?;
            let on = match words[1] {
                "on" => true,
                "off" => false,
                other => return Err(format!("auto {other:?}: say on or off")),
            };
            Request::AutoLearn {
                gesture: words.get(2).map(|g| g.to_string()),
                on,
            }
        }
        "spotting" => {
            let mode = match words.get(1).copied() {
                Some("on") => Some(SegmentationChoice::Spotting),
                Some("off") => Some(SegmentationChoice::Stillness),
                Some("default") => Some(SegmentationChoice::Default),
                Some(other) => return Err(format!("spotting {other:?}: say on, off or default")),
                None => None,
            };
            Request::Segmentation {
                stream: named_stream,
                mode,
            }
        }
        "stats" => Request::Stats {},
        "codebook" => Request::Codebook {},
        "ping" => Request::Ping {},
        "help" | "h" | "?" => return Ok(Input::Help),
        "quit" | "q" | "exit" => return Ok(Input::Quit),
        other => return Err(format!("unknown command {other:?}; type help")),
    };
    Ok(Input::Send {
        request: Box::new(request),
        id: None,
    })
}

/// An enum's name on the wire (`unknown`, `auto`, `not_found`).
fn wire_name(t: &impl serde::Serialize) -> String {
    match serde_json::to_value(t) {
        Ok(Value::String(s)) => s,
        _ => "?".into(),
    }
}

/// The candidates as a person reads them: numbered, with the score they are ranked by
/// (the log-likelihood less a broad model's penalty), so that the list reads in order.
fn candidates(c: &[CandidateMsg]) -> String {
    c.iter()
        .enumerate()
        .map(|(i, c)| format!("{}={} ({:.1})", i + 1, c.gesture, c.score))
        .collect::<Vec<_>>()
        .join(", ")
}

/// One line (or a few) for a person, for a message from the server; `kind` is the kind of
/// request a reply answers, where the client knows it.
pub fn render(m: &Message, kind: Option<&str>) -> String {
    // V is log10 of the others' likelihood over the best's: -1 and below is sure.
    let v = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2}, sure at -1 and below"));
    match m {
        Message::Classified {
            stream,
            decision,
            gesture,
            v: confidence,
            candidates: c,
            ..
        } => format!(
            "[{stream}] {} {} (V {}){}",
            decision.as_str(),
            gesture.as_deref().unwrap_or("-"),
            v(*confidence),
            match decision {
                crate::core::bank::Decision::Certain => String::new(),
                _ => format!("  candidates: {}", candidates(c)),
            }
        ),
        Message::Query {
            qid,
            stream,
            reason,
            best,
            ..
        } => {
            let reason = wire_name(reason);
            match best {
                Some(best) => format!(
                    "? {qid} {reason}: {stream} — best guess {best}. Answer: y (confirm), 1-5, c NAME, n NAME [command]"
                ),
                None => format!(
                    "? {qid} {reason}: {stream} — no guess. Answer: n NAME [command] (a new gesture), c NAME (a known one)"
                ),
            }
        }
        Message::Learned {
            gesture,
            examples,
            created,
            train_ms,
            origin,
            example,
            ..
        } => {
            let origin = wire_name(origin);
            format!(
                "learned {gesture} ({examples} examples{}, {train_ms:.2} ms, example {example} {origin}){}",
                if *created { ", new" } else { "" },
                if origin == "auto" {
                    " — wrong? type undo [NAME] or undo new NAME"
                } else {
                    ""
                }
            )
        }
        Message::Drift {
            gesture,
            reference,
            fit,
            dropped,
            ..
        } => format!(
            "drift: {gesture} dropped {dropped} auto-added examples (user examples' fit {reference:.2} -> {fit:.2} nats/symbol); retrained from the user's"
        ),
        Message::Action { gesture, action, .. } => format!("action {gesture} -> {}", action.command),
        Message::ActionFailed {
            gesture,
            command,
            reason,
            ..
        } => format!("action {gesture} -> {command} not delivered: {reason}"),
        Message::Bank { event, gesture, to, .. } => format!(
            "bank: {event} {gesture}{}",
            to.as_ref().map(|t| format!(" -> {t}")).unwrap_or_default()
        ),
        Message::Error { code, message, .. } => format!("error {code}: {message}"),
        Message::Hello {
            version,
            gestures,
            channels,
            ..
        } => format!("connected to gestured {version} ({gestures} gestures, {channels} channels)"),
        Message::Signal { stream, t_ms, .. } => format!("signal {stream}: {} readings", t_ms.len()),
        Message::Ok { detail, .. } => render_reply(m, kind).unwrap_or_else(|| format!("ok {}", Value::Object(detail.clone()))),
    }
}

/// The `ok` reply to a request of `kind`, for a person; `None` for those shown as they
/// came.
fn render_reply(m: &Message, kind: Option<&str>) -> Option<String> {
    fn typed<T: DeserializeOwned>(m: &Message) -> Option<T> {
        m.ok_detail::<T>()?.ok()
    }
    match kind? {
        "list" => typed::<Listing>(m).map(|l| render_list(&l)),
        "show" => typed::<Shown>(m).map(|s| render_show(&s)),
        "stats" => typed::<Stats>(m).map(|s| render_stats(&s)),
        "segmentation" => typed::<Segmentations>(m).map(|s| render_segmentation(&s)),
        // The learned push said it too; this says it was ours.
        "confirm" | "correct" | "new" => typed::<Taught>(m).map(|t| {
            format!(
                "ok: {} taught, {} examples{}",
                t.gesture,
                t.examples,
                if t.created { " (new)" } else { "" }
            )
        }),
        _ => None,
    }
}

/// A `list` reply: a line per gesture.
fn render_list(l: &Listing) -> String {
    if l.gestures.is_empty() {
        return "no gestures yet".into();
    }
    let mut lines: Vec<String> = l
        .gestures
        .iter()
        .map(|g| {
            format!(
                "  {:<16} {:>3} examples {:>3} states  {}",
                g.name,
                g.examples,
                g.states,
                g.action.as_ref().map_or("", |a| a.command.as_str())
            )
        })
        .collect();
    if let Some(next) = l.next {
        lines.push(format!("  ... {} in all; `list {next}` for the next ones", l.total));
    }
    lines.join("\n")
}

/// The reply to `segmentation`: the mode of the stream asked about, the server's, and the
/// streams with one of their own.
fn render_segmentation(m: &Segmentations) -> String {
    let mode = |s: Segmentation| s.as_str();
    let mut out = match (&m.stream, m.mode) {
        (Some(stream), Some(own)) => format!("{stream}: {}; ", mode(own)),
        _ => String::new(),
    };
    out.push_str(&format!("server: {}", mode(m.server)));
    if m.server != m.command_line {
        out.push_str(&format!(
            " (set by a client; the command line says {})",
            mode(m.command_line)
        ));
    }
    if !m.streams.is_empty() {
        let list: Vec<String> = m.streams.iter().map(|(s, v)| format!("{s} {}", mode(*v))).collect();
        out.push_str(&format!("; streams of their own: {}", list.join(", ")));
    }
    out
}

/// How long ago an epoch-milliseconds time was, for a person.
fn ago(ms: u64) -> String {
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
fn render_show(m: &Shown) -> String {
    let mut lines = vec![format!(
        "{}: {} states, {} examples, action {}, learns from recognitions: {}",
        m.gesture,
        m.states,
        m.examples_total,
        m.action.as_ref().map_or("none", |a| a.command.as_str()),
        if m.auto_learn { "yes" } else { "no" },
    )];
    for e in &m.examples {
        lines.push(format!(
            "  example {:<5} {:<10} {:>4} symbols {:>5} readings  added {}",
            e.id,
            wire_name(&e.origin),
            e.symbols,
            e.readings.map_or("-".into(), |r| r.to_string()),
            ago(e.added_ms)
        ));
    }
    if let Some(next) = m.next {
        lines.push(format!(
            "  ... more from example {next}: {{\"type\":\"show\",\"gesture\":\"{}\",\"offset\":{next}}}",
            m.gesture
        ));
    }
    lines.join("\n")
}

/// A `stats` reply: the counters a person looks at, a line each.
fn render_stats(m: &Stats) -> String {
    let n = &m.counters;
    [
        format!(
            "up {:.0} s; {} clients, {} collectors, {} streams",
            m.uptime_s, m.clients, m.collectors, m.streams
        ),
        format!(
            "gestures known {}; classified {}: {} certain, {} ambiguous, {} unknown",
            m.gestures_known, n.gestures, n.certain, n.ambiguous, n.unknown
        ),
        format!(
            "queries open {}, answered {}, expired {}; undone {}",
            m.queries_open, n.answered, n.expired, n.undone
        ),
        format!(
            "examples learned {} ({} from recognitions, {} refused by the gate, {} evicted, {} drift resets)",
            n.learned, n.auto_learned, n.auto_refused, n.evicted, n.drift_resets
        ),
        format!(
            "actions {}: {} delivered, {} failed",
            n.actions, n.actions_delivered, n.actions_failed
        ),
        format!(
            "readings {} ({} refused, {} duplicates, {} missing)",
            n.readings, n.readings_refused, n.readings_duplicate, n.readings_missing
        ),
        format!(
            "storage errors {}{}",
            n.storage_errors,
            m.storage_failed
                .as_ref()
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
    // The kind of request each id sent asks, so that its reply is shown as it means.
    let mut kinds: HashMap<String, String> = HashMap::new();
    let mut next_id = 0u64;
    'reconnect: loop {
        let mut conn = match Client::connect(&server).await {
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
        if !say(&render(conn.server(), None)) {
            return Ok(());
        }
        if let Some(t) = &token {
            let hello = Hello::new(Role::Client).name("gestured client").token(t.clone());
            let id = Value::from("hello");
            kinds.insert(id.to_string(), "hello".into());
            conn.send_with_id(&hello.request(), id).await?;
        }
        loop {
            tokio::select! {
                m = conn.next_message() => {
                    let m = match m {
                        Ok(Some(m)) => m,
                        Ok(None) | Err(ClientError::Io(_)) | Err(ClientError::Closed) => {
                            if draining.is_some() {
                                // The replies went with the connection; there is nothing to wait for.
                                return Ok(());
                            }
                            eprintln!("lost the server; reconnecting");
                            seen.reset();
                            continue 'reconnect;
                        }
                        // A line of another protocol version, say: shown as it came.
                        Err(e) => {
                            eprintln!("{e}");
                            continue;
                        }
                    };
                    let kind = match &m {
                        Message::Ok { re: Some(re), .. } | Message::Error { re: Some(re), .. } => {
                            if *re == LAST_PING {
                                return Ok(());
                            }
                            kinds.remove(&re.to_string())
                        }
                        _ => None,
                    };
                    seen.follow(&m);
                    if !say(&render(&m, kind.as_deref())) {
                        return Ok(());
                    }
                }
                _ = tokio::time::sleep_until(draining.unwrap_or_else(tokio::time::Instant::now)), if draining.is_some() => {
                    eprintln!("no reply from the server within {} s of the end of input", DRAIN_FOR.as_secs());
                    return Ok(());
                }
                input = stdin.next_line(), if draining.is_none() => {
                    let Ok(Some(input)) = input else {
                        if conn.send_with_id(&Request::Ping {}, Value::from(LAST_PING)).await.is_err() {
                            return Ok(());
                        }
                        draining = Some(tokio::time::Instant::now() + DRAIN_FOR);
                        continue;
                    };
                    let sent = match parse(&input, &seen) {
                        Ok(Input::Send { request, id }) => {
                            let id = id.unwrap_or_else(|| {
                                next_id += 1;
                                format!("c{next_id}")
                            });
                            let id = Value::from(id);
                            kinds.insert(id.to_string(), request.kind().into());
                            conn.send_with_id(&request, id).await
                        }
                        Ok(Input::Raw(v)) => {
                            if let (Some(id), Some(kind)) = (v.get("id"), v["type"].as_str()) {
                                kinds.insert(id.to_string(), kind.into());
                            }
                            conn.send_line(&v.to_string()).await
                        }
                        Ok(other) => {
                            let text = match other {
                                Input::Say(text) => text,
                                Input::Help => HELP.into(),
                                _ => return Ok(()),
                            };
                            if !say(&text) {
                                return Ok(());
                            }
                            Ok(())
                        }
                        Err(e) => {
                            if !say(&e) {
                                return Ok(());
                            }
                            Ok(())
                        }
                    };
                    if sent.is_err() {
                        eprintln!("lost the server; reconnecting");
                        continue 'reconnect;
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

    use serde_json::json;

    /// The request a line sends, and the id it is given.
    fn send(line: &str, seen: &Seen) -> (Request, Option<String>) {
        match parse(line, seen).unwrap() {
            Input::Send { request, id } => (*request, id),
            Input::Raw(v) => (serde_json::from_value(v).unwrap(), None),
            other => panic!("{other:?}"),
        }
    }

    /// A request as its wire form says it, sent with no id of the line's own.
    fn plain(v: Value) -> (Request, Option<String>) {
        (serde_json::from_value(v).unwrap(), None)
    }

    /// An answer to `qid`, as its wire form (less the qid) says it.
    fn answer(mut v: Value, qid: &str) -> (Request, Option<String>) {
        v["qid"] = json!(qid);
        (serde_json::from_value(v).unwrap(), Some(format!("answer:{qid}")))
    }

    fn msg(v: Value) -> Message {
        serde_json::from_value(v).unwrap()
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
        seen.follow(&msg(
            json!({"type":"query","seq":1,"qid":"q1","stream":"s","reason":"ambiguous","best":"A",
            "candidates":[{"gesture":"A","log_likelihood":-1.0}],"expires_s":60.0}),
        ));
        seen.follow(&msg(
            json!({"type":"query","seq":2,"qid":"q2","stream":"t","reason":"unknown","best":null,
            "candidates":[],"expires_s":60.0}),
        ));
        assert_eq!(seen.queries.len(), 2);
        assert_eq!(seen.queries[0].candidates, ["A"]);
        seen.follow(&msg(
            json!({"type":"error","code":"already_answered","message":"","re":"answer:q1","fatal":false}),
        ));
        assert_eq!(seen.queries.iter().map(|q| q.qid.as_str()).collect::<Vec<_>>(), ["q2"]);
        seen.follow(&msg(json!({"type":"ok","re":"answer:q2","gesture":"x"})));
        assert!(seen.queries.is_empty());
    }

    #[test]
    fn the_open_queries_follow_renames_and_deletes() {
        let mut l = q();
        l.bank_changed("renamed", "A", Some("Z"));
        let q3 = &l.queries[0];
        assert_eq!(
            (q3.candidates.clone(), q3.guess.clone()),
            (vec!["Z".to_string(), "B".into()], Some("Z".into()))
        );
        assert_eq!(send("1", &l), answer(json!({"type":"correct","label":"Z"}), "q3"));
        l.bank_changed("deleted", "Z", None);
        let q3 = &l.queries[0];
        assert_eq!((q3.candidates.clone(), q3.guess.clone()), (vec!["B".to_string()], None));
        assert!(parse("y", &l).unwrap_err().contains("no guess"));
        l.bank_changed("bound", "B", None);
        assert_eq!(l.queries[0].candidates, ["B"]);
    }

    #[test]
    fn undo_names_its_stream_when_several_are_live() {
        let one = q();
        assert_eq!(send("undo", &one), plain(json!({"type":"undo"})));
        let mut two = q();
        two.streams.push("glove-2".into());
        assert!(parse("undo", &two).unwrap_err().contains("glove-1, glove-2"));
        assert_eq!(
            send("@glove-2 undo", &two),
            plain(json!({"type":"undo","stream":"glove-2"}))
        );
        assert_eq!(
            send("@glove-1 undo new wave", &two),
            plain(json!({"type":"undo","label":"wave","new":true,"stream":"glove-1"}))
        );
    }

    #[test]
    fn bank_commands() {
        let none = Seen::default();
        assert_eq!(
            send("rename a b", &none),
            plain(json!({"type":"rename","from":"a","to":"b"}))
        );
        assert_eq!(
            send("bind a go home", &none),
            plain(json!({"type":"bind","gesture":"a","action":{"command":"go home"}}))
        );
        assert_eq!(send("{\"type\":\"ping\"}", &none), plain(json!({"type":"ping"})));
        assert_eq!(send("undo", &none), plain(json!({"type":"undo"})));
        assert_eq!(send("undo go", &none), plain(json!({"type":"undo","label":"go"})));
        assert_eq!(send("undo new", &none), plain(json!({"type":"undo","label":"new"})));
        assert_eq!(
            send("undo new wave", &none),
            plain(json!({"type":"undo","label":"wave","new":true}))
        );
        assert_eq!(
            send("undo new wave WAVE arm1", &none),
            plain(json!({"type":"undo","label":"wave","new":true,"action":{"command":"WAVE arm1"}}))
        );
        assert_eq!(
            send("forget go 7", &none),
            plain(json!({"type":"remove_example","gesture":"go","example":7}))
        );
        assert!(parse("forget go seven", &none).is_err());
        assert_eq!(send("auto off", &none), plain(json!({"type":"auto_learn","on":false})));
        assert_eq!(
            send("auto on go", &none),
            plain(json!({"type":"auto_learn","gesture":"go","on":true}))
        );
        assert!(parse("auto maybe", &none).is_err());
        assert_eq!(send("spotting", &none), plain(json!({"type":"segmentation"})));
        assert_eq!(
            send("@glove-2 spotting on", &none),
            plain(json!({"type":"segmentation","mode":"spotting","stream":"glove-2"}))
        );
        assert_eq!(
            send("spotting off", &none),
            plain(json!({"type":"segmentation","mode":"stillness"}))
        );
        assert_eq!(
            send("spotting default", &none),
            plain(json!({"type":"segmentation","mode":"default"}))
        );
        assert!(parse("spotting maybe", &none).is_err());
        assert_eq!(parse("quit", &none), Ok(Input::Quit));
        assert!(parse("fly", &none).is_err());
    }

    #[test]
    fn renders_queries_readably() {
        let query = |qid: &str, reason: &str, best: Value| {
            msg(
                json!({"type":"query","seq":1,"qid":qid,"stream":"g","reason":reason,"best":best,
                "candidates":[],"expires_s":60.0}),
            )
        };
        assert!(render(&query("q1", "ambiguous", json!("A")), None).contains("q1 ambiguous"));
        let line = render(&query("q2", "unknown", Value::Null), None);
        assert!(line.contains("no guess") && !line.contains("confirm"), "{line}");
        // Candidates in the order they are ranked, by score.
        let c = msg(
            json!({"type":"classified","seq":2,"stream":"g","decision":"ambiguous","gesture":"A","v":-0.4,
            "symbols":12,"candidates":[{"gesture":"A","log_likelihood":-3062.2,"score":-3000.0},
            {"gesture":"L","log_likelihood":-3012.0,"score":-3020.0}]}),
        );
        let line = render(&c, None);
        assert!(line.contains("1=A (-3000.0), 2=L (-3020.0)"), "{line}");
        assert!(line.contains("sure at -1"), "{line}");
        // Replies as the request they answer means them; the same fields otherwise as they came.
        let taught = msg(
            json!({"type":"ok","re":"answer:q2","gesture":"first","examples":1,"created":true,
            "train_ms":0.4,"example":1,"stream":"g"}),
        );
        assert_eq!(render(&taught, Some("new")), "ok: first taught, 1 examples (new)");
        assert!(render(&taught, None).starts_with("ok {"), "{}", render(&taught, None));
        let seg = msg(
            json!({"type":"ok","re":"x","server":"spotting","command_line":"stillness",
            "streams":{"phone":"stillness"},"stream":"glove","mode":"spotting"}),
        );
        assert_eq!(
            render(&seg, Some("segmentation")),
            "glove: spotting; server: spotting (set by a client; the command line says stillness); streams of their own: phone stillness"
        );
    }
}
