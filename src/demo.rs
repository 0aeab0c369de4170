//! `gestured demo`: the whole system in one process. The recognizer serves on a loopback
//! port, an emulated CyberGlove performs the 14 letters on a pseudo-terminal, the collector
//! reads it over tokio-serial and streams to the recognizer, and an auto-labelling client
//! that knows what the glove performed answers every query over the same TCP protocol a
//! person's client would use. The terminal shows the system learning.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rand::seq::SliceRandom;
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use tokio::net::TcpListener;
use tokio::sync::mpsc;

use crate::collector::{self, CollectorConfig};
use crate::core::config::Preset;
use crate::emulator::{self, EmulatorConfig};
use crate::eval::continuous::score::quantile;
use crate::glove::hand::LETTERS;
use crate::protocol::reply::{Segmentations, Stats, Subscribed, Taught, Undone};
use crate::protocol::{Message, Request, SegmentationChoice, Topic};
use crate::remote::Client;
use crate::server::{self, ServerConfig};

/// Demo settings.
#[derive(Clone, Debug)]
pub struct DemoConfig {
    /// Rounds of the 14 letters, each round in a new random order.
    pub rounds: usize,
    /// Seed of the order and of the performer.
    pub seed: u64,
    /// Stillness between letters, ms.
    pub pause_ms: f64,
    /// Where to keep the bank (a fresh temporary folder by default).
    pub bank: Option<PathBuf>,
    /// Then, with spotting on, this many rounds of the letters performed back to back with
    /// no pause (and now and then a movement that is no letter); 0 for none.
    pub fluid_rounds: usize,
}

/// What the demo measured.
#[derive(Clone, Debug, Default)]
pub struct DemoReport {
    /// Gestures classified.
    pub gestures: usize,
    /// Gestures of a letter already taught whose best guess was right.
    pub correct: usize,
    /// Gestures of a letter already taught.
    pub known: usize,
    /// Of those, over the last round.
    pub last_round_correct: usize,
    /// Gestures in the last round.
    pub last_round_known: usize,
    /// Queries the labeller answered.
    pub answered: usize,
    /// Wrong actions the labeller took back (undo, with what the gesture really was).
    pub undone: usize,
    /// Gestures with no letter performed for them (one performance cut in two, or a
    /// movement between letters): the labeller leaves their queries unanswered and takes
    /// back their actions, as a user would.
    pub unperformed: usize,
    /// What the fluid rounds gave, if there were any.
    pub fluid: Option<FluidReport>,
}

/// What the letters performed back to back, with spotting on, gave.
#[derive(Clone, Debug, Default)]
pub struct FluidReport {
    /// Letters performed.
    pub letters: usize,
    /// Movements that were no letter, among them.
    pub no_letters: usize,
    /// Gestures the recognizer named (spotted, or cut at stillness).
    pub heard: usize,
    /// Letters heard in the order performed: the longest common subsequence of the letters
    /// and the names heard.
    pub in_order: usize,
    /// For each letter heard in order, its push's arrival less the end of its performance,
    /// ms of wall-clock time (negative when the spotter named it before the hand finished).
    pub latency_ms: Vec<f64>,
}

/// The labelling client's connection to the recognizer, subscribed to what it answers.
async fn labeller(addr: std::net::SocketAddr) -> anyhow::Result<Client> {
    let mut c = Client::connect(addr).await?;
    let topics = vec![Topic::Classified, Topic::Learned];
    let _: Subscribed = c.call(Request::Subscribe { topics }).await?;
    Ok(c)
}

/// The letters the glove performed and has not had a gesture paired with yet, oldest
/// first, from the emulator's `perform` and `done` events.
#[derive(Debug, Default)]
struct Performed {
    /// Each letter and whether its performance has ended.
    letters: VecDeque<(String, bool)>,
}

impl Performed {
    /// Takes in an event line of the emulator.
    fn note(&mut self, event: &str) {
        let Ok(v) = serde_json::from_str::<Value>(event) else {
            return;
        };
        let letter = v["letter"].as_str().unwrap_or("?");
        match v["event"].as_str() {
            Some("perform") => self.letters.push_back((letter.to_string(), false)),
            Some("done") => {
                if let Some(l) = self.letters.iter_mut().find(|(_, done)| !done) {
                    l.1 = true;
                }
            }
            _ => {}
        }
    }

    /// The letter a gesture just classified was, or `None` for a gesture no letter is
    /// left for. A segment ends only after the hand has been still a while, so a whole
    /// performance is classified after its `done` event: a gesture that comes while the
    /// oldest letter is still being performed is a piece of it cut off early, and the
    /// letter waits for the gesture of the rest (pairing by order alone would give the
    /// piece the letter and every later gesture the one before its own).
    fn pair(&mut self) -> Option<String> {
        match self.letters.front() {
            Some((_, true)) => self.letters.pop_front().map(|(l, _)| l),
            _ => None,
        }
    }
}

/// Runs the demo, printing to stdout as it goes.
pub async fn run(config: DemoConfig) -> anyhow::Result<DemoReport> {
    let bank_dir = match &config.bank {
        Some(p) => p.clone(),
        None => std::env::temp_dir().join(format!("gestured-demo-{}", std::process::id())),
    };
    let fresh = config.bank.is_none();
    let listener = TcpListener::bind("127.0.0.1:0").await?;
    let addr = listener.local_addr()?;
    let encoder = Arc::new(crate::assets::default_encoder());
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server_config = ServerConfig::new(bank_dir.clone());
    let server = tokio::spawn(async move {
        let model = Preset::Default.config();
        server::run(listener, encoder, &model, server_config, async {
            let _ = stop_rx.await;
        })
        .await
    });

    // The order the glove performs in: every letter once per round, shuffled.
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut script = Vec::new();
    for _ in 0..config.rounds {
        let mut round: Vec<String> = LETTERS.iter().map(|s| s.to_string()).collect();
        round.shuffle(&mut rng);
        script.extend(round);
    }
    let total = script.len();
    let link = bank_dir.with_extension("pty");
    let emu_config = EmulatorConfig {
        link: Some(link.clone()),
        script: script.clone(),
        seed: config.seed,
        pause_ms: config.pause_ms,
        exit_when_done: false,
        ..EmulatorConfig::default()
    };
    let (cmd_tx, cmd_rx) = mpsc::channel(64);
    let (events_tx, mut events_rx) = mpsc::unbounded_channel::<String>();
    let emu = tokio::spawn(emulator::run(emu_config, cmd_rx, events_tx));
    // Wait for the pty, then start the collector on it.
    while !link.exists() {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let collector = tokio::spawn(collector::run(CollectorConfig::glove(link.clone(), addr.to_string())));

    println!(
        "gestured demo: recognizer on {addr}, emulated CyberGlove on {}",
        link.display()
    );
    println!(
        "The glove performs {} rounds of the 14 letters; the labeller answers each query and takes back each wrong action.\n",
        config.rounds
    );
    println!(
        "{:>3}  {:<6} {:<9} {:<6} {:>7}  {:<16} {:>8}  {:>9}  accuracy",
        "#", "letter", "decision", "guess", "V", "answer", "examples", "update"
    );

    let mut labeller = labeller(addr).await?;
    let mut performed = Performed::default();
    let mut taught = std::collections::HashSet::new();
    let mut report = DemoReport::default();
    let mut n = 0usize;
    while report.gestures - report.unperformed < total {
        let push = tokio::select! {
            e = events_rx.recv() => {
                let Some(e) = e else { break };
                performed.note(&e);
                continue;
            }
            push = labeller.next_push() => match push? {
                Some(push) => push,
                None => break,
            },
            _ = tokio::time::sleep(Duration::from_secs(30)) => {
                anyhow::bail!("nothing happened for 30 s: the glove, collector or recognizer is stuck");
            }
        };
        // Letters announced while this push waited are known before it is paired.
        while let Ok(e) = events_rx.try_recv() {
            performed.note(&e);
        }
        let Message::Classified {
            gesture: guess,
            decision,
            v,
            qid,
            stream,
            ..
        } = push
        else {
            continue;
        };
        n += 1;
        report.gestures += 1;
        let decision = decision.as_str();
        let v = v.map_or("-".to_string(), |v| format!("{v:.2}"));
        let Some(truth) = performed.pair() else {
            report.unperformed += 1;
            let answer = match qid {
                Some(_) => "(left open)".to_string(),
                None => {
                    let undo = Request::Undo {
                        stream: Some(stream),
                        label: None,
                        new: false,
                        action: None,
                    };
                    let _: Undone = labeller.call(undo).await?;
                    "undo".to_string()
                }
            };
            println!(
                "{n:>3}  {:<6} {decision:<9} {:<6} {v:>7}  {answer}",
                "-",
                guess.as_deref().unwrap_or("-")
            );
            continue;
        };
        let in_last_round = report.gestures - report.unperformed > total.saturating_sub(LETTERS.len());
        let (known, right) = (taught.contains(&truth), guess.as_deref() == Some(truth.as_str()));
        if known {
            report.known += 1;
            report.correct += usize::from(right);
            if in_last_round {
                report.last_round_known += 1;
                report.last_round_correct += usize::from(right);
            }
        }
        // The labeller answers every query and, like a user watching the robot
        // do the wrong thing, takes back every wrong action and says what it was.
        let label = truth.clone();
        let request = match qid {
            None if right => None,
            None => Some((
                if known { "undo" } else { "undo new" },
                Request::Undo {
                    stream: Some(stream),
                    label: Some(label),
                    new: !known,
                    action: None,
                },
            )),
            Some(qid) => Some(if !known {
                (
                    "new",
                    Request::New {
                        qid,
                        label,
                        action: None,
                    },
                )
            } else if right {
                ("confirm", Request::Confirm { qid })
            } else {
                ("correct", Request::Correct { qid, label })
            }),
        };
        let (answer, examples, update) = match request {
            None => ("(acted)".to_string(), String::new(), String::new()),
            Some((kind, request)) => {
                // An undo's reply tells of the gesture it moved the example to.
                let learned = match request {
                    Request::Undo { .. } => {
                        report.undone += 1;
                        labeller.call::<Undone>(request).await?.moved_to
                    }
                    answer => {
                        report.answered += 1;
                        Some(labeller.call::<Taught>(answer).await?)
                    }
                };
                taught.insert(truth.clone());
                (
                    format!("{kind} {truth}"),
                    learned.as_ref().map_or(String::new(), |t| t.examples.to_string()),
                    learned.map_or(String::new(), |t| format!("{:.2} ms", t.train_ms)),
                )
            }
        };
        let accuracy = if report.known > 0 {
            format!(
                "{:.0}% of {}",
                100.0 * report.correct as f64 / report.known as f64,
                report.known
            )
        } else {
            "-".into()
        };
        println!(
            "{n:>3}  {truth:<6} {decision:<9} {:<6} {v:>7}  {answer:<16} {examples:>8}  {update:>9}  {accuracy}",
            guess.unwrap_or_else(|| "-".into())
        );
    }
    if config.fluid_rounds > 0 {
        let fluid = fluid(&mut labeller, &cmd_tx, &mut events_rx, config.fluid_rounds, &mut rng).await?;
        report.fluid = Some(fluid);
    }
    let stats: Stats = labeller.call(Request::Stats {}).await?;
    // The collector first, and waited for: with the glove gone first it would warn that
    // the glove was unplugged.
    collector.abort();
    let _ = collector.await;
    emu.abort();
    let _ = emu.await;
    let _ = stop_tx.send(());
    let _ = server.await;
    if fresh {
        let _ = std::fs::remove_dir_all(&bank_dir);
    }
    let _ = std::fs::remove_file(&link);
    println!();
    println!(
        "{} gestures; of those whose letter was already taught, {} of {} right ({:.1}%); last round: {} of {}.",
        report.gestures,
        report.correct,
        report.known,
        100.0 * report.correct as f64 / report.known.max(1) as f64,
        report.last_round_correct,
        report.last_round_known
    );
    if report.unperformed > 0 {
        println!(
            "{} gestures with no letter performed for them (a performance cut in two, or a movement between letters): \
             their queries left open, their actions taken back.",
            report.unperformed
        );
    }
    if let Some(f) = &report.fluid {
        println!(
            "Back to back, with spotting: {} of {} letters heard in order, and {} other gestures named; a letter's push came {:.0} ms (median) and {:.0} ms (95th percentile) after it ended.",
            f.in_order,
            f.letters,
            f.heard - f.in_order,
            quantile(&f.latency_ms, 0.5),
            quantile(&f.latency_ms, 0.95)
        );
    }
    println!(
        "{} queries answered, {} wrong actions taken back; readings {}; mean training time per update {:.2} ms.",
        report.answered,
        report.undone,
        stats.counters.readings,
        stats.counters.train_ms_total / stats.counters.learned.max(1) as f64
    );
    Ok(report)
}

/// The fluid rounds: spotting switched on as a user would (a `segmentation` request), then
/// the letters performed back to back, with now and then a movement that is no letter. The
/// labeller answers nothing here; it prints what the glove performs and what the
/// recognizer hears, and at the end how many letters were heard in order.
async fn fluid(
    labeller: &mut Client,
    glove: &mpsc::Sender<emulator::Command>,
    events: &mut mpsc::UnboundedReceiver<String>,
    rounds: usize,
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<FluidReport> {
    let spotting = Request::Segmentation {
        stream: None,
        mode: Some(SegmentationChoice::Spotting),
    };
    let _: Segmentations = labeller.call(spotting).await?;
    let mut script = Vec::new();
    for _ in 0..rounds {
        let mut round: Vec<&str> = LETTERS.to_vec();
        round.shuffle(rng);
        for letter in round {
            script.push(emulator::Command::Perform(letter.to_string()));
            if rng.gen_range(0..emulator::NO_LETTER_EVERY) == 0 {
                script.push(emulator::Command::NoLetter(()));
            }
        }
    }
    let mut report = FluidReport {
        letters: rounds * LETTERS.len(),
        no_letters: script.len() - rounds * LETTERS.len(),
        ..FluidReport::default()
    };
    println!(
        "\nSpotting on. The glove performs {} letters back to back, with no pause, and {} movements that are no letter among them; nothing is answered now.\n",
        report.letters, report.no_letters
    );
    let performances = script.len();
    for c in script {
        glove.send(c).await?;
    }
    // Each letter performed, with when its performance ended; each name heard, with when.
    let mut performed: Vec<(Option<String>, Option<Instant>)> = Vec::new();
    let mut heard: Vec<(String, Instant)> = Vec::new();
    let ended = |p: &[(Option<String>, Option<Instant>)]| p.len() == performances && p.iter().all(|(_, e)| e.is_some());
    // After the last performance, the hand rests: stillness ends a gesture it was in.
    let settle = Duration::from_secs(2);
    loop {
        let push = tokio::select! {
                e = events.recv() => {
                    let Some(e) = e else { break };
                    let Ok(e) = serde_json::from_str::<Value>(&e) else { continue };
                    let letter = e["letter"].as_str().map(String::from);
                    match e["event"].as_str() {
                        Some("perform") => {
                            println!("     glove performs {}", letter.as_deref().unwrap_or("a movement that is no letter"));
                            performed.push((letter, None));
                        }
                        Some("done") => {
                            if let Some(p) = performed.iter_mut().find(|(_, end)| end.is_none()) {
                                p.1 = Some(Instant::now());
                            }
                        }
                        _ => {}
                    }
                    continue;
                }
                push = labeller.next_push() => match push? {
                    Some(push) => push,
                    None => anyhow::bail!("the recognizer went away"),
                },
                _ = tokio::time::sleep(settle), if ended(&performed) => break,
                _ = tokio::time::sleep(Duration::from_secs(30)) => {
                    anyhow::bail!("nothing happened for 30 s: the glove, collector or recognizer is stuck");
                }
        };
        let Message::Classified {
            gesture,
            decision,
            v,
            span,
            ..
        } = push
        else {
            continue;
        };
        let at = Instant::now();
        println!(
            "  heard {:<6} {:<9} V {:>6}  {:.0} ms of stream",
            gesture.as_deref().unwrap_or("-"),
            decision.as_str(),
            v.map_or("-".to_string(), |v| format!("{v:.2}")),
            span.map_or(0.0, |s| s.end_ms - s.start_ms),
        );
        if let Some(name) = gesture {
            heard.push((name, at));
        }
    }
    let letters: Vec<(&str, Instant)> = performed
        .iter()
        .filter_map(|(l, end)| Some((l.as_deref()?, (*end)?)))
        .collect();
    let names: Vec<&str> = heard.iter().map(|(n, _)| n.as_str()).collect();
    let pairs = in_order(&letters.iter().map(|(l, _)| *l).collect::<Vec<_>>(), &names);
    report.heard = heard.len();
    report.in_order = pairs.len();
    report.latency_ms = pairs
        .iter()
        .map(|&(i, j)| {
            let (end, at) = (letters[i].1, heard[j].1);
            if at >= end {
                (at - end).as_secs_f64() * 1e3
            } else {
                -(end - at).as_secs_f64() * 1e3
            }
        })
        .collect();
    Ok(report)
}

/// The longest common subsequence of `a` and `b`, as pairs of their indices in order.
fn in_order(a: &[&str], b: &[&str]) -> Vec<(usize, usize)> {
    // best[i][j]: the longest common subsequence of a[i..] and b[j..].
    let mut best = vec![vec![0usize; b.len() + 1]; a.len() + 1];
    for i in (0..a.len()).rev() {
        for j in (0..b.len()).rev() {
            best[i][j] = if a[i] == b[j] {
                best[i + 1][j + 1] + 1
            } else {
                best[i + 1][j].max(best[i][j + 1])
            };
        }
    }
    let (mut i, mut j, mut pairs) = (0, 0, Vec::new());
    while i < a.len() && j < b.len() {
        if a[i] == b[j] {
            pairs.push((i, j));
            i += 1;
            j += 1;
        } else if best[i + 1][j] >= best[i][j + 1] {
            i += 1;
        } else {
            j += 1;
        }
    }
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(kind: &str, letter: &str) -> String {
        serde_json::json!({"event": kind, "letter": letter}).to_string()
    }

    #[test]
    fn a_piece_cut_off_a_letter_does_not_shift_the_pairing() {
        let mut p = Performed::default();
        p.note(&event("perform", "A"));
        assert_eq!(p.pair(), None, "a gesture during A's performance is a piece of it");
        p.note(&event("done", "A"));
        assert_eq!(p.pair().as_deref(), Some("A"), "the rest of A");
        assert_eq!(p.pair(), None, "a second piece after A: no letter is left for it");
        p.note(&event("perform", "B"));
        p.note(&event("done", "B"));
        p.note(&event("perform", "C"));
        // A slow pipeline: B's gesture comes while C is being performed.
        assert_eq!(p.pair().as_deref(), Some("B"));
        assert_eq!(p.pair(), None, "C is still being performed");
        p.note(&event("done", "C"));
        p.note(r#"{"event":"pty","path":"/dev/pts/9"}"#);
        p.note("not json");
        assert_eq!(p.pair().as_deref(), Some("C"));
    }

    #[test]
    fn letters_heard_in_order_are_the_longest_common_subsequence() {
        let pairs = in_order(&["A", "B", "C", "D"], &["A", "X", "C", "B", "D"]);
        assert_eq!(pairs.len(), 3);
        assert!(
            pairs.windows(2).all(|w| w[0].0 < w[1].0 && w[0].1 < w[1].1),
            "{pairs:?}"
        );
        assert!(pairs
            .iter()
            .all(|&(i, j)| ["A", "B", "C", "D"][i] == ["A", "X", "C", "B", "D"][j]));
        assert_eq!(in_order(&["A"], &[]), vec![]);
        assert_eq!(in_order(&["A", "A"], &["A", "A", "A"]), vec![(0, 0), (1, 1)]);
    }
}
