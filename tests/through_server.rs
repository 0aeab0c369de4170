//! `gestured eval --through-server` on real recordings: a real server per split, from an
//! empty bank with no codebook, taught by answering its queries, within .03 of `gestured
//! eval` (whose codebook is fitted offline on the same split's training takes).

mod common;

use std::path::Path;
use std::process::Command;

use serde_json::Value;

fn eval(dir: &Path, extra: &[&str]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args([
            "eval",
            "--examples",
            "2,4",
            "--repeats",
            "2",
            "--no-dtw",
            "--json",
            "--data",
        ])
        .arg(dir)
        .args(extra)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn through_a_server_from_an_empty_bank_is_as_accurate_as_offline() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/NATOPS");
    if common::shared_data("NATOPS").is_none() {
        return;
    }
    let offline = eval(&dir, &[]);
    let served = eval(&dir, &["--through-server"]);
    let (a, b) = (
        offline["results"].as_array().unwrap(),
        served["results"].as_array().unwrap(),
    );
    assert_eq!(a.len(), 2);
    for (a, b) in a.iter().zip(b) {
        let (x, y) = (a["accuracy"].as_f64().unwrap(), b["accuracy"].as_f64().unwrap());
        assert_eq!(a["k"], b["k"]);
        assert!(
            (x - y).abs() <= 0.03,
            "k = {}: offline {x:.3}, through the server {y:.3}",
            a["k"]
        );
        assert!(y > 0.6, "k = {}: {y:.3} is no recogniser", a["k"]);
    }
}
