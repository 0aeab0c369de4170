//! The HMM against oracles: a model worked by hand, brute force over all state paths, and
//! the properties Baum-Welch must keep.

use gestured::core::hmm::{DiscreteHmm, Observations, Topology, TrainOptions};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A model from explicit A (N, N), pi and one B (N, K), through the serialised form so that
/// validation runs as it does for a file.
fn model(topology: Topology, a: &[&[f64]], pi: &[f64], b: &[&[f64]]) -> DiscreteHmm {
    let json = serde_json::json!({ "topology": topology, "a": a, "pi": pi, "b": [b] });
    serde_json::from_value(json).expect("valid model")
}

fn two_state() -> DiscreteHmm {
    // States 0 → {0, 1}, 1 → {1}; two symbols.
    model(
        Topology {
            states: 2,
            max_jump: 1,
            end_states: 0,
            pace: None,
        },
        &[&[0.6, 0.4], &[0.0, 1.0]],
        &[1.0, 0.0],
        &[&[0.9, 0.1], &[0.2, 0.8]],
    )
}

#[test]
fn forward_matches_hand_computation() {
    // O = (0, 1). Paths: 0→0: 1 · .9 · .6 · .1 = .054; 0→1: 1 · .9 · .4 · .8 = .288.
    let m = two_state();
    let o = Observations::single(vec![0, 1]);
    let expected = (0.054f64 + 0.288).ln();
    assert!((m.log_likelihood(&o) - expected).abs() < 1e-12);
    // O = (1, 1, 0): 0-0-0: .1·.6·.1·.6·.9 = .00324; 0-0-1: .1·.6·.1·.4·.2 = .00048;
    // 0-1-1: .1·.4·.8·1·.2 = .0064.
    let o = Observations::single(vec![1, 1, 0]);
    let expected = (0.00324f64 + 0.00048 + 0.0064).ln();
    assert!((m.log_likelihood(&o) - expected).abs() < 1e-12);
    // Viterbi picks 0-1-1 with probability .0064.
    let (path, lp) = m.viterbi(&o);
    assert_eq!(path, vec![0, 1, 1]);
    assert!((lp - 0.0064f64.ln()).abs() < 1e-12);
}

#[test]
fn a_pace_band_closes_the_states_it_says_it_does() {
    // Three states in a line (stay or move one on), emitting symbol 0 with .9, .5 and .2.
    // O = (0, 0, 0). Paths: 0-0-0: .9 · .5 · .9 · .5 · .9 = .18225; 0-0-1: .9 · .5 · .9 ·
    // .5 · .5 = .10125; 0-1-1: .9 · .5 · .5 · 1/2 · .5 = .05625; 0-1-2: .9 · .5 · .5 · .5 ·
    // .2 = .0225. The narrowest band (1.5 states) around the diagonal 0, 1, 2 closes state
    // 0 at the last step (centre 2) and nothing else, so 0-0-0 is gone.
    let paced = |pace| {
        model(
            Topology {
                states: 3,
                max_jump: 1,
                end_states: 0,
                pace,
            },
            &[&[0.5, 0.5, 0.0], &[0.0, 0.5, 0.5], &[0.0, 0.0, 1.0]],
            &[1.0, 0.0, 0.0],
            &[&[0.9, 0.1], &[0.5, 0.5], &[0.2, 0.8]],
        )
    };
    let o = Observations::single(vec![0, 0, 0]);
    let free = paced(None);
    assert!((free.log_likelihood(&o) - 0.36225f64.ln()).abs() < 1e-12);
    assert_eq!(free.viterbi(&o).0, vec![0, 0, 0]);
    let m = paced(Some(0.01));
    assert!((m.log_likelihood(&o) - 0.18f64.ln()).abs() < 1e-12);
    let (path, lp) = m.viterbi(&o);
    assert_eq!(path, vec![0, 0, 1]);
    assert!((lp - 0.10125f64.ln()).abs() < 1e-12);
    // A band as wide as the model closes nothing.
    assert!((paced(Some(1.0)).log_likelihood(&o) - 0.36225f64.ln()).abs() < 1e-12);
}

#[test]
fn a_pace_band_outside_its_range_is_refused() {
    for pace in [0.0, -0.5] {
        let topology = serde_json::json!({ "states": 2, "max_jump": 1, "end_states": 0, "pace": pace });
        let json = serde_json::json!({ "topology": topology, "a": [[0.5, 0.5], [0.0, 1.0]], "pi": [1.0, 0.0], "b": [[[1.0], [1.0]]] });
        let err = serde_json::from_value::<DiscreteHmm>(json).expect_err("refused");
        assert!(err.to_string().contains("pace must be a number above 0"), "{err}");
    }
}

/// Calls `visit(path, P(path, O))` for every state path.
fn for_each_path(m: &DiscreteHmm, o: &Observations, visit: impl FnMut(&[usize], f64)) {
    let every_stream: Vec<usize> = (0..o.streams()).collect();
    for_each_path_over(m, o, &every_stream, visit);
}

/// [`for_each_path`] with each step's emission probability the product over `streams`
/// (repeats counting again).
fn for_each_path_over(m: &DiscreteHmm, o: &Observations, streams: &[usize], mut visit: impl FnMut(&[usize], f64)) {
    let n = m.n();
    let t_len = o.len();
    let mut path = vec![0usize; t_len];
    loop {
        let mut p = m.pi(path[0]);
        for t in 0..t_len {
            if !open(m, t, t_len, path[t]) {
                p = 0.0;
            }
            if t > 0 {
                p *= m.a(path[t - 1], path[t]);
            }
            for &s in streams {
                p *= m.b(s, path[t], o.step(t)[s] as usize);
            }
        }
        p *= ln_end(m, path[t_len - 1]).exp();
        visit(&path, p);
        // Next path in lexicographic order.
        let mut i = t_len;
        loop {
            if i == 0 {
                return;
            }
            i -= 1;
            path[i] += 1;
            if path[i] < n {
                break;
            }
            path[i] = 0;
        }
    }
}

/// Whether the model's pace band (if any) leaves state j open at step t of `t_len`, from
/// the rule as `Topology::pace` states it: within the fraction × N states (at least 1.5) of
/// the diagonal t (N - 1) / (T - 1), the band's lower edge never above the furthest state
/// the chain can have reached (max_jump × t).
fn open(m: &DiscreteHmm, t: usize, t_len: usize, j: usize) -> bool {
    let Some(fraction) = m.topology().pace else {
        return true;
    };
    let n = m.n() as f64;
    let centre = if t_len > 1 {
        t as f64 * (n - 1.0) / (t_len - 1) as f64
    } else {
        0.0
    };
    let radius = (fraction * n).max(1.5);
    let j_ = j as f64;
    j_ <= centre + radius && (j_ >= centre - radius || j >= m.topology().max_jump * t)
}

/// Sum over every state path of P(path, O), and the best path's probability.
fn brute_force(m: &DiscreteHmm, o: &Observations) -> (f64, f64) {
    let (mut total, mut best) = (0.0, 0.0f64);
    for_each_path(m, o, |_, p| {
        total += p;
        best = best.max(p);
    });
    (total, best)
}

/// One Baum-Welch re-estimation by brute force: expected transition and emission counts
/// as sums over every state path weighted by its posterior, summed over the sequences.
/// Returns (N, N) transition counts and, per stream, (N, K) emission counts.
fn brute_force_counts(m: &DiscreteHmm, seqs: &[&Observations]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let n = m.n();
    let mut trans = vec![0.0; n * n];
    let mut emit: Vec<Vec<f64>> = m.symbols().iter().map(|&k| vec![0.0; n * k]).collect();
    for o in seqs {
        let (total, _) = brute_force(m, o);
        for_each_path(m, o, |path, p| {
            let w = p / total;
            for t in 0..path.len() {
                if t > 0 {
                    trans[path[t - 1] * n + path[t]] += w;
                }
                for (s, &sym) in o.step(t).iter().enumerate() {
                    emit[s][path[t] * m.symbols()[s] + sym as usize] += w;
                }
            }
        });
    }
    (trans, emit)
}

/// Checks that one Baum-Welch iteration without a prior turns `m` into the maximum
/// likelihood estimate from `counts` (transitions (N, N), emissions per stream (N, K)).
fn assert_one_step_gives(m: &DiscreteHmm, seqs: &[&Observations], counts: (Vec<f64>, Vec<Vec<f64>>)) {
    let (trans, emit) = counts;
    let mut trained = m.clone();
    let opts = TrainOptions {
        max_iterations: 1,
        tolerance: f64::NEG_INFINITY,
        emission_prior: 0.0,
    };
    trained.baum_welch(seqs, &opts).expect("train");
    let n = m.n();
    for i in 0..n {
        let row = &trans[i * n..(i + 1) * n];
        let sum: f64 = row.iter().sum();
        // Rows with (next to) no expected visits keep their old values by design.
        if sum > 1e-6 {
            for (j, count) in row.iter().enumerate() {
                assert!((trained.a(i, j) - count / sum).abs() < 1e-9, "a[{i}][{j}]");
            }
        }
        for (s, counts) in emit.iter().enumerate() {
            let k = m.symbols()[s];
            let row = &counts[i * k..(i + 1) * k];
            let sum: f64 = row.iter().sum();
            if sum > 1e-6 {
                for (sym, count) in row.iter().enumerate() {
                    assert!((trained.b(s, i, sym) - count / sum).abs() < 1e-9, "b{s}[{i}][{sym}]");
                }
            }
        }
    }
}

/// ln Σ exp(v), for the log-domain oracles.
fn ln_sum(v: &[f64]) -> f64 {
    let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if max == f64::NEG_INFINITY {
        max
    } else {
        max + v.iter().map(|x| (x - max).exp()).sum::<f64>().ln()
    }
}

/// ln of a sequence's end weight in state i.
fn ln_end(m: &DiscreteHmm, i: usize) -> f64 {
    let (n, e) = (m.n(), m.topology().end_states.min(m.n()));
    if e == 0 || i >= n - e {
        0.0
    } else {
        gestured::core::hmm::END_PENALTY.ln()
    }
}

/// The expected counts of [`brute_force_counts`] by forward-backward in the log domain,
/// term by term: slow, free of underflow, and sharing no code with the library.
fn log_domain_counts(m: &DiscreteHmm, seqs: &[&Observations]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let n = m.n();
    let mut trans = vec![0.0; n * n];
    let mut emit: Vec<Vec<f64>> = m.symbols().iter().map(|&k| vec![0.0; n * k]).collect();
    for o in seqs {
        let t_len = o.len();
        // A closed state emits nothing: no path passes through it.
        let ln_e = |t: usize, j: usize| -> f64 {
            if !open(m, t, t_len, j) {
                return f64::NEG_INFINITY;
            }
            (0..o.streams()).map(|s| m.b(s, j, o.step(t)[s] as usize).ln()).sum()
        };
        let ln_a = |i: usize, j: usize| m.a(i, j).ln();
        let mut alpha = vec![vec![0.0; n]; t_len];
        alpha[0] = (0..n).map(|j| m.pi(j).ln() + ln_e(0, j)).collect();
        for t in 1..t_len {
            alpha[t] = (0..n)
                .map(|j| ln_sum(&(0..n).map(|i| alpha[t - 1][i] + ln_a(i, j)).collect::<Vec<_>>()) + ln_e(t, j))
                .collect();
        }
        let mut beta = vec![vec![0.0; n]; t_len];
        beta[t_len - 1] = (0..n).map(|i| ln_end(m, i)).collect();
        for t in (0..t_len - 1).rev() {
            beta[t] = (0..n)
                .map(|i| {
                    ln_sum(
                        &(0..n)
                            .map(|j| ln_a(i, j) + ln_e(t + 1, j) + beta[t + 1][j])
                            .collect::<Vec<_>>(),
                    )
                })
                .collect();
        }
        let ln_p = ln_sum(&(0..n).map(|i| alpha[t_len - 1][i] + ln_end(m, i)).collect::<Vec<_>>());
        for t in 0..t_len {
            for i in 0..n {
                let gamma = (alpha[t][i] + beta[t][i] - ln_p).exp();
                for (s, &sym) in o.step(t).iter().enumerate() {
                    emit[s][i * m.symbols()[s] + sym as usize] += gamma;
                }
                if t + 1 < t_len {
                    for j in 0..n {
                        trans[i * n + j] += (alpha[t][i] + ln_a(i, j) + ln_e(t + 1, j) + beta[t + 1][j] - ln_p).exp();
                    }
                }
            }
        }
    }
    (trans, emit)
}

#[test]
fn baum_welch_on_long_sequences_equals_log_domain_forward_backward() {
    // Sequences long enough that the forward and backward variables must be rescaled many
    // times (each step costs a factor of about 1/12): the counts must not depend on where.
    let alphabet = [4usize, 3];
    for (seed, states, jump, end_states, pace) in [
        (1, 5, 2, 2, None),
        (2, 4, 1, 0, None),
        (3, 7, 6, 1, None),
        (4, 16, 2, 2, None),
        (5, 1, 1, 0, None),
        (6, 9, 3, 2, None),
        (7, 16, 2, 2, Some(0.2)),
        (8, 40, 2, 2, Some(0.05)),
    ] {
        let m = random_paced_model(seed, states, jump, end_states, pace, &alphabet);
        let seqs: Vec<Observations> = [300, 120, 650]
            .iter()
            .enumerate()
            .map(|(i, &len)| random_sequence(seed * 10 + i as u64, len, &alphabet))
            .collect();
        let refs: Vec<&Observations> = seqs.iter().collect();
        assert_one_step_gives(&m, &refs, log_domain_counts(&m, &refs));
    }
}

/// A model of eight streams of five symbols, state i emitting symbol i with probability
/// 0.9 in each, and a sequence that runs it backwards: `half` steps of symbol 4, then
/// `half` of symbol 0. At the turn the forward variables sit on state 4 and the backward
/// ones on state 0, and their overlap shrinks by some 1e-12 with every step of `half`.
fn run_backwards(half: usize) -> (DiscreteHmm, Observations) {
    let (n, k, streams) = (5usize, 5usize, 8usize);
    let topology = Topology {
        states: n,
        max_jump: 2,
        end_states: 0,
        pace: None,
    };
    let a: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            let allowed: Vec<usize> = (i..(i + 3).min(n)).collect();
            (0..n)
                .map(|j| {
                    if allowed.contains(&j) {
                        1.0 / allowed.len() as f64
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect();
    let row = |i: usize| -> Vec<f64> { (0..k).map(|s| if s == i { 0.9 } else { 0.025 }).collect() };
    let b: Vec<Vec<Vec<f64>>> = (0..streams).map(|_| (0..n).map(row).collect()).collect();
    let mut pi = vec![0.0; n];
    pi[0] = 1.0;
    let json = serde_json::json!({ "topology": topology, "a": a, "pi": pi, "b": b });
    let m: DiscreteHmm = serde_json::from_value(json).expect("valid model");
    let symbols: Vec<u16> = (0..2 * half)
        .flat_map(|t| vec![if t < half { 4 } else { 0 }; streams])
        .collect();
    (m, Observations::new(streams, symbols).expect("whole steps"))
}

#[test]
fn baum_welch_keeps_posteriors_where_forward_and_backward_disagree() {
    // With 23 steps each way the posteriors' normaliser is some 1e-270 even with both
    // vectors at sum 1, and below f64's range if they are left to shrink as they may
    // between rescalings.
    let (m, o) = run_backwards(23);
    assert_one_step_gives(&m, &[&o], log_domain_counts(&m, &[&o]));
}

#[test]
fn baum_welch_stays_finite_where_the_posteriors_leave_f64s_range() {
    // With 30 steps each way the normaliser at the turn is below f64's normal range even
    // at sum 1: those steps cannot be weighed, but they must not turn the model into NaN.
    let (mut m, o) = run_backwards(30);
    let opts = TrainOptions {
        max_iterations: 3,
        tolerance: f64::NEG_INFINITY,
        emission_prior: 0.01,
    };
    m.baum_welch(&[&o], &opts).expect("train");
    for i in 0..m.n() {
        assert!(m.pi(i).is_finite());
        for j in 0..m.n() {
            assert!(m.a(i, j).is_finite(), "a[{i}][{j}] = {}", m.a(i, j));
        }
        for s in 0..o.streams() {
            for sym in 0..m.symbols()[s] {
                assert!(m.b(s, i, sym).is_finite(), "b{s}[{i}][{sym}] = {}", m.b(s, i, sym));
            }
        }
    }
    m.check().expect("still a valid model");
    assert!(!m.log_likelihood(&o).is_nan());
}

fn random_model(seed: u64, states: usize, jump: usize, end_states: usize, alphabet: &[usize]) -> DiscreteHmm {
    random_paced_model(seed, states, jump, end_states, None, alphabet)
}

fn random_paced_model(
    seed: u64,
    states: usize,
    jump: usize,
    end_states: usize,
    pace: Option<f64>,
    alphabet: &[usize],
) -> DiscreteHmm {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let topology = Topology {
        states,
        max_jump: jump,
        end_states,
        pace,
    };
    DiscreteHmm::random(topology, alphabet, &mut rng).expect("model")
}

fn random_sequence(seed: u64, len: usize, alphabet: &[usize]) -> Observations {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let symbols = (0..len)
        .flat_map(|_| alphabet.iter().map(|&k| rng.gen_range(0..k as u16)).collect::<Vec<_>>())
        .collect();
    Observations::new(alphabet.len(), symbols).expect("whole steps")
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn forward_and_viterbi_equal_brute_force(
        seed in any::<u64>(),
        states in 1usize..=5,
        jump in 1usize..=2,
        end_states in 0usize..=2,
        len in 1usize..=6,
        two_streams in any::<bool>(),
        pace in prop::option::of(0.05f64..0.7),
        start_anywhere in any::<bool>(),
    ) {
        let alphabet: Vec<usize> = if two_streams { vec![3, 2] } else { vec![4] };
        let mut m = random_paced_model(seed, states, jump, end_states, pace, &alphabet);
        if start_anywhere {
            // A model file may start in any state, and the band then closes some starts.
            let mut json = serde_json::to_value(&m).unwrap();
            json["pi"] = serde_json::json!(vec![1.0 / states as f64; states]);
            m = serde_json::from_value(json).expect("valid model");
        }
        let o = random_sequence(seed, len, &alphabet);
        let (total, best) = brute_force(&m, &o);
        let ll = m.log_likelihood(&o);
        prop_assert!((ll - total.ln()).abs() < 1e-9, "forward {} vs brute force {}", ll, total.ln());
        let (path, lp) = m.viterbi(&o);
        prop_assert!((lp - best.ln()).abs() < 1e-9);
        prop_assert_eq!(path.len(), len);
    }

    #[test]
    fn one_baum_welch_step_equals_brute_force_expected_counts(
        seed in any::<u64>(),
        states in 2usize..=6,
        // Bands of width 2-4 (unrolled) and wider ones (a width known at run time).
        jump in 1usize..=5,
        end_states in 0usize..=2,
        two_streams in any::<bool>(),
        pace in prop::option::of(0.05f64..0.7),
        // Up to 10 sequences of 1-5 steps: the E-step takes them side by side in batches
        // of 1, 4 and 8, whose sequences end at different steps.
        lens in prop::collection::vec(1usize..=5, 1..=10),
    ) {
        let alphabet: Vec<usize> = if two_streams { vec![3, 2] } else { vec![4] };
        let m = random_paced_model(seed, states, jump, end_states, pace, &alphabet);
        let seqs: Vec<Observations> = lens.iter().enumerate().map(|(i, &len)| random_sequence(seed.wrapping_add(i as u64), len, &alphabet)).collect();
        let refs: Vec<&Observations> = seqs.iter().collect();
        assert_one_step_gives(&m, &refs, brute_force_counts(&m, &refs));
    }

    #[test]
    fn baum_welch_never_lowers_likelihood_and_keeps_zeros(
        seed in any::<u64>(),
        states in 2usize..=6,
        n_seqs in 1usize..=4,
        pace in prop::option::of(0.05f64..0.7),
    ) {
        let alphabet = [5usize];
        let mut m = random_paced_model(seed, states, 2, 0, pace, &alphabet);
        let seqs: Vec<Observations> = (0..n_seqs).map(|i| random_sequence(seed.wrapping_add(i as u64), 4 + i * 3, &alphabet)).collect();
        let refs: Vec<&Observations> = seqs.iter().collect();
        let opts = TrainOptions { max_iterations: 1, tolerance: 0.0, emission_prior: 0.0 };
        let mut previous = m.total_log_likelihood(&refs);
        for _ in 0..15 {
            m.baum_welch(&refs, &opts).expect("train");
            let now = m.total_log_likelihood(&refs);
            prop_assert!(now >= previous - 1e-9, "likelihood fell from {} to {}", previous, now);
            previous = now;
        }
        m.check().expect("still a valid Bakis model");
        for i in 0..m.n() {
            for j in 0..m.n() {
                if j < i || j > i + 2 {
                    prop_assert_eq!(m.a(i, j), 0.0);
                }
            }
        }
        // Every start in state 0: the others stay zero, and state 0's is 1 but for the
        // rounding of the normalisation (a sum of posteriors times its reciprocal).
        prop_assert!((m.pi(0) - 1.0).abs() <= 2.0 * f64::EPSILON, "pi(0) = {}", m.pi(0));
        for j in 1..m.n() {
            prop_assert_eq!(m.pi(j), 0.0);
        }
    }

    #[test]
    fn serde_round_trip(seed in any::<u64>(), states in 1usize..=8, pace in prop::option::of(0.05f64..1.0)) {
        let m = random_paced_model(seed, states, 2, 1, pace, &[7, 3]);
        let json = serde_json::to_string(&m).unwrap();
        let back: DiscreteHmm = serde_json::from_str(&json).unwrap();
        prop_assert_eq!(back, m);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// However narrow the band and however many states for how few steps, every sequence
    /// keeps a path, so what the free model gives a finite likelihood the paced one does
    /// too, and training on it stays finite.
    #[test]
    fn a_pace_band_never_leaves_a_sequence_without_a_path(
        seed in any::<u64>(),
        states in 1usize..=40,
        jump in 1usize..=3,
        len in 1usize..=30,
        pace in 0.001f64..1.0,
    ) {
        let alphabet = [6usize];
        let m = random_paced_model(seed, states, jump, 2, Some(pace), &alphabet);
        let o = random_sequence(seed, len, &alphabet);
        let ll = m.log_likelihood(&o);
        prop_assert!(ll.is_finite(), "{} states, {} steps: {}", states, len, ll);
        prop_assert!(ll <= random_model(seed, states, jump, 2, &alphabet).log_likelihood(&o) + 1e-9);
        prop_assert!(m.viterbi(&o).1.is_finite());
        let mut trained = m.clone();
        let r = trained.baum_welch(&[&o], &TrainOptions::default()).expect("train");
        prop_assert!(r.log_likelihood.is_finite() && trained.log_likelihood(&o).is_finite());
    }
}

#[test]
fn no_underflow_on_long_sequences() {
    let alphabet = [64usize];
    let m = random_model(7, 5, 2, 2, &alphabet);
    let o = random_sequence(7, 1000, &alphabet);
    let ll = m.log_likelihood(&o);
    assert!(ll.is_finite() && ll < -1000.0, "ll = {ll}");
    let (_, lp) = m.viterbi(&o);
    assert!(lp.is_finite() && lp <= ll);
    // Baum-Welch on it stays finite too.
    let mut m2 = m.clone();
    let r = m2.baum_welch(&[&o], &TrainOptions::default()).unwrap();
    assert!(r.log_likelihood.is_finite() && r.log_likelihood > ll);
}

#[test]
fn the_forward_pass_equals_the_log_domain_at_every_size() {
    // Models of one stream are scored by the forward recursion with the states across
    // vector registers where the CPU has them, others a state at a time: every count of
    // registers (1 to 8 of AVX2's four states, and past them the state-at-a-time pass),
    // band widths of 2 to 5, one stream or three, with and without a pace band and streams
    // counted again, over sequences long enough to be rescaled dozens of times.
    for states in [1, 2, 3, 4, 5, 7, 8, 9, 12, 16, 17, 24, 31, 32, 33, 40] {
        for jump in 1..=4 {
            for (alphabet, pace, extra) in [
                (&[16][..], None, &[][..]),
                (&[16], Some(0.3), &[]),
                (&[5, 3, 4], None, &[]),
                (&[5, 3, 4], Some(0.3), &[2, 0, 2]),
            ] {
                let seed = (states * 10 + jump) as u64;
                let m = random_paced_model(seed, states, jump, 2, pace, alphabet);
                let o = random_sequence(seed, 400, alphabet);
                let streams: Vec<usize> = (0..alphabet.len()).chain(extra.iter().copied()).collect();
                let want = log_forward_over(&m, &o, &streams);
                let got = m.log_likelihood_weighted(&o, extra);
                assert!(
                    got.is_finite() && (got - want).abs() < 1e-9 * want.abs(),
                    "{states} states, jump {jump}, alphabet {alphabet:?}, pace {pace:?}, extra {extra:?}: {got} against {want}"
                );
            }
        }
    }
}

#[test]
fn a_sequence_the_model_cannot_emit_has_no_likelihood() {
    // Symbol 3 has probability zero in every state: wherever it comes, the forward
    // variables vanish and the likelihood is zero, its logarithm -inf.
    for states in [1, 5, 9] {
        let mut v = serde_json::to_value(random_model(3, states, 2, 0, &[4])).unwrap();
        for row in v["b"][0].as_array_mut().unwrap() {
            let mut p: Vec<f64> = serde_json::from_value(row.clone()).unwrap();
            p[3] = 0.0;
            let sum: f64 = p.iter().sum();
            *row = serde_json::json!(p.iter().map(|x| x / sum).collect::<Vec<_>>());
        }
        let m: DiscreteHmm = serde_json::from_value(v).unwrap();
        for at in [0, 1, 7] {
            let mut symbols = vec![0u16, 1, 2, 0, 1, 2, 0, 1];
            symbols[at] = 3;
            let o = Observations::single(symbols.clone());
            assert_eq!(
                m.log_likelihood(&o),
                f64::NEG_INFINITY,
                "{states} states, symbol 3 at {at}"
            );
            symbols[at] = 2;
            assert!(m.log_likelihood(&Observations::single(symbols)).is_finite());
        }
    }
}

#[test]
fn no_underflow_within_one_step_of_many_streams() {
    // 120 streams of 1,000 symbols under uniform emissions: one step's emission product is
    // 1e-360, below f64's range, yet every algorithm must give the exact likelihood
    // T * S * ln(1/1000) whatever path it takes (all paths emit alike).
    let alphabet = vec![1000usize; 120];
    let topology = Topology {
        states: 4,
        max_jump: 2,
        end_states: 0,
        pace: None,
    };
    let m = DiscreteHmm::uniform(topology, &alphabet).unwrap();
    let o = random_sequence(3, 30, &alphabet);
    let exact = 30.0 * 120.0 * (1.0f64 / 1000.0).ln();
    let ll = m.log_likelihood(&o);
    assert!((ll - exact).abs() < 1e-6 * exact.abs(), "ll = {ll}, exact {exact}");
    let (_, lp) = m.viterbi(&o);
    assert!(lp.is_finite() && lp <= ll + 1e-6, "viterbi {lp}");
    let mut m2 = m.clone();
    let r = m2.baum_welch(&[&o], &TrainOptions::default()).unwrap();
    assert!(r.log_likelihood.is_finite() && r.log_likelihood >= ll - 1e-6);
    assert!(m2.log_likelihood(&o).is_finite());
}

#[test]
fn one_example_with_prior_gives_finite_likelihood_to_unseen_symbols() {
    let topology = Topology {
        states: 3,
        max_jump: 2,
        end_states: 0,
        pace: None,
    };
    let train = Observations::single(vec![0, 0, 1, 1, 2, 2]);
    let unseen = Observations::single(vec![5, 6, 7]);
    let with_prior = TrainOptions {
        emission_prior: 0.01,
        ..TrainOptions::default()
    };
    let mut m = DiscreteHmm::from_segmentation(topology, &[8], &[&train], 0.01).unwrap();
    m.baum_welch(&[&train], &with_prior).unwrap();
    assert!(m.log_likelihood(&unseen).is_finite());
    assert!(m.log_likelihood(&train) > m.log_likelihood(&unseen));

    let ml = TrainOptions {
        emission_prior: 0.0,
        max_iterations: 50,
        ..TrainOptions::default()
    };
    let mut m = DiscreteHmm::from_segmentation(topology, &[8], &[&train], 0.0).unwrap();
    m.baum_welch(&[&train], &ml).unwrap();
    // Pure maximum likelihood drives unseen symbols towards zero.
    assert!(m.log_likelihood(&unseen) < -30.0);
}

#[test]
fn corrupt_models_are_rejected() {
    let good = serde_json::to_value(two_state()).unwrap();
    let cases: Vec<(&str, serde_json::Value)> = vec![
        ("row of A does not sum to 1", {
            let mut v = good.clone();
            v["a"][0][0] = 0.9.into();
            v
        }),
        ("A breaks the topology", {
            let mut v = good.clone();
            v["a"][1] = serde_json::json!([0.5, 0.5]);
            v
        }),
        ("B has the wrong shape", {
            let mut v = good.clone();
            v["b"][0][1] = serde_json::json!([1.0]);
            v
        }),
        ("negative probability", {
            let mut v = good.clone();
            v["b"][0][0] = serde_json::json!([1.5, -0.5]);
            v
        }),
        ("too many states", {
            let mut v = good.clone();
            v["topology"]["states"] = 1000.into();
            v
        }),
        ("pi does not sum to 1", {
            let mut v = good.clone();
            v["pi"] = serde_json::json!([0.5, 0.0]);
            v
        }),
    ];
    for (what, v) in cases {
        assert!(serde_json::from_value::<DiscreteHmm>(v).is_err(), "accepted: {what}");
    }
}

#[test]
fn observations_outside_the_alphabet_are_reported() {
    let m = two_state();
    let err = m.check_observation(&Observations::single(vec![0, 2])).unwrap_err();
    assert!(err.to_string().contains("outside"), "{err}");
    assert!(m.check_observation(&Observations::new(2, vec![0, 1]).unwrap()).is_err());
}

#[test]
fn random_starts_are_valid_models_of_their_topology_and_differ() {
    // Batch training's restarts draw from one seeded generator (GRT's all began from the
    // same point): each draw must be a model of the topology, and no two alike.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let t = Topology::PAPER;
    let draws: Vec<DiscreteHmm> = (0..4)
        .map(|_| DiscreteHmm::random(t, &[16, 5], &mut rng).unwrap())
        .collect();
    for (d, m) in draws.iter().enumerate() {
        m.check().unwrap_or_else(|e| panic!("draw {d}: {e}"));
        let n = m.n();
        assert_eq!(m.pi(0), 1.0, "starts in state 0");
        for i in 0..n {
            let row: f64 = (0..n).map(|j| m.a(i, j)).sum();
            assert!((row - 1.0).abs() < 1e-12, "draw {d}: row {i} of A sums to {row}");
            for j in 0..n {
                assert_eq!(m.a(i, j) > 0.0, t.allows(i, j), "draw {d}: a({i},{j}) = {}", m.a(i, j));
            }
            for (stream, &k) in m.symbols().iter().enumerate() {
                let b: Vec<f64> = (0..k).map(|o| m.b(stream, i, o)).collect();
                assert!(b.iter().all(|&p| p > 0.0), "draw {d}: a zero emission in state {i}");
                assert!((b.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            }
        }
    }
    for i in 0..draws.len() {
        for j in i + 1..draws.len() {
            assert_ne!(draws[i], draws[j], "draws {i} and {j} alike");
        }
    }
}

#[test]
fn a_weighted_likelihood_is_the_brute_force_sum_with_streams_counted_again() {
    let alphabet = [3usize, 4, 2];
    // Jumps of 1-2 run the band's forward pass, 5 the dense one.
    // A pace band of 0.1 (1.5 states either side) closes some states at most steps.
    for (seed, states, jump, pace) in [(1, 4, 1, None), (2, 4, 2, None), (3, 5, 5, None), (5, 5, 2, Some(0.1))] {
        let m = random_paced_model(seed, states, jump, 1, pace, &alphabet);
        let o = random_sequence(seed, 5, &alphabet);
        for extra in [vec![1], vec![2, 2, 0], vec![0, 1, 2]] {
            let streams: Vec<usize> = [0, 1, 2].iter().chain(&extra).copied().collect();
            let mut total = 0.0;
            for_each_path_over(&m, &o, &streams, |_, p| total += p);
            let got = m.log_likelihood_weighted(&o, &extra);
            assert!(
                (got - total.ln()).abs() < 1e-9,
                "seed {seed}, {extra:?}: {got} against {}",
                total.ln()
            );
        }
        assert_eq!(
            m.log_likelihood_weighted(&o, &[]),
            m.log_likelihood(&o),
            "no weights: the likelihood"
        );
    }
    // Many repeats of small probabilities: products that need the underflow checks (200^-120
    // is 1e-276), of rows near uniform, so that no state's product falls out of f64's range
    // beside another's and the checked products are exact.
    for pace in [None, Some(0.1)] {
        weighted_checked_products_equal_the_log_domain(pace);
    }
}

fn weighted_checked_products_equal_the_log_domain(pace: Option<f64>) {
    let mut v = serde_json::to_value(random_paced_model(4, 6, 2, 1, pace, &[200, 200])).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for table in v["b"].as_array_mut().unwrap() {
        for row in table.as_array_mut().unwrap() {
            let p: Vec<f64> = (0..200).map(|_| rng.gen_range(1.0..1.5)).collect();
            let sum: f64 = p.iter().sum();
            *row = serde_json::json!(p.iter().map(|x| x / sum).collect::<Vec<_>>());
        }
    }
    let m: DiscreteHmm = serde_json::from_value(v).unwrap();
    let o = random_sequence(4, 300, &[200, 200]);
    let streams: Vec<usize> = std::iter::repeat_n([0, 1], 60).flatten().collect();
    let want = log_forward_over(&m, &o, &streams);
    let got = m.log_likelihood_weighted(&o, &streams[2..]);
    assert!(
        got.is_finite() && (got - want).abs() < 1e-9 * want.abs(),
        "{got} against {want}"
    );
}

/// The forward algorithm in the log domain, term by term, with each step's emission the
/// product over `streams`: slow, and free of underflow.
fn log_forward_over(m: &DiscreteHmm, o: &Observations, streams: &[usize]) -> f64 {
    let n = m.n();
    let ln_e = |t: usize, j: usize| -> f64 {
        if !open(m, t, o.len(), j) {
            return f64::NEG_INFINITY;
        }
        streams.iter().map(|&s| m.b(s, j, o.step(t)[s] as usize).ln()).sum()
    };
    let mut alpha: Vec<f64> = (0..n).map(|j| m.pi(j).ln() + ln_e(0, j)).collect();
    for t in 1..o.len() {
        alpha = (0..n)
            .map(|j| ln_sum(&(0..n).map(|i| alpha[i] + m.a(i, j).ln()).collect::<Vec<_>>()) + ln_e(t, j))
            .collect();
    }
    ln_sum(&(0..n).map(|i| alpha[i] + ln_end(m, i)).collect::<Vec<_>>())
}

#[test]
fn a_marginal_sums_out_the_dropped_streams() {
    // Three streams, the middle one uniform over 5 symbols: summing it out of every path
    // divides each path's probability by 5^T, so the full likelihood is the marginal's
    // plus T ln(1/5), whatever the other streams and the path.
    let alphabet = [6usize, 5, 4];
    let mut v = serde_json::to_value(random_model(11, 6, 2, 2, &alphabet)).unwrap();
    for row in v["b"][1].as_array_mut().unwrap() {
        *row = serde_json::json!([0.2, 0.2, 0.2, 0.2, 0.2]);
    }
    let m: DiscreteHmm = serde_json::from_value(v.clone()).unwrap();
    let o = random_sequence(11, 40, &alphabet);
    let marginal = m.marginal(&[0, 2]);
    let kept = o.select(&[0, 2]);
    assert_eq!(kept.streams(), 2);
    assert_eq!(kept.step(7), [o.step(7)[0], o.step(7)[2]]);
    let expected = m.log_likelihood(&o) - 40.0 * (0.2f64).ln();
    assert!((marginal.log_likelihood(&kept) - expected).abs() < 1e-9);
    // And it is exactly the model with those emission matrices only.
    v["b"] = serde_json::json!([v["b"][0].clone(), v["b"][2].clone()]);
    assert_eq!(marginal, serde_json::from_value::<DiscreteHmm>(v).unwrap());
}

#[test]
fn smoothing_blends_each_row_with_its_image_under_the_kernel() {
    // The definition, row by row: row_j ← normalised((1 - w) row_j + w row_j · K).
    let alphabet = [6usize, 4];
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let m = random_model(21, 7, 2, 1, &alphabet);
    let kernels: Vec<Vec<f64>> = alphabet
        .iter()
        .map(|&k| {
            let mut kernel: Vec<f64> = (0..k * k).map(|_| rng.gen_range(0.0..1.0)).collect();
            for row in kernel.chunks_exact_mut(k) {
                let sum: f64 = row.iter().sum();
                row.iter_mut().for_each(|x| *x /= sum);
            }
            kernel
        })
        .collect();
    let weight = 0.35;
    let mut smoothed = m.clone();
    smoothed.smooth_emissions(&kernels, weight);
    for (s, (&k, kernel)) in alphabet.iter().zip(&kernels).enumerate() {
        for j in 0..m.n() {
            let row = m.emission_row(s, j);
            let mut want: Vec<f64> = (0..k)
                .map(|to| {
                    (1.0 - weight) * row[to]
                        + weight * (0..k).map(|from| row[from] * kernel[from * k + to]).sum::<f64>()
                })
                .collect();
            let sum: f64 = want.iter().sum();
            want.iter_mut().for_each(|x| *x /= sum);
            for (to, w) in want.iter().enumerate() {
                let got = smoothed.b(s, j, to);
                assert!((got - w).abs() < 1e-14, "b{s}[{j}][{to}]: {got} against {w}");
            }
        }
    }
    smoothed.check().expect("rows still sum to one");
    // The other parameters are untouched.
    for i in 0..m.n() {
        assert_eq!(smoothed.pi(i), m.pi(i));
        for j in 0..m.n() {
            assert_eq!(smoothed.a(i, j), m.a(i, j));
        }
    }
}
