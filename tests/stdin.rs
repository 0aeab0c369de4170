//! `gestured collect --stdin` as its users run it: a separate process that another program
//! pipes readings into, streaming to a real `gestured serve` process over TCP.

mod common;

use std::io::{Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::child::ServerChild;
use common::Client;
use gestured::core::recording::Recording;
use serde_json::{json, Value};

const CHANNELS: [&str; 3] = ["ax", "ay", "az"];

/// A take of a 3-axis device at 50 Hz: one of two shapes, in motion throughout.
fn take(shape: usize, n: usize, phase: f64) -> Recording {
    let mut values = Vec::new();
    let times: Vec<f64> = (0..n).map(|i| i as f64 * 20.0).collect();
    for i in 0..n {
        let x = i as f64 / n as f64 * std::f64::consts::TAU + phase;
        match shape {
            0 => values.extend([x.sin() * 5.0, x.cos() * 5.0, 1.0]),
            _ => values.extend([x * 2.0, -x, (2.0 * x).sin() * 3.0]),
        }
    }
    Recording::new(CHANNELS.len(), times, values).unwrap()
}

/// A codebook for the device, fitted by `gestured codebook` on takes of both shapes.
fn codebook(dir: &Path) -> std::path::PathBuf {
    let data = dir.join("takes");
    std::fs::create_dir_all(&data).unwrap();
    let names: Vec<String> = CHANNELS.iter().map(|c| c.to_string()).collect();
    for shape in 0..2 {
        for k in 0..4 {
            let id = format!("{k}");
            gestured::dataset::write_take(
                &data,
                &format!("shape{shape}"),
                &id,
                &names,
                &take(shape, 60, k as f64 * 0.2),
            )
            .unwrap();
        }
    }
    let out = dir.join("codebook.json");
    let status = Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args(["codebook", "--data"])
        .arg(&data)
        .arg("--output")
        .arg(&out)
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    out
}

/// The CSV of takes one after another, the header repeated before each, as a script that
/// concatenates data-set files would write it.
fn csv(takes: &[Recording]) -> String {
    let mut text = String::new();
    for t in takes {
        text.push_str(&format!("t_ms,{}\n", CHANNELS.join(",")));
        for (time, v) in t.readings() {
            let row: Vec<String> = v.iter().map(|x| x.to_string()).collect();
            text.push_str(&format!("{time},{}\n", row.join(",")));
        }
    }
    text
}

/// Runs `gestured collect --stdin ARGS` with `input` on its stdin; its exit status and
/// stderr, within 30 s.
fn collect(addr: &str, args: &[&str], input: &str) -> (std::process::ExitStatus, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args(["collect", "--stdin", "--server", addr])
        .args(args)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(input.as_bytes()).unwrap();
    let mut child = common::child::KillOnDrop(child);
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(s) = child.0.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "collect --stdin did not exit within 30 s");
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    child.0.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    (status, err)
}

/// A `gestured serve` process with a codebook for the 3-channel device, in a directory of
/// its own (kept while the test runs).
fn device_server() -> (tempfile::TempDir, ServerChild) {
    let dir = tempfile::tempdir().unwrap();
    let codebook = codebook(dir.path());
    let server = ServerChild::start(&dir.path().join("bank"), &["--codebook", codebook.to_str().unwrap()]);
    (dir, server)
}

/// The counts `gestured collect` prints on stderr as it exits.
fn collect_stats(err: &str) -> Value {
    let line = err.lines().find_map(|l| l.strip_prefix("gestured collect: "));
    serde_json::from_str(line.unwrap_or_else(|| panic!("no stats in {err}"))).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn piped_takes_reach_the_server_as_gestures_of_the_declared_device() {
    let (_dir, server) = device_server();
    let (mut watcher, hello) = Client::connect(server.socket_addr()).await;
    assert_eq!(hello["channels"], 3);
    let takes = [take(0, 50, 0.1), take(1, 50, 0.3)];
    let addr = server.addr.clone();
    let input = csv(&takes);
    let (status, err) = tokio::task::spawn_blocking(move || {
        collect(
            &addr,
            &["--stream", "phone-1", "--device", "phone", "--rate", "50"],
            &input,
        )
    })
    .await
    .unwrap();
    assert!(status.success(), "{err}");
    let stats = collect_stats(&err);
    assert_eq!(stats["taken"], 100, "{stats}");
    assert_eq!(stats["sent"], 100, "{stats}");
    assert_eq!(stats["bad_records"], 0, "{stats}");
    // Each take is a gesture (the repeated header and the end of input end them), asked
    // about since the bank is empty.
    for _ in 0..2 {
        let q = watcher.recv_type("query").await;
        assert_eq!(q["stream"], "phone-1", "{q}");
    }
    let s = watcher.call(json!({"type":"stats"}), "s").await;
    assert_eq!(s["readings"], 100, "{s}");
    assert_eq!(s["gestures"], 2, "{s}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_device_the_codebook_does_not_fit_is_named_and_the_collector_exits() {
    // The codebook given is for the 3-channel device; this one has 2.
    let (_dir, server) = device_server();
    let addr = server.addr.clone();
    let mut input = String::from("t_ms,x,y\n");
    for (t, v) in take(0, 20, 0.0).readings() {
        input.push_str(&format!("{t},{},{}\n", v[0], v[1]));
    }
    let (status, err) = tokio::task::spawn_blocking(move || collect(&addr, &["--device", "pad"], &input))
        .await
        .unwrap();
    assert!(!status.success(), "{err}");
    assert!(
        err.contains("wrong_channels") && err.contains("device \"pad\" has 2 channels") && err.contains("takes 3"),
        "{err}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_lines_are_skipped_and_counted_and_json_lines_work_too() {
    let (_dir, server) = device_server();
    let (mut watcher, _) = Client::connect(server.socket_addr()).await;
    let mut input = String::from("{\"channels\":[\"ax\",\"ay\",\"az\"]}\n");
    for (t, v) in take(1, 40, 0.0).readings() {
        input.push_str(&format!("{}\n", json!({"t_ms": t, "values": v})));
    }
    input.push_str("{\"values\":[1,2]}\nnot json\n\u{0}\u{1}\n{\"values\":[1,\"x\",3]}\n{\"end\":true}\n");
    let addr = server.addr.clone();
    let (status, err) = tokio::task::spawn_blocking(move || collect(&addr, &["--format", "json"], &input))
        .await
        .unwrap();
    assert!(status.success(), "{err}");
    assert!(err.contains("2 values where the device has 3 channels"), "{err}");
    let stats = collect_stats(&err);
    assert_eq!(
        (stats["sent"].as_u64(), stats["bad_records"].as_u64()),
        (Some(40), Some(4)),
        "{stats}"
    );
    let q = watcher.recv_type("query").await;
    assert_eq!(q["stream"], "glove-1", "{q}");
}

/// Runs tools/sensor-client.py with `args` and `input` on its stdin; its stdout, or None
/// where there is no python3 (a skip, or a failure under CI).
fn python_client(args: &[&str], input: &str) -> Option<String> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/sensor-client.py");
    let child = Command::new("python3")
        .arg(script)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn();
    let Ok(mut child) = child else {
        common::skip("python3 is not installed");
        return None;
    };
    child.stdin.take().unwrap().write_all(input.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{args:?}: {stderr}");
    Some(String::from_utf8(out.stdout).unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_python_client_declares_its_device_streams_takes_and_teaches_from_the_keyboard() {
    let (dir, server) = device_server();
    let names: Vec<String> = CHANNELS.iter().map(|c| c.to_string()).collect();
    let files: Vec<String> = (0..2)
        .map(|shape| {
            let path =
                gestured::dataset::write_take(dir.path(), &format!("new{shape}"), "0", &names, &take(shape, 50, 0.5))
                    .unwrap();
            path.to_str().unwrap().to_string()
        })
        .collect();
    let addr = server.addr.clone();
    let (first, second) = tokio::task::spawn_blocking(move || {
        let common = ["--server", &addr, "--fast", "--device", "phone"];
        let first = python_client(&[&common[..], &["--answer", "circle", &files[0]]].concat(), "");
        // Typed at the keyboard (here, piped): the second shape is named as it is asked about.
        let second = python_client(&[&common[..], &[&files[1]]].concat(), "zigzag\n");
        (first, second)
    })
    .await
    .unwrap();
    let (Some(first), Some(second)) = (first, second) else {
        return;
    };
    assert!(
        first.contains("device 'phone' with 3 channels; 0 gesture(s) known"),
        "{first}"
    );
    assert!(first.contains("learned circle: 1 example(s)"), "{first}");
    assert!(
        second.contains("1 gesture(s) known") && second.contains("learned zigzag: 1 example(s)"),
        "{second}"
    );
    let (mut c, _) = Client::connect(server.socket_addr()).await;
    let list = c.call(json!({"type":"list"}), "l").await;
    assert_eq!(common::gesture_names(&list), ["circle", "zigzag"], "{list}");
}

/// A take that rests for a second in its middle: stillness would cut it in two.
fn take_with_a_rest(shape: usize) -> Recording {
    let moving = take(shape, 30, 0.0);
    let c = CHANNELS.len();
    let mut times: Vec<f64> = moving.times().to_vec();
    let mut values = moving.values().to_vec();
    let last: Vec<f64> = values[values.len() - c..].to_vec();
    for i in 1..=50 {
        times.push(times[29] + i as f64 * 20.0);
        values.extend(&last);
    }
    let again = take(shape, 30, 0.0);
    let t0 = *times.last().unwrap();
    times.extend(again.times().iter().map(|t| t0 + 20.0 + t));
    values.extend(again.values());
    Recording::new(c, times, values).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn as_whole_takes_each_piped_file_is_one_gesture_still_moments_and_all() {
    let (_dir, server) = device_server();
    let (mut watcher, _) = Client::connect(server.socket_addr()).await;
    let takes = [take_with_a_rest(0), take_with_a_rest(1)];
    let input = csv(&takes);
    let addr = server.addr.clone();
    let (status, err) = tokio::task::spawn_blocking(move || collect(&addr, &["--takes", "--rate", "50"], &input))
        .await
        .unwrap();
    assert!(status.success(), "{err}");
    for t in &takes {
        let q = watcher.recv_type("query").await;
        let span = &q["span"];
        let length = span["end_ms"].as_f64().unwrap() - span["start_ms"].as_f64().unwrap();
        assert_eq!(length, t.duration_ms(), "the whole take, first reading to last: {q}");
    }
    let s = watcher.call(json!({"type":"stats"}), "s").await;
    assert_eq!(s["gestures"], 2, "{s}");
}
