//! Spotting as its users use it, over real TCP. A user teaches letters from the queries
//! that stillness-cut gestures raise, switches the glove's stream to spotting, then performs
//! letters back to back with no pause, and each is recognised in order with where it lies in
//! the stream.

mod common;

use common::{letter_stream, send_readings, Client, TestServer};
use gestured::glove::hand::Performer;
use gestured::glove::synth::{self, Performed};
use gestured::server::ServerConfig;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};

/// Letters performed back to back from `t0` by letter_stream's performer 1, with no
/// stillness between them and a movement that is no letter after about one in two, then
/// still: the readings, and what was performed when.
fn fluid(letters: &[&str], t0: f64) -> (Vec<(f64, Vec<f64>)>, Vec<Performed>) {
    let who = Performer::random(&mut ChaCha8Rng::seed_from_u64(1));
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (recording, mut performed) = synth::fluid(letters, 2, &who, synth::Sampling::default(), &mut rng);
    let mut out: Vec<(f64, Vec<f64>)> = recording.readings().map(|(t, v)| (t0 + t, v.to_vec())).collect();
    for p in &mut performed {
        p.start_ms += t0;
        p.end_ms += t0;
    }
    let (last_t, last_v) = out.last().cloned().unwrap();
    out.extend((1..=90).map(|i| (last_t + i as f64 * 10.0, last_v.clone())));
    (out, performed)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn letters_taught_from_queries_are_spotted_back_to_back_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::new(dir.path().to_path_buf());
    // Learning from certain recognitions runs in the background: the models would depend
    // on how fast it ran.
    config.recognizer.auto_learn = false;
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
    // The glove's stream, followed since its first reading, is spotted from now on.
    let r = user
        .call(json!({"type":"segmentation","stream":"glove","mode":"spotting"}), "seg")
        .await;
    assert_eq!(r["mode"], "spotting", "{r}");
    assert_eq!(r["server"], "stillness", "{r}");
    // Not a pause between them, and movements that are no letter among them.
    let order = ["L", "B", "Y", "L", "B", "Y"];
    let (readings, performed) = fluid(&order, t + 1000.0);
    let letters: Vec<&Performed> = performed.iter().filter(|p| p.letter.is_some()).collect();
    assert!(
        performed.len() > letters.len(),
        "some movement is no letter: {performed:?}"
    );
    let seq = send_readings(&mut glove, "glove", &readings, seq).await;
    let mut heard: Vec<Value> = Vec::new();
    while heard.len() < order.len() {
        heard.push(user.recv_type("classified").await);
    }
    let names: Vec<&str> = heard.iter().map(|c| c["gesture"].as_str().unwrap_or("?")).collect();
    assert_eq!(names, order, "{heard:#?}");
    for (c, p) in heard.iter().zip(&letters) {
        assert_eq!(c["decision"], "certain", "{c}");
        let (a, b) = (
            c["span"]["start_ms"].as_f64().unwrap(),
            c["span"]["end_ms"].as_f64().unwrap(),
        );
        let cover = (b.min(p.end_ms) - a.max(p.start_ms)).max(0.0) / (p.end_ms - p.start_ms);
        assert!(cover >= 0.5, "{c} covers {cover:.2} of {p:?}");
    }
    // Every reading handled (the glove's requests are served in order), and nothing else
    // was taken for a gesture.
    glove.call(json!({"type":"ping"}), "p").await;
    let stats = user.call(json!({"type":"stats"}), "s").await;
    assert_eq!(stats["gestures"], 6 + order.len() as u64, "{stats}");
    // A letter, a moment's rest shorter than stillness takes, and `end`: the spotter named
    // it already, so `end` has no other gesture to classify.
    let t = readings.last().unwrap().0 + 10.0;
    let (mut one, _) = fluid(&["Y"], t);
    one.truncate(one.len() - 90 + 30);
    send_readings(&mut glove, "glove", &one, seq).await;
    let spotted = user.recv_type("classified").await;
    assert_eq!(spotted["gesture"], "Y", "{spotted}");
    let r = glove.call(json!({"type":"end","stream":"glove"}), "end").await;
    assert_eq!(r["ended"], false, "{r}");
    glove.call(json!({"type":"ping"}), "p2").await;
    let stats = user.call(json!({"type":"stats"}), "s2").await;
    assert_eq!(stats["gestures"], 7 + order.len() as u64, "{stats}");
    server.stop().await;
}

/// A `segmentation` request sets the server's mode or one stream's, is kept with the bank
/// across a restart, and says what is wrong with a bad one.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn segmentation_chosen_by_request_outlives_a_restart_and_bad_ones_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let config = ServerConfig::new(dir.path().to_path_buf());
    let server = TestServer::start_with(config.clone()).await;
    let (mut user, _) = Client::connect(server.addr).await;
    let now = user.call(json!({"type":"segmentation"}), "a").await;
    assert_eq!(now["server"], "stillness", "{now}");
    assert_eq!(now["command_line"], "stillness", "{now}");
    assert_eq!(now["streams"], json!({}), "{now}");
    for (request, code) in [
        (json!({"type":"segmentation","mode":"fast"}), "bad_field"),
        (
            json!({"type":"segmentation","stream":"","mode":"spotting"}),
            "bad_value",
        ),
        (
            json!({"type":"segmentation","stream":"x".repeat(65),"mode":"spotting"}),
            "bad_value",
        ),
        (
            json!({"type":"segmentation","mode":"spotting","every":true}),
            "bad_field",
        ),
    ] {
        let r = user.call(request.clone(), "bad").await;
        assert_eq!(
            (r["type"].as_str(), r["code"].as_str()),
            (Some("error"), Some(code)),
            "{request} gave {r}"
        );
    }
    let r = user.call(json!({"type":"segmentation","mode":"spotting"}), "b").await;
    assert_eq!(r["server"], "spotting", "{r}");
    let r = user
        .call(json!({"type":"segmentation","stream":"phone","mode":"stillness"}), "c")
        .await;
    assert_eq!(
        (r["stream"].as_str(), r["mode"].as_str()),
        (Some("phone"), Some("stillness")),
        "{r}"
    );
    assert_eq!(r["streams"], json!({"phone":"stillness"}), "{r}");
    server.stop().await;

    let server = TestServer::start_with(config).await;
    let (mut user, _) = Client::connect(server.addr).await;
    let r = user.call(json!({"type":"segmentation"}), "d").await;
    assert_eq!(r["server"], "spotting", "kept with the bank: {r}");
    assert_eq!(r["command_line"], "stillness", "{r}");
    assert_eq!(r["streams"], json!({"phone":"stillness"}), "{r}");
    let r = user.call(json!({"type":"segmentation","stream":"glove"}), "e").await;
    assert_eq!(
        r["mode"], "spotting",
        "a stream with no choice follows the server's: {r}"
    );
    let r = user
        .call(json!({"type":"segmentation","stream":"phone","mode":"default"}), "f")
        .await;
    assert_eq!(
        (r["mode"].as_str(), &r["streams"]),
        (Some("spotting"), &json!({})),
        "{r}"
    );
    let r = user.call(json!({"type":"segmentation","mode":"default"}), "g").await;
    assert_eq!(r["server"], "stillness", "the command line's again: {r}");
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

/// `gestured emulate --write-stream` writes a fluid performance and its truth: the script's
/// letters first, in order, then the random ones, each movement starting a reading after
/// the one before ended, some of them no letter, all inside the recording.
#[test]
fn the_emulator_writes_a_fluid_stream_with_its_truth() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("fluid.csv");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args([
            "emulate",
            "--script",
            "L,Y,B",
            "--random",
            "12",
            "--seed",
            "3",
            "--write-stream",
        ])
        .arg(&csv)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (_, recording) = gestured::dataset::parse_csv(&std::fs::read_to_string(&csv).unwrap()).unwrap();
    let truth: Vec<Value> =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("fluid.truth.json")).unwrap()).unwrap();
    let letters: Vec<&str> = truth.iter().filter_map(|t| t["letter"].as_str()).collect();
    assert_eq!(letters.len(), 15);
    assert_eq!(letters[..3], ["L", "Y", "B"]);
    assert!(truth.iter().any(|t| t["letter"].is_null()), "{truth:?}");
    let times = recording.times();
    assert_eq!(truth[0]["start_ms"], 0.0);
    for w in truth.windows(2) {
        let gap = w[1]["start_ms"].as_f64().unwrap() - w[0]["end_ms"].as_f64().unwrap();
        assert!(gap > 0.0 && gap <= 12.0, "no stillness between movements: {gap} ms");
    }
    assert_eq!(
        truth.last().unwrap()["end_ms"].as_f64().unwrap(),
        *times.last().unwrap()
    );
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args(["emulate", "--script", "L,Z", "--write-stream"])
        .arg(&csv)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--script"));
}
