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

/// `gestured eval` on a data set of 2 classes × 5 takes: the default ks that leave a class
/// no test take are left out, with a word on stderr; a k asked for by name is not; and a
/// rate raised for short takes is reported.
#[test]
fn eval_says_which_ks_it_left_out_and_at_what_rate_it_resampled() {
    let dir = tempfile::tempdir().unwrap();
    for class in 0..2 {
        for take in 0..5 {
            let mut csv = String::from("t_ms,x\n");
            for i in 0..40 {
                let x = i as f64 / 40.0 + 0.01 * take as f64;
                csv += &format!("{},{}\n", i * 25, if class == 0 { x } else { -x });
            }
            std::fs::write(dir.path().join(format!("c{class}__{take}.csv")), csv).unwrap();
        }
    }
    let eval = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_gestured"))
            .args(["eval", "--no-dtw", "--json", "--repeats", "1", "--data"])
            .arg(dir.path())
            .args(extra)
            .output()
            .unwrap()
    };
    let out = eval(&[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("k = 8 left out: class c0 has 5 takes"), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ks: Vec<u64> = report["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["k"].as_u64().unwrap())
        .collect();
    assert_eq!(ks, [1, 2, 4]);
    let out = eval(&["--examples", "2,8"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("k = 8 needs at least 9"));
    // Takes of 975 ms span 30 frames at 30 Hz: the codebooks were fitted at 40 Hz, and the
    // table says so.
    let out = Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args(["eval", "--no-dtw", "--repeats", "1", "--examples", "1", "--data"])
        .arg(dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("resampled at 40.0 Hz, not 30 Hz"), "{stdout}");
}
