//! Benchmarks of the recognition core's hot paths (issue targets in docs/BENCHMARKS.md).
//!
//! Run: `cargo bench --bench core`. Single-threaded.

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use gestured::core::bank::{Bank, DecisionConfig, Example, Origin};
use gestured::core::config::Preset;
use gestured::core::encoder::Encoder;
use gestured::core::hmm::{DiscreteHmm, Observations, Topology};
use gestured::core::model::{ModelConfig, Smoothing, StateRule};
use gestured::core::recording::Recording;
use gestured::core::segment::{ChannelScales, Segmenter, SegmenterConfig};
use gestured::core::vq::{train_lbg, LbgOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const K: usize = 64;

fn sequence(rng: &mut ChaCha8Rng, len: usize) -> Observations {
    Observations::single((0..len).map(|_| rng.gen_range(0..K as u16)).collect())
}

/// The paper's model shape: 5-state Bakis, skip 2, 64 symbols.
fn paper_model() -> ModelConfig {
    ModelConfig {
        states: StateRule::Fixed { states: 5 },
        smoothing: Smoothing::OFF,
        ..Preset::PaperB.config().model
    }
}

fn bank_of(n: usize, rng: &mut ChaCha8Rng) -> Bank {
    let mut bank = Bank::new(paper_model(), DecisionConfig::default(), &[K], &[]).unwrap();
    for g in 0..n {
        let ex = Example::new(sequence(rng, 10), None, Origin::Imported, 0);
        bank.learn(&format!("g{g}"), ex).unwrap();
    }
    bank
}

fn scoring(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let o = sequence(&mut rng, 10);
    for n in [14, 100] {
        let bank = bank_of(n, &mut rng);
        c.bench_function(&format!("classify 10 symbols against {n} gestures"), |b| {
            b.iter(|| black_box(bank.classify(black_box(&o))))
        });
    }
    let m = DiscreteHmm::random(Topology::PAPER, &[K], &mut rng).unwrap();
    c.bench_function("forward, 5 states, 10 symbols", |b| {
        b.iter(|| black_box(m.log_likelihood(black_box(&o))))
    });
    // The default's shape for a gesture of 40 frames (one state per 2.5), with and
    // without its pace band.
    let long = sequence(&mut rng, 40);
    for (name, pace) in [("free", None), ("paced 0.35", Some(0.35))] {
        let topology = Topology {
            states: 16,
            end_states: 2,
            pace,
            ..Topology::PAPER
        };
        let m = DiscreteHmm::random(topology, &[K], &mut rng).unwrap();
        c.bench_function(&format!("forward, 16 states, 40 symbols, {name}"), |b| {
            b.iter(|| black_box(m.log_likelihood(black_box(&long))))
        });
    }
}

fn training(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut bank = bank_of(1, &mut rng);
    for _ in 0..19 {
        let ex = Example::new(sequence(&mut rng, 10), None, Origin::Imported, 0);
        bank.learn("g0", ex).unwrap();
    }
    let next = Example::new(sequence(&mut rng, 10), None, Origin::Imported, 0);
    c.bench_function("incremental update, 20th example, 10 symbols each", |b| {
        b.iter_batched(
            || bank.clone(),
            |mut bank| black_box(bank.learn("g0", next.clone()).unwrap()),
            BatchSize::SmallInput,
        )
    });
}

fn codebook(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let dim = 22;
    let data: Vec<f64> = (0..10_000 * dim).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let mut group = c.benchmark_group("lbg");
    group.sample_size(10);
    group.bench_function("64 codewords from 10,000 vectors of 22", |b| {
        b.iter(|| {
            black_box(
                train_lbg(
                    &data,
                    dim,
                    &LbgOptions {
                        size: 64,
                        ..LbgOptions::default()
                    },
                    |_| {},
                )
                .unwrap(),
            )
        })
    });
    group.finish();
}

/// A 22-channel glove gesture: 150 readings at 100 Hz with jittered times.
fn glove_gesture(rng: &mut ChaCha8Rng) -> Recording {
    let mut r = Recording::empty(22);
    let mut t = 0.0;
    for i in 0..150 {
        let v: Vec<f64> = (0..22)
            .map(|c| ((i as f64) * 0.05 + c as f64).sin() * 40.0 + rng.gen_range(-1.0..1.0))
            .collect();
        r.push(t, &v);
        t += rng.gen_range(9.0..11.0);
    }
    r
}

fn preprocessing(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let train: Vec<Recording> = (0..20).map(|_| glove_gesture(&mut rng)).collect();
    let refs: Vec<&Recording> = train.iter().collect();
    let gesture = glove_gesture(&mut rng);
    for preset in [Preset::Default, Preset::PaperB] {
        let (e, _) = Encoder::fit(&preset.config().preprocess, &refs, &LbgOptions::default(), |_, _| {}).unwrap();
        let e = Arc::new(e);
        let mut p = e.preprocessor();
        c.bench_function(
            &format!("preprocess one 1.5 s, 22-channel gesture ({})", preset.name()),
            |b| b.iter(|| black_box(p.encode(black_box(&gesture)))),
        );
    }
}

/// Rounds of readings per segmenter bench iteration, one reading of each stream a round.
const ROUNDS: usize = 1000;

/// 200 gloves' readings segmented in turn, one reading each per round, as the recognizer
/// sees them under load (though here nothing else passes through the caches between two
/// readings of a stream); and still streams, 20 to 20,000, whose state comes from ever
/// further out: 20 streams' (120 KB) stay in the nearest caches (the arithmetic alone),
/// 200 streams' (1.2 MB) outgrow this machine's 512 KB L2, 20,000 streams' (120 MB) any
/// last-level cache, so that each reading's state comes from memory. The still streams are
/// visited in one fixed random order, as readings arrive, so that no prefetcher follows
/// the allocator's order.
fn segmenting(c: &mut Criterion) {
    // One 10 s pattern at 100 Hz: 1.5 s of motion, 1 s still, repeated; streams start at
    // different places in it, so gestures open and close at different rounds.
    let pattern: Vec<Vec<f64>> = (0..ROUNDS)
        .map(|r| {
            let phase = (r % 250) as f64 / 100.0;
            (0..22)
                .map(|ch| {
                    if phase < 1.5 {
                        (phase * 4.0 + ch as f64).sin() * 40.0
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect();
    // Noise of a hundredth of a degree: never a gesture.
    let noise: Vec<Vec<f64>> = (0..7)
        .map(|j| {
            (0..22)
                .map(|ch| 30.0 + ch as f64 + ((j + ch) % 7) as f64 * 0.01)
                .collect()
        })
        .collect();
    let mut group = c.benchmark_group("segmenter");
    let in_turn: Vec<usize> = (0..200).collect();
    interleaved(
        &mut group,
        "200 streams, 1,000 readings each, interleaved",
        &in_turn,
        ROUNDS,
        |r, s| &pattern[(r + 37 * s) % ROUNDS],
        true,
    );
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for streams in [20, 200, 20_000] {
        let mut order: Vec<usize> = (0..streams).collect();
        rand::seq::SliceRandom::shuffle(&mut order[..], &mut rng);
        // About 200,000 readings an iteration whatever the count.
        let rounds = (200_000 / streams).min(ROUNDS);
        interleaved(
            &mut group,
            &format!("{streams} still streams, {rounds} readings each, interleaved"),
            &order,
            rounds,
            |r, s| &noise[(r + s) % 7],
            false,
        );
    }
    group.finish();
}

/// Readings of `order.len()` streams segmented in turn, one each per round for `rounds`
/// rounds, stream `order[0]` first, `reading(round, stream)` giving each; asserts that
/// gestures were found if and only if `gestures`.
fn interleaved<'a>(
    group: &mut criterion::BenchmarkGroup<criterion::measurement::WallTime>,
    name: &str,
    order: &[usize],
    rounds: usize,
    reading: impl Fn(usize, usize) -> &'a [f64],
    gestures: bool,
) {
    // One copy of the scales for every stream, as the server shares its encoder's.
    let scales = ChannelScales::new(&[20.0; 22]);
    let mut streams: Vec<Segmenter> = (0..order.len())
        .map(|_| Segmenter::with_scales(SegmenterConfig::default(), scales.clone()))
        .collect();
    group.throughput(criterion::Throughput::Elements((streams.len() * rounds) as u64));
    let mut t0 = 0.0;
    group.bench_function(name, |b| {
        b.iter(|| {
            let mut found = 0;
            for r in 0..rounds {
                let t = t0 + r as f64 * 10.0;
                for &s in order {
                    found += usize::from(streams[s].push(t, black_box(reading(r, s))).is_some());
                }
            }
            t0 += rounds as f64 * 10.0;
            assert_eq!(
                found >= streams.len(),
                gestures,
                "gestures where the pattern holds them"
            );
            found
        })
    });
}

fn protocol(c: &mut Criterion) {
    let values: Vec<f64> = (0..22).map(|i| 12.5 + i as f64 * 3.7).collect();
    let line =
        serde_json::json!({"type":"reading","stream":"glove-1","seq":17,"t_ms":1234.5,"values":values}).to_string();
    c.bench_function("decode one 22-value reading line", |b| {
        b.iter(|| black_box(gestured::protocol::decode(black_box(line.as_bytes())).unwrap()))
    });
    // Framing as the server's reader does it: one read per reading line, as a collector
    // sends them (one TCP segment each).
    use gestured::protocol::framing::{Frame, LineFramer};
    let wire = format!("{line}\n");
    let mut group = c.benchmark_group("framing");
    group.throughput(criterion::Throughput::Elements(1000));
    group.bench_function("1,000 reading lines, one read each", |b| {
        let mut framer = LineFramer::new(1 << 20);
        b.iter(|| {
            let mut lines = 0;
            for _ in 0..1000 {
                framer.push(black_box(wire.as_bytes()));
                while let Some(f) = framer.next_frame() {
                    lines += usize::from(matches!(f, Frame::Line(_)));
                }
            }
            assert_eq!(lines, 1000);
        })
    });
    group.finish();
}

fn glove_records(c: &mut Criterion) {
    use gestured::glove::protocol::{encode_record, Frame, Record, RecordParser};
    let n = 10_000;
    let bytes: Vec<u8> = (0..n)
        .flat_map(|i| {
            encode_record(&Record {
                head: b'S',
                values: (0..22).map(|s| ((i + s * 7) % 254 + 1) as u8).collect(),
                timestamp: None,
                status: None,
            })
        })
        .collect();
    let mut group = c.benchmark_group("cyberglove");
    group.throughput(criterion::Throughput::Elements(n as u64));
    group.bench_function("parse 10,000 22-sensor records", |b| {
        b.iter(|| {
            let mut p = RecordParser::new(22, false, false);
            let mut records = 0;
            p.push(black_box(&bytes), |f| {
                records += usize::from(matches!(f, Frame::Record(_)))
            });
            assert_eq!(records, n);
        })
    });
    group.finish();
}

criterion_group!(
    benches,
    scoring,
    training,
    codebook,
    preprocessing,
    segmenting,
    protocol,
    glove_records
);
criterion_main!(benches);
