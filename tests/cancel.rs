//! Cancelling the server's future (dropping it, as a select or a runtime shutting down
//! does) leaves nothing of it running: its recognizer thread finishes. Alone in its test
//! binary, so that no other test's server has a recognizer thread in this process.

mod common;

use std::sync::Arc;
use std::time::Duration;

use gestured::core::config::Preset;
use gestured::server::{self, ServerConfig};
use tokio::net::TcpListener;

/// Threads of this process named "recognizer".
fn recognizer_threads() -> usize {
    std::fs::read_dir("/proc/self/task")
        .expect("Linux's /proc")
        .filter_map(|task| std::fs::read_to_string(task.ok()?.path().join("comm")).ok())
        .filter(|comm| comm.trim() == "recognizer")
        .count()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cancelled_server_lets_its_recognizer_finish() {
    let dir = tempfile::tempdir().unwrap();
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let config = ServerConfig::new(dir.path().to_path_buf());
    let task = tokio::spawn(async move {
        let encoder = Arc::new(gestured::assets::default_encoder());
        server::run(
            listener,
            encoder,
            &Preset::Default.config(),
            config,
            std::future::pending(),
        )
        .await
    });
    // A client connected when it is cancelled, as one usually is; its hello comes from the
    // recognizer, which is then running.
    let (_client, _) = common::Client::connect(addr).await;
    // A thread the recognizer starts (the trainer) bears its creator's name until it has
    // set its own, early in its start: wait for that rather than count it.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while recognizer_threads() != 1 {
        assert!(
            tokio::time::Instant::now() < deadline,
            "{} recognizer threads",
            recognizer_threads()
        );
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    task.abort();
    assert!(task.await.unwrap_err().is_cancelled());
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while recognizer_threads() > 0 {
        assert!(
            tokio::time::Instant::now() < deadline,
            "the recognizer thread still runs 10 s after its server was cancelled"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}
