//! A device no codebook was made for, served from its first gesture: `gestured serve` with
//! no codebook, a collector declaring a 3-channel device to its empty bank, gestures taught
//! by answering queries and recognised next time; the fitted codebook kept across a restart.

mod common;

use std::time::Duration;

use common::child::ServerChild;
use common::Client;
use serde_json::{json, Value};

/// A collector of a 3-axis device: its hello declares the device.
async fn device_collector(addr: std::net::SocketAddr, stream: &str) -> (Client, Value) {
    let (mut c, _) = Client::connect(addr).await;
    let device = json!({"name": "wrist", "channels": ["ax", "ay", "az"], "units": "m/s^2", "rate_hz": 50});
    let r = c
        .call(
            json!({"type":"hello","proto":1,"role":"collector","name":stream,"session":"s1","device":device}),
            "h",
        )
        .await;
    (c, r)
}

/// A take at 50 Hz of one of two shapes, in motion throughout, varied by `phase`.
fn take(shape: usize, phase: f64) -> Vec<(f64, [f64; 3])> {
    (0..60)
        .map(|i| {
            let x = i as f64 / 60.0 * std::f64::consts::TAU + phase;
            let v = match shape {
                0 => [x.sin() * 5.0, x.cos() * 5.0, 1.0],
                _ => [x * 2.0, -x, (2.0 * x).sin() * 3.0],
            };
            (i as f64 * 20.0, v)
        })
        .collect()
}

/// Performs a take on `stream` between start and end, from reading `seq` on, at `t0`.
async fn perform(c: &mut Client, stream: &str, readings: &[(f64, [f64; 3])], seq: &mut u64, t0: f64) {
    c.send(json!({"type":"start","stream":stream})).await;
    let items: Vec<Value> = readings
        .iter()
        .map(|(t, v)| {
            *seq += 1;
            json!({"seq": *seq, "t_ms": t0 + t, "values": v})
        })
        .collect();
    c.send(json!({"type":"readings","stream":stream,"items":items})).await;
    c.send(json!({"type":"end","stream":stream})).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_device_with_no_codebook_is_taught_from_its_first_gesture_and_keeps_its_codebook() {
    let dir = tempfile::tempdir().unwrap();
    let bank = dir.path().join("bank");
    let server = ServerChild::start(&bank, &["--no-auto-learn"]);
    let (mut c, r) = device_collector(server.socket_addr(), "w").await;
    assert_eq!(
        r["type"], "ok",
        "a device the embedded codebook does not take is adopted: {r}"
    );
    let info = c.call(json!({"type":"codebook"}), "cb").await;
    assert_eq!(
        (info["channels"].as_u64(), info["fitted_on"].as_u64()),
        (Some(3), Some(0)),
        "{info}"
    );
    let (mut seq, mut t0) = (0, 0.0);
    // Teach each shape once, by naming the gesture its query asks about.
    for (shape, name) in [(0, "circle"), (1, "zigzag")] {
        perform(&mut c, "w", &take(shape, 0.0), &mut seq, t0).await;
        t0 += 2000.0;
        let m = c.recv_type("classified").await;
        assert_eq!(m["decision"], "unknown", "{m}");
        let q = c.recv_type("query").await;
        let r = c
            .call(json!({"type":"new","qid":q["qid"],"label":name}), &format!("n{shape}"))
            .await;
        assert_eq!(r["type"], "ok", "{r}");
    }
    // The first example fitted the codebook at once; the second fits it again, off the
    // recognizer's thread.
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        let info = c.call(json!({"type":"codebook"}), "cb").await;
        if info["fitted_on"] == 2 {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the codebook was not fitted on both examples: {info}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    // Performed again, each is recognised as the gesture it was taught as.
    for (shape, name) in [(0, "circle"), (1, "zigzag")] {
        perform(&mut c, "w", &take(shape, 0.15), &mut seq, t0).await;
        t0 += 2000.0;
        let m = c.recv_type("classified").await;
        assert_eq!(m["gesture"], name, "{m}");
    }
    let stats = c.call(json!({"type":"stats"}), "s").await;
    assert!(stats["codebook_fits"].as_u64() >= Some(2), "{stats}");
    drop(c);
    drop(server);

    // Restarted on the same bank, the server goes on with the codebook the bank fitted.
    let server = ServerChild::start(&bank, &["--no-auto-learn"]);
    let (mut c, hello) = Client::connect(server.socket_addr()).await;
    assert_eq!(
        (hello["channels"].as_u64(), hello["gestures"].as_u64()),
        (Some(3), Some(2)),
        "{hello}"
    );
    let (mut c2, r) = device_collector(server.socket_addr(), "w2").await;
    assert_eq!(r["type"], "ok", "{r}");
    let mut seq = 0;
    perform(&mut c2, "w2", &take(1, 0.3), &mut seq, 0.0).await;
    let m = c.recv_type("classified").await;
    assert_eq!(m["gesture"], "zigzag", "{m}");
    drop((c, c2, server));

    // A codebook the operator gives is not silently set beside the bank's own.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args(["serve", "--listen", "127.0.0.1:0", "--codebook"])
        .arg(write_embedded_codebook(dir.path()))
        .arg("--bank")
        .arg(&bank)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("built with another codebook"),
        "{err}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bank_with_gestures_refuses_a_device_its_codebook_does_not_take() {
    let dir = tempfile::tempdir().unwrap();
    let server = ServerChild::start(&dir.path().join("bank"), &[]);
    let (mut c, r) = device_collector(server.socket_addr(), "w").await;
    assert_eq!(r["type"], "ok", "{r}");
    let mut seq = 0;
    perform(&mut c, "w", &take(0, 0.0), &mut seq, 0.0).await;
    let q = c.recv_type("query").await;
    let r = c.call(json!({"type":"new","qid":q["qid"],"label":"circle"}), "n").await;
    assert_eq!(r["type"], "ok", "{r}");
    // Another device, of 2 channels, would need another codebook: the bank has a gesture.
    let (mut other, _) = Client::connect(server.socket_addr()).await;
    let device = json!({"name": "pad", "channels": ["x", "y"]});
    let r = other
        .call(
            json!({"type":"hello","proto":1,"role":"collector","name":"p","device":device}),
            "h",
        )
        .await;
    assert_eq!(r["code"], "wrong_channels", "{r}");
    assert!(r["message"].as_str().unwrap().contains("has 2 channels"), "{r}");
}

/// The embedded codebook as a file, as an operator would give one.
fn write_embedded_codebook(dir: &std::path::Path) -> std::path::PathBuf {
    let path = dir.join("glove.codebook.json");
    std::fs::write(&path, serde_json::to_vec(&gestured::assets::default_encoder()).unwrap()).unwrap();
    path
}
