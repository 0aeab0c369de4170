use super::*;
use crate::core::bank::{Example, LearningConfig, Origin};
use crate::core::config::Preset;
use crate::core::vq::LbgOptions;

const RATE_MS: f64 = 20.0;

/// Timed readings of two channels.
type Readings = Vec<(f64, [f64; 2])>;

/// A take of 2 channels lasting `ms`: channel `ch` moves by `sign` along a smooth bump
/// (up and back), with the other still; `wobble` varies the shape a little.
fn take(ch: usize, sign: f64, ms: f64, wobble: f64) -> Vec<[f64; 2]> {
    let n = (ms / RATE_MS) as usize;
    (0..n)
        .map(|i| {
            let s = i as f64 / (n - 1) as f64;
            let bump = (std::f64::consts::PI * s).sin().powi(2) * (1.0 + wobble * (5.0 * s).sin());
            let mut v = [0.0; 2];
            // A hook at the end tells the gestures apart by more than their channel.
            v[ch] = sign * bump;
            v[1 - ch] = 0.3 * sign * (2.0 * std::f64::consts::PI * s).sin() * s;
            v
        })
        .collect()
}

fn recording(frames: &[[f64; 2]]) -> Recording {
    let mut r = Recording::empty(2);
    for (i, v) in frames.iter().enumerate() {
        r.push(i as f64 * RATE_MS, v);
    }
    r
}

/// A bank taught "a" (channel 0 up) and "b" (channel 1 up) three times each.
fn bank() -> (Arc<Encoder>, Bank) {
    let a: Vec<Recording> = [0.0, 0.1, -0.1]
        .iter()
        .map(|&w| recording(&take(0, 1.0, 1000.0, w)))
        .collect();
    let b: Vec<Recording> = [0.0, 0.1, -0.1]
        .iter()
        .map(|&w| recording(&take(1, 1.0, 1200.0, w)))
        .collect();
    let config = Preset::Default.config();
    let all: Vec<&Recording> = a.iter().chain(&b).collect();
    let (encoder, _) = Encoder::fit(&config.preprocess, &all, &LbgOptions::default(), |_, _| {}).expect("fit");
    let encoder = Arc::new(encoder);
    let mut bank = Bank::for_encoder(config.model.clone(), config.decision, &encoder).expect("bank");
    let mut pre = encoder.preprocessor();
    for (ra, rb) in a.iter().zip(&b) {
        for (name, r) in [("a", ra), ("b", rb)] {
            bank.learn(name, Example::new(pre.encode(r), Some(r.clone()), Origin::Imported, 0))
                .expect("learn");
        }
    }
    (encoder, bank)
}

/// Takes back to back, each joined to the next by 200 ms of straight movement; returns
/// the readings and where each take lies.
fn stream(takes: &[Vec<[f64; 2]>]) -> (Readings, Vec<(f64, f64)>) {
    let (mut out, mut spans): (Readings, Vec<(f64, f64)>) = (Vec::new(), Vec::new());
    let mut t = 0.0;
    for take in takes {
        if let Some(&(_, last)) = out.last() {
            let next = take[0];
            for i in 1..10 {
                let w = i as f64 / 10.0;
                t += RATE_MS;
                out.push((
                    t,
                    [last[0] + (next[0] - last[0]) * w, last[1] + (next[1] - last[1]) * w],
                ));
            }
            t += RATE_MS;
        }
        let start = t;
        for (i, v) in take.iter().enumerate() {
            if i > 0 {
                t += RATE_MS;
            }
            out.push((t, *v));
        }
        spans.push((start, t));
    }
    (out, spans)
}

fn run(spotter: &mut Spotter, bank: &Bank, readings: &[(f64, [f64; 2])]) -> Vec<(f64, Found)> {
    let mut out: Vec<(f64, Found)> = Vec::new();
    for (t, v) in readings {
        out.extend(spotter.push(bank, *t, v).into_iter().map(|f| (*t, f)));
    }
    out.extend(spotter.finish().map(|f| (f64::INFINITY, f)));
    out
}

#[test]
fn gestures_back_to_back_are_spotted_in_order_each_over_most_of_its_span() {
    let (encoder, bank) = bank();
    let takes = [
        take(0, 1.0, 1000.0, 0.05),
        take(1, 1.0, 1200.0, -0.05),
        take(1, 1.0, 1150.0, 0.0),
        take(0, 1.0, 950.0, 0.0),
    ];
    let (mut readings, spans) = stream(&takes);
    // Half a second of stillness after the last, so that it is reported as the others were.
    let (end, last) = readings[readings.len() - 1];
    readings.extend((1..=25).map(|i| (end + i as f64 * RATE_MS, last)));
    let mut spotter = Spotter::new(&encoder, SpotConfig::default());
    let found = run(&mut spotter, &bank, &readings);
    let names: Vec<&str> = found
        .iter()
        .map(|(_, f)| bank.gestures()[f.gesture].name.as_str())
        .collect();
    assert_eq!(names, ["a", "b", "b", "a"], "{found:?}");
    for ((at, f), (start, end)) in found.iter().zip(&spans) {
        let cover = (f.end_ms.min(*end) - f.start_ms.max(*start)).max(0.0) / (end - start);
        assert!(cover >= 0.5, "{f:?} covers {cover:.2} of {start}-{end}");
        assert!(
            f.start_ms < f.end_ms && f.end_ms <= *at,
            "reported after its end: {f:?} at {at}"
        );
        // Reported within the evaluation period and the delay of the take's end.
        let wait = SpotConfig::default().every_ms * (SpotConfig::default().delay + 2) as f64;
        assert!(*at <= end + wait, "{f:?} reported at {at}, take ended at {end}");
    }
}

#[test]
fn stillness_and_an_untaught_movement_are_not_reported() {
    let (encoder, bank) = bank();
    // Still, then channel 0 down (untaught), then still.
    let mut frames = vec![[0.0, 0.0]; 50];
    frames.extend(take(0, -1.0, 1000.0, 0.0));
    frames.extend(vec![[0.0, 0.0]; 50]);
    let readings: Readings = frames
        .iter()
        .enumerate()
        .map(|(i, v)| (i as f64 * RATE_MS, *v))
        .collect();
    let mut spotter = Spotter::new(&encoder, SpotConfig::default());
    let found = run(&mut spotter, &bank, &readings);
    assert!(found.is_empty(), "{found:?}");
}

#[test]
fn nothing_is_reported_by_an_empty_bank() {
    let (encoder, _) = bank();
    let config = Preset::Default.config();
    let empty = Bank::for_encoder(config.model.clone(), config.decision, &encoder).expect("bank");
    let (readings, _) = stream(&[take(0, 1.0, 1000.0, 0.0)]);
    let mut spotter = Spotter::new(&encoder, SpotConfig::default());
    assert!(run(&mut spotter, &empty, &readings).is_empty());
}

#[test]
fn stretch_lengths_follow_the_gestures_median_durations_once_each() {
    let (encoder, bank) = bank();
    let mut s = Spotter::new(&encoder, SpotConfig::default());
    s.fit_lengths(&bank);
    // "a" lasts 980 ms, "b" 1180 ms: 0.7-1.3 times each, to the nearest 50 ms.
    assert_eq!(
        s.lengths_ms,
        [700.0, 850.0, 1000.0, 1150.0, 1200.0, 1250.0, 1350.0, 1550.0]
    );
}

#[test]
fn stretch_lengths_follow_examples_replaced_at_the_bound() {
    let (encoder, mut bank) = bank();
    bank.set_learning(LearningConfig {
        max_examples: 3,
        ..LearningConfig::default()
    });
    let mut s = Spotter::new(&encoder, SpotConfig::default());
    s.fit_lengths(&bank);
    let before = s.lengths_ms.clone();
    // Two takes of "a" twice as long replace two of its three: its median doubles, with
    // as many gestures and examples as before.
    let mut pre = encoder.preprocessor();
    for w in [0.05, -0.05] {
        let r = recording(&take(0, 1.0, 2000.0, w));
        bank.learn("a", Example::new(pre.encode(&r), Some(r.clone()), Origin::Imported, 0))
            .expect("learn");
    }
    assert_eq!(bank.gestures().iter().map(|g| g.examples.len()).sum::<usize>(), 6);
    s.fit_lengths(&bank);
    assert_ne!(s.lengths_ms, before);
    assert!(
        s.lengths_ms.contains(&1400.0),
        "0.7 times a's 1980 ms: {:?}",
        s.lengths_ms
    );
}
