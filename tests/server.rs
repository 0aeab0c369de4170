//! The recognizer server as its users use it: real TCP connections to a server on a port-0
//! listener, JSON lines both ways.

mod common;

use std::time::Duration;

use common::{gesture_request, letter_stream, send_readings, Client, TestServer};
use gestured::server::ServerConfig;
use serde_json::{json, Value};
use tokio::io::AsyncBufReadExt;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_interactive_loop_learns_a_gesture_from_one_example() {
    let dir = tempfile::tempdir().unwrap();
    // A robot controller that receives actions.
    let robot = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let robot_addr = robot.local_addr().unwrap();
    let mut config = ServerConfig::new(dir.path().to_path_buf());
    config.action_endpoint = Some(robot_addr.to_string());
    let server = TestServer::start_with(config).await;

    let (_, hello) = Client::connect(server.addr).await;
    assert_eq!(hello["channels"], 22);
    assert_eq!(hello["proto"], 1);
    let (mut user, _) = Client::connect(server.addr).await;
    let mut glove = Client::collector(server.addr, "glove-1").await;

    // 1. A gesture nobody taught: the server asks.
    let seq = send_readings(&mut glove, "glove-1", &letter_stream("L", 1, 10, 0.0), 0).await;
    let classified = user.recv_type("classified").await;
    assert_eq!(classified["decision"], "unknown", "{classified}");
    let query = user.recv_type("query").await;
    assert_eq!(query["reason"], "unknown");
    assert!(query["best"].is_null());
    let qid = query["qid"].as_str().unwrap().to_string();

    // 2. The user names it, with an action.
    let r = user
        .call(
            json!({"type":"new","qid":qid,"label":"halt","action":{"command":"STOP arm1"}}),
            "n1",
        )
        .await;
    assert_eq!(r["type"], "ok", "{r}");
    assert_eq!(r["examples"], 1);
    let learned = user.recv_type("learned").await;
    assert_eq!(learned["gesture"], "halt");
    assert_eq!(learned["created"], true);

    // 3. The same gesture again, another take: recognised with certainty, action performed.
    send_readings(&mut glove, "glove-1", &letter_stream("L", 1, 11, 10_000.0), seq).await;
    let classified = user.recv_type("classified").await;
    assert_eq!(classified["gesture"], "halt", "{classified}");
    assert_eq!(classified["decision"], "certain", "{classified}");
    let action = user.recv_type("action").await;
    assert_eq!(action["action"]["command"], "STOP arm1");
    let (robot_conn, _) = tokio::time::timeout(Duration::from_secs(5), robot.accept())
        .await
        .unwrap()
        .unwrap();
    let mut lines = tokio::io::BufReader::new(robot_conn).lines();
    let line = tokio::time::timeout(Duration::from_secs(5), lines.next_line())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(line.as_deref(), Some("STOP arm1"));

    let list = user.call(json!({"type":"list"}), "l").await;
    assert_eq!(list["gestures"][0]["name"], "halt");
    assert_eq!(list["gestures"][0]["action"]["command"], "STOP arm1");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_first_answer_wins() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(dir.path()).await;
    let (mut a, _) = Client::connect(server.addr).await;
    let (mut b, _) = Client::connect(server.addr).await;
    // A whole gesture sent at once gets a query too.
    let readings = letter_stream("Y", 2, 1, 0.0);
    let t: Vec<f64> = readings.iter().map(|r| r.0).collect();
    let v: Vec<Vec<f64>> = readings.iter().map(|r| r.1.clone()).collect();
    let r = a
        .call(json!({"type":"gesture","stream":"s","t_ms":t,"values":v}), "g")
        .await;
    let qid = r["qid"].as_str().unwrap().to_string();
    let qa = a.recv_type("query").await;
    let qb = b.recv_type("query").await;
    assert_eq!(qa["qid"], qid);
    assert_eq!(qb["qid"], qid);
    a.send(json!({"type":"new","qid":qid,"label":"Y","id":"a"})).await;
    b.send(json!({"type":"new","qid":qid,"label":"why","id":"b"})).await;
    let ra = a.reply("a").await;
    let rb = b.reply("b").await;
    let codes: Vec<&Value> = vec![&ra["type"], &rb["type"]];
    assert_eq!(codes.iter().filter(|c| **c == "ok").count(), 1, "{ra} {rb}");
    let loser = if ra["type"] == "ok" { &rb } else { &ra };
    assert_eq!(loser["code"], "already_answered", "{loser}");
    assert_eq!(loser["fatal"], false);
    let list = a.call(json!({"type":"list"}), "l").await;
    assert_eq!(list["gestures"].as_array().unwrap().len(), 1);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_gets_a_coded_error_and_the_connection_stays_open() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(dir.path()).await;
    let (mut c, _) = Client::connect(server.addr).await;
    let twenty_one: Vec<f64> = vec![1.0; 21];
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (b"this is not json\n".to_vec(), "bad_json"),
        (b"[1,2,3]\n".to_vec(), "bad_json"),
        (b"\xff\xfe\xfd\n".to_vec(), "bad_utf8"),
        (b"{\"type\":\"teleport\"}\n".to_vec(), "unknown_type"),
        (b"{\"no_type\":1}\n".to_vec(), "unknown_type"),
        (b"{\"type\":\"confirm\",\"qid\":7}\n".to_vec(), "bad_field"),
        (b"{\"type\":\"rename\",\"from\":\"a\"}\n".to_vec(), "bad_field"),
        (
            format!(
                "{}\n",
                json!({"type":"reading","stream":"g","seq":1,"t_ms":0,"values":twenty_one})
            )
            .into_bytes(),
            "wrong_channels",
        ),
        (
            b"{\"type\":\"reading\",\"stream\":\"g\",\"seq\":1,\"t_ms\":-1,\"values\":[1]}\n".to_vec(),
            "bad_value",
        ),
        (
            b"{\"type\":\"reading\",\"stream\":\"g\",\"seq\":1,\"t_ms\":1e999,\"values\":[1]}\n".to_vec(),
            "bad_json",
        ),
        // Resampling would make 3e13 frames of it: refused, not allocated. Its last time
        // goes back, so its first-to-last duration is short, but not what it spans.
        (
            format!(
                "{}\n",
                json!({"type":"gesture","t_ms":[0.0, 1e15, 5.0],"values":vec![vec![1.0; 22]; 3]})
            )
            .into_bytes(),
            "bad_value",
        ),
        (
            format!("{}\n", json!({"type":"hello","proto":1,"name":"x".repeat(65)})).into_bytes(),
            "bad_value",
        ),
        // An action must go out as one line to a host:port.
        (
            b"{\"type\":\"bind\",\"gesture\":\"x\",\"action\":{\"command\":\"GO\\nSTOP\"}}\n".to_vec(),
            "bad_value",
        ),
        (
            b"{\"type\":\"bind\",\"gesture\":\"x\",\"action\":{\"command\":\" \"}}\n".to_vec(),
            "bad_value",
        ),
        (
            b"{\"type\":\"new\",\"qid\":\"q1\",\"label\":\"x\",\"action\":{\"command\":\"GO\",\"target\":\"robot:99999\"}}\n"
                .to_vec(),
            "bad_value",
        ),
        (b"{\"type\":\"confirm\",\"qid\":\"q999\"}\n".to_vec(), "not_found"),
        (
            b"{\"type\":\"rename\",\"from\":\"nope\",\"to\":\"x\"}\n".to_vec(),
            "not_found",
        ),
        (b"{\"type\":\"show\",\"gesture\":\"nope\"}\n".to_vec(), "not_found"),
        (format!("{}\n", "x".repeat(100_000)).into_bytes(), "line_too_long"),
        (b"GET / HTTP/1.1\r\n".to_vec(), "bad_json"),
    ];
    for (line, code) in cases {
        c.send_raw(&line).await;
        let m = c
            .recv()
            .await
            .unwrap_or_else(|| panic!("no reply for {}", String::from_utf8_lossy(&line)));
        assert_eq!(m["type"], "error", "{m}");
        assert_eq!(
            m["code"],
            code,
            "for {:?}: {m}",
            String::from_utf8_lossy(&line[..line.len().min(60)])
        );
        assert_eq!(m["fatal"], false);
        let pong = c.call(json!({"type":"ping"}), "p").await;
        assert_eq!(pong["pong"], true);
    }
    // An empty or invalid label.
    let r = c
        .call(gesture_request("default", &letter_stream("B", 3, 1, 0.0)), "g")
        .await;
    let qid = r["qid"].as_str().unwrap().to_string();
    for label in ["", "has space", &"x".repeat(65)] {
        let r = c.call(json!({"type":"new","qid":qid,"label":label}), "bad").await;
        assert_eq!(r["code"], "bad_label", "{r}");
    }
    // The query is still open after the refusals.
    let r = c.call(json!({"type":"new","qid":qid,"label":"B"}), "ok").await;
    assert_eq!(r["type"], "ok", "{r}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restart_keeps_the_bank() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(dir.path()).await;
    let (mut c, _) = Client::connect(server.addr).await;
    for (i, letter) in ["A", "B", "C"].iter().enumerate() {
        let r = c
            .call(
                gesture_request("default", &letter_stream(letter, 5, i as u64, 0.0)),
                "g",
            )
            .await;
        let qid = r["qid"].as_str().unwrap().to_string();
        let r = c.call(json!({"type":"new","qid":qid,"label":letter}), "n").await;
        assert_eq!(r["type"], "ok", "{r}");
    }
    let r = c
        .call(json!({"type":"bind","gesture":"B","action":{"command":"go"}}), "b")
        .await;
    assert_eq!(r["type"], "ok");
    let r = c.call(json!({"type":"rename","from":"C","to":"see"}), "r").await;
    assert_eq!(r["type"], "ok");
    let before = server.stop().await;

    let server = TestServer::start(dir.path()).await;
    let (mut c, hello) = Client::connect(server.addr).await;
    assert_eq!(hello["gestures"], 3);
    let list = c.call(json!({"type":"list"}), "l").await;
    assert_eq!(common::gesture_names(&list), ["A", "B", "see"]);
    assert_eq!(list["gestures"][1]["action"]["command"], "go");
    let after = server.stop().await;
    assert_eq!(before.gestures(), after.gestures());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_does_not_read_is_dropped_and_others_keep_everything() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::new(dir.path().to_path_buf());
    config.send_queue_bytes = 256 << 10;
    let server = TestServer::start_with(config).await;
    // The sleeper connects and never reads; the kernel buffers fill, then its queue.
    let sleeper = tokio::net::TcpStream::connect(server.addr).await.unwrap();
    let (mut watcher, _) = Client::connect(server.addr).await;
    // The glove reads its replies on a task of its own, as a collector would.
    let (glove_read, mut glove) = tokio::net::TcpStream::connect(server.addr).await.unwrap().into_split();
    let drain = tokio::spawn(async move {
        let mut lines = tokio::io::BufReader::new(glove_read).lines();
        let mut n = 0u64;
        while let Ok(Some(_)) = lines.next_line().await {
            n += 1;
        }
        n
    });
    // Many small gestures, each answered by two pushes: far more than the kernel buffers
    // between the server and the sleeper hold.
    let v = vec![vec![0.5; 22], vec![0.6; 22]];
    let n = 20_000;
    let line = format!("{}\n", json!({"type":"gesture","stream":"s","t_ms":[0, 10],"values":v}));
    let batch = line.repeat(20);
    {
        // The glove wants its replies only, not every push (as a collector would).
        use tokio::io::AsyncWriteExt;
        glove
            .write_all(b"{\"type\":\"subscribe\",\"topics\":[]}\n")
            .await
            .unwrap();
    }
    let mut last_seq = 0;
    for _ in 0..n / 20 {
        use tokio::io::AsyncWriteExt;
        glove.write_all(batch.as_bytes()).await.unwrap();
        // The watcher reads as fast as a live client would: it gets all 40 pushes in order.
        let mut seen = 0;
        while seen < 40 {
            let m = watcher.recv().await.expect("the watcher keeps getting messages");
            if m["type"] != "classified" && m["type"] != "query" {
                continue;
            }
            let seq = m["seq"].as_u64().unwrap();
            assert_eq!(seq, last_seq + 1, "a push went missing or out of order");
            last_seq = seq;
            seen += 1;
        }
    }
    let stats = watcher.call(json!({"type":"stats"}), "s").await;
    assert!(stats["slow_consumers"].as_u64().unwrap() >= 1, "{stats}");
    drop(sleeper);
    drop(glove);
    server.stop().await;
    assert!(
        drain.await.unwrap() >= n as u64,
        "the glove got a reply to every gesture"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_token_is_checked_in_hello() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::new(dir.path().to_path_buf());
    config.token = Some("s3cret-0123456789".into());
    let server = TestServer::start_with(config).await;
    let (mut c, hello) = Client::connect(server.addr).await;
    assert_eq!(hello["auth_required"], true);
    let r = c.call(json!({"type":"list"}), "x").await;
    assert_eq!(r["code"], "unauthorized", "{r}");
    assert_eq!(r["fatal"], true);
    assert!(c.recv().await.is_none(), "closed after a fatal error");

    let (mut c, _) = Client::connect(server.addr).await;
    c.send(json!({"type":"hello","proto":1,"token":"wrong"})).await;
    let r = c.recv_type("error").await;
    assert_eq!(r["code"], "unauthorized");

    let (mut c, _) = Client::connect(server.addr).await;
    let r = c
        .call(json!({"type":"hello","proto":1,"token":"s3cret-0123456789"}), "h")
        .await;
    assert_eq!(r["type"], "ok");
    let r = c.call(json!({"type":"list"}), "l").await;
    assert_eq!(r["type"], "ok");

    let (mut c, _) = Client::connect(server.addr).await;
    c.send(json!({"type":"hello","proto":2,"token":"s3cret-0123456789"}))
        .await;
    let r = c.recv_type("error").await;
    assert_eq!(r["code"], "unsupported_proto");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn too_many_connections_get_server_busy() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::new(dir.path().to_path_buf());
    config.max_connections = 2;
    let server = TestServer::start_with(config).await;
    let (_a, _) = Client::connect(server.addr).await;
    let (_b, _) = Client::connect(server.addr).await;
    let s = tokio::net::TcpStream::connect(server.addr).await.unwrap();
    let mut lines = tokio::io::BufReader::new(s).lines();
    let line = tokio::time::timeout(Duration::from_secs(5), lines.next_line())
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    let m: Value = serde_json::from_str(&line).unwrap();
    assert_eq!(m["code"], "server_busy");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_connection_is_closed_after_the_idle_timeout() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::new(dir.path().to_path_buf());
    config.idle_timeout = Some(Duration::from_millis(300));
    let server = TestServer::start_with(config).await;
    let (mut c, _) = Client::connect(server.addr).await;
    let t0 = std::time::Instant::now();
    let m = c.recv().await.expect("an error before the close");
    assert_eq!(m["code"], "idle_timeout", "{m}");
    assert_eq!(m["fatal"], true);
    assert!(c.recv().await.is_none(), "closed");
    assert!(t0.elapsed() >= Duration::from_millis(250));
    // A connection that keeps talking stays.
    let (mut c, _) = Client::connect(server.addr).await;
    for _ in 0..5 {
        tokio::time::sleep(Duration::from_millis(150)).await;
        assert_eq!(c.call(json!({"type":"ping"}), "p").await["pong"], true);
    }
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_time_is_used_for_batch_retraining() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::new(dir.path().to_path_buf());
    config.recognizer.idle_retrain_after = Duration::from_millis(100);
    let server = TestServer::start_exact("127.0.0.1:0", config).await;
    let addr = server.addr;
    let (mut c, _) = Client::connect(addr).await;
    for take in 0..2 {
        let r = c
            .call(gesture_request("s", &letter_stream("W", 4, take, 0.0)), "g")
            .await;
        let qid = r["qid"].as_str().map(String::from);
        let answer = match (take, qid) {
            (0, Some(q)) => json!({"type":"new","qid":q,"label":"W"}),
            (_, Some(q)) => json!({"type":"correct","qid":q,"label":"W"}),
            (_, None) => continue,
        };
        assert_eq!(c.call(answer, "a").await["type"], "ok");
    }
    // Nothing arrives for a while: the server tries batch training on its own.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let stats = c.call(json!({"type":"stats"}), "s").await;
    assert!(stats["retrain_attempts"].as_u64().unwrap() >= 1, "{stats}");
    // Whatever it kept, the gesture is still recognised (a fresh connection sees only this
    // gesture's push).
    let (mut c2, _) = Client::connect(addr).await;
    let r = c2
        .call(gesture_request("s", &letter_stream("W", 4, 9, 0.0)), "g2")
        .await;
    let classified = c2.recv_type("classified").await;
    assert_eq!(classified["gesture"], "W", "{classified} {r}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn candidates_are_ranked_by_score() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start_exact("127.0.0.1:0", ServerConfig::new(dir.path().to_path_buf())).await;
    let (mut c, _) = Client::connect(server.addr).await;
    let mut taught = 0;
    for letter in ["A", "B", "C", "W"] {
        let r = c
            .call(gesture_request("s", &letter_stream(letter, 1, 0, 0.0)), "g")
            .await;
        // Taken for a taught letter with certainty: no query, nothing to name.
        let Some(q) = r["qid"].as_str() else { continue };
        let answer = json!({"type":"new","qid":q,"label":letter});
        assert_eq!(c.call(answer, "a").await["type"], "ok", "{r}");
        taught += 1;
    }
    assert!(taught >= 3, "distinct letters are asked about");
    // A fresh connection sees only its own gestures' pushes.
    let (mut c2, _) = Client::connect(server.addr).await;
    for take in 1..4 {
        c2.call(gesture_request("s", &letter_stream("B", 2, take, 0.0)), "t")
            .await;
        let classified = c2.recv_type("classified").await;
        let candidates = classified["candidates"].as_array().unwrap();
        assert_eq!(candidates.len(), taught, "{classified}");
        let score = |k: &Value| k["score"].as_f64().unwrap();
        assert!(
            candidates.windows(2).all(|w| score(&w[0]) >= score(&w[1])),
            "{classified}"
        );
        let ll = |k: &Value| k["log_likelihood"].as_f64().unwrap();
        // The penalty only takes away, and the broadest of the gestures pays some.
        assert!(candidates.iter().all(|k| score(k) <= ll(k) + 1e-9), "{classified}");
        assert!(candidates.iter().any(|k| score(k) < ll(k) - 1e-9), "{classified}");
        assert_eq!(classified["gesture"], candidates[0]["gesture"]);
    }
    server.stop().await;
}

/// With one gesture in the bank, another letter is asked about, with that gesture as its
/// guess; returns the query's id.
async fn query_with_guess(c: &mut Client, id: &str) -> String {
    // Some letters are taken for it with certainty: the first that is asked about.
    for (take, letter) in ["M", "W", "L", "Y", "U", "K", "E", "D"].iter().enumerate() {
        let r = c
            .call(gesture_request("g", &letter_stream(letter, 2, take as u64, 0.0)), id)
            .await;
        if let Some(qid) = r["qid"].as_str() {
            return qid.to_string();
        }
    }
    panic!("no letter was asked about");
}

/// A query's guess follows the gesture, not its name: renamed, confirming the query adds
/// to the renamed gesture (it once created a gesture under the old name); deleted, there
/// is no guess left to confirm (confirming once brought the gesture back).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_queried_guess_follows_renames_and_deletes() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::new(dir.path().to_path_buf());
    // Only answers teach, so that the example counts below are the answers'.
    config.recognizer.auto_learn = false;
    let server = TestServer::start_with(config).await;
    let (mut c, _) = Client::connect(server.addr).await;
    let r = c.call(gesture_request("g", &letter_stream("A", 1, 1, 0.0)), "a").await;
    let r = c.call(json!({"type":"new","qid":r["qid"],"label":"A"}), "teach").await;
    assert_eq!(r["created"], true, "{r}");
    let q = query_with_guess(&mut c, "m1").await;
    let r = c.call(json!({"type":"rename","from":"A","to":"Z"}), "ren").await;
    assert_eq!(r["type"], "ok", "{r}");
    let r = c.call(json!({"type":"confirm","qid":q}), "conf").await;
    assert_eq!(
        (r["gesture"].clone(), r["created"].clone(), r["examples"].clone()),
        (json!("Z"), json!(false), json!(2)),
        "{r}"
    );
    let list = c.call(json!({"type":"list"}), "l").await;
    assert_eq!(list["gestures"].as_array().unwrap().len(), 1, "{list}");
    let q = query_with_guess(&mut c, "m2").await;
    c.call(json!({"type":"delete","gesture":"Z"}), "del").await;
    let r = c.call(json!({"type":"confirm","qid":q}), "conf2").await;
    assert_eq!(r["code"], "not_found", "{r}");
    let list = c.call(json!({"type":"list"}), "l2").await;
    assert_eq!(list["gestures"].as_array().unwrap().len(), 0, "{list}");
    server.stop().await;
}

/// A rename to the gesture's own name changes nothing: it is answered as a rename is, but
/// pushes no `bank` event (it once told every client of a rename that did not happen).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn renaming_a_gesture_to_its_own_name_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(dir.path()).await;
    let (mut c, _) = Client::connect(server.addr).await;
    let r = c.call(gesture_request("g", &letter_stream("A", 1, 1, 0.0)), "a").await;
    c.call(json!({"type":"new","qid":r["qid"],"label":"A"}), "teach").await;
    let r = c.call(json!({"type":"rename","from":"A","to":"A"}), "same").await;
    assert_eq!(
        (r["type"].clone(), r["gesture"].clone()),
        (json!("ok"), json!("A")),
        "{r}"
    );
    let r = c.call(json!({"type":"rename","from":"B","to":"B"}), "missing").await;
    assert_eq!(r["code"], "not_found", "{r}");
    c.call(json!({"type":"rename","from":"A","to":"Z"}), "real").await;
    let push = c.recv_type("bank").await;
    assert_eq!(
        (push["event"].clone(), push["to"].clone()),
        (json!("renamed"), json!("Z")),
        "{push}"
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn streams_past_the_limit_are_refused_until_idle_ones_are_forgotten() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::new(dir.path().to_path_buf());
    config.recognizer.max_streams = 3;
    config.recognizer.stream_idle = Duration::from_millis(600);
    let server = TestServer::start_with(config).await;
    let (mut c, hello) = Client::connect(server.addr).await;
    let values = vec![0.0; hello["channels"].as_u64().unwrap() as usize];
    let reading =
        |stream: &str, id: &str| json!({"type":"reading","stream":stream,"seq":1,"t_ms":0.0,"values":values,"id":id});
    // Readings are answered only when refused: a ping after them tells that none was.
    for s in ["g0", "g1", "g2"] {
        c.send(reading(s, s)).await;
    }
    assert_eq!(c.call(json!({"type":"ping"}), "p1").await["type"], "ok");
    let refused = c.call(reading("g3", "g3"), "g3").await;
    assert_eq!(
        (refused["type"].as_str(), refused["code"].as_str()),
        (Some("error"), Some("too_many_streams")),
        "{refused}"
    );
    // A stream already followed still takes readings, and the connection goes on.
    c.send(reading("g1", "g1-again")).await;
    let stats = c.call(json!({"type":"stats"}), "s1").await;
    assert_eq!(stats["streams"], 3, "{stats}");
    // Silent for longer than stream_idle (and a 200 ms tick): all three are forgotten.
    tokio::time::sleep(Duration::from_millis(1200)).await;
    let stats = c.call(json!({"type":"stats"}), "s2").await;
    assert_eq!(stats["streams"], 0, "{stats}");
    c.send(reading("g3", "g3-again")).await;
    assert_eq!(c.call(json!({"type":"ping"}), "p2").await["type"], "ok");
    let stats = c.call(json!({"type":"stats"}), "s3").await;
    assert_eq!(stats["streams"], 1, "{stats}");
    assert!(
        c.pending().is_empty(),
        "no reading but g3's first was refused: {:?}",
        c.pending()
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_collector_is_heard_from_its_first_reading() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(dir.path()).await;
    let hello = |session: &str| json!({"type":"hello","proto":1,"role":"collector","name":"glove-9","session":session});
    // One connection of a collector's run: hello, readings `seqs`, and a ping to be sure
    // the server has them.
    async fn run_of(addr: std::net::SocketAddr, hello: Value, seqs: std::ops::RangeInclusive<u64>) {
        let (mut c, h) = Client::connect(addr).await;
        assert_eq!(c.call(hello, "h").await["type"], "ok");
        let values = vec![0.0; h["channels"].as_u64().unwrap() as usize];
        for seq in seqs {
            c.send(json!({"type":"reading","stream":"glove-9","seq":seq,"t_ms":seq as f64 * 10.0,"values":values}))
                .await;
        }
        assert_eq!(c.call(json!({"type":"ping"}), "p").await["type"], "ok");
    }
    run_of(server.addr, hello("run-1"), 1..=100).await;
    // The same run reconnects and resends its last ten before going on.
    run_of(server.addr, hello("run-1"), 91..=110).await;
    // The collector restarts: a new run, from seq 1 and its clock at 0.
    run_of(server.addr, hello("run-2"), 1..=50).await;
    let (mut c, _) = Client::connect(server.addr).await;
    let stats = c.call(json!({"type":"stats"}), "s").await;
    assert_eq!(
        (stats["readings"].as_u64(), stats["readings_duplicate"].as_u64()),
        (Some(160), Some(10)),
        "{stats}"
    );
    assert_eq!(stats["streams"], 1, "{stats}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gaps_in_seq_are_counted_and_implausible_jumps_refused() {
    use gestured::server::recognizer::MAX_SEQ_GAP;
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(dir.path()).await;
    let (mut c, h) = Client::connect(server.addr).await;
    let values = vec![0.0; h["channels"].as_u64().unwrap() as usize];
    // Two streams, each from seq 1 to the largest jump allowed, then on to the largest
    // seq: that jump is refused (it would make every later reading a duplicate).
    for stream in ["a", "b"] {
        for (i, seq) in [1, 1 + MAX_SEQ_GAP, u64::MAX].into_iter().enumerate() {
            c.send(json!({"type":"reading","stream":stream,"seq":seq,"t_ms":i as f64,"values":values,"id":format!("{stream}{i}")}))
                .await;
        }
        let r = c.reply(&format!("{stream}2")).await;
        assert_eq!(r["code"], "bad_seq", "{r}");
    }
    let stats = c.call(json!({"type":"stats"}), "s").await;
    assert_eq!(
        stats["readings_missing"].as_u64(),
        Some(2 * (MAX_SEQ_GAP - 1)),
        "{stats}"
    );
    assert_eq!(stats["readings"], 4, "{stats}");
    assert_eq!(stats["readings_refused"], 2, "{stats}");
    server.stop().await;
}

#[tokio::test]
async fn an_end_resent_after_a_reconnection_does_not_cut_the_next_gesture() {
    let dir = tempfile::tempdir().unwrap();
    let server = common::TestServer::start(dir.path()).await;
    let mut c = Client::collector(server.addr, "g").await;
    // Each letter without the stillness after it, so only an end can end it.
    let a: Vec<_> = common::letter_stream("A", 1, 1, 0.0).into_iter().take(60).collect();
    let seq = common::send_readings(&mut c, "g", &a, 0).await;
    let r = c.call(json!({"type":"end","stream":"g","seq":seq}), "e1").await;
    assert_eq!(r["ended"], true, "{r}");
    let l: Vec<_> = common::letter_stream("L", 1, 2, 2000.0).into_iter().take(60).collect();
    let last = common::send_readings(&mut c, "g", &l, seq).await;
    let r = c.call(json!({"type":"end","stream":"g","seq":seq}), "e2").await;
    assert_eq!(r["ended"], false, "a resent end must not end L: {r}");
    let r = c.call(json!({"type":"end","stream":"g","seq":last}), "e3").await;
    assert_eq!(r["ended"], true, "{r}");
}

/// `start` holds a gesture open through the still moments a stillness cut would end it at,
/// until `end`; a resent `start` (its seq seen already) begins nothing.
#[tokio::test]
async fn a_started_gesture_lasts_until_its_end_and_a_resent_start_is_ignored() {
    let dir = tempfile::tempdir().unwrap();
    let server = common::TestServer::start(dir.path()).await;
    let mut c = common::Client::collector(server.addr, "g").await;
    let r = c.call(json!({"type":"start","stream":"g","seq":0}), "s1").await;
    assert_eq!(r["started"], true, "{r}");
    // A letter with its stillness after it, then another: two gestures by stillness.
    let a = common::letter_stream("A", 1, 1, 0.0);
    let t = a.last().unwrap().0 + 10.0;
    let b = common::letter_stream("B", 1, 2, t);
    let seq = common::send_readings(&mut c, "g", &a, 0).await;
    let seq = common::send_readings(&mut c, "g", &b, seq).await;
    let r = c.call(json!({"type":"start","stream":"g","seq":0}), "s2").await;
    assert_eq!(r["started"], false, "a resent start: {r}");
    let r = c.call(json!({"type":"end","stream":"g","seq":seq}), "e").await;
    assert_eq!(r["ended"], true, "{r}");
    let q = c.recv_type("classified").await;
    let span = &q["span"];
    assert_eq!(
        (span["start_ms"].as_f64(), span["end_ms"].as_f64()),
        (Some(a[0].0), Some(b.last().unwrap().0)),
        "{q}"
    );
    let s = c.call(json!({"type":"stats"}), "st").await;
    assert_eq!(s["gestures"], 1, "one gesture from start to end: {s}");
}

/// A glove whose readings come in units four times finer than its codebook's, with its
/// noise: the fixed motion threshold takes its rest for motion, and a threshold from each
/// stream's own noise (`--noise-factor`) finds its two letters, after a second of rest to
/// calibrate on. Counted by the `classified` pushes, one a gesture cut.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_threshold_from_the_noise_cuts_a_sensor_in_other_units() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let mut noisy = |readings: Vec<(f64, Vec<f64>)>| -> Vec<(f64, Vec<f64>)> {
        readings
            .into_iter()
            .map(|(t, v)| {
                let v = v
                    .iter()
                    .map(|x| 4.0 * (x + 2.0 * (rng.gen::<f64>() - 0.5) * 3.46))
                    .collect();
                (t, v)
            })
            .collect()
    };
    // 1.5 s of rest, A, 1 s of rest (beside the 0.9 s of each letter's own), B: 10 ms apart.
    let a = letter_stream("A", 1, 1, 1500.0);
    let mut readings: Vec<(f64, Vec<f64>)> = (0..150).map(|i| (i as f64 * 10.0, a[0].1.clone())).collect();
    readings.extend(a);
    let (t, last) = readings.last().cloned().unwrap();
    readings.extend((1..=100).map(|i| (t + i as f64 * 10.0, last.clone())));
    readings.extend(letter_stream("B", 1, 2, t + 1010.0));
    let stream = noisy(readings);
    let cuts = |noise_factor: Option<f64>| {
        let stream = stream.clone();
        async move {
            let dir = tempfile::tempdir().unwrap();
            let mut config = ServerConfig::new(dir.path().to_path_buf());
            config.recognizer.segmenter.noise_factor = noise_factor;
            let server = TestServer::start_with(config).await;
            let (mut user, _) = Client::connect(server.addr).await;
            let mut glove = Client::collector(server.addr, "glove-1").await;
            send_readings(&mut glove, "glove-1", &stream, 0).await;
            glove.call(json!({"type":"end","stream":"glove-1"}), "e").await;
            user.call(json!({"type":"ping"}), "p").await;
            let cut = user.pending().iter().filter(|m| m["type"] == "classified").count();
            server.stop().await;
            cut
        }
    };
    let fixed = cuts(None).await;
    assert_ne!(fixed, 2, "the fixed threshold should fail on this sensor: {fixed} cut");
    assert_eq!(cuts(Some(2.0)).await, 2);
}
