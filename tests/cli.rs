//! The binary as a shell user runs it.

use std::process::{Command, Stdio};

/// `gestured config | head -0`: the reader has gone before the report is written. An
/// offline subcommand ends as a Unix filter does (by SIGPIPE), not with a panic.
#[cfg(unix)]
#[test]
fn an_offline_report_into_a_closed_pipe_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_gestured"))
        .arg("config")
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.signal(), Some(libc::SIGPIPE), "{:?}: {stderr}", out.status);
}
