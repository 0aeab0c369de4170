//! The E-step of one stream's sequences four at a time, sequence l in lane l of AVX2
//! registers, for models of few states ([`MAX_N`]): each state's variable is a register of
//! its own, so a step of either recursion is the band's fused multiply-adds, with nothing
//! shifted across lanes and no loop over the states at run time (N and the band's width
//! are constants of each instance).
//!
//! One sequence's five states fill a register and a quarter (`states` takes them that
//! way, with shifts and spills among them); four sequences fill each state's register,
//! for well under twice the instructions a step of one. The
//! emissions of a step are the four lanes' columns of the table, turned into one register
//! per state by a 4 × 4 transpose and kept for the backward pass; its posteriors are
//! turned back the same way to be added to the four columns of counts. A lane past its
//! sequence's end has emissions of zero, so its variables and every count it adds are
//! zero. The transitions' counts are summed in a third pass over the stored weights and
//! backward terms, where their sums fit in registers. Each lane's arithmetic is `states`'
//! but for the order of some sums, a normaliser taken at every step, and beta left
//! unzeroed where the emissions are zero (alpha is zero there, and so are the
//! posteriors): the last bits can differ.

use super::columns::Kernel;
use super::{NORM_BELOW, RESCALE_BELOW};
use crate::core::hmm::ln_product::LnProduct;
use crate::core::hmm::register::{Avx2, Register};
use crate::core::hmm::train::Accumulator;
use crate::core::hmm::{DiscreteHmm, Observations};

/// Sequences side by side: the lanes of an AVX2 register.
pub(super) const L: usize = 4;

/// The most states this E-step takes (two registers of a table's column).
pub(in crate::core::hmm) const MAX_N: usize = 8;

/// The widest band it takes: jumps of up to 2, as the paper's.
const MAX_W: usize = 3;

/// Whether this E-step can take `m`'s: one stream, no pace band, 2..=[`MAX_N`] states, a
/// band of at most [`MAX_W`], and a CPU with AVX2 and FMA.
pub(in crate::core::hmm) fn takes(m: &DiscreteHmm) -> bool {
    m.symbols().len() == 1
        && m.topology.pace.is_none()
        && (2..=MAX_N).contains(&m.n())
        && m.band_width() <= MAX_W
        && Avx2::available()
}

/// Adds the expected counts of every sequence to `acc` (as [`Accumulator::add_all`]
/// does), four at a time in the order given (best by length: a batch runs as long as its
/// longest); returns the sum of their log-likelihoods.
///
/// # Panics
/// If this E-step cannot [`take`](takes) `m`'s.
pub(in crate::core::hmm) fn add_all<'s>(
    acc: &mut Accumulator<'s>,
    m: &DiscreteHmm,
    sequences: &[&'s Observations],
) -> f64 {
    assert!(takes(m), "the E-step of few states cannot take this model");
    // SAFETY: `takes` checked the CPU; N and W are the model's.
    unsafe { for_model!(m.n(), acc.w, add_all_avx2(acc, m, sequences)) }
}

/// `$f::<N, W>(args)` for the N and band width W of a model [`takes`] takes.
macro_rules! for_model {
    ($n:expr, $w:expr, $f:ident($($arg:expr),*)) => {
        match $w {
            1 => super::few_states::for_states!($n, 1, $f($($arg),*)),
            2 => super::few_states::for_states!($n, 2, $f($($arg),*)),
            _ => super::few_states::for_states!($n, 3, $f($($arg),*)),
        }
    };
}
pub(super) use for_model;

/// `$f::<N, $w>(args)` for N in 2..=[`MAX_N`].
macro_rules! for_states {
    ($n:expr, $w:literal, $f:ident($($arg:expr),*)) => {
        match $n {
            2 => $f::<2, $w>($($arg),*),
            3 => $f::<3, $w>($($arg),*),
            4 => $f::<4, $w>($($arg),*),
            5 => $f::<5, $w>($($arg),*),
            6 => $f::<6, $w>($($arg),*),
            7 => $f::<7, $w>($($arg),*),
            _ => $f::<8, $w>($($arg),*),
        }
    };
}
pub(super) use for_states;

/// The model's constants as registers, and the counts gathered over the batches.
struct Sums<const N: usize, const W: usize> {
    /// (N, W) the incoming band: entry (j, k) multiplies alpha_{t-1}(j - jump + k).
    into: [[Avx2; W]; N],
    /// (N, W) the outgoing band: entry (i, d) is a_{i,i+d}.
    out: [[Avx2; W]; N],
    start: [Avx2; N],
    /// A sequence's backward variables at its last step: the end weights, sum 1.
    last: [Avx2; N],
    counts: Counts<N, W>,
}

/// What an E-step of states in registers of their own gathers, lane by lane, over its
/// batches.
pub(super) struct Counts<const N: usize, const W: usize> {
    /// Expected starts and transitions (before the transition's own factor), per lane.
    pub(super) pi: [Avx2; N],
    pub(super) xi: [[Avx2; W]; N],
    /// The product of every rescaling sum and every sequence's likelihood past them: its
    /// logarithm is the sequences' log-likelihood (an impossible sequence makes the
    /// whole -∞, so the factors of its lane need not be told apart).
    pub(super) likelihood: LnProduct,
    pub(super) impossible: bool,
}

impl<const N: usize, const W: usize> Counts<N, W> {
    #[inline(always)]
    pub(super) fn new() -> Self {
        Self {
            pi: [Avx2::zero(); N],
            xi: [[Avx2::zero(); W]; N],
            likelihood: LnProduct::new(),
            impossible: false,
        }
    }

    /// Adds the counts to the accumulator's, in its layouts, the transitions multiplied
    /// by their factor once; returns the sequences' log-likelihood.
    #[inline(always)]
    pub(super) fn finish(self, acc: &mut Accumulator) -> f64 {
        for j in 0..N {
            acc.pi[j] += self.pi[j].sum();
            for d in 0..W.min(N - j) {
                acc.trans[j * W + d] += self.xi[j][d].mul(Avx2::splat(acc.out[j * W + d])).sum();
            }
        }
        if self.impossible {
            f64::NEG_INFINITY
        } else {
            self.likelihood.value()
        }
    }
}

#[target_feature(enable = "avx2,fma")]
unsafe fn add_all_avx2<'s, const N: usize, const W: usize>(
    acc: &mut Accumulator<'s>,
    m: &DiscreteHmm,
    sequences: &[&'s Observations],
) -> f64 {
    debug_assert!(acc.n == N && acc.w == W);
    let end_scale = end_weight(m);
    let mut sums = Sums::<N, W> {
        into: each(|j| each(|k| Avx2::splat(m.band[j * W + k]))),
        out: each(|i| each(|d| Avx2::splat(acc.out[i * W + d]))),
        start: each(|j| Avx2::splat(m.pi[j])),
        last: each(|j| Avx2::splat(m.end[j] / end_scale)),
        counts: Counts::new(),
    };
    for batch in sequences.chunks(L) {
        if batch.len() == L && batch.iter().all(|o| o.len() == batch[0].len()) {
            add_batch::<N, W, true>(acc, m, batch, &mut sums);
        } else {
            add_batch::<N, W, false>(acc, m, batch, &mut sums);
        }
    }
    sums.counts.finish(acc)
}

/// The sum of the end weights where it can scale them to sum 1, else 1.
pub(super) fn end_weight(m: &DiscreteHmm) -> f64 {
    let sum: f64 = m.end.iter().sum();
    if sum > 0.0 && sum.is_finite() {
        sum
    } else {
        1.0
    }
}

pub(super) type Mask = <Avx2 as Register<4>>::Mask;

/// N registers, one per state.
pub(super) type States<const N: usize> = [Avx2; N];

/// `[f(0), .., f(K - 1)]`, as `std::array::from_fn` builds it, but always inlined. Out of
/// line, as LLVM left it once the kernels grew (3f9cfde doubled them), its closures call
/// the intrinsics as functions compiled without AVX2: the fits of the peers' workload took
/// 4-8 times as long (`tests/inlined.rs` now looks for intrinsics out of line). K must be
/// above 0 (no kernel's array is empty): it does not compile otherwise.
#[inline(always)]
pub(super) fn each<T: Copy, const K: usize>(mut f: impl FnMut(usize) -> T) -> [T; K] {
    const { assert!(K > 0, "an array of no entries") };
    let mut out = [f(0); K];
    for (i, x) in out.iter_mut().enumerate().skip(1) {
        *x = f(i);
    }
    out
}

/// A step's rows of N registers of four lanes, as the buffers hold them.
pub(super) type Row<const N: usize> = [[f64; L]; N];

#[inline(always)]
fn load_row<const N: usize>(row: &Row<N>) -> States<N> {
    each(|j| Avx2::load(&row[j]))
}

#[inline(always)]
pub(super) fn store_row<const N: usize>(x: &States<N>, row: &mut Row<N>) {
    for (v, lanes) in x.iter().zip(row.iter_mut()) {
        v.store(lanes);
    }
}

/// Σ over the states, lane by lane.
#[inline(always)]
fn total<const N: usize>(x: &States<N>) -> Avx2 {
    x[1..].iter().fold(x[0], |s, v| s.add(*v))
}

/// The largest state, lane by lane.
#[inline(always)]
fn largest<const N: usize>(x: &States<N>) -> Avx2 {
    x[1..].iter().fold(x[0], |s, v| s.max(*v))
}

/// Σ over the states of x ⊙ y, lane by lane.
#[inline(always)]
pub(super) fn dot<const N: usize>(x: &States<N>, y: &States<N>) -> Avx2 {
    (1..N).fold(x[0].mul(y[0]), |s, j| x[j].mul_add(y[j], s))
}

/// Divides every state of the lanes in `mask` by that lane of `by`.
#[inline(always)]
pub(super) fn divide_lanes<const N: usize>(x: &mut States<N>, mask: Mask, by: Avx2) {
    let by = Avx2::select(mask, by, Avx2::splat(1.0));
    for v in x.iter_mut() {
        *v = v.div(by);
    }
}

/// The lanes above zero and finite.
#[inline(always)]
fn positive(x: Avx2) -> Mask {
    Avx2::and(x.above(Avx2::zero()), x.at_most(Avx2::splat(f64::MAX)))
}

/// The lanes in `mask` whose states sum to less than [`RESCALE_BELOW`] (but more than
/// zero), and that sum: only where the largest state is below the bound can it be.
#[inline(always)]
pub(super) fn to_rescale<const N: usize>(x: &States<N>, mask: Mask) -> Option<(Mask, Avx2)> {
    let bound = Avx2::splat(RESCALE_BELOW);
    let low = Avx2::and(largest(x).below(bound), mask);
    if Avx2::bits(low) == 0 {
        return None;
    }
    let s = total(x);
    Some((Avx2::and(Avx2::and(low, s.above(Avx2::zero())), s.below(bound)), s))
}

/// One step's emissions, a register per state: lane l from the column at `at[l]` (its 4
/// entries from 4 c for every c), zero in the lanes outside `here`; with `SAME` every
/// lane is in its sequence, and `here` is not read.
///
/// # Safety
/// Each column must have N entries rounded up to a multiple of 4 from `at[l]`.
#[inline(always)]
pub(super) unsafe fn emissions<const N: usize, const SAME: bool>(
    table: &[f64],
    at: &[usize; L],
    here: Mask,
) -> States<N> {
    let mut e = [Avx2::zero(); N];
    for c in 0..N.div_ceil(4) {
        // SAFETY: passed on from the caller.
        let rows = each(|l| unsafe { Avx2::load_at(table.as_ptr().wrapping_add(at[l] + 4 * c)) });
        for (i, v) in Avx2::transpose(rows).into_iter().enumerate().take(N - 4 * c) {
            e[4 * c + i] = if SAME { v } else { v.keep(here) };
        }
    }
    e
}

/// Adds lane l of the posteriors to the column of counts at `at[l]`, for each lane.
///
/// # Safety
/// As for [`emissions`], in `emit`.
#[inline(always)]
pub(super) unsafe fn add_posteriors<const N: usize>(emit: &mut [f64], at: &[usize; L], gamma: &States<N>) {
    for c in 0..N.div_ceil(4) {
        let part: [Avx2; 4] = each(|i| gamma.get(4 * c + i).copied().unwrap_or(Avx2::zero()));
        for (l, v) in Avx2::transpose(part).into_iter().enumerate() {
            // SAFETY: passed on from the caller; the posteriors past N are zero.
            unsafe { v.add_at(emit.as_mut_ptr().wrapping_add(at[l] + 4 * c)) };
        }
    }
}

/// One batch of up to four sequences; `SAME`, four of one length. Then every lane is in
/// its sequence at every step, and neither pass masks its lanes nor looks for lanes
/// starting.
#[inline(always)]
fn add_batch<'s, const N: usize, const W: usize, const SAME: bool>(
    acc: &mut Accumulator<'s>,
    m: &DiscreteHmm,
    batch: &[&'s Observations],
    sums: &mut Sums<N, W>,
) {
    let jump = W - 1;
    let lens: [usize; L] = each(|l| batch.get(l).map_or(0, |o| o.len()));
    let t_len = lens.iter().copied().max().unwrap_or(0);
    if t_len == 0 {
        return;
    }
    let lens_v = Avx2::load(&lens.map(|len| len as f64));
    let (zero, one) = (Avx2::zero(), Avx2::splat(1.0));

    // Every entry a pass reads it writes first: the buffers only grow. `alpha` holds the
    // forward variables, then the weights of the transitions' terms, alpha_t / norm_t;
    // `e` the emissions, then f = e_t ⊙ beta_t.
    let buffers = &mut acc.lanes;
    for buf in [&mut buffers.alpha, &mut buffers.e] {
        if buf.len() < t_len * N * L {
            buf.resize(t_len * N * L, 0.0);
        }
    }
    let alpha: &mut [Row<N>] = buffers.alpha[..t_len * N * L]
        .as_chunks_mut::<L>()
        .0
        .as_chunks_mut::<N>()
        .0;
    let e: &mut [Row<N>] = buffers.e[..t_len * N * L].as_chunks_mut::<L>().0.as_chunks_mut::<N>().0;
    // (T, L): where each lane's column of each step starts, in the table and in the
    // counts. A lane past its end, or empty, reads and adds to symbol 0's column: its
    // emissions are masked to zero, and it adds zeros.
    let (first, stride) = (m.b.column_start(0, 0), m.b.stride());
    let columns = buffers.batches.next(Kernel::FewStates, batch, |columns| {
        columns.resize(t_len * L, first);
        for (l, o) in batch.iter().enumerate() {
            for (at, &s) in columns[l..].iter_mut().step_by(L).zip(o.as_slice()) {
                *at = first + s as usize * stride;
            }
        }
    });
    // Its length told, the compiler checks no index of it.
    let columns: &[[usize; L]] = &columns.as_chunks::<L>().0[..t_len];
    let table = m.b.table();
    debug_assert!(columns.iter().flatten().all(|&at| at + stride <= table.len()));

    // Forward, keeping every step's variables and emissions for the backward pass.
    let mut alive = lens_v.above(zero);
    let mut a = [zero; N];
    let mut t_v = zero;
    let every = Avx2::load(&[1.0; L]).nonzero();
    for (t, ((a_row, e_row), at)) in alpha.iter_mut().zip(e.iter_mut()).zip(columns).enumerate() {
        let here = if SAME { every } else { t_v.below(lens_v) };
        // SAFETY: the columns are the table's.
        let et: States<N> = unsafe { emissions::<N, SAME>(table, at, here) };
        store_row(&et, e_row);
        a = if t == 0 {
            each(|j| sums.start[j].mul(et[j]))
        } else {
            each(|j| {
                // The unshifted term first: the recursion's chain starts sooner.
                let mut s = a[j].mul(sums.into[j][jump]);
                for k in 0..jump {
                    if let Some(from) = (j + k).checked_sub(jump) {
                        s = a[from].mul_add(sums.into[j][k], s);
                    }
                }
                s.mul(et[j])
            })
        };
        // A lane whose variables have grown small is rescaled, one whose sum is zero
        // cannot be produced by the model; lanes past their end, all zero, are not looked
        // at.
        let live = if SAME { alive } else { Avx2::and(here, alive) };
        if let Some((rescale, s)) = to_rescale(&a, live) {
            alive = Avx2::and_not(alive, Avx2::and(live, s.at_most(zero)));
            let mut lanes = [0.0; L];
            s.store(&mut lanes);
            for (l, &x) in lanes.iter().enumerate() {
                if Avx2::bits(rescale) >> l & 1 == 1 {
                    sums.counts.likelihood.mul(x);
                }
            }
            divide_lanes(&mut a, rescale, s);
        }
        store_row(&a, a_row);
        if !SAME {
            t_v = t_v.add(one);
        }
    }
    let mut live_bits = Avx2::bits(alive);
    for (l, &len) in lens.iter().enumerate().take(batch.len()) {
        if len == 0 {
            continue;
        }
        let end: f64 = alpha[len - 1].iter().zip(&m.end).map(|(a, w)| a[l] * w).sum();
        if live_bits >> l & 1 == 0 || end <= 0.0 {
            // Impossible: adds nothing.
            sums.counts.impossible = true;
            live_bits &= !(1 << l);
        } else {
            sums.counts.likelihood.mul(end);
        }
    }
    let alive = Avx2::load(&each(|l| f64::from(live_bits >> l & 1))).nonzero();

    // Backward, with the posteriors of each step: gamma_t = alpha_t ⊙ beta_t / norm_t,
    // norm_t = alpha_t · beta_t, and the transitions' weights alpha_t / norm_t, whose
    // products with f = e_{t+1} ⊙ beta_{t+1} (zero in lanes at or past their end) are
    // summed afterwards. Beta is the plain backward variable, not zeroed where the
    // emissions are: alpha is zero there, and so are the posteriors.
    let mut f = [zero; N];
    let mut after = zero.nonzero();
    let mut t_v = Avx2::splat((t_len - 1) as f64);
    for t in (0..t_len).rev() {
        let here = if SAME { every } else { t_v.below(lens_v) };
        let mut beta: States<N> = each(|i| {
            let mut s = f[i].mul(sums.out[i][0]);
            for d in 1..W {
                if i + d < N {
                    s = f[i + d].mul_add(sums.out[i][d], s);
                }
            }
            s
        });
        // Lanes at their last step start from the end weights.
        begin_lanes::<N, SAME>(&mut beta, &sums.last, t + 1 == t_len, here, &mut after);
        let mut a = load_row(&alpha[t]);
        let live = if SAME { alive } else { Avx2::and(here, alive) };
        let mut norm = dot(&a, &beta);
        let tiny = Avx2::and(norm.below(Avx2::splat(NORM_BELOW)), live);
        if Avx2::bits(tiny) != 0 {
            // f is e_{t+1}'s row by now (zero at the last step, where there is none).
            norm = restart(&mut a, &mut beta, e.get_mut(t + 1), tiny);
        }
        let inv = inverse_norm(norm, live);
        let weights: States<N> = each(|j| a[j].mul(inv));
        store_row(&weights, &mut alpha[t]);
        let gamma: States<N> = each(|j| weights[j].mul(beta[j]));
        if t == 0 {
            for j in 0..N {
                sums.counts.pi[j] = sums.counts.pi[j].add(gamma[j]);
            }
        }
        // SAFETY: the counts have the table's layout.
        unsafe { add_posteriors(&mut acc.emit, &columns[t], &gamma) };
        if t == 0 {
            break;
        }
        if let Some((rescale, s)) = to_rescale(&beta, here) {
            divide_lanes(&mut beta, rescale, s);
        }
        let et = load_row(&e[t]);
        f = each(|j| et[j].mul(beta[j]));
        store_row(&f, &mut e[t]);
        if !SAME {
            t_v = t_v.add(Avx2::splat(-1.0));
        }
    }

    // The transitions' terms: weights_t(i) f_{t+1}(i + d), with the sums in registers.
    let mut xi = sums.counts.xi;
    for (w, f) in alpha.iter().zip(&e[1..]) {
        for i in 0..N {
            let wi = Avx2::load(&w[i]);
            for d in 0..W {
                if i + d < N {
                    xi[i][d] = wi.mul_add(Avx2::load(&f[i + d]), xi[i][d]);
                }
            }
        }
    }
    sums.counts.xi = xi;
}

/// Sets the lanes of `x` that begin their recursion at this step to `first`'s: with
/// `SAME`, every lane at the first step (`at_first`); else those in `here` that were not
/// in `before`, which becomes `here`.
#[inline(always)]
pub(super) fn begin_lanes<const N: usize, const SAME: bool>(
    x: &mut States<N>,
    first: &States<N>,
    at_first: bool,
    here: Mask,
    before: &mut Mask,
) {
    if SAME {
        if at_first {
            *x = *first;
        }
    } else {
        let starting = Avx2::and_not(here, *before);
        if Avx2::bits(starting) != 0 {
            *x = each(|j| Avx2::select(starting, first[j], x[j]));
        }
        *before = here;
    }
}

/// 1 / norm in the lanes of `live` where it is a normal number, zero elsewhere: a
/// subnormal normaliser would make it infinite, and the counts NaN, so such a step adds
/// nothing, as do the lanes not live.
#[inline(always)]
pub(super) fn inverse_norm(norm: Avx2, live: Mask) -> Avx2 {
    let normal = Avx2::and(
        Avx2::splat(f64::MIN_POSITIVE).at_most(norm),
        norm.at_most(Avx2::splat(f64::MAX)),
    );
    Avx2::splat(1.0).div(norm).keep(Avx2::and(live, normal))
}

/// Brings the lanes in `mask` of alpha_t and beta_t back to sum 1 (and f, the row of
/// e_{t+1} ⊙ beta_{t+1} where there is one, by beta's factor) before their overlap
/// underflows; returns the new normaliser (see `super::restart`). Rare: f is read from
/// its row, so that the loop need not keep its registers.
#[inline(always)]
fn restart<const N: usize>(a: &mut States<N>, beta: &mut States<N>, f: Option<&mut Row<N>>, mask: Mask) -> Avx2 {
    let (by, s) = rebalance(a, beta, mask);
    if let Some(row) = f {
        let mut f = load_row(row);
        divide_lanes(&mut f, by, s);
        store_row(&f, row);
    }
    dot(a, beta)
}

/// Brings the lanes in `mask` of alpha_t and beta_t back to sum 1 (where they sum to a
/// positive number); returns the lanes where beta was divided, and by what, for the
/// variables that share its scale.
#[inline(always)]
pub(super) fn rebalance<const N: usize>(a: &mut States<N>, beta: &mut States<N>, mask: Mask) -> (Mask, Avx2) {
    let s = total(a);
    divide_lanes(a, Avx2::and(mask, positive(s)), s);
    let s = total(beta);
    let by = Avx2::and(mask, positive(s));
    divide_lanes(beta, by, s);
    (by, s)
}
