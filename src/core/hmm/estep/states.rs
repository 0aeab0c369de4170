//! The E-step of one sequence at a time with its states across vector registers, L to a
//! register ([`Register`]: eight in AVX-512, four in AVX2): for models of one stream, or of
//! several whose products need no underflow checks. Its forward recursion also scores
//! models of one stream without a pace band ([`log_likelihood`]).
//!
//! A Bakis band moves each state's variable at most `jump` states up (forward) or down
//! (backward), so a step of either recursion is, per register, w multiplies of the
//! variables shifted by 0..jump states (across a pair of registers) by one column of the
//! band, and the posteriors and counts of a step are whole-register products. Nothing is
//! gathered lane by lane: the emissions of a step are columns of the tables, loaded
//! masked to the open states. The arithmetic is the one-lane recursion's of [`super`] but
//! for its order: the band's terms are fused multiply-adds, the unshifted one first (the
//! recursions are chains of dependent steps, and these shorten each step), the transition
//! multiplies a state's expected transitions once at the end rather than at every step,
//! and sums over states are taken in another order, so the last bits can differ.

use super::{NORM_BELOW, RESCALE_BELOW};
use crate::core::hmm::band::{with_width, Width};
use crate::core::hmm::emissions::whole_registers;
use crate::core::hmm::ln_product::LnProduct;
use crate::core::hmm::pace;
use crate::core::hmm::register::{Avx2, Avx512, Register};
use crate::core::hmm::train::Accumulator;
use crate::core::hmm::{DiscreteHmm, Observations};

/// The most registers a state vector takes here: models of more states than that holds
/// (over 64 in AVX-512, over 32 in AVX2) take the E-step side by side.
const MAX_REGISTERS: usize = 8;

/// Room for the widest band any register type serves (AVX-512's, jumps of up to 8).
const WIDEST: usize = <Avx512 as Register<8>>::MAX_WIDTH;

/// The registers the E-step can run on: the widest the CPU has of those that take the
/// model ([`takes`]: the band fits a shift across two of them, the states fit
/// [`MAX_REGISTERS`], and the model has one stream or products that need no checks).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(in crate::core::hmm) enum Kind {
    Avx512,
    Avx2,
}

impl Kind {
    /// Widest first.
    pub(in crate::core::hmm) const ALL: [Kind; 2] = [Kind::Avx512, Kind::Avx2];

    #[cfg(test)]
    pub(in crate::core::hmm) fn name(self) -> &'static str {
        match self {
            Kind::Avx512 => "AVX-512 registers",
            Kind::Avx2 => "AVX2 registers",
        }
    }

    /// Whether this CPU has the registers.
    pub(in crate::core::hmm) fn available(self) -> bool {
        match self {
            Kind::Avx512 => Avx512::available(),
            Kind::Avx2 => Avx2::available(),
        }
    }
}

/// Whether this CPU has registers of `kind` and they can take `m`'s E-step.
pub(in crate::core::hmm) fn takes(kind: Kind, m: &DiscreteHmm) -> bool {
    let fits = |lanes: usize, max_width: usize| m.band_width() <= max_width && m.n() <= lanes * MAX_REGISTERS;
    kind.available()
        && match kind {
            Kind::Avx512 => fits(8, <Avx512 as Register<8>>::MAX_WIDTH),
            Kind::Avx2 => fits(4, <Avx2 as Register<4>>::MAX_WIDTH),
        }
        && (m.symbols().len() == 1 || m.b.unchecked())
}

/// The register kinds that can take `m`'s E-step here, widest first.
#[cfg(test)]
pub(in crate::core::hmm) fn kinds(m: &DiscreteHmm) -> Vec<Kind> {
    Kind::ALL.into_iter().filter(|&k| takes(k, m)).collect()
}

/// The E-step of `sequences` here on the widest registers that can take it (see
/// [`takes`]); None where none can.
pub(in crate::core::hmm) fn try_add_all(
    acc: &mut Accumulator,
    m: &DiscreteHmm,
    sequences: &[&Observations],
) -> Option<f64> {
    let kind = Kind::ALL.into_iter().find(|&k| takes(k, m))?;
    Some(add_all_on(kind, acc, m, sequences))
}

/// Calls `$f::<width, R>(args.., width)` for a band of width `$w` and R = ⌈N / L⌉
/// registers of `$lanes` states: the caller's safety conditions are `$f`'s.
macro_rules! for_registers {
    ($n:expr, $w:expr, $lanes:expr, $f:ident($($arg:expr),*)) => {
        with_width!($w, |width| match $n.div_ceil($lanes) {
            1 => $f::<_, 1>($($arg,)* width),
            2 => $f::<_, 2>($($arg,)* width),
            3 => $f::<_, 3>($($arg,)* width),
            4 => $f::<_, 4>($($arg,)* width),
            5 => $f::<_, 5>($($arg,)* width),
            6 => $f::<_, 6>($($arg,)* width),
            7 => $f::<_, 7>($($arg,)* width),
            _ => $f::<_, 8>($($arg,)* width),
        })
    };
}

/// The E-step of `sequences` on registers of `kind`, which must [`take`](takes) `m`'s.
pub(in crate::core::hmm) fn add_all_on(
    kind: Kind,
    acc: &mut Accumulator,
    m: &DiscreteHmm,
    sequences: &[&Observations],
) -> f64 {
    assert!(takes(kind, m), "{kind:?} registers cannot take this E-step");
    assert!(
        sequences.iter().all(|o| m.check_observation(o).is_ok()),
        "a symbol outside its stream's alphabet"
    );
    // SAFETY: `takes` checked the CPU and the model, and every symbol has its column.
    match kind {
        Kind::Avx512 => unsafe { for_registers!(m.n(), acc.w, 8, add_all_avx512(acc, m, sequences)) },
        Kind::Avx2 => unsafe { for_registers!(m.n(), acc.w, 4, add_all_avx2(acc, m, sequences)) },
    }
}

#[target_feature(enable = "avx512f")]
unsafe fn add_all_avx512<B: Width, const R: usize>(
    acc: &mut Accumulator,
    m: &DiscreteHmm,
    sequences: &[&Observations],
    width: B,
) -> f64 {
    // SAFETY: passed on from the caller.
    unsafe { add_all::<B, Avx512, 8, R>(acc, m, sequences, width) }
}

#[target_feature(enable = "avx2,fma")]
unsafe fn add_all_avx2<B: Width, const R: usize>(
    acc: &mut Accumulator,
    m: &DiscreteHmm,
    sequences: &[&Observations],
    width: B,
) -> f64 {
    // SAFETY: passed on from the caller.
    unsafe { add_all::<B, Avx2, 4, R>(acc, m, sequences, width) }
}

/// R registers, register r from `f(r)`.
#[inline(always)]
fn each<V: Copy, const R: usize>(zero: V, mut f: impl FnMut(usize) -> V) -> [V; R] {
    let mut x = [zero; R];
    for (r, v) in x.iter_mut().enumerate() {
        *v = f(r);
    }
    x
}

/// Σ of every lane of R registers.
#[inline(always)]
fn total<const L: usize, V: Register<L>, const R: usize>(x: &[V; R]) -> f64 {
    let mut s = x[0];
    for v in &x[1..] {
        s = s.add(*v);
    }
    s.sum()
}

/// Σ of every lane of x ⊙ y.
#[inline(always)]
fn dot<const L: usize, V: Register<L>, const R: usize>(x: &[V; R], y: &[V; R]) -> f64 {
    let products: [V; R] = each(V::zero(), |r| x[r].mul(y[r]));
    total(&products)
}

/// Divides every lane by `s`.
#[inline(always)]
fn divide<const L: usize, V: Register<L>, const R: usize>(x: &mut [V; R], s: f64) {
    let s = V::splat(s);
    for v in x.iter_mut() {
        *v = v.div(s);
    }
}

/// Register r of `x` shifted up by `s` states (zeros coming in below state 0).
#[inline(always)]
fn up<const L: usize, V: Register<L>, const R: usize>(shifts: &V::Shifts, x: &[V; R], r: usize, s: usize) -> V {
    if s == 0 {
        return x[r];
    }
    let below = if r > 0 { x[r - 1] } else { V::zero() };
    V::up(shifts, x[r], below, s)
}

/// `f` shifted down by 0..w states: entry d holds state i + d in lane i.
#[inline(always)]
fn shifted_down<const L: usize, V: Register<L>, const R: usize>(
    shifts: &V::Shifts,
    f: &[V; R],
    w: usize,
) -> [[V; R]; WIDEST] {
    let mut shifted = [[V::zero(); R]; WIDEST];
    for (d, column) in shifted.iter_mut().enumerate().take(w) {
        *column = each(V::zero(), |r| {
            if d == 0 {
                return f[r];
            }
            let above = if r + 1 < R { f[r + 1] } else { V::zero() };
            V::down(shifts, f[r], above, d)
        });
    }
    shifted
}

/// (w, R) registers from a (N, w) band: register (k, r) holds entry k of states
/// L r..L r + L (zero past N).
#[inline(always)]
fn band_columns<const L: usize, V: Register<L>, const R: usize>(band: &[f64], n: usize, w: usize) -> [[V; R]; WIDEST] {
    let mut columns = [[V::zero(); R]; WIDEST];
    for (k, column) in columns.iter_mut().enumerate().take(w) {
        for (r, v) in column.iter_mut().enumerate() {
            let lanes: [f64; L] = std::array::from_fn(|i| {
                let j = L * r + i;
                if j < n {
                    band[j * w + k]
                } else {
                    0.0
                }
            });
            *v = V::load(&lanes);
        }
    }
    columns
}

/// R registers from N values (zero past N).
#[inline(always)]
fn states<const L: usize, V: Register<L>, const R: usize>(v: &[f64]) -> [V; R] {
    each(V::zero(), |r| {
        // SAFETY: the masked-off lanes, past v's end, are not read.
        unsafe { V::load_masked(V::mask(&(0..v.len()), r), v.as_ptr().wrapping_add(L * r)) }
    })
}

/// The first T steps of a buffer, R registers of L lanes each (whose length the compiler
/// then knows).
#[inline(always)]
fn by_step<const L: usize, const R: usize>(buf: &mut [f64], t_len: usize) -> &mut [[[f64; L]; R]] {
    &mut buf.as_chunks_mut::<L>().0.as_chunks_mut::<R>().0[..t_len]
}

/// Adds register r's lanes in `mask` to the values of `v` from state L r.
#[inline(always)]
fn add_into<const L: usize, V: Register<L>>(v: &mut [f64], x: V, r: usize, mask: V::Mask) {
    // SAFETY: `mask` holds only lanes inside `v`.
    unsafe { x.add_into(mask, v.as_mut_ptr().wrapping_add(L * r)) }
}

/// Register r of the column at `column`: its lanes in `valid` (states below N), zero in
/// the others, or the whole register where [`whole_registers`] (the lanes past N hold the
/// tables' padding, finite, and meet zero band entries and zero posteriors). Masks cost
/// AVX2 a rebuilt mask vector per load and a test per add, a tenth of the instructions of
/// a backward step.
///
/// # Safety
/// `column` must start a column of the tables (or of counts in their layout).
#[inline(always)]
unsafe fn column_register<const L: usize, V: Register<L>>(valid: V::Mask, column: *const f64, r: usize) -> V {
    let at = column.wrapping_add(L * r);
    // SAFETY: the lanes read are inside the column (see `whole_registers`).
    unsafe {
        if whole_registers::<L>() {
            V::load(&*at.cast::<[f64; L]>())
        } else {
            V::load_masked(valid, at)
        }
    }
}

/// Adds the posteriors `gamma` to the column of counts at `column`: whole registers where
/// [`whole_registers`], else each register's lanes in `inside` (those inside the stride).
///
/// # Safety
/// `column` must start a column of counts in the tables' layout, and nothing else may
/// reference it.
#[inline(always)]
unsafe fn add_column<const L: usize, V: Register<L>, const R: usize>(
    column: *mut f64,
    gamma: &[V; R],
    inside: &[V::Mask; R],
) {
    for r in 0..R {
        let at = column.wrapping_add(L * r);
        // SAFETY: as for `column_register`.
        unsafe {
            if whole_registers::<L>() {
                let x = &mut *at.cast::<[f64; L]>();
                V::load(x).add(gamma[r]).store(x);
            } else {
                gamma[r].add_into(inside[r], at);
            }
        }
    }
}

/// Each step's emissions, R registers of them (zero in closed states and past N).
trait Emit<const L: usize, V: Register<L>, const R: usize> {
    fn step(&self, t: usize) -> [V; R];
}

/// The product of the columns of `table` starting at `columns` (register r's lanes from
/// each column's state L r), in the lanes of `mask`, zero elsewhere: in four partial
/// products, columns c, c + 4, ..., as one chain of dependent multiplies over dozens of
/// streams would wait on each in turn.
///
/// # Safety
/// The lanes in `mask` must be inside every column.
#[inline(always)]
unsafe fn product<const L: usize, V: Register<L>>(mask: V::Mask, table: &[f64], columns: &[usize], r: usize) -> V {
    // No closure for the loads: one too large to be inlined would be a function without
    // the caller's target features, each intrinsic in it a call.
    let base = table.as_ptr().wrapping_add(L * r);
    let one = V::splat(1.0);
    let (mut v0, mut v1, mut v2, mut v3) = (one, one, one, one);
    let quads = columns.len() / 4 * 4;
    for c in (0..quads).step_by(4) {
        // SAFETY: passed on from the caller.
        unsafe {
            v0 = v0.mul(V::load_masked(mask, base.wrapping_add(columns[c])));
            v1 = v1.mul(V::load_masked(mask, base.wrapping_add(columns[c + 1])));
            v2 = v2.mul(V::load_masked(mask, base.wrapping_add(columns[c + 2])));
            v3 = v3.mul(V::load_masked(mask, base.wrapping_add(columns[c + 3])));
        }
    }
    for &at in &columns[quads..] {
        // SAFETY: as above.
        v0 = v0.mul(unsafe { V::load_masked(mask, base.wrapping_add(at)) });
    }
    v0.mul(v1).mul(v2.mul(v3)).keep(mask)
}

/// The E-step's emissions: the product of every stream's column gathered before the
/// passes into `e`, or with one stream and no pace band the table's column itself.
struct Emission<'a, const L: usize, V: Register<L>, const R: usize> {
    direct: bool,
    /// The lanes of states below N.
    valid: &'a [V::Mask; R],
    table: &'a [f64],
    /// Where each step's column starts in `table` (one stream).
    columns: &'a [usize],
    /// (T) R registers of the gathered products each, where not direct.
    e: &'a [[[f64; L]; R]],
}

impl<const L: usize, V: Register<L>, const R: usize> Emit<L, V, R> for Emission<'_, L, V, R> {
    #[inline(always)]
    fn step(&self, t: usize) -> [V; R] {
        let mut x = [V::zero(); R];
        for (r, x) in x.iter_mut().enumerate() {
            *x = if self.direct {
                // SAFETY: each step's column starts a column of the table.
                unsafe { column_register(self.valid[r], self.table.as_ptr().wrapping_add(self.columns[t]), r) }
            } else {
                V::load(&self.e[t][r])
            };
        }
        x
    }
}

/// Scoring's emissions with one stream and no pace band: the table's columns as they
/// stand.
struct Column<'a, const L: usize, V: Register<L>, const R: usize> {
    valid: &'a [V::Mask; R],
    table: &'a [f64],
    first: usize,
    stride: usize,
    /// Each inside the alphabet.
    symbols: &'a [crate::core::hmm::Symbol],
}

impl<const L: usize, V: Register<L>, const R: usize> Emit<L, V, R> for Column<'_, L, V, R> {
    #[inline(always)]
    fn step(&self, t: usize) -> [V; R] {
        let at = self
            .table
            .as_ptr()
            .wrapping_add(self.first + self.symbols[t] as usize * self.stride);
        let mut x = [V::zero(); R];
        for (r, x) in x.iter_mut().enumerate() {
            // SAFETY: the symbol's column is in the table.
            *x = unsafe { column_register(self.valid[r], at, r) };
        }
        x
    }
}

/// Whether every lane is below `bound`: one comparison per register where a sum over the
/// lanes would take a chain of shuffles. Only then can their sum be below
/// [`RESCALE_BELOW`], or zero.
#[inline(always)]
fn all_below<const L: usize, V: Register<L>, const R: usize>(x: &[V; R], bound: f64) -> bool {
    let largest = x[1..].iter().fold(x[0], |m, v| m.max(*v));
    !largest.any_at_least(V::splat(bound))
}

/// The largest a backward variable scaled to a normaliser of 1 may be: beyond, where the
/// forward variables are nearly zero in the states of the backward's mass, the steps
/// below take their normalisers one by one as before.
const UNIT_BELOW: f64 = 1e200;

/// What a forward step needs of the model: the incoming band's columns, in registers.
struct Steps<'a, const L: usize, V: Register<L>, const R: usize> {
    shifts: &'a V::Shifts,
    into: &'a [[V; R]; WIDEST],
    jump: usize,
}

impl<const L: usize, V: Register<L>, const R: usize> Steps<'_, L, V, R> {
    /// The forward recursion of T steps from alpha_0 = `a`, the emissions of step t's
    /// registers from `emission`: passes each alpha_t to `keep`, after its
    /// rescaling (and whether there was one), and multiplies the rescalings' factors into
    /// `log_p`. Returns alpha_{T-1}, or None where the variables vanish (the model cannot
    /// produce the sequence).
    #[inline(always)]
    fn forward(
        &self,
        mut a: [V; R],
        t_len: usize,
        emission: &impl Emit<L, V, R>,
        log_p: &mut LnProduct,
        mut keep: impl FnMut(usize, &[V; R], bool),
    ) -> Option<[V; R]> {
        let jump = self.jump;
        for t in 1..t_len {
            let mut scaled = false;
            if all_below(&a, RESCALE_BELOW) {
                let sum = total(&a);
                if sum <= 0.0 {
                    return None;
                }
                if sum < RESCALE_BELOW {
                    log_p.mul(sum);
                    divide(&mut a, sum);
                    scaled = true;
                }
            }
            keep(t - 1, &a, scaled);
            let et = emission.step(t);
            // A loop, not a closure: one that is not inlined has none of the caller's
            // target features, and each intrinsic in it becomes a call.
            let mut next = [V::zero(); R];
            for (r, x) in next.iter_mut().enumerate() {
                // The unshifted term first: it needs no shift, so the chain of fused
                // multiply-adds, the recursion's critical path, starts sooner.
                let mut s = a[r].mul(self.into[jump][r]);
                for (k, column) in self.into[..jump].iter().enumerate() {
                    s = up(self.shifts, &a, r, jump - k).mul_add(column[r], s);
                }
                *x = s.mul(et[r]);
            }
            a = next;
        }
        keep(t_len - 1, &a, false);
        Some(a)
    }

    /// ln of the forward algorithm's value over T steps: from the start weights, to the
    /// end weights.
    #[inline(always)]
    fn score(&self, start: &[V; R], end: &[V; R], t_len: usize, emission: &impl Emit<L, V, R>) -> f64 {
        let mut log_p = LnProduct::new();
        let e0 = emission.step(0);
        let a0: [V; R] = each(V::zero(), |r| start[r].mul(e0[r]));
        let Some(a) = self.forward(a0, t_len, emission, &mut log_p, |_, _, _| {}) else {
            return f64::NEG_INFINITY;
        };
        let end_sum = dot(&a, end);
        if end_sum <= 0.0 {
            return f64::NEG_INFINITY;
        }
        log_p.mul(end_sum);
        log_p.value()
    }
}

/// ln P(O | λ) of a model of one stream and no pace band by the forward recursion with
/// its states across registers, as the E-step runs it, where its probabilities need no
/// underflow checks (as the emission tables say) and a register type here
/// takes the model (see [`takes`]); None otherwise, and where a symbol is outside the
/// alphabet. It runs a fraction of the instructions of the forward pass a state at a
/// time (`DiscreteHmm::forward_band`). Other models keep that pass, which works out the
/// open states alone: with a pace band the registers' masks, and with the default's many
/// streams the products over every state of a register, made scoring slower
/// (the history of docs/BENCHMARKS.md).
pub(in crate::core::hmm) fn log_likelihood(m: &DiscreteHmm, o: &Observations) -> Option<f64> {
    if !m.b.unchecked() || o.is_empty() || m.symbols().len() != 1 || m.topology.pace.is_some() {
        return None;
    }
    let kind = Kind::ALL.into_iter().find(|&k| takes(k, m))?;
    if m.check_observation(o).is_err() {
        return None;
    }
    // SAFETY: `takes` checked the CPU and the model, and every symbol has its column.
    Some(match kind {
        Kind::Avx512 => unsafe { for_registers!(m.n(), m.band_width(), 8, log_likelihood_avx512(m, o)) },
        Kind::Avx2 => unsafe { for_registers!(m.n(), m.band_width(), 4, log_likelihood_avx2(m, o)) },
    })
}

#[target_feature(enable = "avx512f")]
unsafe fn log_likelihood_avx512<B: Width, const R: usize>(m: &DiscreteHmm, o: &Observations, width: B) -> f64 {
    // SAFETY: passed on from the caller.
    unsafe { log_likelihood_on::<B, Avx512, 8, R>(m, o, width) }
}

#[target_feature(enable = "avx2,fma")]
unsafe fn log_likelihood_avx2<B: Width, const R: usize>(m: &DiscreteHmm, o: &Observations, width: B) -> f64 {
    // SAFETY: passed on from the caller.
    unsafe { log_likelihood_on::<B, Avx2, 4, R>(m, o, width) }
}

/// # Safety
/// As for [`add_all`], with one stream and every symbol inside its alphabet.
#[inline(always)]
unsafe fn log_likelihood_on<B: Width, V: Register<L>, const L: usize, const R: usize>(
    m: &DiscreteHmm,
    o: &Observations,
    width: B,
) -> f64 {
    let (n, w) = (m.n(), width.get());
    let valid: [V::Mask; R] = std::array::from_fn(|r| V::mask(&(0..n), r));
    let into = band_columns::<L, V, R>(&m.band, n, w);
    let (start, end) = (states::<L, V, R>(&m.pi), states::<L, V, R>(&m.end));
    let shifts = V::shifts();
    let steps = Steps {
        shifts: &shifts,
        into: &into,
        jump: w - 1,
    };
    let column = Column {
        valid: &valid,
        table: m.b.table(),
        first: m.b.column_start(0, 0),
        stride: m.b.stride(),
        symbols: o.as_slice(),
    };
    steps.score(&start, &end, o.len(), &column)
}

/// Adds the expected counts of every sequence, one at a time, to `acc` (as
/// [`Accumulator::add_all`] does); returns the sum of their log-likelihoods.
///
/// # Safety
/// The CPU must have V's features, and V's kind must [`take`](takes) `m`'s E-step; R is
/// ⌈N / L⌉; every symbol is inside its stream's alphabet.
#[inline(always)]
unsafe fn add_all<B: Width, V: Register<L>, const L: usize, const R: usize>(
    acc: &mut Accumulator,
    m: &DiscreteHmm,
    sequences: &[&Observations],
    width: B,
) -> f64 {
    let (n, w) = (acc.n, width.get());
    debug_assert!(n.div_ceil(L) == R && w <= V::MAX_WIDTH);
    let jump = w - 1;
    let shifts = V::shifts();
    let valid: [V::Mask; R] = std::array::from_fn(|r| V::mask(&(0..n), r));
    // Counts are added over a column's whole stride (the posteriors past N are zero): a
    // step's store under a mask cannot be forwarded to the next step's load of the same
    // column, which a stream's symbol often repeats; a whole register's can.
    let stride = m.b.stride();
    let inside: [V::Mask; R] = std::array::from_fn(|r| V::mask(&(0..stride), r));
    // The counts are in the tables' layout: a column of the table is one of them.
    assert_eq!(acc.emit.len(), m.b.table().len(), "counts in another layout");
    let into = band_columns::<L, V, R>(&m.band, n, w);
    let out = band_columns::<L, V, R>(&acc.out, n, w);
    let (start, end) = (states::<L, V, R>(&m.pi), states::<L, V, R>(&m.end));
    let zero = [V::zero(); R];
    let (mut xi, mut pi) = ([zero; WIDEST], zero);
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
            if buf.len() < t_len * R * L {
                buf.resize(t_len * R * L, 0.0);
            }
        }
        let alpha = by_step::<L, R>(&mut buffers.alpha, t_len);
        let e = by_step::<L, R>(&mut buffers.e, t_len);

        // (T, streams): where each step's column of each stream starts, found once for
        // the emissions and the counts (and for every register of them).
        let columns = &mut buffers.columns;
        columns.clear();
        if streams == 1 {
            // From the symbols as a slice: a step's slice and the stream's base looked up
            // at every step were 5% of a fit at k = 1.
            let (first, stride) = (m.b.column_start(0, 0), m.b.stride());
            columns.extend(o.as_slice().iter().map(|&s| first + s as usize * stride));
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
        let columns = &buffers.columns[..t_len * streams];
        let columns_at = |t: usize| &columns[t * streams..][..streams];
        // Emissions: the product of each stream's column, zero in closed states; with one
        // stream and no pace band, read from the table's columns as they stand.
        let direct = streams == 1 && pace.is_none();
        let gathered = if direct { 0..0 } else { 0..t_len };
        for t in gathered {
            let (open, step) = (pace::open(pace.as_ref(), t, n), columns_at(t));
            for r in 0..R {
                let mask = V::and(V::mask(&open, r), valid[r]);
                // SAFETY: the mask holds states below N, inside each column.
                unsafe { product::<L, V>(mask, table, step, r) }.store(&mut e[t][r]);
            }
        }
        let emission = Emission {
            direct,
            valid: &valid,
            table,
            columns,
            e,
        };

        // Forward, keeping every step's variables for the backward pass, and which of
        // them were rescaled.
        let rescaled = &mut buffers.rescaled;
        rescaled.clear();
        // One more, never set: the backward pass asks after step t + 1 at the last step.
        rescaled.resize(t_len + 1, false);
        let e0 = emission.step(0);
        let a0: [V; R] = each(V::zero(), |r| start[r].mul(e0[r]));
        let steps = Steps {
            shifts: &shifts,
            into: &into,
            jump,
        };
        let last = t_len - 1;
        let kept = steps.forward(a0, t_len, &emission, &mut log_p, |t, a, scaled| {
            if scaled {
                rescaled[t] = true;
            }
            for r in 0..R {
                a[r].store(&mut alpha[t][r]);
            }
        });
        // Zero where the variables vanished.
        let end_sum = kept.map_or(0.0, |a| dot(&a, &end));
        if end_sum <= 0.0 {
            impossible = true;
            continue;
        }
        log_p.mul(end_sum);

        // Backward, with the posteriors of each step (see `Accumulator::add_lanes`). A
        // step's normaliser, alpha_t · beta_t, is the same at every step (the sequence's
        // likelihood) but for the rescalings: where the forward pass rescaled alpha_{t+1},
        // or this pass rescales beta_{t+1} or restarts, it moves by their factors. So
        // where it is taken, beta is scaled by its inverse, making it 1 until the next
        // rescaling, and the steps in between need neither the sum over the states nor
        // the division.
        let rescaled = &buffers.rescaled[..t_len + 1];
        let mut unit = false;
        let mut f = zero;
        // At the last step: the end weights where the emissions are not zero, sum 1.
        let e_last = emission.step(last);
        let mut beta: [V; R] = each(V::zero(), |r| end[r].keep(e_last[r].nonzero()));
        let s = total(&beta);
        if s > 0.0 && s.is_finite() {
            divide(&mut beta, s);
        }
        for t in (0..t_len).rev() {
            let et = emission.step(t);
            // f shifted down by 0..w states, for beta and for the transitions' counts.
            let mut shifted = shifted_down(&shifts, &f, w);
            if t != last {
                beta = each(V::zero(), |r| {
                    let mut s = shifted[0][r].mul(out[0][r]);
                    for (d, column) in out[..w].iter().enumerate().skip(1) {
                        s = shifted[d][r].mul_add(column[r], s);
                    }
                    s.keep(et[r].nonzero())
                });
            }
            let mut a: [V; R] = each(V::zero(), |r| V::load(&alpha[t][r]));
            // Alpha_t, scaled by the normaliser's inverse where it is not 1.
            let mut weights = a;
            let mut gamma: [V; R] = each(V::zero(), |r| a[r].mul(beta[r]));
            let mut adds = true;
            if !unit || rescaled[t + 1] {
                let mut norm = dot(&a, &beta);
                // A restart rescales alpha_t as the forward pass did not: the next step's
                // normaliser moves by its factor too.
                let restarted = norm < NORM_BELOW;
                if restarted {
                    norm = restart(&mut a, &mut beta, &mut f);
                    shifted = shifted_down(&shifts, &f, w);
                }
                // See `add_lanes`: a subnormal normaliser adds nothing.
                let inv = if norm >= f64::MIN_POSITIVE && norm.is_finite() {
                    1.0 / norm
                } else {
                    0.0
                };
                adds = inv != 0.0;
                let inv_v = V::splat(inv);
                weights = each(V::zero(), |r| a[r].mul(inv_v));
                gamma = each(V::zero(), |r| weights[r].mul(beta[r]));
                // Scaled, beta must stay inside f64's range: from here its largest lane
                // only shrinks until the next rescaling.
                let scaled: [V; R] = each(V::zero(), |r| beta[r].mul(inv_v));
                unit = !restarted && adds && all_below(&scaled, UNIT_BELOW);
                if unit {
                    beta = scaled;
                }
            }
            if t == 0 {
                for r in 0..R {
                    pi[r] = pi[r].add(gamma[r]);
                }
            }
            if adds {
                // One stream's column straight: the loop over a slice of one made the
                // workload's fits at k = 20 some 10% slower.
                if streams == 1 {
                    // SAFETY: a column of the table starts there, and of the counts.
                    unsafe { add_column(acc.emit.as_mut_ptr().wrapping_add(columns[t]), &gamma, &inside) };
                } else {
                    for &at in columns_at(t) {
                        // SAFETY: as above.
                        unsafe { add_column(acc.emit.as_mut_ptr().wrapping_add(at), &gamma, &inside) };
                    }
                }
            }
            // f holds e_{t+1} ⊙ beta_{t+1}: zero at the last step. The transition itself,
            // the same at every step, multiplies the sums once at the end.
            for r in 0..R {
                for (d, column) in xi[..w].iter_mut().enumerate() {
                    column[r] = weights[r].mul_add(shifted[d][r], column[r]);
                }
            }
            if t == 0 {
                break;
            }
            if all_below(&beta, RESCALE_BELOW) {
                let s = total(&beta);
                if s > 0.0 && s < RESCALE_BELOW {
                    divide(&mut beta, s);
                    unit = false;
                }
            }
            f = each(V::zero(), |r| et[r].mul(beta[r]));
        }
    }
    // Back to the accumulator's layouts: (N) starts and the (N, w) band of transitions.
    for r in 0..R {
        add_into(&mut acc.pi, pi[r], r, valid[r]);
    }
    let mut lanes = [0.0f64; L];
    for (d, column) in xi[..w].iter().enumerate() {
        for (r, &v) in column.iter().enumerate() {
            v.mul(out[d][r]).store(&mut lanes);
            for (i, &x) in lanes.iter().enumerate().take(n.saturating_sub(L * r)) {
                acc.trans[(L * r + i) * w + d] += x;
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
#[inline(always)]
fn restart<const L: usize, V: Register<L>, const R: usize>(a: &mut [V; R], beta: &mut [V; R], f: &mut [V; R]) -> f64 {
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
