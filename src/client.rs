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
answers to the latest query:
  y | <enter>           confirm the guess
  1..5                  pick candidate N
  c NAME                correct: it was the known gesture NAME
  n NAME [COMMAND...]   new gesture NAME, optionally with an action command
the bank:
  list [FROM]           the gestures (100 at a time, from number FROM)
  show NAME             one gesture and its examples
  rename OLD NEW        rename a gesture
  delete NAME           delete a gesture
  bind NAME COMMAND...  bind an action (a command line sent to the robot endpoint)
  unbind NAME           remove the action
  retrain NAME          batch-retrain from random starts, keep it if better
learning from recognitions:
  undo [NAME]           the last recognition was wrong (it was NAME): take it back
  undo new NAME [COMMAND...]
                        it was a gesture not taught yet: take it back, name it NAME
  forget NAME ID        remove example ID (from show) of gesture NAME
  auto on|off [NAME]    learn from certain recognitions, for the bank or gesture NAME
  stats | codebook | ping
  {...}                 any JSON request, as is
  help | quit";

/// What the client knows of the latest query.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Latest {
    /// Its id.
    pub qid: Option<String>,
    /// Its candidates, best first.
    pub candidates: Vec<String>,
    /// Its guess, the gesture a confirmation adds to.
    pub guess: Option<String>,
}

impl Latest {
    /// Follows a `bank` push: a renamed gesture keeps its place among the candidates under
    /// its new name, a deleted one leaves them (and is no guess any more), as the server
    /// has it.
    pub fn bank_changed(&mut self, m: &Value) {
        let (Some(event), Some(gesture)) = (m["event"].as_str(), m["gesture"].as_str()) else {
            return;
        };
        match (event, m["to"].as_str()) {
            ("renamed", Some(to)) => {
                for name in self.candidates.iter_mut().chain(self.guess.as_mut()) {
                    if name == gesture {
                        *name = to.to_string();
                    }
                }
            }
            ("deleted", _) => {
                self.candidates.retain(|c| c != gesture);
                if self.guess.as_deref() == Some(gesture) {
                    self.guess = None;
                }
            }
            _ => {}
        }
    }
}

/// What a typed line means.
#[derive(Clone, Debug, PartialEq)]
pub enum Input {
    /// Send this request.
    Send(Value),
    /// Print the help.
    Help,
    /// Leave.
    Quit,
}

/// Parses one typed line against the latest query.
pub fn parse(line: &str, latest: &Latest) -> Result<Input, String> {
    let line = line.trim();
    if line.starts_with('{') {
        return serde_json::from_str(line)
            .map(Input::Send)
            .map_err(|e| format!("not JSON: {e}"));
    }
    let words: Vec<&str> = line.split_whitespace().collect();
    let qid = || latest.qid.clone().ok_or_else(|| "no open query to answer".to_string());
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
            let qid = qid()?;
            if latest.guess.is_none() {
                return Err("the query has no guess to confirm: answer with n NAME".into());
            }
            json!({"type":"confirm","qid":qid})
        }
        n if n.len() == 1 && n.as_bytes()[0].is_ascii_digit() => {
            let qid = qid()?;
            let i = n.parse::<usize>().unwrap_or(0);
            let name = latest
                .candidates
                .get(i.wrapping_sub(1))
                .ok_or_else(|| format!("no candidate {n}"))?;
            json!({"type":"correct","qid":qid,"label":name})
        }
        "c" | "correct" => {
            need(2, "c NAME")?;
            json!({"type":"correct","qid":qid()?,"label":words[1]})
        }
        "n" | "new" => {
            need(2, "n NAME [COMMAND...]")?;
            let mut m = json!({"type":"new","qid":qid()?,"label":words[1]});
            if words.len() > 2 {
                m["action"] = json!({"command": rest(2)});
            }
            m
        }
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
        "undo" | "u" => match words.get(1..) {
            Some(["new", label, ..]) => {
                let mut m = json!({"type":"undo","label":label,"new":true});
                if words.len() > 3 {
                    m["action"] = json!({"command": rest(3)});
                }
                m
            }
            Some([label, ..]) => json!({"type":"undo","label":label}),
            _ => json!({"type":"undo"}),
        },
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
                        format!(
                            "{}={} ({:.1})",
                            i + 1,
                            c["gesture"].as_str().unwrap_or("?"),
                            c["log_likelihood"].as_f64().unwrap_or(f64::NAN)
                        )
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            })
            .unwrap_or_default()
    };
    let v = |m: &Value| m["v"].as_f64().map_or("-".into(), |v| format!("{v:.2}"));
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
        "query" => format!(
            "? {} {}: {} — best guess {}. Answer: y (confirm), 1-5, c NAME, n NAME [command]",
            m["qid"].as_str().unwrap_or("?"),
            m["reason"].as_str().unwrap_or("?"),
            m["stream"].as_str().unwrap_or("?"),
            m["best"].as_str().unwrap_or("none")
        ),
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

/// The id of the ping sent at the end of input: the server replies in request order, so
/// its reply comes after those of every command typed (or piped) before.
const LAST_PING: &str = "gestured-client-end-of-input";

/// How long the client waits, at the end of its input, for the replies still to come.
const DRAIN_FOR: Duration = Duration::from_secs(10);

/// Runs the client on stdin and stdout until `quit`, or end of input and the replies to
/// what was sent before it.
pub async fn run(server: String, token: Option<String>) -> anyhow::Result<()> {
    let mut stdin = BufReader::new(tokio::io::stdin()).lines();
    let mut latest = Latest::default();
    // Set at the end of input: (when to give up waiting).
    let mut draining: Option<tokio::time::Instant> = None;
    let mut backoff = Duration::from_millis(200);
    'reconnect: loop {
        let conn = match TcpStream::connect(&server).await {
            Ok(c) => c,
            Err(e) => {
                eprintln!("cannot reach gestured at {server} ({e}); retrying");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(5));
                continue;
            }
        };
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
                        latest = Latest::default();
                        continue 'reconnect;
                    };
                    let Ok(m) = serde_json::from_str::<Value>(&line) else { continue };
                    if m["re"] == LAST_PING {
                        return Ok(());
                    }
                    if m["type"] == "query" {
                        latest = Latest {
                            qid: m["qid"].as_str().map(String::from),
                            candidates: m["candidates"].as_array().map(|c| c.iter().filter_map(|c| c["gesture"].as_str().map(String::from)).collect()).unwrap_or_default(),
                            guess: m["best"].as_str().map(String::from),
                        };
                    }
                    if m["type"] == "bank" {
                        latest.bank_changed(&m);
                    }
                    if m["type"] == "learned" || (m["type"] == "ok" && m["stream"].is_string()) {
                        // The latest query was answered (by us or someone else).
                        if m["type"] == "ok" { latest = Latest::default(); }
                    }
                    println!("{}", render(&m));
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
                    match parse(&input, &latest) {
                        Ok(Input::Send(req)) => {
                            if write.write_all(format!("{req}\n").as_bytes()).await.is_err() {
                                eprintln!("lost the server; reconnecting");
                                continue 'reconnect;
                            }
                        }
                        Ok(Input::Help) => println!("{HELP}"),
                        Ok(Input::Quit) => return Ok(()),
                        Err(e) => println!("{e}"),
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn q() -> Latest {
        Latest {
            qid: Some("q3".into()),
            candidates: vec!["A".into(), "B".into()],
            guess: Some("A".into()),
        }
    }

    fn send(line: &str, l: &Latest) -> Value {
        match parse(line, l).unwrap() {
            Input::Send(v) => v,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn answers_go_to_the_latest_query() {
        assert_eq!(send("", &q()), json!({"type":"confirm","qid":"q3"}));
        assert_eq!(send("y", &q()), json!({"type":"confirm","qid":"q3"}));
        assert_eq!(send("2", &q()), json!({"type":"correct","qid":"q3","label":"B"}));
        assert_eq!(send("c B", &q()), json!({"type":"correct","qid":"q3","label":"B"}));
        assert_eq!(
            send("n halt STOP arm 1", &q()),
            json!({"type":"new","qid":"q3","label":"halt","action":{"command":"STOP arm 1"}})
        );
        assert!(parse("3", &q()).is_err());
        assert!(parse("n", &q()).is_err());
        // With no query open, every answer says so, not what the query lacks.
        let none = Latest::default();
        for answer in ["y", "", "1", "c B", "n halt"] {
            assert_eq!(
                parse(answer, &none),
                Err("no open query to answer".into()),
                "{answer:?}"
            );
        }
        let unguessed = Latest { guess: None, ..q() };
        assert!(parse("y", &unguessed).unwrap_err().contains("no guess to confirm"));
    }

    #[test]
    fn the_latest_query_follows_renames_and_deletes() {
        let mut l = q();
        l.bank_changed(&json!({"type":"bank","event":"renamed","gesture":"A","to":"Z"}));
        assert_eq!(
            (l.candidates.clone(), l.guess.clone()),
            (vec!["Z".to_string(), "B".into()], Some("Z".into()))
        );
        assert_eq!(send("1", &l), json!({"type":"correct","qid":"q3","label":"Z"}));
        l.bank_changed(&json!({"type":"bank","event":"deleted","gesture":"Z"}));
        assert_eq!((l.candidates.clone(), l.guess.clone()), (vec!["B".to_string()], None));
        assert!(parse("y", &l).unwrap_err().contains("no guess"));
        l.bank_changed(&json!({"type":"bank","event":"bound","gesture":"B"}));
        assert_eq!(l.candidates, ["B"]);
    }

    #[test]
    fn bank_commands() {
        let none = Latest::default();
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
        assert_eq!(parse("quit", &none), Ok(Input::Quit));
        assert!(parse("fly", &none).is_err());
    }

    #[test]
    fn renders_queries_readably() {
        let m = json!({"type":"query","qid":"q1","stream":"g","reason":"ambiguous","best":"A","candidates":[]});
        assert!(render(&m).contains("q1 ambiguous"));
    }
}
