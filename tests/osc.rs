//! OSC over loopback UDP, with real OSC packets (rosc's encoder), into and out of a
//! `gestured serve` process: readings in, malformed packets dropped, recognitions out.

mod common;

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use common::child::ServerChild;
use common::Client;
use rosc::{OscBundle, OscMessage, OscPacket, OscType};
use serde_json::json;

fn packet(addr: &str, args: Vec<OscType>) -> Vec<u8> {
    rosc::encoder::encode(&OscPacket::Message(OscMessage {
        addr: addr.into(),
        args,
    }))
    .unwrap()
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// The OSC messages `socket` receives within `wait`.
fn received(socket: &UdpSocket, wait: Duration) -> Vec<OscMessage> {
    let deadline = Instant::now() + wait;
    let mut got = Vec::new();
    let mut buf = [0u8; 65_536];
    while Instant::now() < deadline {
        socket.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
        if let Ok(n) = socket.recv(&mut buf) {
            match rosc::decoder::decode_udp(&buf[..n]).unwrap().1 {
                OscPacket::Message(m) => got.push(m),
                OscPacket::Bundle(b) => panic!("the server sends messages, not bundles: {b:?}"),
            }
        }
    }
    got
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn osc_readings_become_a_gesture_and_its_recognition_comes_back_as_osc() {
    let dir = tempfile::tempdir().unwrap();
    let out = UdpSocket::bind("127.0.0.1:0").unwrap();
    let osc_in = format!("127.0.0.1:{}", free_udp_port());
    let osc_out = out.local_addr().unwrap().to_string();
    let server = ServerChild::start(&dir.path().join("bank"), &["--osc-in", &osc_in, "--osc-out", &osc_out]);
    let (mut watcher, _) = Client::connect(server.socket_addr()).await;
    let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
    let send = |bytes: &[u8]| sender.send_to(bytes, &osc_in).unwrap();
    let stream = || OscType::String("glove-osc".into());

    // Garbage, an address not ours, a reading with no stream, a value that is no number:
    // each dropped, and the input goes on.
    send(b"not an OSC packet at all");
    send(&packet("/other/thing", vec![OscType::Float(1.0)]));
    send(&packet("/gestured/reading", vec![OscType::Float(1.0)]));
    send(&packet(
        "/gestured/reading",
        vec![stream(), OscType::String("x".into())],
    ));
    // Wekinator's layout, with 3 values where the codebook has 22: refused by the server.
    send(&packet("/wek/inputs", vec![OscType::Float(0.1); 3]));

    let letter = common::letter_stream("A", 1, 1, 0.0);
    send(&packet("/gestured/start", vec![stream()]));
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    for (i, (_, values)) in letter.iter().enumerate().take(150) {
        tick.tick().await;
        let args = std::iter::once(stream())
            .chain(values.iter().map(|&v| OscType::Float(v as f32)))
            .collect();
        if i % 2 == 0 {
            send(&packet("/gestured/reading", args));
        } else {
            // Every other reading inside a bundle, as OSC senders often send them.
            let bundle = OscPacket::Bundle(OscBundle {
                timetag: (0, 1).into(),
                content: vec![OscPacket::Message(OscMessage {
                    addr: "/gestured/reading".into(),
                    args,
                })],
            });
            send(&rosc::encoder::encode(&bundle).unwrap());
        }
    }
    send(&packet("/gestured/end", vec![stream()]));

    let q = watcher.recv_type("query").await;
    assert_eq!(q["stream"], "glove-osc", "{q}");
    let got = tokio::task::spawn_blocking(move || received(&out, Duration::from_secs(2)))
        .await
        .unwrap();
    let classified = got
        .iter()
        .find(|m| m.addr == "/gestured/classified")
        .unwrap_or_else(|| panic!("no /gestured/classified in {got:?}"));
    assert_eq!(
        classified.args,
        vec![
            OscType::String("glove-osc".into()),
            OscType::String(String::new()),
            OscType::String("unknown".into())
        ],
        "an empty bank: no guess, no V"
    );
    let query = got
        .iter()
        .find(|m| m.addr == "/gestured/query")
        .expect("the query as OSC");
    assert_eq!(query.args[0], OscType::String(q["qid"].as_str().unwrap().into()));
    let s = watcher.call(json!({"type":"stats"}), "s").await;
    assert_eq!(s["readings"], 150, "{s}");
    assert_eq!(s["readings_refused"], 1, "the 3-value /wek/inputs: {s}");
    assert_eq!(s["gestures"], 1, "{s}");
}
