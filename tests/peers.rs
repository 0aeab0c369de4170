//! The splits that `gestured eval --export-splits` writes for the peer script, on the real
//! BasicMotions recordings in ../shared/data (skips, saying so, where they are absent).

mod common;

use gestured::core::config::Preset;
use gestured::eval::{peers::export_splits, Protocol};

#[test]
fn each_split_carries_its_per_class_fit_times_and_their_median() {
    let Some(data) = common::shared_data("BasicMotions") else {
        return;
    };
    let protocol = Protocol {
        ks: vec![1, 2],
        repeats: 1,
        dtw: false,
        ..Protocol::default()
    };
    let doc = export_splits(&data, &Preset::PaperB.config(), &protocol).expect("single-stream preset");
    let splits = doc["splits"].as_array().expect("splits");
    assert_eq!(splits.len(), 2, "one split per k and repeat");
    for split in splits {
        let classes = split["train"].as_array().expect("train").len();
        let alphabet = split["alphabet"].as_u64().expect("alphabet");
        let mut each: Vec<f64> = split["gestured"]["fit_each_us"]
            .as_array()
            .expect("per-class fit times")
            .iter()
            .map(|t| t.as_f64().expect("a time"))
            .collect();
        assert_eq!(each.len(), classes, "one fit time per class");
        assert!(each.iter().all(|&t| t > 0.0));
        // numpy's median, as the peer script takes it: BasicMotions has four classes.
        each.sort_by(f64::total_cmp);
        assert_eq!(classes, 4);
        let median = split["gestured"]["fit_us"].as_f64().expect("median");
        assert_eq!(median, (each[1] + each[2]) / 2.0);
        let symbols = split["test"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|c| c.as_array().unwrap());
        assert!(symbols
            .flat_map(|take| take.as_array().unwrap())
            .all(|s| s.as_u64().unwrap() < alphabet));
    }
}
