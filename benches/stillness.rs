//! How well stillness segmentation cuts a stream of gestures separated by pauses, with the
//! motion threshold fixed (`speed_threshold`) and taken from the stream's noise
//! (`noise_factor`): the measurement behind the segmenter's default.
//!
//! Each source's takes are joined into one stream, each followed by a pause of 1-2 s made of
//! its own still readings (its first five, drawn at random at its median interval: the
//! sensor's noise at rest). The stream goes through the segmenter with the channel scales
//! of a codebook fitted on those takes, as the server does, and also as a sensor in finer
//! units (every scale a quarter) and a noisier one (white noise of 0.05 scale units added
//! to every value). A take is cut right when exactly one segment covers at least half of
//! it and that segment covers no other take's half.
//!
//! Run: `cargo bench --bench stillness` (the emulated glove), or `-- --data DIR` for a
//! recorded data set in the layout of `gestured eval`.

use gestured::core::config::Preset;
use gestured::core::encoder::Encoder;
use gestured::core::recording::Recording;
use gestured::core::segment::{Segmenter, SegmenterConfig};
use gestured::core::vq::LbgOptions;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// A stream and its takes' spans.
struct Paused {
    stream: Recording,
    spans: Vec<(f64, f64)>,
}

fn median_interval(r: &Recording) -> f64 {
    let mut d: Vec<f64> = r.times().windows(2).map(|w| w[1] - w[0]).collect();
    d.sort_by(f64::total_cmp);
    d.get(d.len() / 2).copied().filter(|&x| x > 0.0).unwrap_or(10.0)
}

/// Appends `ms` of rest from `from`: readings `step` apart, each one of `rest` at random.
fn rest(stream: &mut Recording, from: f64, rest: &[&[f64]], step: f64, ms: f64, rng: &mut StdRng) -> f64 {
    let mut t = from;
    while t < from + ms {
        stream.push(t, rest[rng.gen_range(0..rest.len())]);
        t += step;
    }
    t
}

fn paused(takes: &[&Recording], rng: &mut StdRng) -> Paused {
    let mut stream = Recording::empty(takes[0].channels());
    let mut spans = Vec::new();
    let mut t0 = 0.0;
    for take in takes {
        let step = median_interval(take);
        let still: Vec<&[f64]> = (0..take.len().min(5)).map(|i| take.reading(i).1).collect();
        let ms = rng.gen_range(1000.0..2000.0);
        t0 = rest(&mut stream, t0, &still, step, ms, rng);
        let first = take.times()[0];
        for (t, v) in take.readings() {
            stream.push(t0 + t - first, v);
        }
        spans.push((t0, t0 + take.duration_ms()));
        t0 += take.duration_ms() + step;
    }
    // A last pause, so that the last take ends in stillness too.
    let last = takes.last().expect("takes");
    rest(
        &mut stream,
        t0,
        &[last.reading(0).1],
        median_interval(last),
        1500.0,
        rng,
    );
    Paused { stream, spans }
}

fn normal(rng: &mut StdRng) -> f64 {
    let (u, v): (f64, f64) = (rng.gen_range(1e-12..1.0), rng.gen());
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// Takes cut right, segments that cover no take's half, and the threshold at the end.
fn score(p: &Paused, config: &SegmenterConfig, scale: &[f64]) -> (usize, usize, f64) {
    let mut s = Segmenter::new(config.clone(), scale);
    let mut segments = Vec::new();
    for (t, v) in p.stream.readings() {
        if let Some(seg) = s.push(t, v) {
            segments.push(seg);
        }
    }
    segments.extend(s.flush());
    let covers = |(a, b): (f64, f64), (from, to): (f64, f64)| (b.min(to) - a.max(from)).max(0.0) >= 0.5 * (b - a);
    let span = |seg: &gestured::core::segment::Segment| {
        let t = seg.recording.times();
        (t[0], *t.last().expect("a segment has readings"))
    };
    let right = p
        .spans
        .iter()
        .filter(|&&take| {
            let over: Vec<_> = segments.iter().filter(|seg| covers(take, span(seg))).collect();
            over.len() == 1 && p.spans.iter().filter(|&&other| covers(other, span(over[0]))).count() == 1
        })
        .count();
    let spurious = segments
        .iter()
        .filter(|seg| !p.spans.iter().any(|&take| covers(take, span(seg))))
        .count();
    (right, spurious, s.speed_threshold())
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let data = args.iter().position(|a| a == "--data").and_then(|i| args.get(i + 1));
    let (name, takes): (String, Vec<Recording>) = match data {
        Some(dir) => {
            let d = gestured::dataset::load(std::path::Path::new(dir)).expect("a data set");
            (d.name.clone(), d.takes.into_iter().map(|t| t.recording).collect())
        }
        None => (
            "emulated glove".into(),
            gestured::glove::synth::corpus(4, 4, 7)
                .into_iter()
                .map(|(_, r)| r)
                .collect(),
        ),
    };
    let mut rng = StdRng::seed_from_u64(1);
    let mut order: Vec<&Recording> = takes.iter().collect();
    for i in (1..order.len()).rev() {
        order.swap(i, rng.gen_range(0..=i));
    }
    order.truncate(200);
    let config = Preset::Default.config();
    let (encoder, _) = Encoder::fit(&config.preprocess, &order, &LbgOptions::default(), |_, _| {}).expect("a codebook");
    let scale = encoder.channel_scale().to_vec();
    let fine: Vec<f64> = scale.iter().map(|s| s / 4.0).collect();
    let clean = paused(&order, &mut StdRng::seed_from_u64(2));
    let noisy_values: Vec<f64> = scale.iter().map(|s| 0.05 * s).collect();
    let noisy = {
        // Noise in each channel's own units: 0.05 of its scale.
        let mut p = paused(&order, &mut StdRng::seed_from_u64(2));
        let mut r = StdRng::seed_from_u64(3);
        let c = p.stream.channels();
        let mut out = Recording::empty(c);
        for (t, v) in p.stream.readings() {
            let v: Vec<f64> = v
                .iter()
                .zip(&noisy_values)
                .map(|(x, s)| x + s * normal(&mut r))
                .collect();
            out.push(t, &v);
        }
        p.stream = out;
        p
    };
    println!(
        "{name}: {} takes, each after a pause of 1-2 s of its own rest",
        order.len()
    );
    println!("| threshold | as fitted | units 4x finer | noise 0.05 scale |");
    println!("|---|---|---|---|");
    let mut rows: Vec<(String, SegmenterConfig)> = vec![("fixed 1.0".into(), SegmenterConfig::default())];
    for f in [1.0, 1.5, 2.0, 3.0, 4.0] {
        rows.push((
            format!("noise x {f}"),
            SegmenterConfig {
                noise_factor: Some(f),
                ..SegmenterConfig::default()
            },
        ));
    }
    let n = order.len();
    for (label, c) in rows {
        let cell = |p: &Paused, s: &[f64]| {
            let (right, spurious, th) = score(p, &c, s);
            format!(
                "{:.1}% right, {spurious} spurious (threshold {th:.2})",
                100.0 * right as f64 / n as f64
            )
        };
        println!(
            "| {label} | {} | {} | {} |",
            cell(&clean, &scale),
            cell(&clean, &fine),
            cell(&noisy, &scale)
        );
    }
}
