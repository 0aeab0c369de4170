//! Runs tests/nc.sh: the protocol as a shell script sees it, over bash's /dev/tcp, against
//! the real binary.

#[test]
fn netcat_style_transcript() {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/nc.sh");
    let out = std::process::Command::new("bash")
        .arg(script)
        .arg(env!("CARGO_BIN_EXE_gestured"))
        .output()
        .expect("bash runs");
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "tests/nc.sh failed:\n{text}");
    assert!(text.contains("replies as expected"), "{text}");
}
