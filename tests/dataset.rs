//! The data-set reader and the few-shot protocol on tiny fixtures whose answers are known.

use std::fs;
use std::path::Path;

use gestured::core::config::Preset;
use gestured::dataset::{load, DatasetError};
use gestured::eval::{evaluate, splits, EvalError, Protocol};

/// Writes a data set of `classes` × `takes`: class c is a ramp of slope ±(c+1) on channel c
/// % 2, with a little take-to-take variation in timing and amplitude.
fn write_fixture(dir: &Path, classes: usize, takes: usize) {
    for c in 0..classes {
        for k in 0..takes {
            let mut text = String::from("t_ms,a,b\n");
            let n = 30 + k * 3;
            for i in 0..n {
                let x = i as f64 / n as f64;
                let amp = 1.0 + 0.1 * k as f64;
                let shape = match c {
                    0 => [amp * x, 0.0],
                    1 => [0.0, amp * x],
                    _ => [amp * (x * 6.0).sin(), amp * (x * 6.0).cos()],
                };
                text += &format!("{},{},{}\n", i * 20, shape[0], shape[1]);
            }
            fs::write(dir.join(format!("class{c}__take{k}.csv")), text).unwrap();
        }
    }
}

#[test]
fn loads_the_layout() {
    let dir = tempfile::tempdir().unwrap();
    write_fixture(dir.path(), 3, 4);
    fs::write(dir.path().join("INFO.json"), "{}").unwrap();
    let d = load(dir.path()).unwrap();
    assert_eq!(d.channels, vec!["a", "b"]);
    assert_eq!(d.classes(), vec!["class0", "class1", "class2"]);
    assert_eq!(d.takes.len(), 12);
    assert_eq!(d.takes[0].recording.len(), 30);
}

#[test]
fn bad_files_are_named_with_their_line() {
    let cases = [
        ("ragged", "t_ms,a,b\n0,1,2\n10,1\n", ":3:"),
        ("no_t_ms", "time,a,b\n0,1,2\n", ":1:"),
        ("not_a_number", "t_ms,a,b\n0,1,2\n10,x,2\n", ":3:"),
        ("nan", "t_ms,a,b\n0,1,NaN\n", ":2:"),
        ("time_goes_back", "t_ms,a\n0,1\n10,1\n5,1\n", ":4:"),
        ("spans_a_day", "t_ms,a\n0,1\n10,1\n86400000,1\n", ":4:"),
        ("empty", "", ":1:"),
    ];
    for (name, text, line) in cases {
        let dir = tempfile::tempdir().unwrap();
        fs::write(dir.path().join(format!("{name}__1.csv")), text).unwrap();
        let err = load(dir.path()).unwrap_err().to_string();
        assert!(err.contains(&format!("{name}__1.csv{line}")), "{name}: {err}");
    }
    let empty = tempfile::tempdir().unwrap();
    assert!(matches!(load(empty.path()), Err(DatasetError::Empty(_))));
    // A clock of coarse resolution repeats a stamp: that loads.
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("same_ms__1.csv"), "t_ms,a\n0,1\n10,2\n10,3\n20,4\n").unwrap();
    assert_eq!(
        load(dir.path()).unwrap().takes[0].recording.times(),
        [0.0, 10.0, 10.0, 20.0]
    );
    // As does a spreadsheet's export: a byte-order mark, CRLF line ends, an upper-case
    // extension.
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("excel__1.CSV"), "\u{feff}t_ms,a\r\n0,1\r\n10,2\r\n").unwrap();
    assert_eq!(load(dir.path()).unwrap().takes[0].recording.values(), [1.0, 2.0]);
    assert!(matches!(
        load(Path::new("/nonexistent/gestured")),
        Err(DatasetError::Io { .. })
    ));
}

#[test]
fn mixed_channels_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("a__1.csv"), "t_ms,x\n0,1\n").unwrap();
    fs::write(dir.path().join("b__1.csv"), "t_ms,y\n0,1\n").unwrap();
    let err = load(dir.path()).unwrap_err().to_string();
    assert!(err.contains("b__1.csv") && err.contains("differ"), "{err}");
}

#[test]
fn one_class_or_too_few_takes_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    write_fixture(dir.path(), 1, 5);
    let d = load(dir.path()).unwrap();
    assert!(matches!(
        splits(&d, &Protocol::default()),
        Err(EvalError::TooFewClasses(_))
    ));
    let dir = tempfile::tempdir().unwrap();
    write_fixture(dir.path(), 2, 5);
    let d = load(dir.path()).unwrap();
    let p = Protocol {
        ks: vec![8],
        ..Protocol::default()
    };
    assert!(matches!(splits(&d, &p), Err(EvalError::TooFewTakes { .. })));
}

#[test]
fn protocol_on_a_fixture_dtw_must_get_right() {
    let dir = tempfile::tempdir().unwrap();
    write_fixture(dir.path(), 3, 6);
    let d = load(dir.path()).unwrap();
    let p = Protocol {
        ks: vec![1, 2],
        test_per_class: 3,
        repeats: 2,
        seed: 7,
        dtw: true,
        threads: 2,
    };
    // Splits: k train takes per class, the rest up to 3 for test, disjoint.
    let s = splits(&d, &p).unwrap();
    assert_eq!(s.len(), 4);
    for split in &s {
        for (train, test) in split.train.iter().zip(&split.test) {
            assert_eq!(train.len(), split.k);
            assert_eq!(test.len(), 3);
            assert!(train.iter().all(|i| !test.contains(i)));
        }
    }
    let report = evaluate(&d, &Preset::Default.config(), &p).unwrap();
    assert_eq!(report.classes, 3);
    for r in &report.results {
        assert_eq!(r.dtw_accuracy, Some(1.0), "DTW must separate these classes: {r:?}");
        assert!(r.accuracy >= 0.99, "gestured on an easy fixture: {r:?}");
        assert!(r.mean_v < 0.0 && r.frac_v_negative >= 0.99);
        assert!((r.error_rate - (1.0 - r.accuracy)).abs() < 1e-12);
        // Every test take counted once, in its true class's row; the diagonal is the accuracy.
        assert_eq!(r.confusion.len(), 3);
        assert!(
            r.confusion.iter().all(|row| row.iter().sum::<usize>() == 2 * 3),
            "{r:?}"
        );
        let diagonal: usize = (0..3).map(|i| r.confusion[i][i]).sum();
        assert!((diagonal as f64 / 18.0 - r.accuracy).abs() < 1e-12, "{r:?}");
    }
    assert_eq!(report.class_names.len(), 3);
    // Same seed, same figures.
    let again = evaluate(&d, &Preset::Default.config(), &p).unwrap();
    for (a, b) in report.results.iter().zip(&again.results) {
        assert_eq!(
            (a.accuracy, a.mean_v, a.dtw_accuracy),
            (b.accuracy, b.mean_v, b.dtw_accuracy)
        );
    }
    // Another seed, other splits.
    let other = splits(&d, &Protocol { seed: 8, ..p }).unwrap();
    assert!(other.iter().zip(&s).any(|(a, b)| a.train != b.train));
}

#[test]
fn the_learning_curve_improves_with_examples() {
    let dir = tempfile::tempdir().unwrap();
    write_fixture(dir.path(), 3, 8);
    let d = load(dir.path()).unwrap();
    let points = gestured::eval::curve::curve(&d, &Preset::Default.config(), 4, 4, 1).unwrap();
    assert_eq!(points.len(), 4);
    assert_eq!(points.iter().map(|p| p.examples).collect::<Vec<_>>(), vec![1, 2, 3, 4]);
    assert!(
        points.iter().all(|p| p.error_rate == 0.0 && p.batch_error_rate == 0.0),
        "{points:?}"
    );
    assert!(points[3].mean_v < 0.0 && points[3].batch_mean_v < 0.0);
    assert!(
        gestured::eval::curve::curve(&d, &Preset::Default.config(), 8, 4, 1).is_err(),
        "8 examples leave none to test"
    );
}

/// The continual experiment on a fixture: the four arms start from the same bank, every
/// scoring point has an accuracy, and the queries per interval add up to the total.
#[test]
fn the_continual_stream_counts_its_queries_interval_by_interval() {
    use gestured::eval::continual::{run, Options};
    let dir = tempfile::tempdir().unwrap();
    write_fixture(dir.path(), 3, 12);
    let d = load(dir.path()).unwrap();
    let o = Options {
        initial: 1,
        test_per_class: 2,
        wrong: 0.0,
        every: 4,
        seed: 3,
        natural: false,
    };
    let r = run(&d, &Preset::Default.config(), &o).unwrap();
    assert_eq!(r.streamed, 3 * 9);
    // 27 streamed, scored after every 4 and at the end: 7 intervals, 8 points.
    assert_eq!(r.at, [0, 4, 8, 12, 16, 20, 24, 27]);
    for arm in &r.arms {
        assert_eq!(arm.accuracy.len(), r.at.len());
        assert_eq!(arm.accuracy[0], r.arms[0].accuracy[0], "one bank before the stream");
        assert_eq!(arm.answered_per_interval.len(), r.at.len() - 1);
        assert_eq!(arm.answered_per_interval.iter().sum::<usize>(), arm.answered);
        // Every streamed take was either answered or offered as an example (or neither,
        // where learning from recognitions is off).
        assert!(arm.answered + arm.auto_offered <= r.streamed);
        if arm.arm.auto_learn {
            assert_eq!(arm.answered + arm.auto_offered, r.streamed);
        }
    }
}
