//! The E-step of one stream's sequences two at a time for models of few states, as
//! `few_states` takes four, each state's variable a register of its own: lanes 0 and 1
//! run the two sequences' forward recursions while lanes 2 and 3 run their backward
//! ones, in the same instructions, so that two sequences fill the four lanes.
//!
//! Both recursions step as x_s = e_s ⊙ (C x_{s-1}): forward, x_s = alpha_t at t = s;
//! backward, x_s = e_t ⊙ beta_t at t = T - 1 - s, where T is the longer length (the
//! shorter sequence's backward lane starts late, so that each step's backward lanes are
//! at the same t). C holds the band's entries below the diagonal in the forward lanes
//! and those above it in the backward lanes, zero elsewhere: 2 jump + 1 multiply-adds a
//! state where one direction has jump + 1. Each lane is rescaled on its own (only the
//! forward lanes' factors make the likelihood): the posteriors are normalised at every
//! step, and beta_t (kept before its step's rescaling) shares its scale with
//! e_{t+1} ⊙ beta_{t+1}, which is all the transitions' terms need.
//!
//! The posteriors and counts come in a second pass, which has no recursion: its lanes
//! are the two sequences at step t and at step t + ⌈T / 2⌉, so it takes half the steps.
//! Each lane's arithmetic is `few_states`' but for the order of some sums and where the
//! backward variables are rescaled: the last bits can differ.
//!
//! Two sequences a register take fewer instructions than two one at a time with their
//! states across registers. A single sequence leaves half the lanes empty and is dearer
//! so than one at a time (see `super::Accumulator::add_all`; the history of
//! docs/BENCHMARKS.md has the counts).

use super::columns::Kernel;
use super::few_states::{
    self, add_posteriors, begin_lanes, divide_lanes, dot, each, emissions, end_weight, inverse_norm, rebalance,
    store_row, to_rescale, Counts, Mask, Row, States, L,
};
use super::NORM_BELOW;
use crate::core::hmm::register::{Avx2, Register};
use crate::core::hmm::train::Accumulator;
use crate::core::hmm::{DiscreteHmm, Observations, Symbol};

/// Sequences a batch takes: one per half of a register.
const PAIR: usize = 2;

/// Adds the expected counts of every sequence to `acc` (as [`Accumulator::add_all`]
/// does), two at a time in the order given; returns the sum of their log-likelihoods.
///
/// # Panics
/// If `few_states` cannot [`take`](few_states::takes) `m`'s E-step.
pub(in crate::core::hmm) fn add_all<'s>(
    acc: &mut Accumulator<'s>,
    m: &DiscreteHmm,
    sequences: &[&'s Observations],
) -> f64 {
    assert!(few_states::takes(m), "the E-step of few states cannot take this model");
    // SAFETY: `takes` checked the CPU; N and W are the model's.
    unsafe { few_states::for_model!(m.n(), acc.w, add_all_avx2(acc, m, sequences)) }
}

/// The model's constants in the lanes of both directions.
struct Band<const N: usize, const W: usize> {
    /// (N, W) entry (j, k) multiplies x_{s-1}(j - jump + k): the incoming band's entry in
    /// the forward lanes; in the backward lanes a_jj at k = jump, else zero.
    down: [[Avx2; W]; N],
    /// (N, W) entry (j, d), d ≥ 1, multiplies x_{s-1}(j + d): a_{j,j+d} in the backward
    /// lanes, zero in the forward ones.
    up: [[Avx2; W]; N],
    /// Where each lane's recursion starts: π forward, the end weights (sum 1) backward.
    first: [Avx2; N],
}

/// A register of the forward lanes' value `forward` and the backward lanes' `backward`.
#[inline(always)]
fn split(forward: f64, backward: f64) -> Avx2 {
    Avx2::load(&[forward, forward, backward, backward])
}

/// The mask of the lanes whose bit is set in `bits`.
#[inline(always)]
fn lanes(bits: [bool; L]) -> Mask {
    Avx2::load(&bits.map(f64::from)).nonzero()
}

#[target_feature(enable = "avx2,fma")]
unsafe fn add_all_avx2<'s, const N: usize, const W: usize>(
    acc: &mut Accumulator<'s>,
    m: &DiscreteHmm,
    sequences: &[&'s Observations],
) -> f64 {
    debug_assert!(acc.n == N && acc.w == W);
    let jump = W - 1;
    let out = |j: usize, d: usize| if j + d < N { acc.out[j * W + d] } else { 0.0 };
    let end_scale = end_weight(m);
    let band = Band::<N, W> {
        down: each(|j| each(|k| split(m.band[j * W + k], if k == jump { out(j, 0) } else { 0.0 }))),
        up: each(|j| each(|d| split(0.0, if d > 0 { out(j, d) } else { 0.0 }))),
        first: each(|j| split(m.pi[j], m.end[j] / end_scale)),
    };
    let mut counts = Counts::<N, W>::new();
    for pair in sequences.chunks(PAIR) {
        if pair.len() == PAIR && pair[0].len() == pair[1].len() {
            add_pair::<N, W, true>(acc, m, pair, &band, &mut counts);
        } else {
            add_pair::<N, W, false>(acc, m, pair, &band, &mut counts);
        }
    }
    counts.finish(acc)
}

/// Of the first T + 1 rows, the `half` up to row T and the `half` up to row T - half:
/// rows T - t and T - half - t are entry half - 1 - t of each.
#[inline(always)]
fn from_the_end<const N: usize>(rows: &[Row<N>], t_len: usize, half: usize) -> (&[Row<N>], &[Row<N>]) {
    (
        &rows[t_len + 1 - half..=t_len],
        &rows[t_len + 1 - 2 * half..=t_len - half],
    )
}

/// Lanes `lane` and `lane + 1` of each state's entry in `low`, then in `high`.
#[inline(always)]
fn halves<const N: usize>(low: &Row<N>, high: &Row<N>, lane: usize) -> States<N> {
    fn two(lanes: &[f64; L], lane: usize) -> &[f64; 2] {
        lanes[lane..lane + 2].try_into().expect("two lanes")
    }
    let mut x = [Avx2::zero(); N];
    for (j, x) in x.iter_mut().enumerate() {
        *x = Avx2::halves(two(&low[j], lane), two(&high[j], lane));
    }
    x
}

/// The first `count` rows of `buffer`, grown to hold them.
#[inline(always)]
fn rows<const N: usize>(buffer: &mut Vec<f64>, count: usize) -> &mut [Row<N>] {
    let len = count * N * L;
    if buffer.len() < len {
        buffer.resize(len, 0.0);
    }
    buffer[..len].as_chunks_mut::<L>().0.as_chunks_mut::<N>().0
}

/// One or two sequences; `SAME`, two of the same length (as all of BasicMotions' are).
/// Then every lane is in its sequence at every step of the recursions, which need not
/// mask their emissions nor look for lanes starting, and that is measurably faster
/// though it runs about as many instructions.
#[inline(always)]
fn add_pair<'s, const N: usize, const W: usize, const SAME: bool>(
    acc: &mut Accumulator<'s>,
    m: &DiscreteHmm,
    pair: &[&'s Observations],
    band: &Band<N, W>,
    counts: &mut Counts<N, W>,
) {
    let jump = W - 1;
    let lens: [usize; PAIR] = each(|l| pair.get(l).map_or(0, |o| o.len()));
    let t_len = lens.iter().copied().max().unwrap_or(0);
    if t_len == 0 {
        return;
    }
    // The second pass's upper lanes start here.
    let half = t_len.div_ceil(2);
    let (zero, one) = (Avx2::zero(), Avx2::splat(1.0));
    // Each lane's sequence's length.
    let lens_v = Avx2::load(&[lens[0], lens[1], lens[0], lens[1]].map(|len| len as f64));
    let forward = lanes([true, true, false, false]);

    // `alpha` holds x_s in row s + 2 of T + 3, the first two and the last zeros (read as
    // the backward lanes' steps past the end and the upper lanes' step past T - 1 when T
    // is odd); `e` C x_{s-1} in row s + 1 of T + 1, the first zeros: the backward lanes'
    // beta_t before its step's rescaling. Every entry a pass reads is written first.
    let buffers = &mut acc.lanes;
    let x_rows = rows::<N>(&mut buffers.alpha, t_len + 3);
    let beta_rows = rows::<N>(&mut buffers.e, t_len + 1);
    let none = [[0.0; L]; N];
    (x_rows[0], x_rows[1], x_rows[t_len + 2], beta_rows[0]) = (none, none, none, none);
    // (T, L) each lane's column of each step of the recursions, then (half, L) of each
    // step of the second pass. A lane with no step there reads and adds to symbol 0's
    // column: its emissions are masked to zero, and it adds zeros.
    let (first, stride) = (m.b.column_start(0, 0), m.b.stride());
    let columns = buffers.batches.next(Kernel::Pairs, pair, |columns| {
        columns.resize((t_len + half) * L, first);
        let column = |s: &Symbol| first + *s as usize * stride;
        for (l, o) in pair.iter().enumerate() {
            let symbols = o.as_slice();
            let (forward, rest) = columns.split_at_mut(t_len * L);
            for (at, s) in forward[l..].iter_mut().step_by(L).zip(symbols) {
                *at = column(s);
            }
            let backward = &mut forward[(t_len - symbols.len()) * L + 2 + l..];
            for (at, s) in backward.iter_mut().step_by(L).zip(symbols.iter().rev()) {
                *at = column(s);
            }
            let (low, high) = symbols.split_at(half.min(symbols.len()));
            for (at, s) in rest[l..].iter_mut().step_by(L).zip(low) {
                *at = column(s);
            }
            for (at, s) in rest[2 + l..].iter_mut().step_by(L).zip(high) {
                *at = column(s);
            }
        }
    });
    let (steps, second) = columns.as_chunks::<L>().0[..t_len + half].split_at(t_len);
    let table = m.b.table();
    debug_assert!(steps
        .iter()
        .chain(second)
        .flatten()
        .all(|&at| at + stride <= table.len()));

    // Both recursions. Lane l's t at step s: s forward, T - 1 - s backward.
    let mut t_v = Avx2::load(&[0.0, 0.0, (t_len - 1) as f64, (t_len - 1) as f64]);
    let t_step = split(1.0, -1.0);
    let mut alive = lens_v.above(zero);
    let (mut before, every) = (lanes([false; L]), lanes([true; L]));
    let mut x = [zero; N];
    for (s, at) in steps.iter().enumerate() {
        let here = if SAME { every } else { t_v.below(lens_v) };
        // SAFETY: the columns are the table's.
        let et: States<N> = unsafe { emissions::<N, SAME>(table, at, here) };
        let mut c: States<N> = each(|j| {
            // Two chains, each direction's terms in one (the diagonal's with those from
            // below), and the unshifted term first: each step waits on the one before.
            let mut below = x[j].mul(band.down[j][jump]);
            for k in (0..jump).rev() {
                if let Some(from) = (j + k).checked_sub(jump) {
                    below = x[from].mul_add(band.down[j][k], below);
                }
            }
            if j + 1 == N {
                return below;
            }
            let mut above = x[j + 1].mul(band.up[j][1]);
            for d in 2..W {
                if j + d < N {
                    above = x[j + d].mul_add(band.up[j][d], above);
                }
            }
            below.add(above)
        });
        begin_lanes::<N, SAME>(&mut c, &band.first, s == 0, here, &mut before);
        x = each(|j| c[j].mul(et[j]));
        // A lane whose variables have grown small is rescaled, one whose sum is zero
        // cannot be produced by the model (in either direction).
        let live = if SAME { alive } else { Avx2::and(here, alive) };
        if let Some((rescale, sum)) = to_rescale(&x, live) {
            alive = Avx2::and_not(alive, Avx2::and(live, sum.at_most(zero)));
            let mut factors = [0.0; L];
            sum.store(&mut factors);
            for (l, &f) in factors.iter().enumerate().take(PAIR) {
                if Avx2::bits(rescale) >> l & 1 == 1 {
                    counts.likelihood.mul(f);
                }
            }
            divide_lanes(&mut x, rescale, sum);
        }
        store_row(&x, &mut x_rows[s + 2]);
        store_row(&c, &mut beta_rows[s + 1]);
        if !SAME {
            t_v = t_v.add(t_step);
        }
    }
    let alive_bits = Avx2::bits(alive);
    let mut possible = [false; PAIR];
    for (l, &len) in lens.iter().enumerate().take(pair.len()) {
        if len == 0 {
            continue;
        }
        let end: f64 = x_rows[len + 1].iter().zip(&m.end).map(|(x, w)| x[l] * w).sum();
        if alive_bits >> l & 1 == 0 || end <= 0.0 {
            // Impossible: adds nothing.
            counts.impossible = true;
        } else {
            counts.likelihood.mul(end);
            possible[l] = true;
        }
    }
    let possible = lanes([possible[0], possible[1], possible[0], possible[1]]);

    // The posteriors: gamma_t = alpha_t ⊙ beta_t / norm_t, norm_t = alpha_t · beta_t, and
    // the transitions' terms (alpha_t / norm_t) ⊙ f_{t+1}, f_{t+1} = e_{t+1} ⊙ beta_{t+1}
    // (zero at a sequence's last step, whose next backward row is zero or another lane's
    // before its start), t in the lower lanes and t + half in the upper ones: alpha_t is
    // row t + 2 of x, beta_t row T - t of beta, and f_{t+1} row T - t of x.
    let x_rows: &[Row<N>] = x_rows;
    // Slices of exactly `half` rows each, so that indexing them by t needs no checks.
    let (alpha_low, alpha_high) = (&x_rows[2..half + 2], &x_rows[half + 2..2 * half + 2]);
    let (beta_low, beta_high) = from_the_end(beta_rows, t_len, half);
    let (f_low, f_high) = from_the_end(x_rows, t_len, half);
    // The weights and f are kept for a third pass, which sums the transitions' terms in
    // registers.
    let weight_rows = rows::<N>(&mut buffers.beta, half);
    let f_rows = rows::<N>(&mut buffers.f, half);
    let mut t_v = Avx2::load(&[0.0, 0.0, half as f64, half as f64]);
    for (t, at) in second.iter().enumerate().take(half) {
        let back = half - 1 - t;
        let live = Avx2::and(t_v.below(lens_v), possible);
        let mut a = halves(&alpha_low[t], &alpha_high[t], 0);
        let mut beta = halves(&beta_low[back], &beta_high[back], 2);
        let mut norm = dot(&a, &beta);
        let tiny = Avx2::and(norm.below(Avx2::splat(NORM_BELOW)), live);
        let mut f_by = None;
        if Avx2::bits(tiny) != 0 {
            f_by = Some(rebalance(&mut a, &mut beta, tiny));
            norm = dot(&a, &beta);
        }
        let inv = inverse_norm(norm, live);
        let weights: States<N> = each(|j| a[j].mul(inv));
        let gamma: States<N> = each(|j| weights[j].mul(beta[j]));
        if t == 0 {
            for j in 0..N {
                counts.pi[j] = counts.pi[j].add(gamma[j].keep(forward));
            }
        }
        // SAFETY: the counts have the table's layout.
        unsafe { add_posteriors(&mut acc.emit, at, &gamma) };
        store_row(&weights, &mut weight_rows[t]);
        let mut f = halves(&f_low[back], &f_high[back], 2);
        if let Some((by, s)) = f_by {
            // f_{t+1} shares beta_t's scale.
            divide_lanes(&mut f, by, s);
        }
        store_row(&f, &mut f_rows[t]);
        t_v = t_v.add(one);
    }
    let mut xi = counts.xi;
    for (w, f) in weight_rows.iter().zip(f_rows.iter()) {
        for i in 0..N {
            let wi = Avx2::load(&w[i]);
            for d in 0..W {
                if i + d < N {
                    xi[i][d] = wi.mul_add(Avx2::load(&f[i + d]), xi[i][d]);
                }
            }
        }
    }
    counts.xi = xi;
}
