//! LBG and the quantiser against brute force and LBG's own guarantees.

use gestured::core::vq::{train_lbg, Codebook, LbgOptions, Scaler};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn clustered(seed: u64, n: usize, dim: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let centres: Vec<Vec<f64>> = (0..5)
        .map(|_| (0..dim).map(|_| rng.gen_range(-10.0..10.0)).collect())
        .collect();
    (0..n)
        .flat_map(|i| {
            let c = &centres[i % centres.len()];
            c.iter().map(|x| x + rng.gen_range(-1.0..1.0)).collect::<Vec<_>>()
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn lbg_distortion_never_increases(seed in any::<u64>(), size in 1usize..40, dim in 1usize..6) {
        let data = clustered(seed, 400, dim);
        let opts = LbgOptions { size, ..LbgOptions::default() };
        let (cb, stages) = train_lbg(&data, dim, &opts, |_| {}).unwrap();
        prop_assert_eq!(cb.len(), size);
        for w in stages.windows(2) {
            prop_assert!(w[1].distortion <= w[0].distortion + 1e-9, "{:?}", stages);
        }
        // The reported distortion is the real mean squared quantisation error.
        let real: f64 = data.chunks(dim).map(|v| cb.quantize(v).1).sum::<f64>() / 400.0;
        prop_assert!((real - stages.last().unwrap().distortion).abs() < 1e-9);
    }

    #[test]
    fn quantize_is_the_brute_force_nearest(seed in any::<u64>(), size in 1usize..40, dim in 1usize..30) {
        // Random codebooks of every size: the search takes codewords eight at a time, the
        // last block padded. The last codeword repeats the first, and the first is among
        // the vectors: equal distances in different blocks.
        let mut words = clustered(seed, size, dim);
        words.extend_from_within(..dim);
        let cb = Codebook::new(dim, words.clone()).unwrap();
        let mut vectors = clustered(seed ^ 1, 50, dim);
        vectors.extend_from_slice(&words[..dim]);
        for v in vectors.chunks(dim) {
            let (k, d) = cb.quantize(v);
            let dist: Vec<f64> = (0..cb.len())
                .map(|i| cb.word(i).iter().zip(v).map(|(a, b)| (a - b) * (a - b)).sum::<f64>())
                .collect();
            let best = dist.iter().copied().fold(f64::INFINITY, f64::min);
            let first = dist.iter().position(|&x| x == best).unwrap();
            prop_assert_eq!(d, best);
            prop_assert_eq!(k as usize, first, "the first of equally near codewords");
        }
    }
}

#[test]
fn more_codewords_than_distinct_points_is_handled() {
    // Three distinct points, eight codewords: empty cells must not produce NaN.
    let data = [0.0, 0.0, 1.0, 1.0, 5.0, 5.0, 0.0, 0.0, 1.0, 1.0];
    let (cb, stages) = train_lbg(
        &data,
        2,
        &LbgOptions {
            size: 8,
            ..LbgOptions::default()
        },
        |_| {},
    )
    .unwrap();
    assert_eq!(cb.len(), 8);
    assert_eq!(stages.last().unwrap().distortion, 0.0);
}

#[test]
fn bad_inputs_are_errors() {
    assert!(train_lbg(&[], 2, &LbgOptions::default(), |_| {}).is_err());
    assert!(train_lbg(&[1.0, 2.0, 3.0], 2, &LbgOptions::default(), |_| {}).is_err());
    assert!(train_lbg(&[1.0, f64::NAN], 2, &LbgOptions::default(), |_| {}).is_err());
    assert!(Codebook::new(2, vec![1.0, 2.0, 3.0]).is_err());
    assert!(Scaler::fit(&[], 3).is_err());
}

#[test]
fn codebook_serde_round_trip() {
    let data = clustered(1, 100, 4);
    let (cb, _) = train_lbg(
        &data,
        4,
        &LbgOptions {
            size: 8,
            ..LbgOptions::default()
        },
        |_| {},
    )
    .unwrap();
    let back: Codebook = serde_json::from_str(&serde_json::to_string(&cb).unwrap()).unwrap();
    assert_eq!(back, cb);
    let bad = r#"{"dim":2,"words":[[1.0,2.0],[3.0]]}"#;
    assert!(serde_json::from_str::<Codebook>(bad).is_err());
}
