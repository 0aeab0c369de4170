//! Accuracy of the default configuration on the real recordings in ../shared/data (k = 1, 2,
//! 4, 8), against floors three points below what it measures (two repeats, seed 1), so that
//! a real loss fails; each set's comment gives the data folder's 1-NN DTW figures beside
//! them. Skips, saying so, where the data is absent (and fails under CI). Two repeats keep
//! it quick; docs/ACCURACY.md has the five-repeat table.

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
    // Measured .754 / .804 / .804 / .879; DTW table: .59 / .64 / .70 / .75.
    check("NATOPS", [0.72, 0.77, 0.77, 0.84]);
}

#[test]
fn cagliari_beats_the_dtw_table() {
    // Measured .859 / .934 / .952 / .971; DTW table: .65 / .75 / .79 / .88 (k = 8 has only
    // 5-6 test takes per class).
    check("CagliariMidAir3D", [0.82, 0.90, 0.92, 0.94]);
}

#[test]
fn basic_motions_stays_near_perfect() {
    // Measured .993 / 1 / 1 / 1; DTW table: .86 / .84 / .91 / .94.
    check("BasicMotions", [0.96, 0.97, 0.97, 0.97]);
}

#[test]
fn uwave_does_not_regress() {
    // Measured .772 / .822 / .881 / .941; DTW table: .73 / .82 / .90 / .91.
    check("UWaveGestureLibrary", [0.74, 0.79, 0.85, 0.91]);
}
