//! Hostile and slow clients against a `gestured serve` child process, whose memory and open
//! files are read from /proc: a 100 MB line with no newline, 1,000 connections of which 100
//! never read while pushes flow, connections that never say hello, parallel token guesses,
//! and clients that try to take another's stream. The figures are printed (`cargo test
//! --release --test hostile -- --nocapture`) and docs/RELIABILITY.md quotes them.

mod common;

use std::net::SocketAddr;

use common::child::ServerChild;
use common::proc::footprint;
use common::{gesture_request, letter_stream, send_readings, Client};
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt};

const TOKEN: &str = "hostile-test-token";

fn start(bank: &std::path::Path) -> ServerChild {
    ServerChild::start(bank, &["--max-connections", "1200", "--token", TOKEN])
}

async fn authed(addr: SocketAddr) -> Client {
    let (mut c, _) = Client::connect(addr).await;
    let r = c.call(json!({"type":"hello","proto":1,"token":TOKEN}), "h").await;
    assert_eq!(r["type"], "ok", "{r}");
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hostile_clients_leave_memory_bounded_and_the_others_served_in_order() {
    if !std::path::Path::new("/proc/self/status").exists() {
        common::skip("needs /proc to read the server's memory");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let server = start(dir.path());
    let pid = server.child.id();
    let mut user = authed(server.socket_addr()).await;
    let (rss0, fds0) = footprint(pid);
    println!("at start: {rss0:.1} MB resident, {fds0} open files");

    // 1. A 100 MB line with no newline: one line_too_long, nothing buffered, then service.
    let mut big = authed(server.socket_addr()).await;
    let chunk = vec![b'x'; 1 << 20];
    for _ in 0..100 {
        big.send_raw(&chunk).await;
    }
    let (rss_line, _) = footprint(pid);
    big.send_raw(b"\n").await;
    let r = big.recv_type("error").await;
    assert_eq!(r["code"], "line_too_long", "{r}");
    let pong = big.call(json!({"type":"ping"}), "p").await;
    assert_eq!(pong["pong"], true);
    println!("after a 100 MB line: {rss_line:.1} MB resident");
    assert!(
        rss_line - rss0 < 32.0,
        "the server buffered the long line: {rss0:.1} -> {rss_line:.1} MB"
    );

    // 2. (Wrong tokens: see token_guesses_from_one_address_are_checked_five_a_second.)
    let addr = server.socket_addr();
    // 3. 1,000 connections: 900 read every push, 100 never read at all.
    let mut sleepers = Vec::new();
    for _ in 0..100 {
        sleepers.push(tokio::net::TcpStream::connect(addr).await.unwrap());
    }
    for s in &mut sleepers {
        s.write_all(format!("{}\n", json!({"type":"hello","proto":1,"token":TOKEN})).as_bytes())
            .await
            .unwrap();
    }
    const GESTURES: usize = 300;
    // Each gesture pushes `classified` and `query` to everyone: 2 pushes per gesture.
    let pushes = 2 * GESTURES;
    let mut readers = Vec::new();
    for _ in 0..900 {
        let c = authed(addr).await;
        readers.push(tokio::spawn(async move {
            let mut c = c;
            let mut last = 0u64;
            let mut seen = 0usize;
            while seen < pushes {
                let m = c.recv().await.expect("a reader gets every push");
                if let Some(seq) = m["seq"].as_u64() {
                    assert!(
                        seq == last + 1 || last == 0,
                        "pushes in order, no gap: {last} then {seq}"
                    );
                    last = seq;
                    seen += 1;
                }
            }
            seen
        }));
    }
    let (rss_conn, fds_conn) = footprint(pid);
    println!("with 1,002 connections open: {rss_conn:.1} MB resident, {fds_conn} open files");
    let take = letter_stream("W", 3, 1, 0.0);
    for i in 0..GESTURES {
        let r = user.call(gesture_request("hostile", &take), &format!("g{i}")).await;
        assert_eq!(r["type"], "ok", "{r}");
    }
    for r in readers {
        assert_eq!(r.await.unwrap(), pushes);
    }
    let (rss_end, fds_end) = footprint(pid);
    println!(
        "after {GESTURES} gestures ({} pushes to each of 1,001 clients): {rss_end:.1} MB resident, {fds_end} open files",
        pushes
    );
    // The sleepers hold at most their kernel buffers and 1 MiB each of queued pushes.
    assert!(rss_end < rss0 + 150.0, "memory grew from {rss0:.1} to {rss_end:.1} MB");
    // Whoever is still connected is still served.
    assert_eq!(user.call(json!({"type":"ping"}), "p3").await["pong"], true);
    drop(sleepers);
    let mut r = user.call(json!({"type":"stats"}), "s").await;
    let clients = r["clients"].take();
    println!(
        "stats after the sleepers left: clients {clients}, slow consumers {}",
        r["slow_consumers"]
    );
    let _: Value = r;
}

/// The next message within `wait`, or `None` if nothing came (or the connection closed).
async fn within(c: &mut Client, wait: Duration) -> Option<Value> {
    tokio::time::timeout(wait, c.recv()).await.ok().flatten()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nothing_but_the_servers_hello_reaches_a_connection_before_its_own() {
    let dir = tempfile::tempdir().unwrap();
    let server = ServerChild::start(dir.path(), &["--token", TOKEN, "--hello-timeout-s", "3"]);
    let addr = server.socket_addr();
    let (mut silent, hello) = Client::connect(addr).await;
    assert_eq!(hello["auth_required"], true);
    let connected = Instant::now();
    let mut user = authed(addr).await;
    // Every kind of push: classified and query, then learned and bank (bound) from the
    // answer, then action on a certain recognition of the taught gesture.
    let r = user
        .call(gesture_request("glove", &letter_stream("W", 3, 1, 0.0)), "g1")
        .await;
    let qid = r["qid"].as_str().expect("an empty bank asks").to_string();
    let r = user
        .call(
            json!({"type":"new","qid":qid,"label":"W","action":{"command":"UNLOCK door"}}),
            "n",
        )
        .await;
    assert_eq!(r["type"], "ok", "{r}");
    let r = user
        .call(gesture_request("glove", &letter_stream("W", 3, 2, 0.0)), "g2")
        .await;
    assert_eq!(r["type"], "ok", "{r}");
    for t in ["classified", "query", "learned", "bank"] {
        user.recv_type(t).await;
    }
    assert!(
        within(&mut silent, Duration::from_millis(500)).await.is_none(),
        "a connection without hello got a push"
    );
    // Then its hello deadline closes it.
    let m = silent.recv().await.expect("an error before the close");
    assert_eq!(m["code"], "unauthorized", "{m}");
    assert!(m["message"].as_str().unwrap().contains("no hello"), "{m}");
    assert!(silent.recv().await.is_none(), "closed");
    let waited = connected.elapsed();
    println!(
        "a connection without hello: no push, closed after {:.1} s",
        waited.as_secs_f64()
    );
    assert!(waited >= Duration::from_millis(2_500), "{waited:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn silent_connections_cannot_keep_a_token_holder_out() {
    let dir = tempfile::tempdir().unwrap();
    let server = ServerChild::start(
        dir.path(),
        &[
            "--token",
            TOKEN,
            "--max-connections",
            "8",
            "--max-unauthenticated",
            "16",
        ],
    );
    let addr = server.socket_addr();
    // 200 connections that never say hello, more than both limits together.
    let mut silent = Vec::new();
    for _ in 0..200 {
        silent.push(tokio::net::TcpStream::connect(addr).await.unwrap());
    }
    let mut user = authed(addr).await;
    assert_eq!(user.call(json!({"type":"ping"}), "p").await["pong"], true);
    // The oldest waiting were closed to make room, each told why.
    let mut busy = 0;
    for s in silent {
        let mut lines = tokio::io::BufReader::new(s).lines();
        while let Ok(Ok(Some(line))) = tokio::time::timeout(Duration::from_millis(200), lines.next_line()).await {
            let m: Value = serde_json::from_str(&line).unwrap();
            if m["code"] == "server_busy" {
                busy += 1;
            }
        }
    }
    println!(
        "200 silent connections beside a limit of 16 waiting: {busy} closed with server_busy; the token holder served"
    );
    assert!(busy >= 200 - 16, "{busy}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn token_guesses_from_one_address_are_checked_five_a_second() {
    let dir = tempfile::tempdir().unwrap();
    let server = ServerChild::start(dir.path(), &["--token", TOKEN]);
    let addr = server.socket_addr();
    let t0 = Instant::now();
    let guesses: Vec<_> = (0..25)
        .map(|i| {
            tokio::spawn(async move {
                let (mut c, _) = Client::connect(addr).await;
                c.send(json!({"type":"hello","proto":1,"token":format!("guess-{i:012}")}))
                    .await;
                let r = c.recv_type("error").await;
                assert_eq!(r["code"], "unauthorized", "{r}");
                assert!(c.recv().await.is_none(), "closed after a wrong token");
                (t0.elapsed(), r["message"].as_str().unwrap().to_string())
            })
        })
        .collect();
    let mut checked = Vec::new();
    let mut turned_away = 0;
    for g in guesses {
        let (at, message) = g.await.unwrap();
        if message == "wrong or missing token" {
            checked.push(at);
        } else {
            assert!(message.starts_with("too many wrong tokens"), "{message}");
            turned_away += 1;
        }
    }
    checked.sort();
    let span = *checked.last().unwrap() - checked[0];
    let per_s = (checked.len() - 1) as f64 / span.as_secs_f64();
    println!(
        "25 parallel guesses from one address: {} checked over {:.2} s ({per_s:.1} a second), {turned_away} turned away unchecked",
        checked.len(),
        span.as_secs_f64()
    );
    assert!(checked.len() >= 5, "{checked:?}");
    assert!(per_s <= 5.5, "{per_s} checks a second");
}

#[test]
fn a_token_too_short_to_be_secret_is_refused() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args(["serve", "--listen", "127.0.0.1:0", "--token", "x", "--bank"])
        .arg(tempfile::tempdir().unwrap().path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("at least 16 bytes"), "{err}");
    assert!(!err.contains("listening"), "{err}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn another_connection_cannot_silence_or_end_a_glove() {
    let dir = tempfile::tempdir().unwrap();
    let server = ServerChild::start(dir.path(), &["--token", TOKEN]);
    let addr = server.socket_addr();
    // The watcher says hello first: pushes reach a connection only from its hello on.
    let mut watcher = authed(addr).await;
    let (mut glove, _) = Client::connect(addr).await;
    let hello = json!({"type":"hello","proto":1,"token":TOKEN,"role":"collector","name":"glove-1","session":"run-1"});
    assert_eq!(glove.call(hello, "h").await["type"], "ok");
    let mut seq = send_readings(&mut glove, "glove-1", &letter_stream("W", 3, 1, 0.0), 0).await;
    let first = watcher.recv_type("classified").await;
    assert_eq!(first["stream"], "glove-1");

    // The attacks, each refused with stream_owned, the connection answering after.
    let mut attacker = authed(addr).await;
    let silence =
        json!({"type":"reading","stream":"glove-1","seq":u64::MAX,"t_ms":1.0,"values":vec![0.0; 22],"id":"r"});
    let take_over =
        json!({"type":"hello","proto":1,"token":TOKEN,"role":"collector","name":"glove-1","session":"evil","id":"h"});
    let end = json!({"type":"end","stream":"glove-1","id":"e"});
    for (what, request) in [("reading", silence), ("hello", take_over), ("end", end)] {
        attacker.send(request).await;
        let r = attacker.recv_type("error").await;
        assert_eq!(r["code"], "stream_owned", "{what}: {r}");
        assert_eq!(attacker.call(json!({"type":"ping"}), "p").await["pong"], true);
    }

    // The glove goes on: its next gesture is heard, none of its readings a duplicate.
    let t0 = letter_stream("W", 3, 1, 0.0).last().unwrap().0 + 10.0;
    seq = send_readings(&mut glove, "glove-1", &letter_stream("W", 3, 2, t0), seq).await;
    let next = watcher.recv_type("classified").await;
    assert_eq!(next["stream"], "glove-1", "{next}");
    // The glove's own ping: its reply comes after every reading it sent was taken.
    assert_eq!(glove.call(json!({"type":"ping"}), "gp").await["pong"], true);
    let stats = watcher.call(json!({"type":"stats"}), "s").await;
    assert_eq!(stats["readings_duplicate"], 0, "{stats}");
    assert_eq!(stats["readings"], seq, "{stats}");

    // An implausible jump of the glove's own seq is refused, and seq from before goes on.
    let jump = json!({"type":"reading","stream":"glove-1","seq":seq + (1u64 << 33),"t_ms":t0 + 5000.0,"values":vec![0.0; 22],"id":"j"});
    glove.send(jump).await;
    let r = glove.reply("j").await;
    assert_eq!(r["code"], "bad_seq", "{r}");
    let after = json!({"type":"reading","stream":"glove-1","seq":seq + 1,"t_ms":t0 + 5000.0,"values":vec![0.0; 22]});
    glove.send(after).await;
    assert_eq!(glove.call(json!({"type":"ping"}), "p").await["pong"], true);
    let stats = watcher.call(json!({"type":"stats"}), "s2").await;
    assert_eq!(stats["readings"], seq + 1, "{stats}");

    // Once the glove has gone, the stream is free to be taken (afresh).
    drop(glove);
    let mut taken = false;
    for i in 0..50 {
        let claim =
            json!({"type":"reading","stream":"glove-1","seq":1,"t_ms":1.0,"values":vec![0.0; 22],"id":format!("c{i}")});
        attacker.send(claim).await;
        let r = attacker.call(json!({"type":"ping"}), &format!("p{i}")).await;
        assert_eq!(r["pong"], true);
        if attacker.pending().iter().all(|m| m["re"] != format!("c{i}")) {
            taken = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(taken, "the stream stayed owned after its owner left");
    println!(
        "another connection's reading, collector hello and end on a glove's stream: refused; the glove lost nothing"
    );
}

/// A robot controller on loopback, one connection at a time: every line it receives, in
/// order, and its task (aborted, it closes the listener and the connection).
fn robot(
    listener: tokio::net::TcpListener,
) -> (
    tokio::sync::mpsc::UnboundedReceiver<String>,
    tokio::task::JoinHandle<()>,
) {
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    let task = tokio::spawn(async move {
        while let Ok((conn, _)) = listener.accept().await {
            let mut lines = tokio::io::BufReader::new(conn).lines();
            while let Ok(Some(line)) = lines.next_line().await {
                let _ = tx.send(line);
            }
        }
    });
    (rx, task)
}

async fn next_line(rx: &mut tokio::sync::mpsc::UnboundedReceiver<String>) -> String {
    tokio::time::timeout(Duration::from_secs(10), rx.recv())
        .await
        .expect("the robot got a line in time")
        .expect("the robot is listening")
}

/// Performs a take of `letter` as a whole gesture; the classified push it gets.
async fn perform(user: &mut Client, letter: &str, take: u64) -> Value {
    let r = user
        .call(gesture_request("glove", &letter_stream(letter, 1, take, 0.0)), "g")
        .await;
    assert_eq!(r["type"], "ok", "{r}");
    user.recv_type("classified").await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn actions_are_delivered_or_reported() {
    let dir = tempfile::tempdir().unwrap();
    // The robot, and a target that takes connections into its backlog and never accepts:
    // once the backlog is full, a connection to it hangs.
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let robot_addr = listener.local_addr().unwrap();
    let (mut lines, robot_task) = robot(listener);
    let stuck = tokio::net::TcpSocket::new_v4().unwrap();
    stuck.bind("127.0.0.1:0".parse().unwrap()).unwrap();
    let stuck_addr = stuck.local_addr().unwrap();
    let _stuck = stuck.listen(1).unwrap();
    let mut filling = Vec::new();
    for _ in 0..4 {
        if let Ok(Ok(c)) =
            tokio::time::timeout(Duration::from_millis(200), tokio::net::TcpStream::connect(stuck_addr)).await
        {
            filling.push(c);
        }
    }
    let (robot_s, stuck_s) = (robot_addr.to_string(), stuck_addr.to_string());
    let server = ServerChild::start(
        dir.path(),
        &[
            "--token",
            TOKEN,
            "--action-endpoint",
            &robot_s,
            "--action-target",
            &stuck_s,
        ],
    );
    let mut user = authed(server.socket_addr()).await;

    // Actions that could not be sent as meant are refused when they are bound.
    for (command, target, code) in [
        ("GO", Some("127.0.0.1:9"), "target_not_allowed"),
        ("GO\u{2028}STOP", None, "bad_value"),
        ("GO\u{1b}[2J", None, "bad_value"),
        ("GO\u{7f}", None, "bad_value"),
    ] {
        let mut action = json!({ "command": command });
        if let Some(t) = target {
            action["target"] = json!(t);
        }
        let r = user
            .call(json!({"type":"bind","gesture":"none","action":action}), "b")
            .await;
        assert_eq!(r["code"], code, "{command:?} {target:?}: {r}");
    }
    let long = "x".repeat(gestured::core::bank::MAX_COMMAND + 1);
    let r = user
        .call(json!({"type":"bind","gesture":"none","action":{"command":long}}), "b")
        .await;
    assert_eq!(r["code"], "bad_value", "{r}");

    // Two gestures: L stops the arm (the default endpoint), W opens the stuck target's door.
    for (letter, name, action) in [
        ("L", "halt", json!({"command":"STOP arm1"})),
        ("W", "open", json!({"command":"OPEN","target":stuck_s})),
    ] {
        let c = perform(&mut user, letter, 1).await;
        let qid = c["qid"].as_str().expect("asked").to_string();
        let r = user
            .call(json!({"type":"new","qid":qid,"label":name,"action":action}), "n")
            .await;
        assert_eq!(r["type"], "ok", "{r}");
    }
    // The stuck target's command first: it holds up only itself, and is reported.
    let c = perform(&mut user, "W", 2).await;
    assert_eq!(
        (c["gesture"].as_str(), c["decision"].as_str()),
        (Some("open"), Some("certain")),
        "{c}"
    );
    let c = perform(&mut user, "L", 2).await;
    assert_eq!(
        (c["gesture"].as_str(), c["decision"].as_str()),
        (Some("halt"), Some("certain")),
        "{c}"
    );
    assert_eq!(next_line(&mut lines).await, "STOP arm1");
    let failed = user.recv_type("action_failed").await;
    assert_eq!(failed["command"], "OPEN", "{failed}");
    assert_eq!(failed["target"], stuck_s, "{failed}");
    assert_eq!(failed["gesture"], "open", "{failed}");
    println!("stuck target: {}", failed["reason"]);

    // The robot restarts: the next command reaches the new listener, not the old connection.
    robot_task.abort();
    let _ = robot_task.await;
    let (mut lines, robot_task) = robot(tokio::net::TcpListener::bind(robot_addr).await.unwrap());
    let c = perform(&mut user, "L", 3).await;
    assert_eq!(c["decision"], "certain", "{c}");
    assert_eq!(next_line(&mut lines).await, "STOP arm1");

    // The robot gone for good: its command is reported, not logged as sent.
    robot_task.abort();
    let _ = robot_task.await;
    let c = perform(&mut user, "L", 4).await;
    assert_eq!(c["decision"], "certain", "{c}");
    let failed = user.recv_type("action_failed").await;
    assert_eq!(
        (failed["command"].as_str(), failed["target"].as_str()),
        (Some("STOP arm1"), Some(robot_s.as_str())),
        "{failed}"
    );
    assert!(
        failed["reason"].as_str().unwrap().starts_with("cannot connect"),
        "{failed}"
    );

    let stats = user.call(json!({"type":"stats"}), "s").await;
    assert_eq!(
        (
            stats["actions"].as_u64(),
            stats["actions_delivered"].as_u64(),
            stats["actions_failed"].as_u64()
        ),
        (Some(4), Some(2), Some(2)),
        "{stats}"
    );
    drop(filling);
}

/// Writes a bank for the server's default codebook, as a server would have journaled it:
/// gestures `g0`.. with one example each and a command of `command_len` bytes, then `ten`
/// with ten examples.
fn write_bank(dir: &std::path::Path, gestures: usize, command_len: usize) {
    use gestured::core::bank::Op;
    use gestured::core::bank::{Action, Bank, Example, LearningConfig, Origin};
    use gestured::server::store::Store;
    use std::sync::Arc;
    let encoder = Arc::new(gestured::assets::default_encoder());
    let model = gestured::core::config::Preset::Default.config();
    let codebook = gestured::server::codebooks::fingerprint_of(&encoder);
    let empty = || Bank::for_encoder(model.model.clone(), model.decision, &encoder).unwrap();
    let (mut store, mut bank, _) = Store::open(dir, codebook, 1_000_000, empty, |b| {
        b.attach_distances(&encoder.all_codeword_distances())
    })
    .unwrap();
    bank.set_learning(LearningConfig {
        max_examples: 200,
        ..model.learning
    });
    let mut preprocessor = encoder.preprocessor();
    let mut change = |bank: &mut Bank, op: Op| {
        op.check(bank).unwrap();
        store.append(&op).unwrap();
        op.apply(bank).unwrap();
    };
    let take = |letter: &str, seed: u64| {
        let readings = letter_stream(letter, 1, seed, 0.0);
        let t: Vec<f64> = readings.iter().map(|r| r.0).collect();
        let v: Vec<f64> = readings.iter().flat_map(|r| r.1.clone()).collect();
        gestured::core::recording::Recording::new(22, t, v).unwrap()
    };
    let letters = gestured::glove::hand::LETTERS;
    for i in 0..gestures {
        let symbols = preprocessor.encode(&take(letters[i % letters.len()], i as u64));
        let name = format!("g{i}");
        let update = bank
            .prepare_learn(&name, Example::new(symbols, None, Origin::Named, 0))
            .unwrap();
        change(
            &mut bank,
            Op::Learn {
                gesture: name.clone(),
                trained: Box::new(update.trained),
            },
        );
        let action = Action {
            command: "x".repeat(command_len),
            target: None,
        };
        change(
            &mut bank,
            Op::SetAction {
                gesture: name,
                action: Some(action),
            },
        );
    }
    for i in 0..10 {
        let symbols = preprocessor.encode(&take("W", 1000 + i));
        let update = bank
            .prepare_learn("ten", Example::new(symbols, None, Origin::Named, 0))
            .unwrap();
        change(
            &mut bank,
            Op::Learn {
                gesture: "ten".into(),
                trained: Box::new(update.trained),
            },
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replies_come_in_pages_that_a_client_can_take() {
    let dir = tempfile::tempdir().unwrap();
    // 150 gestures with 1 KiB commands: some 170 kB in one reply before pages.
    write_bank(dir.path(), 150, gestured::core::bank::MAX_COMMAND);
    let server = ServerChild::start(dir.path(), &["--token", TOKEN, "--max-gestures", "151"]);
    let mut user = authed(server.socket_addr()).await;
    let mut names = Vec::new();
    let mut offset = Some(0);
    let mut pages = 0;
    while let Some(at) = offset {
        let r = user.call(json!({"type":"list","offset":at}), "l").await;
        assert_eq!(r["type"], "ok", "{r}");
        assert_eq!(r["total"], 151, "{r}");
        let page = r["gestures"].as_array().unwrap();
        assert!(!page.is_empty() && page.len() <= gestured::protocol::MAX_PAGE);
        names.extend(page.iter().map(|g| g["name"].as_str().unwrap().to_string()));
        offset = r["next"].as_u64();
        pages += 1;
    }
    assert_eq!(names.len(), 151);
    assert_eq!(pages, 2);
    let r = user.call(json!({"type":"show","gesture":"ten","limit":4}), "s").await;
    assert_eq!(
        (
            r["examples"].as_array().unwrap().len(),
            r["examples_total"].as_u64(),
            r["next"].as_u64()
        ),
        (4, Some(10), Some(4)),
        "{r}"
    );
    let r = user.call(json!({"type":"show","gesture":"ten","offset":8}), "s").await;
    assert_eq!(
        (r["examples"].as_array().unwrap().len(), r["next"].as_u64()),
        (2, None),
        "{r}"
    );

    // The bank is full: a new gesture is refused, whether asked about or recognised.
    let c = perform(&mut user, "Y", 1).await;
    let r = match c["qid"].as_str() {
        Some(qid) => user.call(json!({"type":"new","qid":qid,"label":"extra"}), "n").await,
        None => user.call(json!({"type":"undo","label":"extra","new":true}), "u").await,
    };
    assert_eq!(r["code"], "bank_full", "{r}");
    assert_eq!(user.call(json!({"type":"ping"}), "p").await["pong"], true);
    println!("151 gestures with 1 KiB commands: listed in {pages} pages; a new one past --max-gestures refused");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_clients_pipelined_retrains_do_not_hold_up_another() {
    let dir = tempfile::tempdir().unwrap();
    write_bank(dir.path(), 0, 1);
    let server = ServerChild::start(dir.path(), &["--token", TOKEN]);
    let addr = server.socket_addr();
    let mut storm = authed(addr).await;
    let mut other = authed(addr).await;
    const RETRAINS: usize = 100;
    let mut burst = String::new();
    for i in 0..RETRAINS {
        burst.push_str(&format!(
            "{}\n",
            json!({"type":"retrain","gesture":"ten","id":format!("t{i}")})
        ));
    }
    storm.send_raw(burst.as_bytes()).await;
    // Give the burst a moment to reach the server ahead of the ping.
    tokio::time::sleep(Duration::from_millis(50)).await;
    let t0 = Instant::now();
    assert_eq!(other.call(json!({"type":"ping"}), "p").await["pong"], true);
    let ping = t0.elapsed();
    let stats = other.call(json!({"type":"stats"}), "s").await;
    let done = stats["retrain_attempts"].as_u64().unwrap();
    let last = storm.reply(&format!("t{}", RETRAINS - 1)).await;
    assert_eq!(last["type"], "ok", "{last}");
    let all = t0.elapsed();
    println!(
        "{RETRAINS} pipelined retrains of a 10-example gesture: another client's ping answered in {:.1} ms, with {done} done; all done in {:.0} ms",
        ping.as_secs_f64() * 1e3,
        all.as_secs_f64() * 1e3
    );
    assert!(done < RETRAINS as u64 / 2, "the ping waited for {done} retrains");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_connection_holds_a_bounded_share_of_streams_and_readings() {
    let dir = tempfile::tempdir().unwrap();
    let server = ServerChild::start(
        dir.path(),
        &[
            "--token",
            TOKEN,
            "--max-streams-per-connection",
            "4",
            "--max-held-readings",
            "1000",
        ],
    );
    let mut hog = authed(server.socket_addr()).await;
    // Moving fast on every channel: a gesture under way from the first readings on.
    let values = |i: usize| -> Vec<f64> { (0..22).map(|c| 60.0 * ((i as f64 / 3.0) + c as f64).sin()).collect() };
    for s in 0..5 {
        hog.send(json!({"type":"reading","stream":format!("s{s}"),"seq":1,"t_ms":0.0,"values":values(0),"id":format!("r{s}")}))
            .await;
    }
    assert_eq!(hog.call(json!({"type":"ping"}), "p").await["pong"], true);
    let refused: Vec<&Value> = hog.pending().iter().filter(|m| m["type"] == "error").collect();
    assert_eq!(refused.len(), 1, "{refused:?}");
    assert_eq!(
        (refused[0]["re"].as_str(), refused[0]["code"].as_str()),
        (Some("r4"), Some("too_many_streams"))
    );

    // Another connection's small gesture under way is not the one dropped.
    let mut honest = authed(server.socket_addr()).await;
    let items: Vec<Value> = (0..20)
        .map(|i| json!({"seq": i + 1, "t_ms": i as f64 * 5.0, "values": values(i)}))
        .collect();
    honest
        .send(json!({"type":"readings","stream":"h0","items":items,"id":"h"}))
        .await;
    assert_eq!(honest.call(json!({"type":"ping"}), "hp").await["pong"], true);

    // 1,500 readings of one gesture, 5 ms apart: past the 1,000 held, it is dropped.
    let mut codes = Vec::new();
    for batch in 0..15 {
        let items: Vec<Value> = (0..100)
            .map(|k| {
                let i = 1 + batch * 100 + k;
                json!({"seq": i + 1, "t_ms": i as f64 * 5.0, "values": values(i)})
            })
            .collect();
        hog.send(json!({"type":"readings","stream":"s0","items":items,"id":format!("b{batch}")}))
            .await;
    }
    assert_eq!(hog.call(json!({"type":"ping"}), "p2").await["pong"], true);
    for m in hog.pending() {
        if m["re"].as_str().is_some_and(|re| re.starts_with('b')) {
            codes.push(m["code"].as_str().unwrap_or("").to_string());
        }
    }
    let stats = hog.call(json!({"type":"stats"}), "s").await;
    println!(
        "a gesture of 1,500 readings beside --max-held-readings 1000: replies {codes:?}; gestures dropped {}",
        stats["gestures_dropped"]
    );
    assert!(codes.iter().any(|c| c == "too_many_readings"), "{codes:?}");
    assert!(stats["gestures_dropped"].as_u64().unwrap() >= 1, "{stats}");
    assert_eq!(honest.call(json!({"type":"ping"}), "hp2").await["pong"], true);
    assert!(
        honest.pending().iter().all(|m| m["type"] != "error"),
        "the small gesture was dropped: {:?}",
        honest.pending()
    );
}
