//! The interactive client as a person uses it: the real binary, typed lines on its stdin,
//! against a real server that restarts under it.

mod common;

use std::process::Stdio;
use std::time::Duration;

use common::{gesture_request, letter_stream, Client, TestServer};
use gestured::server::ServerConfig;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};

async fn wait_for(lines: &mut tokio::io::Lines<BufReader<tokio::process::ChildStdout>>, what: &str) -> String {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(15);
    loop {
        let line = tokio::time::timeout_at(deadline, lines.next_line())
            .await
            .unwrap_or_else(|_| panic!("the client never printed {what:?}"))
            .unwrap()
            .unwrap_or_else(|| panic!("the client exited before printing {what:?}"));
        if line.contains(what) {
            return line;
        }
    }
}

/// `gestured client` against `addr`, typed to through its stdin.
fn client(addr: std::net::SocketAddr) -> tokio::process::Child {
    tokio::process::Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args(["client", "--server", &addr.to_string()])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .unwrap()
}

async fn gesture(c: &mut Client, letter: &str, take: u64) {
    c.call(gesture_request("glove-1", &letter_stream(letter, 1, take, 0.0)), "g")
        .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn label_from_the_terminal_and_survive_a_restart() {
    let bank = tempfile::tempdir().unwrap();
    let server = TestServer::start(bank.path()).await;
    let addr = server.addr;
    let mut child = client(addr);
    let mut stdin = child.stdin.take().unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap()).lines();
    wait_for(&mut out, "connected to gestured").await;

    let (mut glove, _) = Client::connect(addr).await;
    gesture(&mut glove, "L", 1).await;
    wait_for(&mut out, "? q1 unknown").await;
    stdin.write_all(b"n halt STOP\n").await.unwrap();
    wait_for(&mut out, "learned halt (1 examples, new").await;
    gesture(&mut glove, "L", 2).await;
    wait_for(&mut out, "certain halt").await;
    wait_for(&mut out, "action halt -> STOP").await;

    // The server restarts on the same port; the client reconnects by itself.
    drop(glove);
    server.stop().await;
    let server = TestServer::start_on(&addr.to_string(), ServerConfig::new(bank.path().to_path_buf())).await;
    wait_for(&mut out, "connected to gestured").await;
    stdin.write_all(b"list\n").await.unwrap();
    let line = wait_for(&mut out, "halt").await;
    assert!(line.contains("STOP"), "{line}");
    stdin.write_all(b"rename halt stop\n").await.unwrap();
    wait_for(&mut out, "bank: renamed halt -> stop").await;
    stdin.write_all(b"quit\n").await.unwrap();
    let status = tokio::time::timeout(Duration::from_secs(5), child.wait())
        .await
        .unwrap()
        .unwrap();
    assert!(status.success());
    server.stop().await;
}

/// A script piped in (`printf 'list\n...' | gestured client`): at the end of its input the
/// client waits for the replies to every command sent, prints them and exits, rather than
/// leaving with them unread.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_piped_script_gets_every_reply_before_the_client_exits() {
    let bank = tempfile::tempdir().unwrap();
    let server = TestServer::start(bank.path()).await;
    let mut child = client(server.addr);
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(b"list\nshow nosuch\nping\n").await.unwrap();
    drop(stdin);
    let out = tokio::time::timeout(Duration::from_secs(10), child.wait_with_output())
        .await
        .expect("the client did not exit at the end of its input")
        .unwrap();
    assert!(out.status.success());
    let out = String::from_utf8_lossy(&out.stdout);
    for reply in ["no gestures yet", "no gesture named \"nosuch\"", "pong"] {
        assert!(out.contains(reply), "{reply:?} missing from {out}");
    }
    server.stop().await;
}

/// `printf 'list\n' | gestured client | head -0`: the client's stdout closes under it, and
/// it ends quietly rather than panicking on the broken pipe.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_closed_stdout_ends_the_client_quietly() {
    let bank = tempfile::tempdir().unwrap();
    let server = TestServer::start(bank.path()).await;
    let mut child = tokio::process::Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args(["client", "--server", &server.addr.to_string()])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(b"list\nstats\nping\n").await.unwrap();
    drop(stdin);
    let out = tokio::time::timeout(Duration::from_secs(15), child.wait_with_output())
        .await
        .expect("the client ended")
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert!(out.status.success(), "{err}");
    server.stop().await;
}

/// Piped input and no server: the client gives up after a few tries and says so, where it
/// used to retry for good.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_piped_input_and_no_server_the_client_gives_up() {
    // A port nothing listens on: bound, then let go.
    let addr = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let out = tokio::time::timeout(
        Duration::from_secs(30),
        tokio::process::Command::new(env!("CARGO_BIN_EXE_gestured"))
            .args(["client", "--server", &addr.to_string()])
            .stdin(Stdio::null())
            .output(),
    )
    .await
    .expect("the client gave up in time")
    .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("cannot reach gestured"), "{err}");
}
