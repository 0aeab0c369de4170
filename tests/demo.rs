//! End to end, as a user runs it: `gestured demo` as a child process, with the recognizer,
//! the emulated glove on a pty, the collector and the labelling client inside it.

#[test]
fn the_demo_learns_the_fourteen_letters() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args(["demo", "--rounds", "2", "--pause-ms", "500", "--seed", "3"])
        .env("RUST_LOG", "error")
        .output()
        .expect("run gestured demo");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}\n{}", String::from_utf8_lossy(&out.stderr));
    // "28 gestures; ... last round: N of 14."
    let last = text
        .lines()
        .find(|l| l.contains("last round:"))
        .unwrap_or_else(|| panic!("no summary:\n{text}"));
    assert!(last.starts_with("28 gestures"), "{last}");
    let n: usize = last
        .split("last round: ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap();
    assert!(
        n >= 13,
        "after one example each, the second round should be nearly all right: {last}"
    );
}
