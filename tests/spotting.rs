//! Spotting as its users use it: a server with spotting on, over real TCP. A user teaches
//! letters from the queries that stillness-cut gestures raise, then performs letters back to
//! back with no pause, and each is recognised in order with where it lies in the stream.

mod common;

use common::{letter_stream, send_readings, Client, TestServer};
use gestured::server::ServerConfig;
use serde_json::{json, Value};

/// Timed readings.
type Readings = Vec<(f64, Vec<f64>)>;

/// Letters performed back to back from `t0`: no stillness between them. Returns the
/// readings and where each letter lies.
fn fluid(letters: &[(&str, u64)], t0: f64) -> (Readings, Vec<(f64, f64)>) {
    let (mut out, mut spans): (Readings, Vec<(f64, f64)>) = (Vec::new(), Vec::new());
    let mut t = t0;
    for &(letter, take) in letters {
        // letter_stream pads 900 ms of stillness after the letter: leave it out.
        let mut one = letter_stream(letter, 1, take, 0.0);
        one.truncate(one.len() - 90);
        let start = t;
        for (dt, v) in one {
            out.push((start + dt, v));
        }
        t = out.last().unwrap().0 + 10.0;
        spans.push((start, t - 10.0));
    }
    // Then still, so that the last is reported too.
    let (last_t, last_v) = out.last().cloned().unwrap();
    out.extend((1..=90).map(|i| (last_t + i as f64 * 10.0, last_v.clone())));
    (out, spans)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn letters_taught_from_queries_are_spotted_back_to_back_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::new(dir.path().to_path_buf());
    config.recognizer.spotting = true;
    let server = TestServer::start_with(config).await;
    let (mut glove, _) = Client::connect(server.addr).await;
    let (mut user, _) = Client::connect(server.addr).await;

    // Teach three letters twice each, from the queries their stillness-cut takes raise.
    let (mut seq, mut t) = (0, 0.0);
    for (round, take) in [10, 11].into_iter().enumerate() {
        for letter in ["L", "Y", "B"] {
            let readings = letter_stream(letter, 1, take, t);
            t = readings.last().unwrap().0 + 10.0;
            seq = send_readings(&mut glove, "glove", &readings, seq).await;
            let classified = user.recv_type("classified").await;
            let span = &classified["span"];
            assert!(
                span["start_ms"].as_f64().unwrap() < span["end_ms"].as_f64().unwrap(),
                "{classified}"
            );
            if classified["decision"] == "certain" {
                continue;
            }
            let query = user.recv_type("query").await;
            assert_eq!(query["span"], *span, "a query says where its gesture lies: {query}");
            let qid = query["qid"].as_str().unwrap();
            let answer = if round == 0 { "new" } else { "correct" };
            let r = user
                .call(json!({"type":answer,"qid":qid,"label":letter}), "answer")
                .await;
            assert_eq!(r["type"], "ok", "{r}");
        }
    }
    // Not a pause between them.
    let order = [("L", 20), ("B", 21), ("Y", 22), ("L", 23), ("B", 24)];
    let (readings, spans) = fluid(&order, t + 1000.0);
    send_readings(&mut glove, "glove", &readings, seq).await;
    let mut heard: Vec<Value> = Vec::new();
    while heard.len() < order.len() {
        heard.push(user.recv_type("classified").await);
    }
    let names: Vec<&str> = heard.iter().map(|c| c["gesture"].as_str().unwrap_or("?")).collect();
    assert_eq!(names, order.map(|(l, _)| l), "{heard:#?}");
    for (c, (start, end)) in heard.iter().zip(&spans) {
        assert_eq!(c["decision"], "certain", "{c}");
        let (a, b) = (
            c["span"]["start_ms"].as_f64().unwrap(),
            c["span"]["end_ms"].as_f64().unwrap(),
        );
        let cover = (b.min(*end) - a.max(*start)).max(0.0) / (end - start);
        assert!(cover >= 0.5, "{c} covers {cover:.2} of {start}-{end}");
    }
    let stats = user.call(json!({"type":"stats"}), "s").await;
    assert_eq!(stats["gestures"], 6 + order.len() as u64, "{stats}");
    server.stop().await;
}

/// `eval --continuous` on real recordings (two repeats, seed 1): F1 above SPRING's at every
/// k, and not below floors five points under what it measured.
#[test]
fn spotting_real_takes_beats_subsequence_dtw() {
    for (name, floors) in [("NATOPS", [0.70, 0.63]), ("BasicMotions", [0.76, 0.71])] {
        let Some(data) = common::shared_data(name) else { return };
        let protocol = gestured::eval::Protocol {
            ks: vec![4, 8],
            repeats: 2,
            ..gestured::eval::Protocol::default()
        };
        let config = gestured::core::config::Preset::Default.config();
        let report = gestured::eval::continuous::evaluate(&data, &config, &protocol).unwrap();
        for (r, floor) in report.results.iter().zip(floors) {
            let dtw = r.dtw_f1.unwrap();
            eprintln!("{name} k={}: F1 {:.3} (floor {floor}), SPRING {dtw:.3}", r.k, r.f1);
            assert!(r.f1 >= floor, "{name} k={}: F1 {:.3} < {floor}", r.k, r.f1);
            assert!(r.f1 > dtw, "{name} k={}: F1 {:.3} <= SPRING's {dtw:.3}", r.k, r.f1);
            assert!(r.takes > 0 && r.untaught > 0, "{r:?}");
        }
    }
}
