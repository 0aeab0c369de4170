//! The segmenter on synthetic streams: still, move, still, move, still.

use gestured::core::segment::{SegmentEnd, Segmenter, SegmenterConfig};

/// A 100 Hz stream of two channels: rest, then each (start_ms, end_ms) a smooth move out and
/// back (both channels start and end at rest).
fn stream(moves: &[(f64, f64)], total_ms: f64) -> Vec<(f64, Vec<f64>)> {
    let mut out = Vec::new();
    let mut t = 0.0;
    while t <= total_ms {
        let mut v = vec![0.0, 0.0];
        for &(a, b) in moves {
            if t > a && t < b {
                let phase = (t - a) / (b - a) * std::f64::consts::PI;
                v[0] += 2.0 * phase.sin();
                v[1] += 1.0 - (2.0 * phase).cos();
            }
        }
        out.push((t, v));
        t += 10.0;
    }
    out
}

#[test]
fn splits_at_stillness() {
    let mut s = Segmenter::new(SegmenterConfig::default(), &[1.0, 1.0]);
    let mut got = Vec::new();
    for (t, v) in stream(&[(500.0, 1500.0), (2500.0, 3300.0)], 5000.0) {
        if let Some(seg) = s.push(t, &v) {
            got.push(seg);
        }
    }
    assert!(s.flush().is_none());
    assert_eq!(got.len(), 2, "{got:?}");
    for (seg, (a, b)) in got.iter().zip([(500.0, 1500.0), (2500.0, 3300.0)]) {
        assert_eq!(seg.end, SegmentEnd::Still);
        let start = seg.recording.times()[0];
        let end = *seg.recording.times().last().unwrap();
        assert!(
            (start - a).abs() <= 60.0 && (end - b).abs() <= 60.0,
            "{start}..{end} for {a}..{b}"
        );
    }
}

#[test]
fn short_twitches_are_dropped_and_long_moves_cut() {
    let config = SegmenterConfig {
        max_ms: 800.0,
        ..SegmenterConfig::default()
    };
    let mut s = Segmenter::new(config, &[1.0, 1.0]);
    let mut got = Vec::new();
    for (t, v) in stream(&[(500.0, 540.0), (1500.0, 3500.0)], 5000.0) {
        got.extend(s.push(t, &v));
    }
    got.extend(s.flush());
    // The 40 ms twitch is either smoothed away or dropped as too short: never a gesture.
    assert!(got.iter().all(|g| g.recording.times()[0] > 1000.0), "{got:?}");
    assert!(got.iter().any(|g| g.end == SegmentEnd::MaxLength));
    assert!(got.iter().all(|g| g.recording.duration_ms() <= 800.0));
}

#[test]
fn acceleration_threshold_cuts_gestures_that_do_not_stop() {
    // A stroke out and a stroke back with no pause: the hand slows to a stop for an
    // instant at the turn (far shorter than still_ms), then speeds up again.
    let moves: Vec<(f64, Vec<f64>)> = (0..=400)
        .map(|i| {
            let t = i as f64 * 10.0;
            let x = if t <= 500.0 {
                0.0
            } else if t <= 1500.0 {
                1.0 - ((t - 500.0) / 1000.0 * std::f64::consts::PI).cos()
            } else if t <= 2500.0 {
                1.0 + ((t - 1500.0) / 1000.0 * std::f64::consts::PI).cos()
            } else {
                0.0
            };
            (t, vec![0.0, x])
        })
        .collect();
    let count = |accel: Option<f64>| {
        let config = SegmenterConfig {
            accel_threshold: accel,
            speed_threshold: 0.2,
            ..SegmenterConfig::default()
        };
        let mut s = Segmenter::new(config, &[1.0, 1.0]);
        let mut n = 0;
        for (t, v) in &moves {
            n += usize::from(s.push(*t, v).is_some());
        }
        n += usize::from(s.flush().is_some());
        n
    };
    assert_eq!(count(None), 1);
    assert_eq!(count(Some(2.0)), 2);
}

#[test]
fn channel_scales_matter() {
    // A move of 0.002 units is noise on a channel whose scale is 1, a gesture at scale 0.001.
    let moves: Vec<(f64, Vec<f64>)> = stream(&[(500.0, 1500.0)], 3000.0)
        .into_iter()
        .map(|(t, v)| (t, v.iter().map(|x| x * 0.001).collect()))
        .collect();
    let run = |scale: f64| {
        let mut s = Segmenter::new(SegmenterConfig::default(), &[scale, scale]);
        moves.iter().filter_map(|(t, v)| s.push(*t, v)).count()
    };
    assert_eq!(run(1.0), 0);
    assert_eq!(run(0.001), 1);
}

#[test]
fn configs_that_could_not_segment_are_refused() {
    assert_eq!(SegmenterConfig::default().check(), Ok(()));
    let bad = [
        SegmenterConfig {
            still_ms: f64::NAN,
            ..Default::default()
        },
        SegmenterConfig {
            smooth_ms: -1.0,
            ..Default::default()
        },
        SegmenterConfig {
            speed_threshold: 0.0,
            ..Default::default()
        },
        SegmenterConfig {
            speed_window_ms: f64::INFINITY,
            ..Default::default()
        },
        SegmenterConfig {
            accel_threshold: Some(-2.0),
            ..Default::default()
        },
        SegmenterConfig {
            max_ms: 100.0,
            min_ms: 150.0,
            ..Default::default()
        },
        SegmenterConfig {
            max_readings: 0,
            ..Default::default()
        },
    ];
    for c in bad {
        assert!(c.check().is_err(), "{c:?}");
    }
}

/// A gesture begun by hand (push-to-talk) takes exactly the readings from `begin` to
/// `flush`, the still ones among them, with no pre-roll and no trimmed tail.
#[test]
fn a_begun_gesture_holds_every_reading_until_it_is_ended() {
    let readings = stream(&[(500.0, 1500.0), (2500.0, 3300.0)], 5000.0);
    let mut s = Segmenter::new(SegmenterConfig::default(), &[1.0, 1.0]);
    let mut cut = Vec::new();
    for (t, v) in &readings {
        if *t == 300.0 {
            assert!(s.begin().is_none(), "nothing was under way");
            assert!(s.is_held());
        }
        if let Some(seg) = s.push(*t, v) {
            cut.push(seg);
        }
        if *t == 4000.0 {
            let seg = s.flush().expect("the held gesture");
            assert_eq!(seg.end, SegmentEnd::Flush);
            assert_eq!(seg.recording.times()[0], 300.0);
            assert_eq!(*seg.recording.times().last().unwrap(), 4000.0);
            assert_eq!(seg.recording.len(), 371);
            assert!(!s.is_held());
        }
    }
    assert!(cut.is_empty(), "stillness cut a held gesture: {cut:?}");

    // Begun while a gesture is under way: that one ends first; and the length limit ends a
    // hold too, after which stillness segments again.
    let config = SegmenterConfig {
        max_ms: 1500.0,
        ..SegmenterConfig::default()
    };
    let mut s = Segmenter::new(config, &[1.0, 1.0]);
    let mut got = Vec::new();
    for (t, v) in &readings {
        if *t == 1000.0 {
            let first = s.begin().expect("the gesture under way since about 500 ms");
            assert!(first.recording.times()[0] < 600.0, "{:?}", first.recording.times()[0]);
        }
        if let Some(seg) = s.push(*t, v) {
            got.push((seg.end, seg.recording.times()[0]));
        }
    }
    assert_eq!(got[0], (SegmentEnd::MaxLength, 1000.0), "{got:?}");
    assert_eq!(got.len(), 2, "{got:?}");
    assert_eq!(got[1].0, SegmentEnd::Still, "{got:?}");

    // Ended before any reading, or too short: nothing, and nothing counted as a twitch.
    let mut s = Segmenter::new(SegmenterConfig::default(), &[1.0, 1.0]);
    s.begin();
    assert!(s.flush().is_none());
    assert_eq!(s.dropped_short(), 0);
    s.begin();
    s.push(0.0, &[0.0, 0.0]);
    s.push(50.0, &[0.0, 0.0]);
    assert!(s.flush().is_none());
    assert_eq!(s.dropped_short(), 1);
}

/// `stream` with white noise of `sigma` added to every value, from a fixed seed.
fn noisy(moves: &[(f64, f64)], total_ms: f64, sigma: f64) -> Vec<(f64, Vec<f64>)> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let mut normal = || {
        let (u, v): (f64, f64) = (rng.gen_range(1e-12..1.0), rng.gen());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    stream(moves, total_ms)
        .into_iter()
        .map(|(t, v)| (t, v.into_iter().map(|x| x + sigma * normal()).collect()))
        .collect()
}

fn segments(config: SegmenterConfig, readings: &[(f64, Vec<f64>)]) -> Vec<(f64, f64)> {
    let mut s = Segmenter::new(config, &[1.0, 1.0]);
    let mut got: Vec<_> = readings.iter().filter_map(|(t, v)| s.push(*t, v)).collect();
    got.extend(s.flush());
    got.iter()
        .map(|g| (g.recording.times()[0], *g.recording.times().last().unwrap()))
        .collect()
}

/// A sensor noisier than the fixed threshold allows seems to move all the time; with the
/// threshold taken from its noise, its two moves are found where they are.
#[test]
fn a_threshold_from_the_streams_noise_holds_where_a_fixed_one_cannot() {
    let moves = [(3000.0, 4000.0), (6000.0, 7000.0)];
    let readings = noisy(&moves, 9000.0, 0.3);
    let fixed = segments(SegmenterConfig::default(), &readings);
    assert!(
        fixed.len() != 2,
        "the noise should defeat the fixed threshold: {fixed:?}"
    );
    let calibrated = SegmenterConfig {
        noise_factor: Some(2.0),
        ..SegmenterConfig::default()
    };
    let got = segments(calibrated, &readings);
    assert_eq!(got.len(), 2, "{got:?}");
    for ((start, end), (a, b)) in got.iter().zip(moves) {
        assert!(
            (start - a).abs() <= 300.0 && (end - b).abs() <= 300.0,
            "{start}..{end} for {a}..{b}"
        );
    }
}

/// Until a second has been measured nothing moves; a sensor that repeats its readings
/// exactly when still gets `min_speed_threshold`, not zero.
#[test]
fn a_noise_threshold_starts_fixed_and_has_a_floor() {
    let config = SegmenterConfig {
        noise_factor: Some(2.0),
        min_speed_threshold: 0.3,
        ..SegmenterConfig::default()
    };
    let mut s = Segmenter::new(config, &[1.0, 1.0]);
    for (t, v) in stream(&[], 500.0) {
        s.push(t, &v);
    }
    assert_eq!(s.speed_threshold(), f64::INFINITY);
    assert_eq!(s.noise_level(), None);
    for (t, v) in stream(&[], 3000.0).into_iter().skip(51) {
        s.push(t, &v);
    }
    assert_eq!(s.noise_level(), Some(0.0));
    assert_eq!(s.speed_threshold(), 0.3);
}
