//! `gestured tune` on a fixture whose right answer is known by construction, run as a user
//! runs it: the binary, a data-set folder, a progress file that lets it resume.

use std::path::Path;
use std::process::Command;

use gestured::core::recording::Recording;
use rand::{Rng, SeedableRng};

/// Two classes that differ only by an 8 Hz wobble. Resampled at 4 Hz, every sample falls on
/// a zero of the wobble, so the classes look the same; at 32 Hz they do not. The right rate
/// is 32 by construction. Blind exactly: the wobble is 0.0 at the 4 Hz sample times (sin
/// leaves residues of 1e-15 there, which a codebook fitted on near-identical vectors can
/// tell apart), and both classes' takes have the same slopes (their sizes cannot tell them
/// apart either).
fn write_fixture(dir: &Path) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let slopes: Vec<f64> = (0..6).map(|_| rng.gen_range(0.5..1.5)).collect();
    let channels = vec!["x".to_string(), "y".to_string()];
    for class in ["flat", "wobble"] {
        for (take, &slope) in slopes.iter().enumerate() {
            let (mut t, mut v) = (Vec::new(), Vec::new());
            for i in 0..=100 {
                let s = i as f64 / 100.0;
                let wobble = if class == "wobble" && i % 25 != 0 {
                    (2.0 * std::f64::consts::PI * 8.0 * s).sin()
                } else {
                    0.0
                };
                t.push(i as f64 * 10.0);
                v.extend([slope * s + wobble, slope * s]);
            }
            let rec = Recording::new(2, t, v).unwrap();
            gestured::dataset::write_take(dir, class, &format!("t{take}"), &channels, &rec).unwrap();
        }
    }
}

fn tune(data: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args(["tune", "--data"])
        .arg(data)
        .args([
            "--grid",
            "rate=4,32 window=2 hop=1",
            "--examples",
            "2",
            "--repeats",
            "2",
        ])
        .args(["--test-per-class", "3", "-o"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn tune_picks_the_rate_that_is_right_by_construction_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("Wobble");
    std::fs::create_dir(&data).unwrap();
    write_fixture(&data);
    let out = dir.path().join("best.json");
    let first = tune(&data, &out, &[]);
    let stdout = String::from_utf8_lossy(&first.stdout);
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    let best: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(best["preprocess"]["resample_hz"], 32.0, "{stdout}");
    // The table is sorted: the right rate first, well above chance; the blind one at
    // chance or below (its takes of the two classes come out the same). 11 of the 12
    // test takes at the right rate.
    let rows: Vec<&str> = stdout.lines().filter(|l| l.contains("rate=")).collect();
    assert!(rows[0].contains("rate=32"), "{stdout}");
    let accuracy = |row: &str| row.split_whitespace().nth(1).unwrap().parse::<f64>().unwrap();
    assert!(accuracy(rows[0]) >= 0.8, "{stdout}");
    assert!(accuracy(rows[1]) <= 0.6, "{stdout}");
    // The file is a configuration that eval accepts.
    let eval = Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args([
            "eval",
            "--no-dtw",
            "--examples",
            "2",
            "--repeats",
            "1",
            "--test-per-class",
            "3",
            "--data",
        ])
        .arg(&data)
        .arg("--config")
        .arg(&out)
        .output()
        .unwrap();
    assert!(eval.status.success(), "{}", String::from_utf8_lossy(&eval.stderr));
    // A rerun finds every combination done and gives the same answer.
    let again = tune(&data, &out, &[]);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(stderr.contains("2 of 2 combinations done"), "{stderr}");
    assert_eq!(String::from_utf8_lossy(&again.stdout), stdout);
    // A progress file from another search is refused rather than mixed in.
    let other = tune(&data, &out, &["--seed", "9"]);
    assert!(!other.status.success());
    assert!(String::from_utf8_lossy(&other.stderr).contains("another search"));
}
