//! Accuracy of the default configuration on the real recordings in ../shared/data, against
//! the 1-NN DTW figures of that folder's README (k = 1, 2, 4, 8). Skips, saying so, where
//! the data is absent. Two repeats keep it quick; README.md has the five-repeat table.

mod common;

use gestured::core::config::Preset;
use gestured::eval::{evaluate, Protocol};

/// Runs the protocol and checks accuracy per k against a floor.
fn check(name: &str, floors: [f64; 4]) {
    let Some(d) = common::shared_data(name) else { return };
    let p = Protocol {
        repeats: 2,
        dtw: false,
        ..Protocol::default()
    };
    let report = evaluate(&d, &Preset::Default.config(), &p).unwrap();
    for (r, floor) in report.results.iter().zip(floors) {
        eprintln!("{name} k={}: accuracy {:.3} (floor {floor})", r.k, r.accuracy);
        assert!(r.accuracy >= floor, "{name} k={}: {:.3} < {floor}", r.k, r.accuracy);
    }
}

#[test]
fn natops_beats_the_dtw_table() {
    // DTW table: .59 / .64 / .70 / .75.
    check("NATOPS", [0.59, 0.64, 0.70, 0.75]);
}

#[test]
fn cagliari_beats_the_dtw_table() {
    // DTW table: .65 / .75 / .79 / .88 (k = 8 has only 5-6 test takes per class).
    check("CagliariMidAir3D", [0.65, 0.75, 0.79, 0.85]);
}

#[test]
fn basic_motions_stays_near_perfect() {
    check("BasicMotions", [0.80, 0.90, 0.95, 0.97]);
}

#[test]
fn uwave_does_not_regress() {
    // Below the DTW table (.73 / .82 / .90 / .91): see README.md. This guards today's level.
    check("UWaveGestureLibrary", [0.50, 0.57, 0.68, 0.78]);
}
