//! End to end, as a user runs it: `gestured demo` as a child process, with the recognizer,
//! the emulated glove on a pty, the collector and the labelling client inside it.

/// The number after `before` in `line`.
fn number_after(line: &str, before: &str) -> usize {
    line.split(before)
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no number after {before:?} in {line}"))
}

/// Two rounds with pauses, each letter taught from its first query; then, with spotting
/// switched on by the labeller, one round performed back to back.
#[test]
fn the_demo_learns_the_fourteen_letters_then_hears_them_without_pauses() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args([
            "demo",
            "--rounds",
            "2",
            "--pause-ms",
            "500",
            "--seed",
            "3",
            "--continuous",
            "--fluid-rounds",
            "1",
        ])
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
    let n = number_after(last, "last round: ");
    assert!(
        n >= 13,
        "after one example each, the second round should be nearly all right: {last}"
    );
    // "Back to back, with spotting: N of 14 letters heard in order, and M other gestures named; ..."
    let fluid = text
        .lines()
        .find(|l| l.starts_with("Back to back"))
        .unwrap_or_else(|| panic!("no summary of the fluid round:\n{text}"));
    let (in_order, other) = (number_after(fluid, "spotting: "), number_after(fluid, "in order, and "));
    assert!(in_order >= 12, "{fluid}\n{text}");
    assert!(other <= 5, "{fluid}\n{text}");
}
