//! How the recognizer's cost grows: scoring one gesture as the bank grows from 10 to 1,000
//! gestures, and training as a gesture's examples grow from 1 to 100. Real-shaped work: the
//! emulated glove's letters through the embedded default codebook (two symbol streams).
//! Single-threaded; medians of many runs. Draws benches/figures/scaling-*.svg.
//!
//! Run: `cargo bench --bench scaling`.

use std::hint::black_box;
use std::time::Instant;

use gestured::core::bank::{Bank, Example, LearningConfig, Origin};
use gestured::core::config::Preset;
use gestured::core::hmm::Observations;
use gestured::plot::{lines, Series};

mod common;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    common::percentile(&v, 0.5)
}

fn main() {
    let encoder = std::sync::Arc::new(gestured::assets::default_encoder());
    let config = Preset::Default.config();
    // 4 performers x 8 takes of 14 letters: varied, real-length gestures.
    let takes: Vec<(String, Observations)> = gestured::glove::synth::corpus(4, 8, 1)
        .into_iter()
        .map(|(letter, rec)| (letter, encoder.encode(&rec)))
        .collect();
    let mean_len = takes.iter().map(|(_, o)| o.len()).sum::<usize>() as f64 / takes.len() as f64;
    println!(
        "{} takes, {mean_len:.1} symbols each on average ({} streams)",
        takes.len(),
        encoder.streams().len()
    );
    let empty = || {
        let mut b = Bank::for_encoder(config.model.clone(), config.decision, &encoder).unwrap();
        b.set_learning(LearningConfig {
            max_examples: 200,
            ..LearningConfig::default()
        });
        b
    };

    println!("\nscore one gesture against the bank (µs, median):");
    let mut score_points = Vec::new();
    for n in [10, 30, 100, 300, 1000] {
        let mut bank = empty();
        for g in 0..n {
            let (_, o) = &takes[g % takes.len()];
            bank.learn(&format!("g{g}"), Example::new(o.clone(), None, Origin::Named, 0))
                .unwrap();
        }
        let rounds = (20_000 / n).max(20);
        let times: Vec<f64> = (0..rounds)
            .map(|i| {
                let (_, o) = &takes[(i * 7) % takes.len()];
                let t0 = Instant::now();
                black_box(bank.classify(black_box(o)));
                t0.elapsed().as_secs_f64() * 1e6
            })
            .collect();
        let m = median(times);
        println!("  {n:>5} gestures: {m:>9.1} µs  ({:.2} µs per gesture)", m / n as f64);
        score_points.push((n as f64, m));
    }

    println!("\nteach one more example to a gesture (incremental Baum-Welch on all, ms, median):");
    let mut train_points = Vec::new();
    let letter_a: Vec<&Observations> = takes.iter().filter(|(l, _)| l == "A").map(|(_, o)| o).collect();
    for n in [1, 2, 5, 10, 20, 50, 100] {
        let mut bank = empty();
        for i in 0..n - 1 {
            let o = letter_a[i % letter_a.len()];
            bank.learn("A", Example::new(o.clone(), None, Origin::Confirmed, 0))
                .unwrap();
        }
        let next = letter_a[(n - 1) % letter_a.len()];
        let rounds = (200 / n).max(5);
        // Training runs to convergence, so the iterations it took say as much as the time.
        let mut iterations = 0;
        let times: Vec<f64> = (0..rounds)
            .map(|_| {
                let mut b = bank.clone();
                let t0 = Instant::now();
                let learned = black_box(
                    b.learn("A", Example::new(next.clone(), None, Origin::Confirmed, 0))
                        .unwrap(),
                );
                let elapsed = t0.elapsed().as_secs_f64() * 1e3;
                iterations = learned.report.iterations;
                elapsed
            })
            .collect();
        let m = median(times);
        println!(
            "  {n:>4} examples: {m:>8.2} ms  ({iterations} Baum-Welch iterations, {:.3} ms each)",
            m / iterations.max(1) as f64
        );
        train_points.push((n as f64, m));
    }

    println!("\nteach a second example to a gesture of a bank of N, breadth penalty on / off (ms, median):");
    println!("  (the bank's first gesture has its newest examples in the breadth cohort: every");
    println!("  model scores the new one; the last gesture's are outside it once N > 32)");
    for n in [10, 100, 1000] {
        let mut off = config.decision;
        off.breadth_penalty = 0.0;
        let mut banks = Vec::new();
        for decision in [config.decision, off] {
            let mut bank = Bank::for_encoder(config.model.clone(), decision, &encoder).unwrap();
            for g in 0..n {
                let (_, o) = &takes[g % takes.len()];
                bank.learn(&format!("g{g}"), Example::new(o.clone(), None, Origin::Named, 0))
                    .unwrap();
            }
            banks.push(bank);
        }
        let mut row = Vec::new();
        for g in [0, n - 1] {
            let (_, o) = &takes[(g + 1) % takes.len()];
            for bank in &banks {
                let times: Vec<f64> = (0..5)
                    .map(|_| {
                        let mut b = bank.clone();
                        let t0 = Instant::now();
                        black_box(
                            b.learn(&format!("g{g}"), Example::new(o.clone(), None, Origin::Confirmed, 0))
                                .unwrap(),
                        );
                        t0.elapsed().as_secs_f64() * 1e3
                    })
                    .collect();
                row.push(median(times));
            }
        }
        println!(
            "  {n:>5} gestures: first {:>7.2} / {:>7.2} ms, last {:>7.2} / {:>7.2} ms",
            row[0], row[1], row[2], row[3]
        );
    }

    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/figures");
    let draw = |file: &str, title: &str, x: &str, y: &str, name: &str, points: Vec<(f64, f64)>| {
        let series = [Series {
            name: name.into(),
            points,
        }];
        if let Err(e) = lines(&dir.join(file), title, x, y, &series) {
            eprintln!("could not draw {file}: {e}");
        }
    };
    draw(
        "scaling-bank.svg",
        "Scoring one gesture against the bank",
        "gestures in the bank",
        "µs (median)",
        "classify",
        score_points,
    );
    draw(
        "scaling-examples.svg",
        "Teaching one more example (incremental Baum-Welch on all of them)",
        "examples of the gesture",
        "ms (median)",
        "learn",
        train_points,
    );
}
