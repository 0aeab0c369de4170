//! Bytes from a client, as the server sees them: framed into lines (never buffering past the
//! limit), decoded (a request or a coded error, never a panic), and dispatched to a real
//! recognizer with a bank directory on disk.
#![no_main]

use std::sync::{Arc, Mutex, OnceLock};

use gestured::protocol::decode;
use gestured::protocol::framing::{Frame, LineFramer};
use gestured::server::recognizer::{ClientHandle, Event, Recognizer};
use gestured::server::{outbox, ServerConfig};
use libfuzzer_sys::fuzz_target;

const MAX_LINE: usize = 4096;

fn recognizer() -> &'static Mutex<Recognizer> {
    static R: OnceLock<Mutex<Recognizer>> = OnceLock::new();
    R.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("gestured-fuzz-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let config = ServerConfig::new(dir);
        let encoder = Arc::new(gestured::assets::default_encoder());
        let preset = gestured::core::config::Preset::Default.config();
        let opened = gestured::server::open(encoder, &preset, &config, None).expect("a fresh bank opens");
        Mutex::new(opened.recognizer)
    })
}

fuzz_target!(|data: &[u8]| {
    let mut framer = LineFramer::new(MAX_LINE);
    let mut lines = Vec::new();
    // Feed in uneven chunks, as TCP delivers them.
    for chunk in data.chunks(7) {
        framer.push(chunk);
        assert!(framer.buffered() <= MAX_LINE + 1 + 7, "the framer buffers past its limit");
        while let Some(frame) = framer.next_frame() {
            if let Frame::Line(line) = frame {
                assert!(line.len() <= MAX_LINE);
                lines.push(line.to_vec());
            }
        }
    }
    let mut r = recognizer().lock().unwrap();
    let (tx, _inbox) = outbox::outbox(1 << 20);
    r.handle(Event::Connect {
        client: 1,
        handle: ClientHandle::new(tx, Arc::new(tokio::sync::Notify::new()), Arc::new(tokio::sync::Notify::new()), true),
    });
    for line in lines {
        match decode(&line) {
            Ok(envelope) => r.handle(Event::Request {
                client: 1,
                id: envelope.id,
                request: envelope.request,
            }),
            Err((_, e)) => assert!(!e.message.is_empty(), "every error says what went wrong"),
        }
    }
    r.learn_pending();
    r.handle(Event::Tick);
    r.handle(Event::Disconnect { client: 1 });
});
