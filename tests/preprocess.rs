//! The preprocessor as a data filter: resampling against an independent batch reference,
//! streaming symbols equal to whole-recording symbols however the input is chunked, and
//! what each normalisation ignores.
#![allow(clippy::needless_range_loop)]

use std::sync::Arc;

use gestured::core::config::Preset;
use gestured::core::dsp::{hamming, Feature, WindowFeatures};
use gestured::core::encoder::Encoder;
use gestured::core::features::{Normalization, PreprocessConfig, StreamSpec, Trim};
use gestured::core::recording::Recording;
use gestured::core::resample::resample;
use gestured::core::vq::LbgOptions;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Irregularly timed readings of smooth random signals.
fn recording(seed: u64, readings: usize, channels: usize) -> Recording {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let phase: Vec<f64> = (0..channels)
        .map(|_| rng.gen_range(0.0..std::f64::consts::TAU))
        .collect();
    let mut t = 0.0;
    let mut rec = Recording::empty(channels);
    for _ in 0..readings {
        let v: Vec<f64> = (0..channels)
            .map(|c| (t / 150.0 + phase[c]).sin() * (c + 1) as f64 + rng.gen_range(-0.05..0.05))
            .collect();
        rec.push(t, &v);
        t += rng.gen_range(5.0..30.0);
    }
    rec
}

/// Batch reference: for every output time, find its interval by search and evaluate the
/// Catmull-Rom segment there.
fn reference_resample(t: &[f64], v: &[f64], c: usize, rate: f64) -> Vec<f64> {
    let n = t.len();
    let period = 1000.0 / rate;
    let p = |i: usize| &v[i * c..(i + 1) * c];
    let mut out = Vec::new();
    let mut m = 0u64;
    loop {
        let g = t[0] + m as f64 * period;
        if g > t[n - 1] {
            break;
        }
        if m == 0 || n == 1 {
            out.extend_from_slice(p(0));
            m += 1;
            continue;
        }
        // The interval (t[b], t[b+1]] that holds g.
        let b = t.partition_point(|&x| x < g).max(1) - 1;
        let (a, c2, d) = (b.saturating_sub(1), b + 1, (b + 2).min(n - 1));
        let h = t[c2] - t[b];
        let s = (g - t[b]) / h;
        for ch in 0..c {
            let mb = (p(c2)[ch] - p(a)[ch]) / (t[c2] - t[a]);
            let mc = (p(d)[ch] - p(b)[ch]) / (t[d] - t[b]);
            let (s2, s3) = (s * s, s * s * s);
            out.push(
                (2.0 * s3 - 3.0 * s2 + 1.0) * p(b)[ch]
                    + (s3 - 2.0 * s2 + s) * h * mb
                    + (-2.0 * s3 + 3.0 * s2) * p(c2)[ch]
                    + (s3 - s2) * h * mc,
            );
        }
        m += 1;
    }
    out
}

#[test]
fn resampling_reproduces_linear_signals_exactly() {
    let t = [0.0, 7.0, 19.0, 40.0, 41.0, 77.0];
    let v: Vec<f64> = t.iter().map(|&x| 3.0 - 0.25 * x).collect();
    let out = resample(&t, &v, 1, 100.0);
    assert_eq!(out.len(), 8); // 0, 10, ..., 70 ms
    for (m, y) in out.iter().enumerate() {
        let want = 3.0 - 0.25 * (m as f64 * 10.0);
        assert!((y - want).abs() < 1e-12, "at {} ms: {y} != {want}", m * 10);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn streaming_resampler_equals_batch_reference(seed in any::<u64>(), n in 1usize..40, rate in 5.0f64..120.0) {
        let rec = recording(seed, n, 3);
        let got = resample(rec.times(), rec.values(), 3, rate);
        let want = reference_resample(rec.times(), rec.values(), 3, rate);
        prop_assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            prop_assert!((g - w).abs() < 1e-9, "{} vs {}", g, w);
        }
    }

    #[test]
    fn streaming_symbols_equal_whole_recording_symbols(seed in any::<u64>(), n in 1usize..80, cut in 0usize..80) {
        let encoder = trained_encoder();
        let rec = recording(seed, n, 4);
        let whole = encoder.encode(&rec);
        // Feed the same readings through one preprocessor that has already seen another
        // gesture, collecting symbols as they are emitted.
        let mut p = encoder.preprocessor();
        let _ = p.encode(&recording(seed ^ 1, 30, 4));
        let mut streamed = Vec::new();
        let mut emitted_before_end = 0;
        for (i, (t, v)) in rec.readings().enumerate() {
            p.push(t, v, |s| streamed.extend_from_slice(s));
            if i == cut.min(n - 1) {
                emitted_before_end = streamed.len();
            }
        }
        p.finish(|s| streamed.extend_from_slice(s));
        prop_assert_eq!(streamed.as_slice(), whole.as_slice());
        // A data filter: long gestures give symbols before they end.
        if n >= 40 && cut >= 30 {
            prop_assert!(emitted_before_end > 0);
        }
    }
}

fn config() -> PreprocessConfig {
    PreprocessConfig {
        resample_hz: 25.0,
        window: 4,
        hop: 2,
        normalization: Normalization::Start,
        trim: None,
        min_frames: None,
        streams: vec![
            StreamSpec {
                features: vec![Feature::Mean, Feature::Spectrum],
                codebook_size: 8,
                channels_per_codebook: None,
                judges_fit: true,
                rank_weight: 1,
            },
            StreamSpec {
                features: vec![Feature::Slope],
                codebook_size: 4,
                channels_per_codebook: None,
                judges_fit: true,
                rank_weight: 1,
            },
        ],
    }
}

fn trained_encoder() -> Arc<Encoder> {
    encoder_with(Normalization::Start)
}

fn encoder_with(normalization: Normalization) -> Arc<Encoder> {
    let train: Vec<Recording> = (0..6).map(|s| recording(100 + s, 50, 4)).collect();
    let refs: Vec<&Recording> = train.iter().collect();
    let config = PreprocessConfig {
        normalization,
        ..config()
    };
    let (e, _) = Encoder::fit(&config, &refs, &LbgOptions::default(), |_, _| {}).expect("fit");
    Arc::new(e)
}

/// `rec` with every value mapped by `f`.
fn mapped(rec: &Recording, f: impl Fn(f64) -> f64) -> Recording {
    Recording::new(
        rec.channels(),
        rec.times().to_vec(),
        rec.values().iter().map(|&v| f(v)).collect(),
    )
    .unwrap()
}

#[test]
fn take_normalisation_ignores_offset_and_size_but_does_not_amplify_small_moves() {
    let encoder = encoder_with(Normalization::Take);
    let rec = recording(9, 60, 4);
    // Channels span about their fitted scale, so made three or six times larger, and
    // moved, they are divided back to the same frames.
    let big = encoder.encode(&mapped(&rec, |v| 3.0 * v + 7.0));
    let bigger = encoder.encode(&mapped(&rec, |v| 6.0 * v - 2.0));
    assert_eq!(big, bigger);
    // A hundred times smaller is below the floor: it stays small, so it looks different.
    let tiny = encoder.encode(&mapped(&rec, |v| 0.01 * v));
    assert_ne!(tiny, big);
    let still = encoder.encode(&mapped(&rec, |_| 4.0));
    assert_eq!(
        tiny, still,
        "a move far below the channel's scale is about as good as none"
    );
}

#[test]
fn take_normalisation_streams_the_same_symbols_at_the_end() {
    let encoder = encoder_with(Normalization::Take);
    streams_the_same_symbols_at_the_end(&encoder);
}

#[test]
fn trimmed_takes_stream_the_same_symbols_at_the_end_and_lose_their_still_ends() {
    let train: Vec<Recording> = (0..6).map(|s| recording(100 + s, 50, 4)).collect();
    let refs: Vec<&Recording> = train.iter().collect();
    let config = PreprocessConfig {
        normalization: Normalization::Take,
        trim: Some(Trim {
            fraction: 0.3,
            margin: 1,
        }),
        ..config()
    };
    let (e, _) = Encoder::fit(&config, &refs, &LbgOptions::default(), |_, _| {}).expect("fit");
    let encoder = Arc::new(e);
    streams_the_same_symbols_at_the_end(&encoder);
    // The same take with a second of stillness before and after it: the still frames
    // beyond the margin are gone, so it gives barely more windows than the take alone.
    let rec = recording(5, 70, 4);
    let c = rec.channels();
    let (first, last) = (
        rec.values()[..c].to_vec(),
        rec.values()[rec.values().len() - c..].to_vec(),
    );
    let mut padded = Recording::empty(c);
    for i in 0..25 {
        padded.push(i as f64 * 40.0, &first);
    }
    for (t, v) in rec.readings() {
        padded.push(1000.0 + t, v);
    }
    let end = padded.times().last().copied().unwrap();
    for i in 1..=25 {
        padded.push(end + i as f64 * 40.0, &last);
    }
    let (alone, with_rest) = (encoder.encode(&rec).len(), encoder.encode(&padded).len());
    assert!(
        with_rest <= alone + 4,
        "{with_rest} windows with 2 s of rest, {alone} without"
    );
}

fn streams_the_same_symbols_at_the_end(encoder: &Arc<Encoder>) {
    let rec = recording(5, 70, 4);
    let whole = encoder.encode(&rec);
    let mut p = encoder.preprocessor();
    let _ = p.encode(&recording(6, 30, 4));
    let mut streamed = Vec::new();
    for (t, v) in rec.readings() {
        p.push(t, v, |s| streamed.extend_from_slice(s));
    }
    assert!(
        streamed.is_empty(),
        "nothing is known of the gesture's spread before it ends"
    );
    p.finish(|s| streamed.extend_from_slice(s));
    assert_eq!(streamed.as_slice(), whole.as_slice());
}

#[test]
fn window_features_match_a_direct_dft() {
    let w = 8;
    let frames: Vec<f64> = (0..w).map(|t| ((t * t) as f64 * 0.3).cos()).collect();
    let mut f = WindowFeatures::new(w, 1);
    let mut out = Vec::new();
    f.extract(
        (&frames[..3], &frames[3..]),
        &[Feature::Spectrum, Feature::Mean, Feature::Slope],
        &mut out,
    );
    assert_eq!(out.len(), w / 2 + 1 + 2);
    let h = hamming(w);
    for k in 0..=w / 2 {
        let (mut re, mut im) = (0.0, 0.0);
        for t in 0..w {
            let ang = -2.0 * std::f64::consts::PI * (k * t) as f64 / w as f64;
            re += frames[t] * h[t] * ang.cos();
            im += frames[t] * h[t] * ang.sin();
        }
        assert!((out[k] - (re * re + im * im) / w as f64).abs() < 1e-12);
    }
    let mean = frames.iter().sum::<f64>() / w as f64;
    assert!((out[w / 2 + 1] - mean).abs() < 1e-12);
    // Slope of an exact line is its gradient.
    let line: Vec<f64> = (0..w).map(|t| 2.0 + 0.5 * t as f64).collect();
    out.clear();
    f.extract((&line, &[]), &[Feature::Slope], &mut out);
    assert!((out[0] - 0.5).abs() < 1e-12);
}

#[test]
fn short_gestures_still_give_a_symbol() {
    let encoder = trained_encoder();
    let mut rec = Recording::empty(4);
    rec.push(0.0, &[0.0, 1.0, 2.0, 3.0]);
    assert_eq!(encoder.encode(&rec).len(), 1);
}

#[test]
fn start_normalisation_ignores_where_the_gesture_began() {
    let encoder = trained_encoder();
    let rec = recording(9, 60, 4);
    let shifted = Recording::new(4, rec.times().to_vec(), rec.values().iter().map(|v| v + 5.0).collect()).unwrap();
    assert_eq!(encoder.encode(&rec), encoder.encode(&shifted));
}

#[test]
fn encoder_round_trips_and_rejects_bad_files() {
    let encoder = trained_encoder();
    let json = serde_json::to_string(&*encoder).unwrap();
    let back: Encoder = serde_json::from_str(&json).unwrap();
    assert_eq!(&back, &*encoder);
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    v["version"] = 99.into();
    assert!(serde_json::from_value::<Encoder>(v)
        .unwrap_err()
        .to_string()
        .contains("version 99"));
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    v["scale"][0] = (-1.0).into();
    assert!(serde_json::from_value::<Encoder>(v).is_err());
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    v["streams"][0]["codebook"]["dim"] = 3.into();
    assert!(serde_json::from_value::<Encoder>(v).is_err());
}

#[test]
fn presets_are_valid() {
    for p in Preset::ALL {
        let c = p.config();
        c.preprocess.check().unwrap();
        c.model.check().unwrap();
    }
}

#[test]
fn channel_groups_feed_their_own_codebooks() {
    // Window 4: Mean is 1 value per channel, Spectrum 3; three channels.
    let mut c = config();
    c.streams[0].channels_per_codebook = Some(2);
    c.streams[1].judges_fit = false;
    // Block 0 = Mean (0..3) then Spectrum (3..12, 3 bins per channel); block 1 = Slope (12..15).
    assert_eq!(
        c.codebook_inputs(3),
        vec![vec![0, 1, 3, 4, 5, 6, 7, 8], vec![2, 9, 10, 11], vec![12, 13, 14],]
    );
    let train: Vec<Recording> = (0..6).map(|s| recording(100 + s, 50, 3)).collect();
    let refs: Vec<&Recording> = train.iter().collect();
    let (encoder, _) = Encoder::fit(&c, &refs, &LbgOptions::default(), |_, _| {}).unwrap();
    let dims: Vec<usize> = encoder.streams().iter().map(|s| s.codebook.dim()).collect();
    assert_eq!(dims, [8, 4, 3]);
    assert_eq!(encoder.alphabet(), [8, 8, 4]);
    assert_eq!(encoder.fit_streams(), [0, 1], "the slope stream does not judge the fit");
    // Saved and loaded, the groups are derived again from the config.
    let back: Encoder = serde_json::from_str(&serde_json::to_string(&encoder).unwrap()).unwrap();
    let encoder = Arc::new(encoder);
    assert_eq!(Arc::new(back).encode(&train[0]), encoder.encode(&train[0]));
    assert!(encoder.rank_weights().is_empty(), "every weight 1: plain ranking");
    // A spec's rank weight is each of its codebooks'; 0 and above 8 are refused.
    c.streams[0].rank_weight = 3;
    let (weighted, _) = Encoder::fit(&c, &refs, &LbgOptions::default(), |_, _| {}).unwrap();
    assert_eq!(weighted.rank_weights(), [3, 3, 1]);
    for bad in [0, 9] {
        c.streams[0].rank_weight = bad;
        assert!(c.check().unwrap_err().to_string().contains("rank_weight"), "{bad}");
    }
    c.streams[0].rank_weight = 1;
    // A config in which no stream judges the fit is refused.
    c.streams[0].judges_fit = false;
    assert!(c.check().is_err());
}

#[test]
fn one_channel_codebooks_quantise_each_channel_alone() {
    // Under one-channel codebooks, changing one channel of a recording changes only the
    // symbols of that channel's stream.
    let mut c = config();
    c.streams = vec![StreamSpec {
        features: vec![Feature::Mean],
        codebook_size: 4,
        channels_per_codebook: Some(1),
        judges_fit: true,
        rank_weight: 1,
    }];
    let train: Vec<Recording> = (0..6).map(|s| recording(200 + s, 50, 3)).collect();
    let refs: Vec<&Recording> = train.iter().collect();
    let encoder = Arc::new(Encoder::fit(&c, &refs, &LbgOptions::default(), |_, _| {}).unwrap().0);
    let original = &train[0];
    let changed = Recording::new(
        3,
        original.readings().map(|(t, _)| t).collect(),
        original
            .values()
            .chunks(3)
            .enumerate()
            .flat_map(|(i, v)| [v[0], v[1] + (i as f64 * 0.7).sin() * 50.0, v[2]])
            .collect(),
    )
    .unwrap();
    let (a, b) = (encoder.encode(original), encoder.encode(&changed));
    assert_eq!(a.len(), b.len());
    let stream =
        |o: &gestured::core::hmm::Observations, s: usize| (0..o.len()).map(|t| o.step(t)[s]).collect::<Vec<_>>();
    assert_eq!(stream(&a, 0), stream(&b, 0));
    assert_eq!(stream(&a, 2), stream(&b, 2));
    assert_ne!(stream(&a, 1), stream(&b, 1));
}

/// `rec` with every time stamp multiplied by `factor`.
fn time_scaled(rec: &Recording, factor: f64) -> Recording {
    Recording::new(
        rec.channels(),
        rec.times().iter().map(|&t| t * factor).collect(),
        rec.values().to_vec(),
    )
    .unwrap()
}

#[test]
fn short_recordings_raise_the_rate_so_their_time_scale_does_not_matter() {
    let train: Vec<Recording> = (0..5).map(|s| recording(200 + s, 40, 3)).collect();
    let config = PreprocessConfig {
        normalization: Normalization::Take,
        min_frames: Some(60),
        ..config()
    };
    let fit = |recs: &[Recording]| {
        let refs: Vec<&Recording> = recs.iter().collect();
        let (e, report) = Encoder::fit(&config, &refs, &LbgOptions::default(), |_, _| {}).expect("fit");
        assert_eq!(
            report.resample_hz,
            e.config().resample_hz,
            "the encoder keeps the rate fitted"
        );
        (Arc::new(e), report.resample_hz)
    };
    let median = {
        let mut d: Vec<f64> = train.iter().map(Recording::duration_ms).collect();
        d.sort_by(f64::total_cmp);
        d[2]
    };
    let (normal, rate) = fit(&train);
    // 40 readings 5-30 ms apart last about 700 ms: 25 Hz gives about 18 frames, not 60.
    assert_eq!(rate, 59.0 * 1000.0 / median);
    assert!(rate > config.resample_hz);
    // The same takes made 16 times faster: the rate is raised 16 times as far, so every
    // take gives the same frames, hence the same symbols, bit for bit (a power of two
    // scales time stamps exactly).
    let fast: Vec<Recording> = train.iter().map(|r| time_scaled(r, 1.0 / 16.0)).collect();
    let (quick, quick_rate) = fit(&fast);
    assert_eq!(quick_rate, 16.0 * rate);
    for seed in 0..4 {
        let test = recording(300 + seed, 45, 3);
        assert_eq!(normal.encode(&test), quick.encode(&time_scaled(&test, 1.0 / 16.0)));
    }
    // Long enough takes keep the configured rate.
    let slow: Vec<Recording> = train.iter().map(|r| time_scaled(r, 8.0)).collect();
    assert_eq!(fit(&slow).1, config.resample_hz);
}
