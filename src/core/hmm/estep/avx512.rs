//! The E-step of one sequence at a time with its states across AVX-512 registers, eight
//! to a register: for models of one stream, or of several whose products need no
//! underflow checks.
//!
//! A Bakis band moves each state's variable at most `jump` states up (forward) or down
//! (backward), so a step of either recursion is, per register, w multiplies of the
//! variables shifted by 0..jump states (a two-register permute) by one column of the band,
//! and the posteriors and counts of a step are whole-register products. Nothing is
//! gathered lane by lane: the emissions of a step are columns of the tables, loaded
//! masked to the open states. The arithmetic is the one-lane recursion's of [`super`] but
//! for its order: the band's terms are fused multiply-adds, the unshifted one first (the
//! recursions are chains of dependent steps, and these shorten each step), the transition
//! multiplies a state's expected transitions once at the end rather than at every step,
//! and sums over states are taken in another order, so the last bits can differ.

use std::arch::x86_64::*;
use std::ops::Range;

use super::{NORM_BELOW, RESCALE_BELOW};
use crate::core::hmm::band::{with_width, Width};
use crate::core::hmm::ln_product::LnProduct;
use crate::core::hmm::pace;
use crate::core::hmm::train::Accumulator;
use crate::core::hmm::{DiscreteHmm, Observations};

/// f64 per register.
const LANES: usize = 8;

/// The widest band a permute of two registers can shift: jumps of up to 8 states.
pub(in crate::core::hmm) const MAX_WIDTH: usize = LANES + 1;

/// Whether [`add_all`] can take the E-step of `m`: the CPU has AVX-512F, the band fits a
/// two-register permute, and the model has one stream or products that need no checks.
pub(in crate::core::hmm) fn applies(m: &DiscreteHmm) -> bool {
    m.band_width() <= MAX_WIDTH
        && (m.symbols().len() == 1 || m.b.unchecked_with(&[]))
        && std::arch::is_x86_feature_detected!("avx512f")
}

/// The E-step of `sequences` here when [`applies`] holds for `m`; None where it does not.
pub(in crate::core::hmm) fn try_add_all(
    acc: &mut Accumulator,
    m: &DiscreteHmm,
    sequences: &[&Observations],
) -> Option<f64> {
    if !applies(m) {
        return None;
    }
    // SAFETY: `applies` checked the CPU and the model; R is ⌈N / 8⌉.
    let log_p = with_width!(acc.w, |width| unsafe {
        match m.n().div_ceil(LANES) {
            1 => add_all::<_, 1>(acc, m, sequences, width),
            2 => add_all::<_, 2>(acc, m, sequences, width),
            3 => add_all::<_, 3>(acc, m, sequences, width),
            4 => add_all::<_, 4>(acc, m, sequences, width),
            5 => add_all::<_, 5>(acc, m, sequences, width),
            6 => add_all::<_, 6>(acc, m, sequences, width),
            7 => add_all::<_, 7>(acc, m, sequences, width),
            _ => add_all::<_, 8>(acc, m, sequences, width),
        }
    });
    Some(log_p)
}

/// The lanes of register r (states 8r..8r + 8) that lie in `states`.
#[inline(always)]
fn lane_mask(states: &Range<usize>, r: usize) -> __mmask8 {
    let lo = states.start.saturating_sub(LANES * r).min(LANES);
    let hi = states.end.saturating_sub(LANES * r).min(LANES);
    ((1u32 << hi) - (1u32 << lo.min(hi))) as __mmask8
}

/// R registers, register r from `f(r)`: `std::array::from_fn` with this module's target
/// feature, which a closure passed to a function without it would lose (the intrinsics
/// in it would then be calls, not instructions).
#[inline]
#[target_feature(enable = "avx512f")]
fn each<const R: usize>(mut f: impl FnMut(usize) -> __m512d) -> [__m512d; R] {
    let mut x = [_mm512_setzero_pd(); R];
    for (r, v) in x.iter_mut().enumerate() {
        *v = f(r);
    }
    x
}

/// Σ of every lane of R registers.
#[inline]
#[target_feature(enable = "avx512f")]
fn total<const R: usize>(x: &[__m512d; R]) -> f64 {
    let mut s = x[0];
    for v in &x[1..] {
        s = _mm512_add_pd(s, *v);
    }
    _mm512_reduce_add_pd(s)
}

/// Σ of every lane of x ⊙ y.
#[inline]
#[target_feature(enable = "avx512f")]
fn dot<const R: usize>(x: &[__m512d; R], y: &[__m512d; R]) -> f64 {
    let products: [__m512d; R] = each(|r| _mm512_mul_pd(x[r], y[r]));
    total(&products)
}

/// Divides every lane by `s`.
#[inline]
#[target_feature(enable = "avx512f")]
fn divide<const R: usize>(x: &mut [__m512d; R], s: f64) {
    let s = _mm512_set1_pd(s);
    for v in x.iter_mut() {
        *v = _mm512_div_pd(*v, s);
    }
}

/// Lane i of `UP[s]` takes state i - s, from the register below where i < s (index bit 3
/// picks the second operand of `_mm512_permutex2var_pd`).
const UP: [[i64; LANES]; MAX_WIDTH] = shift_indices(true);
/// Lane i of `DOWN[d]` takes state i + d, from the register above where i + d ≥ 8.
const DOWN: [[i64; LANES]; MAX_WIDTH] = shift_indices(false);

const fn shift_indices(up: bool) -> [[i64; LANES]; MAX_WIDTH] {
    let lanes = LANES as i64;
    let mut idx = [[0; LANES]; MAX_WIDTH];
    let mut s = 0;
    while s < MAX_WIDTH {
        let mut i = 0;
        while i < LANES {
            // The state lane i takes, counted from the first lane of this register.
            let from = if up { i as i64 - s as i64 } else { i as i64 + s as i64 };
            idx[s][i] = if from < 0 {
                lanes | (from + lanes)
            } else if from >= lanes {
                lanes | (from - lanes)
            } else {
                from
            };
            i += 1;
        }
        s += 1;
    }
    idx
}

/// The permutes that shift states by 0..=8 places across a pair of registers.
struct Shifts {
    up: [__m512i; MAX_WIDTH],
    down: [__m512i; MAX_WIDTH],
}

impl Shifts {
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn new() -> Self {
        let mut shifts = Self {
            up: [_mm512_setzero_si512(); MAX_WIDTH],
            down: [_mm512_setzero_si512(); MAX_WIDTH],
        };
        for s in 0..MAX_WIDTH {
            // SAFETY: 8 i64 are 64 bytes, an unaligned load's width.
            unsafe {
                shifts.up[s] = _mm512_loadu_epi64(UP[s].as_ptr());
                shifts.down[s] = _mm512_loadu_epi64(DOWN[s].as_ptr());
            }
        }
        shifts
    }

    /// Register r of `x` shifted up by `s` states (zeros coming in below state 0).
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn up<const R: usize>(&self, x: &[__m512d; R], r: usize, s: usize) -> __m512d {
        if s == 0 {
            return x[r];
        }
        let below = if r > 0 { x[r - 1] } else { _mm512_setzero_pd() };
        _mm512_permutex2var_pd(x[r], self.up[s], below)
    }

    /// Register r of `x` shifted down by `d` states (zeros coming in past the last).
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn down<const R: usize>(&self, x: &[__m512d; R], r: usize, d: usize) -> __m512d {
        if d == 0 {
            return x[r];
        }
        let above = if r + 1 < R { x[r + 1] } else { _mm512_setzero_pd() };
        _mm512_permutex2var_pd(x[r], self.down[d], above)
    }
}

/// `f` shifted down by 0..w states: entry d holds state i + d in lane i.
#[inline]
#[target_feature(enable = "avx512f")]
fn shifted_down<const R: usize>(shifts: &Shifts, f: &[__m512d; R], w: usize) -> [[__m512d; R]; MAX_WIDTH] {
    let mut shifted = [[_mm512_setzero_pd(); R]; MAX_WIDTH];
    for (d, column) in shifted.iter_mut().enumerate().take(w) {
        *column = each(|r| shifts.down(f, r, d));
    }
    shifted
}

/// (w, R) registers from a (N, w) band: register (k, r) holds entry k of states 8r..8r + 8
/// (zero past N).
#[inline]
#[target_feature(enable = "avx512f")]
fn band_columns<const R: usize>(band: &[f64], n: usize, w: usize) -> [[__m512d; R]; MAX_WIDTH] {
    let mut columns = [[_mm512_setzero_pd(); R]; MAX_WIDTH];
    for (k, column) in columns.iter_mut().enumerate().take(w) {
        for (r, v) in column.iter_mut().enumerate() {
            let mut lanes = [0.0; LANES];
            for (i, x) in lanes.iter_mut().enumerate() {
                let j = LANES * r + i;
                if j < n {
                    *x = band[j * w + k];
                }
            }
            *v = load(&lanes);
        }
    }
    columns
}

/// R registers from N values (zero past N).
#[inline]
#[target_feature(enable = "avx512f")]
fn states<const R: usize>(v: &[f64]) -> [__m512d; R] {
    each(|r| {
        let mask = lane_mask(&(0..v.len()), r);
        // SAFETY: the masked-off lanes, past v's end, are not read.
        unsafe { _mm512_maskz_loadu_pd(mask, v.as_ptr().wrapping_add(LANES * r)) }
    })
}

/// Adds register r's lanes in `mask` to the N values of `v` from state 8r.
#[inline]
#[target_feature(enable = "avx512f")]
fn add_into(v: &mut [f64], x: __m512d, r: usize, mask: __mmask8) {
    let at = v.as_mut_ptr().wrapping_add(LANES * r);
    // SAFETY: `mask` holds only lanes inside `v`.
    unsafe {
        if mask == !0 {
            _mm512_storeu_pd(at, _mm512_add_pd(_mm512_loadu_pd(at), x));
        } else {
            _mm512_mask_storeu_pd(at, mask, _mm512_add_pd(_mm512_maskz_loadu_pd(mask, at), x));
        }
    }
}

/// One register from 8 values.
#[inline]
#[target_feature(enable = "avx512f")]
fn load(x: &[f64; LANES]) -> __m512d {
    // SAFETY: 8 f64, an unaligned load's width.
    unsafe { _mm512_loadu_pd(x.as_ptr()) }
}

/// One register into 8 values.
#[inline]
#[target_feature(enable = "avx512f")]
fn store(v: __m512d, x: &mut [f64; LANES]) {
    // SAFETY: as for `load`.
    unsafe { _mm512_storeu_pd(x.as_mut_ptr(), v) }
}

/// Whether every lane is below [`RESCALE_BELOW`]: one comparison per register where a
/// sum over the lanes would take a chain of shuffles. Only then can their sum be below
/// it, or zero.
#[inline]
#[target_feature(enable = "avx512f")]
fn all_small<const R: usize>(x: &[__m512d; R]) -> bool {
    let limit = _mm512_set1_pd(RESCALE_BELOW);
    let mut large: __mmask8 = 0;
    for v in x {
        large |= _mm512_cmp_pd_mask::<_CMP_GE_OQ>(*v, limit);
    }
    large == 0
}

/// Adds the expected counts of every sequence, one at a time, to `acc` (as
/// [`Accumulator::add_all`] does); returns the sum of their log-likelihoods.
///
/// # Safety
/// The CPU must have AVX-512F, and [`applies`] must hold for `m`; R is ⌈N / 8⌉.
#[target_feature(enable = "avx512f")]
pub(in crate::core::hmm) unsafe fn add_all<B: Width, const R: usize>(
    acc: &mut Accumulator,
    m: &DiscreteHmm,
    sequences: &[&Observations],
    width: B,
) -> f64 {
    let (n, w) = (acc.n, width.get());
    debug_assert!(n.div_ceil(LANES) == R && w <= MAX_WIDTH);
    let jump = w - 1;
    let shifts = Shifts::new();
    let valid: [__mmask8; R] = std::array::from_fn(|r| lane_mask(&(0..n), r));
    // Counts are added over a column's whole stride (the posteriors past N are zero): a
    // step's store under a mask cannot be forwarded to the next step's load of the same
    // column, which a stream's symbol often repeats; a whole register's can.
    let stride = m.b.stride();
    let whole: [__mmask8; R] = std::array::from_fn(|r| lane_mask(&(0..stride), r));
    let into = band_columns::<R>(&m.band, n, w);
    let out = band_columns::<R>(&acc.out, n, w);
    let (start, end) = (states::<R>(&m.pi), states::<R>(&m.end));
    let zero = [_mm512_setzero_pd(); R];
    let (mut xi, mut pi) = ([zero; MAX_WIDTH], zero);
    let table = m.b.table();
    let streams = m.symbols().len();
    let mut log_p = LnProduct::new();
    let mut impossible = false;
    for o in sequences {
        let t_len = o.len();
        if t_len == 0 {
            continue;
        }
        let pace = m.topology.pace_for(t_len);
        // Every entry a pass reads it writes first: the buffers only grow.
        let buffers = &mut acc.lanes;
        for buf in [&mut buffers.alpha, &mut buffers.e] {
            if buf.len() < t_len * R * LANES {
                buf.resize(t_len * R * LANES, 0.0);
            }
        }
        let (alpha, e) = (
            buffers.alpha.as_chunks_mut::<LANES>().0,
            buffers.e.as_chunks_mut::<LANES>().0,
        );

        // (T, streams): where each step's column of each stream starts, found once for
        // the emissions and the counts (and for every register of them).
        let columns = &mut buffers.columns;
        columns.clear();
        if streams == 1 {
            columns.extend((0..t_len).map(|t| m.b.column_start(0, o.step(t)[0] as usize)));
        } else {
            for t in 0..t_len {
                columns.extend(
                    o.step(t)
                        .iter()
                        .enumerate()
                        .map(|(s, &sym)| m.b.column_start(s, sym as usize)),
                );
            }
        }
        let columns = &buffers.columns[..];
        let columns_at = |t: usize| &columns[t * streams..][..streams];
        // Emissions: the product of each stream's column, zero in closed states; with one
        // stream and no pace band, read from the table's columns as they stand.
        let direct = streams == 1 && pace.is_none();
        let emission = |e: &[[f64; LANES]], t: usize, r: usize| {
            if direct {
                // SAFETY: the mask holds states below N, inside the column.
                unsafe { _mm512_maskz_loadu_pd(valid[r], table.as_ptr().wrapping_add(columns[t] + LANES * r)) }
            } else {
                load(&e[t * R + r])
            }
        };
        let gathered = if direct { 0..0 } else { 0..t_len };
        for t in gathered {
            let (open, step) = (pace::open(pace.as_ref(), t, n), columns_at(t));
            for r in 0..R {
                let mask = lane_mask(&open, r) & valid[r];
                // Four partial products, streams s, s + 4, ...: one chain of dependent
                // multiplies over dozens of streams would wait on each in turn.
                let column = |s: usize| {
                    let at = step[s] + LANES * r;
                    // SAFETY: the mask holds states below N, inside the column.
                    _mm512_maskz_loadu_pd(mask, table.as_ptr().wrapping_add(at))
                };
                let one = _mm512_set1_pd(1.0);
                let (mut v0, mut v1, mut v2, mut v3) = (one, one, one, one);
                let quads = streams / 4 * 4;
                for s in (0..quads).step_by(4) {
                    v0 = _mm512_mul_pd(v0, column(s));
                    v1 = _mm512_mul_pd(v1, column(s + 1));
                    v2 = _mm512_mul_pd(v2, column(s + 2));
                    v3 = _mm512_mul_pd(v3, column(s + 3));
                }
                for s in quads..streams {
                    v0 = _mm512_mul_pd(v0, column(s));
                }
                let v = _mm512_mul_pd(_mm512_mul_pd(v0, v1), _mm512_mul_pd(v2, v3));
                store(_mm512_maskz_mov_pd(mask, v), &mut e[t * R + r]);
            }
        }

        // Forward, keeping every step's variables for the backward pass.
        let mut a: [__m512d; R] = each(|r| _mm512_mul_pd(start[r], emission(e, 0, r)));
        let mut alive = true;
        for t in 1..t_len {
            if all_small(&a) {
                let sum = total(&a);
                if sum <= 0.0 {
                    alive = false;
                    break;
                }
                if sum < RESCALE_BELOW {
                    log_p.mul(sum);
                    divide(&mut a, sum);
                }
            }
            for r in 0..R {
                store(a[r], &mut alpha[(t - 1) * R + r]);
            }
            let next: [__m512d; R] = each(|r| {
                // The unshifted term first: it needs no permute, so the chain of fused
                // multiply-adds, the recursion's critical path, starts sooner.
                let mut s = _mm512_mul_pd(a[r], into[jump][r]);
                for (k, column) in into[..jump].iter().enumerate() {
                    s = _mm512_fmadd_pd(shifts.up(&a, r, jump - k), column[r], s);
                }
                _mm512_mul_pd(s, emission(e, t, r))
            });
            a = next;
        }
        let last = t_len - 1;
        for r in 0..R {
            store(a[r], &mut alpha[last * R + r]);
        }
        let end_sum = dot(&a, &end);
        if !alive || end_sum <= 0.0 {
            impossible = true;
            continue;
        }
        log_p.mul(end_sum);

        // Backward, with the posteriors of each step (see `Accumulator::add_lanes`).
        let mut f = zero;
        // At the last step: the end weights where the emissions are not zero, sum 1.
        let e_last: [__m512d; R] = each(|r| emission(e, last, r));
        let mut beta: [__m512d; R] = each(|r| {
            let emits = _mm512_cmp_pd_mask::<_CMP_NEQ_OQ>(e_last[r], _mm512_setzero_pd());
            _mm512_maskz_mov_pd(emits, end[r])
        });
        let s = total(&beta);
        if s > 0.0 && s.is_finite() {
            divide(&mut beta, s);
        }
        for t in (0..t_len).rev() {
            let et: [__m512d; R] = each(|r| emission(e, t, r));
            // f shifted down by 0..w states, for beta and for the transitions' counts.
            let mut shifted = shifted_down(&shifts, &f, w);
            if t != last {
                beta = each(|r| {
                    let mut s = _mm512_mul_pd(shifted[0][r], out[0][r]);
                    for (d, column) in out[..w].iter().enumerate().skip(1) {
                        s = _mm512_fmadd_pd(shifted[d][r], column[r], s);
                    }
                    let emits = _mm512_cmp_pd_mask::<_CMP_NEQ_OQ>(et[r], _mm512_setzero_pd());
                    _mm512_maskz_mov_pd(emits, s)
                });
            }
            let mut a: [__m512d; R] = each(|r| load(&alpha[t * R + r]));
            let mut norm = dot(&a, &beta);
            if norm < NORM_BELOW {
                norm = restart(&mut a, &mut beta, &mut f);
                shifted = shifted_down(&shifts, &f, w);
            }
            // See `add_lanes`: a subnormal normaliser adds nothing.
            let inv = if norm >= f64::MIN_POSITIVE && norm.is_finite() {
                1.0 / norm
            } else {
                0.0
            };
            let inv_v = _mm512_set1_pd(inv);
            let gamma: [__m512d; R] = each(|r| _mm512_mul_pd(_mm512_mul_pd(a[r], beta[r]), inv_v));
            if t == 0 {
                for r in 0..R {
                    pi[r] = _mm512_add_pd(pi[r], gamma[r]);
                }
            }
            if inv != 0.0 {
                let mut add_column = |at: usize| {
                    for r in 0..R {
                        add_into(&mut acc.emit[at..at + stride], gamma[r], r, whole[r]);
                    }
                };
                // One stream's column straight: the loop over a slice of one made the
                // workload's fits at k = 20 some 10% slower.
                if streams == 1 {
                    add_column(columns[t]);
                } else {
                    for &at in columns_at(t) {
                        add_column(at);
                    }
                }
            }
            // f holds e_{t+1} ⊙ beta_{t+1}: zero at the last step. The transition itself,
            // the same at every step, multiplies the sums once at the end.
            for r in 0..R {
                let wi = _mm512_mul_pd(a[r], inv_v);
                for (d, column) in xi[..w].iter_mut().enumerate() {
                    column[r] = _mm512_fmadd_pd(wi, shifted[d][r], column[r]);
                }
            }
            if t == 0 {
                break;
            }
            if all_small(&beta) {
                let s = total(&beta);
                if s > 0.0 && s < RESCALE_BELOW {
                    divide(&mut beta, s);
                }
            }
            f = each(|r| _mm512_mul_pd(et[r], beta[r]));
        }
    }
    // Back to the accumulator's layouts: (N) starts and the (N, w) band of transitions.
    for r in 0..R {
        add_into(&mut acc.pi, pi[r], r, valid[r]);
    }
    let mut lanes = [0.0f64; LANES];
    for (d, column) in xi[..w].iter().enumerate() {
        for (r, &v) in column.iter().enumerate() {
            _mm512_storeu_pd(lanes.as_mut_ptr(), _mm512_mul_pd(v, out[d][r]));
            for (i, &x) in lanes.iter().enumerate().take(n.saturating_sub(LANES * r)) {
                acc.trans[(LANES * r + i) * w + d] += x;
            }
        }
    }
    if impossible {
        f64::NEG_INFINITY
    } else {
        log_p.value()
    }
}

/// Brings alpha_t and beta_t back to sum 1 (and f by beta's factor) before their overlap
/// underflows; returns the new normaliser (see `super::restart`). Rare, but inlined: a
/// call from the backward loop would keep its registers on the stack.
#[inline]
#[target_feature(enable = "avx512f")]
fn restart<const R: usize>(a: &mut [__m512d; R], beta: &mut [__m512d; R], f: &mut [__m512d; R]) -> f64 {
    let s = total(a);
    if s > 0.0 && s.is_finite() {
        divide(a, s);
    }
    let s = total(beta);
    if s > 0.0 && s.is_finite() {
        divide(beta, s);
        divide(f, s);
    }
    dot(a, beta)
}
