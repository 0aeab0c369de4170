//! The emission matrices B_s of a multi-stream model, laid out for the forward pass.
//!
//! One step's emission probabilities are a product over S streams: b_j(o_t) = Π_s B_s[j, o_t,s].
//! With one-channel codebooks S is 2C + 2 (46 for the glove), so this product, not the
//! Bakis band's N·3 multiply-adds, is most of the cost of scoring. The tables are stored
//! transposed, (K_s, stride) per stream and all streams in one allocation, so that the
//! column for one symbol is contiguous; the stride is N rounded up to [`LANES`] so that
//! the product can run over whole blocks of states held in registers, one column load
//! per stream and block.

use std::ops::Range;

use super::alphabet::UsedSymbols;
use super::ln_product::LnProduct;
use super::{Symbol, MAX_STATES};

/// States per register block; strides are multiples of it.
const LANES: usize = 4;

/// Whether registers of L lanes tile every column from its start without crossing its
/// stride, whatever N: they do where L divides [`LANES`] (AVX2's four lanes). Then a
/// column can be read and written a whole register at a time, with no masks.
pub(super) const fn whole_registers<const L: usize>() -> bool {
    LANES.is_multiple_of(L)
}

/// States whose products are accumulated together: 16 f64 accumulators fit the 16 vector
/// registers of SSE2 and AVX2 with room for the loads.
const BLOCK: usize = 16;

/// Forward variables, and a step's product in [`Emissions::product_checked`], are rescaled
/// when they have fallen below this, keeping them inside f64's range.
pub(super) const RESCALE_BELOW: f64 = 1e-50;

/// Streams multiplied between checks of a product against [`RESCALE_BELOW`]: 4
/// probabilities of at least 1e-50 each cannot take a product from 1e-50 past f64's least
/// normal value (2.2e-308).
const RESCALE_STREAMS: usize = 4;

/// ln of the least product that needs no check: the forward passes keep their state's sum
/// at [`RESCALE_BELOW`] = 1e-50 or more, so a step's product of at least 1e-250 leaves it
/// at 1e-300 or more, inside f64's normal range. (The per-stream minima of the default's
/// 46 streams multiply to 1e-100 to 1e-220 in the glove models of `cargo bench --bench
/// scaling`, taught 1 to 100 examples.)
const LN_UNCHECKED_FLOOR: f64 = -575.6; // ln 1e-250

/// Whether a product of `factors`, each in (0, 1], is at least e^[`LN_UNCHECKED_FLOOR`],
/// usually without a logarithm (one per stream at each M-step was some 3% of a fit on the
/// peers' workload).
fn at_least_floor(factors: impl Iterator<Item = f64>) -> bool {
    factors.collect::<LnProduct>().at_least(LN_UNCHECKED_FLOOR)
}

/// The emission tables of every stream of one model.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Emissions {
    /// Number of states N.
    n: usize,
    /// N rounded up to a multiple of [`LANES`]; entries past N are 0.
    stride: usize,
    /// Alphabet size K_s per stream.
    symbols: Vec<usize>,
    /// Start of stream s's (K_s, stride) table in `p`.
    base: Vec<usize>,
    /// Per stream, 0 for a whole table; in tables restricted to the symbols some training
    /// sequences use ([`Self::restrict`]), the number of unused symbols its last column
    /// stands for. That column is never observed; the M-step gives it their prior mass.
    lumped: Vec<usize>,
    /// p[base[s] + k * stride + j] = P(symbol k | state j) in stream s.
    p: Vec<f64>,
    /// Per stream, its least positive probability (1 where it has none): what bounds a
    /// product from below. Current whenever `unchecked` is set.
    least: Vec<f64>,
    /// True when no step's product of positive probabilities can fall below 1e-250, so
    /// that [`Self::product`] can skip its underflow checks. Set by [`Self::refresh`] and
    /// [`Self::reestimate`]; any other change to a row clears it, so a stale value only
    /// costs speed.
    unchecked: bool,
}

impl Emissions {
    /// Uniform emissions over each stream's alphabet.
    pub(super) fn uniform(n: usize, symbols: &[usize]) -> Self {
        let stride = n.div_ceil(LANES) * LANES;
        let mut base = Vec::with_capacity(symbols.len());
        let mut len = 0;
        for &k in symbols {
            base.push(len);
            len += k * stride;
        }
        let mut p = vec![0.0; len];
        for (&from, &k) in base.iter().zip(symbols) {
            for column in p[from..from + k * stride].chunks_exact_mut(stride) {
                column[..n].fill(1.0 / k as f64);
            }
        }
        // What `refresh` would find, without reading the tables: every entry is 1 / K_s.
        let least: Vec<f64> = symbols.iter().map(|&k| 1.0 / k as f64).collect();
        Self {
            n,
            stride,
            symbols: symbols.to_vec(),
            base,
            lumped: vec![0; symbols.len()],
            p,
            unchecked: at_least_floor(least.iter().copied()),
            least,
        }
    }

    /// The columns of the symbols `used` names, in its order, and after them, in each
    /// stream that has unused symbols, one column holding their total probability.
    pub(super) fn restrict(&self, used: &UsedSymbols) -> Self {
        let symbols: Vec<usize> = (0..self.symbols.len())
            .map(|s| used.used(s).len() + usize::from(used.unused(s) > 0))
            .collect();
        let mut e = Self::uniform(self.n, &symbols);
        for s in 0..symbols.len() {
            let kept = used.used(s);
            for (to, &from) in kept.iter().enumerate() {
                let (at, from) = (e.column_start(s, to), self.column_start(s, from as usize));
                e.p[at..at + self.stride].copy_from_slice(&self.p[from..from + self.stride]);
            }
            e.lumped[s] = used.unused(s);
            if e.lumped[s] > 0 {
                let at = e.column_start(s, kept.len());
                for j in 0..self.n {
                    let total: f64 = (0..self.symbols[s]).map(|k| self.get(s, j, k)).sum::<f64>()
                        - kept.iter().map(|&k| self.get(s, j, k as usize)).sum::<f64>();
                    e.p[at + j] = total.max(0.0);
                }
            }
        }
        e.refresh();
        e
    }

    /// Takes back the rows of `restricted` (from [`Self::restrict`] with the same `used`)
    /// whose bit is set in `updated[s]`: used symbols get their re-estimated values and the
    /// unused ones share the last column's mass equally, as each had the same prior. Rows
    /// never re-estimated keep their values.
    pub(super) fn absorb(&mut self, restricted: &Emissions, used: &UsedSymbols, updated: &[u64]) {
        for (s, &mask) in updated.iter().enumerate() {
            let kept = used.used(s);
            let lumped = used.unused(s);
            for j in (0..self.n).filter(|&j| mask >> j & 1 == 1) {
                let rest = if lumped > 0 {
                    restricted.get(s, j, kept.len()) / lumped as f64
                } else {
                    0.0
                };
                for k in 0..self.symbols[s] {
                    let at = self.column_start(s, k) + j;
                    self.p[at] = rest;
                }
                for (from, &k) in kept.iter().enumerate() {
                    let at = self.column_start(s, k as usize) + j;
                    self.p[at] = restricted.get(s, j, from);
                }
            }
        }
        self.refresh();
    }

    /// Where the column of `symbol` in `stream` starts: N entries, one per state, in `p`
    /// and in a table from [`Self::zeros`].
    #[inline]
    pub(super) fn column_start(&self, stream: usize, symbol: usize) -> usize {
        self.base[stream] + symbol * self.stride
    }

    /// Entries per column: N rounded up to a multiple of 4, zero past N.
    pub(super) fn stride(&self) -> usize {
        self.stride
    }

    /// Every stream's table, columns at [`Self::column_start`], `stride` entries apart.
    pub(super) fn table(&self) -> &[f64] {
        &self.p
    }

    /// Alphabet size of each stream.
    pub(super) fn symbols(&self) -> &[usize] {
        &self.symbols
    }

    /// B_s[j, k].
    pub(super) fn get(&self, stream: usize, state: usize, symbol: usize) -> f64 {
        self.p[self.column_start(stream, symbol) + state]
    }

    /// Row j of B_s: state j's distribution over stream s's symbols.
    pub(super) fn row(&self, stream: usize, state: usize) -> Vec<f64> {
        (0..self.symbols[stream]).map(|k| self.get(stream, state, k)).collect()
    }

    /// Replaces row j of B_s; [`Self::refresh`] re-enables the unchecked product after.
    pub(super) fn set_row(&mut self, stream: usize, state: usize, row: &[f64]) {
        assert_eq!(row.len(), self.symbols[stream], "row length differs from the alphabet");
        for (k, &p) in row.iter().enumerate() {
            let at = self.column_start(stream, k) + state;
            self.p[at] = p;
        }
        self.unchecked = false;
    }

    /// Blends each state's distribution over stream s's symbols with its image under the
    /// row-stochastic (K, K) `kernel`: row_j ← normalised((1 - weight) row_j + weight
    /// row_j·K). Column by column over the states, which are contiguous here, with the
    /// additions of each entry in the order of the row-by-row definition (so the same
    /// values to the last bit); [`Self::refresh`] re-enables the unchecked product after.
    pub(super) fn smooth(&mut self, stream: usize, kernel: &[f64], weight: f64) {
        let (n, k, stride) = (self.n, self.symbols[stream], self.stride);
        assert_eq!(kernel.len(), k * k, "kernel must be K x K");
        let table = &mut self.p[self.base[stream]..][..k * stride];
        let old = table.to_vec();
        for (out, col) in table.chunks_exact_mut(stride).zip(old.chunks_exact(stride)) {
            for j in 0..n {
                out[j] = (1.0 - weight) * col[j];
            }
        }
        for (col, row) in old.chunks_exact(stride).zip(kernel.chunks_exact(k)) {
            for (out, &kv) in table.chunks_exact_mut(stride).zip(row) {
                for j in 0..n {
                    out[j] += weight * col[j] * kv;
                }
            }
        }
        let mut sums = [0.0f64; MAX_STATES];
        for out in table.chunks_exact(stride) {
            for j in 0..n {
                sums[j] += out[j];
            }
        }
        for out in table.chunks_exact_mut(stride) {
            for j in 0..n {
                // As `normalize`: a row summing to zero is left alone.
                if sums[j] > 0.0 && sums[j].is_finite() {
                    out[j] /= sums[j];
                }
            }
        }
        self.unchecked = false;
    }

    /// Recomputes what the tables' values decide: whether products need underflow checks.
    pub(super) fn refresh(&mut self) {
        for s in 0..self.symbols.len() {
            let table = &self.p[self.base[s]..][..self.symbols[s] * self.stride];
            // Zeros (padding, and symbols a state cannot emit) make a product 0, which
            // is exact, so only the least positive entry bounds it. Branch-free and one
            // minimum per lane of a column, not one chain through the table: this runs
            // after every smoothing.
            let mut lanes = [1.0f64; LANES];
            for chunk in table.chunks_exact(LANES) {
                for (l, &p) in lanes.iter_mut().zip(chunk) {
                    let v = if p > 0.0 { p } else { 1.0 };
                    *l = if v < *l { v } else { *l };
                }
            }
            self.least[s] = lanes.iter().copied().fold(1.0, f64::min);
        }
        self.unchecked = at_least_floor(self.least.iter().copied());
    }

    /// Whether a product of every stream needs no underflow checks (see `unchecked`).
    pub(super) fn unchecked(&self) -> bool {
        self.unchecked
    }

    /// Whether a product of every stream and, once more, each of `extra` (see
    /// [`Self::product_with`]) may skip its underflow checks.
    pub(super) fn unchecked_with(&self, extra: &[usize]) -> bool {
        self.unchecked && at_least_floor(self.least.iter().chain(extra.iter().map(|&s| &self.least[s])).copied())
    }

    /// A table of zeros in this layout, for expected counts (see [`Self::reestimate`]).
    pub(super) fn zeros(&self) -> Vec<f64> {
        vec![0.0; self.p.len()]
    }

    /// Adds `weights` (one per state, zero past N) to the counts, in a table from
    /// [`Self::zeros`], of the symbols of one step: a contiguous vector per stream.
    #[inline]
    pub(super) fn accumulate(&self, counts: &mut [f64], step: &[Symbol], weights: &[f64; MAX_STATES]) {
        let weights = &weights[..self.stride];
        for (s, &sym) in step.iter().enumerate() {
            let from = self.column_start(s, sym as usize);
            let column = &mut counts[from..from + self.stride];
            for (c, w) in column.chunks_exact_mut(LANES).zip(weights.chunks_exact(LANES)) {
                for l in 0..LANES {
                    c[l] += w[l];
                }
            }
        }
    }

    /// The M-step: every row becomes its expected counts plus `prior`, normalised (a
    /// lumped column, see [`Self::restrict`], gets `prior` once for each symbol it stands
    /// for). A row whose counts sum to `min_visits` or less keeps its values when there is
    /// no prior. Sets bit j of `updated[s]` for each row j of stream s it re-estimated, and
    /// refreshes the underflow flag on the way, as [`Self::refresh`] would.
    pub(super) fn reestimate(&mut self, counts: &[f64], prior: f64, min_visits: f64, updated: &mut [u64]) {
        // In registers for one stream, whose columns are many and long passes: on the
        // peers' workload a fit takes 6-10% less time with AVX-512, and with AVX2 the
        // M-step of the emissions went from 15% to 8% of a BasicMotions fit of paper-b
        // at k = 1 (the portable loop's selects and minima stay scalar). The default's
        // dozens of streams have a few columns each, and `cargo bench --bench scaling`
        // taught them no faster so (teaching 20-100 examples of a glove gesture measured
        // 4-10% dearer with AVX-512, within this VM's spread of a run or two).
        #[cfg(target_arch = "x86_64")]
        if self.symbols.len() == 1 {
            use super::register::{Avx2, Avx512, Register};
            if Avx512::available() {
                // SAFETY: the CPU has AVX-512F.
                unsafe { self.reestimate_avx512(counts, prior, min_visits, updated) };
                return;
            }
            if Avx2::available() {
                // SAFETY: the CPU has AVX2 and FMA.
                unsafe { self.reestimate_avx2_registers(counts, prior, min_visits, updated) };
                return;
            }
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2.
            unsafe { self.reestimate_avx2(counts, prior, min_visits, updated) };
            return;
        }
        self.reestimate_portable(counts, prior, min_visits, updated);
    }

    /// The portable loop compiled for AVX2: four states to a register where the baseline
    /// x86-64 target has two.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn reestimate_avx2(&mut self, counts: &[f64], prior: f64, min_visits: f64, updated: &mut [u64]) {
        self.reestimate_portable(counts, prior, min_visits, updated);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn reestimate_avx512(&mut self, counts: &[f64], prior: f64, min_visits: f64, updated: &mut [u64]) {
        self.reestimate_registers::<8, super::register::Avx512, 1>(counts, prior, min_visits, updated);
    }

    /// Two registers at a time: the sums over a stream's columns are chains of dependent
    /// additions, and two of them overlap.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn reestimate_avx2_registers(&mut self, counts: &[f64], prior: f64, min_visits: f64, updated: &mut [u64]) {
        self.reestimate_registers::<4, super::register::Avx2, 2>(counts, prior, min_visits, updated);
    }

    /// [`Self::reestimate_portable`] L states to a register, B registers at a time,
    /// multiplying by each state's reciprocal total where it divides. Each state's sums
    /// add its symbols in the portable loop's order, whatever L and B.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn reestimate_registers<const L: usize, V: super::register::Register<L>, const B: usize>(
        &mut self,
        counts: &[f64],
        prior: f64,
        min_visits: f64,
        updated: &mut [u64],
    ) {
        assert_eq!(counts.len(), self.p.len(), "counts in another layout");
        let (n, stride) = (self.n, self.stride);
        let (zero, one, prior_v) = (V::zero(), V::splat(1.0), V::splat(prior));
        let (min_visits_v, infinity, tiny_v) = (V::splat(min_visits), V::splat(f64::INFINITY), V::splat(1e-290));
        for (s, (&base, &k)) in self.base.iter().zip(&self.symbols).enumerate() {
            let extra = prior * self.lumped[s].saturating_sub(1) as f64;
            let mut least = 1.0f64;
            for first in (0..stride.div_ceil(L)).step_by(B) {
                // Register b holds states L (first + b) onwards; its lanes inside the stride,
                // and of them the states below N.
                let inside: [V::Mask; B] = std::array::from_fn(|b| V::mask(&(0..stride), first + b));
                let states: [V::Mask; B] = std::array::from_fn(|b| V::mask(&(0..n), first + b));
                let at = |c: usize, b: usize| base + c * stride + L * (first + b);
                let (mut visits, mut total) = ([zero; B], [V::splat(extra); B]);
                for c in 0..k {
                    for b in 0..B {
                        // SAFETY: the lanes in `inside` are within the column.
                        let counted = unsafe { V::load_masked(inside[b], counts.as_ptr().wrapping_add(at(c, b))) };
                        visits[b] = visits[b].add(counted);
                        total[b] = total[b].add(counted.add(prior_v));
                    }
                }
                let update: [V::Mask; B] = std::array::from_fn(|b| {
                    let usable = V::and(total[b].above(zero), total[b].below(infinity));
                    let usable = V::and(states[b], usable);
                    if prior <= 0.0 {
                        V::and_not(usable, visits[b].at_most(min_visits_v))
                    } else {
                        usable
                    }
                });
                for b in 0..B {
                    updated[s] |= u64::from(V::bits(update[b])) << (L * (first + b));
                }
                // One division per state, not per entry (a vector division takes 5-16
                // cycles): within an ulp of dividing each entry, unless a total is so
                // small that its reciprocal would overflow.
                let tiny: [bool; B] = std::array::from_fn(|b| V::bits(V::and(total[b].below(tiny_v), update[b])) != 0);
                let reciprocal: [V; B] = std::array::from_fn(|b| one.div(total[b]));
                let mut low = [one; B];
                for c in 0..k {
                    for b in 0..B {
                        let to = at(c, b);
                        // SAFETY: as above, for the table and the counts alike.
                        unsafe {
                            let counted = V::load_masked(inside[b], counts.as_ptr().wrapping_add(to));
                            let old = V::load_masked(inside[b], self.p.as_ptr().wrapping_add(to));
                            let fresh = if tiny[b] {
                                counted.add(prior_v).div(total[b])
                            } else {
                                counted.add(prior_v).mul(reciprocal[b])
                            };
                            let v = V::select(update[b], fresh, old);
                            v.store_masked(inside[b], self.p.as_mut_ptr().wrapping_add(to));
                            // Zeros (and the lanes past N) count as 1.
                            let positive = V::and(v.above(zero), states[b]);
                            low[b] = low[b].min(V::select(positive, v, one));
                        }
                    }
                }
                for b in 0..B {
                    if extra > 0.0 {
                        // The lumped column, computed above as if it were one symbol.
                        let mut totals = [0.0f64; L];
                        total[b].store(&mut totals);
                        let last = at(k - 1, b);
                        for l in (0..L).filter(|&l| V::bits(update[b]) >> l & 1 == 1) {
                            self.p[last + l] = (counts[last + l] + prior + extra) / totals[l];
                        }
                    }
                    least = least.min(low[b].least());
                }
            }
            self.least[s] = least;
        }
        self.unchecked = at_least_floor(self.least.iter().copied());
    }

    #[inline(always)]
    fn reestimate_portable(&mut self, counts: &[f64], prior: f64, min_visits: f64, updated: &mut [u64]) {
        assert_eq!(counts.len(), self.p.len(), "counts in another layout");
        let (n, stride) = (self.n, self.stride);
        for (s, (&base, &k)) in self.base.iter().zip(&self.symbols).enumerate() {
            let table = base..base + k * stride;
            // The prior mass of the unused symbols beyond the lumped column's own.
            let extra = prior * self.lumped[s].saturating_sub(1) as f64;
            let mut least = 1.0f64;
            // LANES states at a time, over every column: each state's sums add its symbols
            // in order, and the sums stay in registers (a sum kept in memory across columns
            // and stored under a mask cannot be forwarded to the next column's load).
            for from in (0..stride).step_by(LANES) {
                let (mut visits, mut total) = ([0.0f64; LANES], [extra; LANES]);
                for column in counts[table.clone()].chunks_exact(stride) {
                    let c = &column[from..from + LANES];
                    for l in 0..LANES {
                        visits[l] += c[l];
                        total[l] += c[l] + prior;
                    }
                }
                let update: [bool; LANES] = std::array::from_fn(|l| {
                    from + l < n && !(visits[l] <= min_visits && prior <= 0.0) && total[l] > 0.0 && total[l].is_finite()
                });
                updated[s] |= update
                    .iter()
                    .enumerate()
                    .fold(0, |m, (l, &u)| m | u64::from(u) << (from + l));
                // One minimum per state, not a chain of dependent ones. Every step is a
                // select or a comparison the vector units do lane by lane (f64::min's NaN
                // rules would keep it scalar; no value here is NaN), so the loop vectorises.
                let mut low = [1.0f64; LANES];
                for (p, c) in self.p[table.clone()]
                    .chunks_exact_mut(stride)
                    .zip(counts[table.clone()].chunks_exact(stride))
                {
                    let (p, c) = (&mut p[from..from + LANES], &c[from..from + LANES]);
                    for l in 0..LANES {
                        let fresh = (c[l] + prior) / total[l];
                        let v = if update[l] { fresh } else { p[l] };
                        p[l] = v;
                        let v = if v > 0.0 { v } else { 1.0 };
                        low[l] = if v < low[l] { v } else { low[l] };
                    }
                }
                if extra > 0.0 {
                    // The lumped column, computed above as if it were one symbol.
                    let last = table.end - stride + from;
                    for l in (0..LANES).filter(|&l| update[l]) {
                        self.p[last + l] = (counts[last + l] + prior + extra) / total[l];
                    }
                }
                // States past N hold zeros, which count as 1.
                least = low.iter().copied().fold(least, f64::min);
            }
            self.least[s] = least;
        }
        self.unchecked = at_least_floor(self.least.iter().copied());
    }

    /// The tables of some streams alone, in the order given.
    pub(super) fn select(&self, streams: &[usize]) -> Self {
        let symbols: Vec<usize> = streams.iter().map(|&s| self.symbols[s]).collect();
        let mut e = Self::uniform(self.n, &symbols);
        for (to, &from) in streams.iter().enumerate() {
            let len = self.symbols[from] * self.stride;
            e.p[e.base[to]..][..len].copy_from_slice(&self.p[self.base[from]..][..len]);
        }
        e.refresh();
        e
    }

    /// Emission probabilities of the `states` for one step's symbols, as `out[states]` ·
    /// e^offset; returns the offset (0 unless the product had to be rescaled). `out` must
    /// hold [`Self::stride`] entries; other entries are left as they were or overwritten
    /// with junk (those of the lanes the states share, and those past N).
    #[inline]
    pub(super) fn product(&self, step: &[Symbol], states: Range<usize>, out: &mut [f64]) -> f64 {
        assert!(out.len() >= self.stride, "the product needs stride entries");
        if self.unchecked {
            self.product_unchecked(step, &[], states, out);
            0.0
        } else {
            self.product_checked(step, states, out)
        }
    }

    /// [`Self::product`] with the columns of the `extra` streams' symbols multiplied in
    /// again, once for each time a stream is named; `unchecked` is [`Self::unchecked_with`]
    /// for the same streams.
    #[inline]
    pub(super) fn product_with(
        &self,
        step: &[Symbol],
        extra: &[usize],
        unchecked: bool,
        states: Range<usize>,
        out: &mut [f64],
    ) -> f64 {
        assert!(out.len() >= self.stride, "the product needs stride entries");
        if unchecked {
            self.product_unchecked(step, extra, states, out);
            return 0.0;
        }
        let mut offset = self.product_checked(step, states.clone(), out);
        let out = &mut out[states.clone()];
        for &s in extra {
            let col = &self.p[self.column_start(s, step[s] as usize)..][states.clone()];
            out.iter_mut().zip(col).for_each(|(x, &p)| *x *= p);
            offset += rescale_if_small(out);
        }
        offset
    }

    /// The column of a single-stream model for one symbol: its emissions, with no copy.
    #[inline]
    pub(super) fn column(&self, symbol: Symbol) -> &[f64] {
        &self.p[self.column_start(0, symbol as usize)..][..self.n]
    }

    fn product_unchecked(&self, step: &[Symbol], extra: &[usize], states: Range<usize>, out: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2.
            unsafe { self.product_unchecked_avx2(step, extra, states, out) };
            return;
        }
        self.product_unchecked_portable(step, extra, states, out);
    }

    /// The portable loop compiled for AVX2: four-lane multiplies where the baseline x86-64
    /// target has two (a tenth off scoring in `cargo bench --bench scaling`).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn product_unchecked_avx2(&self, step: &[Symbol], extra: &[usize], states: Range<usize>, out: &mut [f64]) {
        self.product_unchecked_portable(step, extra, states, out);
    }

    /// Whole lanes from the one holding the first of the `states` to the one holding the
    /// last.
    #[inline(always)]
    fn product_unchecked_portable(&self, step: &[Symbol], extra: &[usize], states: Range<usize>, out: &mut [f64]) {
        let mut from = states.start / LANES * LANES;
        let end = states.end.div_ceil(LANES) * LANES;
        while from + BLOCK <= end {
            self.block::<BLOCK>(step, extra, from, out);
            from += BLOCK;
        }
        match end - from {
            0 => {}
            4 => self.block::<4>(step, extra, from, out),
            8 => self.block::<8>(step, extra, from, out),
            12 => self.block::<12>(step, extra, from, out),
            _ => unreachable!("strides are multiples of {LANES}"),
        }
    }

    /// States from..from + L: the product over all streams and, again, the `extra` ones,
    /// accumulated in registers.
    #[inline(always)]
    fn block<const L: usize>(&self, step: &[Symbol], extra: &[usize], from: usize, out: &mut [f64]) {
        let column = |s: usize, sym: Symbol| -> &[f64; L] {
            self.p[self.column_start(s, sym as usize) + from..][..L]
                .try_into()
                .expect("L entries")
        };
        let mut acc = *column(0, step[0]);
        for (s, &sym) in step.iter().enumerate().skip(1) {
            let col = column(s, sym);
            for l in 0..L {
                acc[l] *= col[l];
            }
        }
        for &s in extra {
            let col = column(s, step[s]);
            for l in 0..L {
                acc[l] *= col[l];
            }
        }
        out[from..from + L].copy_from_slice(&acc);
    }

    /// The product for tables with probabilities small enough to leave f64's range within
    /// one step (a hundred streams at 1e-3 each, or a model trained with no emission
    /// prior): every [`RESCALE_STREAMS`] streams a product that has fallen below
    /// [`RESCALE_BELOW`] is scaled back up and the scale returned.
    fn product_checked(&self, step: &[Symbol], states: Range<usize>, out: &mut [f64]) -> f64 {
        let out = &mut out[states.clone()];
        out.copy_from_slice(&self.p[self.column_start(0, step[0] as usize)..][states.clone()]);
        let mut offset = 0.0;
        for (s, &sym) in step.iter().enumerate().skip(1) {
            let col = &self.p[self.column_start(s, sym as usize)..][states.clone()];
            out.iter_mut().zip(col).for_each(|(x, &p)| *x *= p);
            if s % RESCALE_STREAMS == 0 {
                offset += rescale_if_small(out);
            }
        }
        offset
    }
}

/// Divides a partial product by its largest entry when that has fallen below
/// [`RESCALE_BELOW`]; returns the logarithm of what it divided by (0 if nothing).
fn rescale_if_small(out: &mut [f64]) -> f64 {
    let max = out.iter().copied().fold(0.0, f64::max);
    if max > 0.0 && max < RESCALE_BELOW {
        out.iter_mut().for_each(|x| *x /= max);
        max.ln()
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};

    /// Uniform tables come with the bound that reading them gives.
    #[test]
    fn uniform_tables_know_their_least_entry() {
        for (n, symbols) in [(1, vec![1]), (5, vec![64]), (9, vec![3, 1000, 7]), (16, vec![40; 46])] {
            let e = Emissions::uniform(n, &symbols);
            let mut read = e.clone();
            read.refresh();
            assert_eq!(
                (&e.least, e.unchecked),
                (&read.least, read.unchecked),
                "{n} states, {symbols:?}"
            );
        }
        assert!(!Emissions::uniform(3, &[1000; 90]).unchecked, "1e-270 needs checks");
    }

    /// The product test agrees with the sum of logarithms it stands for, on factors from
    /// 1e-300 to 1 and one to sixty of them, and at the floor's edge.
    #[test]
    fn the_floor_test_is_the_sum_of_logarithms() {
        let mut rng = StdRng::seed_from_u64(3);
        let mut both = [0; 2];
        for _ in 0..20_000 {
            let count = rng.gen_range(1..=60);
            let spread = rng.gen_range(1.0..300.0);
            let factors: Vec<f64> = (0..count).map(|_| 10f64.powf(-rng.gen_range(0.0..spread))).collect();
            let ln: f64 = factors.iter().map(|x| x.ln()).sum();
            if (ln - LN_UNCHECKED_FLOOR).abs() < 1e-9 {
                continue;
            }
            let want = ln >= LN_UNCHECKED_FLOOR;
            assert_eq!(at_least_floor(factors.iter().copied()), want, "{factors:?}: ln {ln}");
            both[usize::from(want)] += 1;
        }
        assert!(both[0] > 1000 && both[1] > 1000, "both sides drawn: {both:?}");
        assert!(at_least_floor([1e-120, 1e-120].into_iter()));
        assert!(!at_least_floor([1e-120, 1e-120, 1e-20].into_iter()));
        assert!(at_least_floor(std::iter::empty()));
    }

    /// Random tables with every probability in [lo, 1) before normalising.
    fn random(n: usize, symbols: &[usize], lo: f64, rng: &mut StdRng) -> Emissions {
        let mut e = Emissions::uniform(n, symbols);
        for (s, &k) in symbols.iter().enumerate() {
            for j in 0..n {
                let mut row: Vec<f64> = (0..k).map(|_| rng.gen_range(lo..1.0)).collect();
                let sum: f64 = row.iter().sum();
                row.iter_mut().for_each(|p| *p /= sum);
                e.set_row(s, j, &row);
            }
        }
        e.refresh();
        e
    }

    /// ln Π_s B_s[j, step_s], term by term in the log domain: the oracle.
    fn ln_product(e: &Emissions, step: &[Symbol], j: usize) -> f64 {
        step.iter()
            .enumerate()
            .map(|(s, &k)| e.get(s, j, k as usize).ln())
            .sum()
    }

    fn random_step(e: &Emissions, rng: &mut StdRng) -> Vec<Symbol> {
        e.symbols().iter().map(|&k| rng.gen_range(0..k) as Symbol).collect()
    }

    #[test]
    fn every_block_shape_multiplies_every_stream() {
        let mut rng = StdRng::seed_from_u64(1);
        // 1-64 states cover every tail after the 16-state blocks.
        for n in 1..=MAX_STATES {
            let streams = 1 + n % 9;
            let symbols: Vec<usize> = (0..streams).map(|s| 2 + (s * 7 + n) % 20).collect();
            let e = random(n, &symbols, 0.05, &mut rng);
            assert!(e.unchecked, "{n} states, {streams} streams of moderate probabilities");
            let step = random_step(&e, &mut rng);
            let mut fast = [f64::NAN; MAX_STATES];
            let mut portable = [f64::NAN; MAX_STATES];
            assert_eq!(e.product(&step, 0..e.n, &mut fast), 0.0);
            e.product_unchecked_portable(&step, &[], 0..e.n, &mut portable);
            for j in 0..n {
                let want = ln_product(&e, &step, j);
                assert!((fast[j].ln() - want).abs() < 1e-12, "state {j} of {n}");
                assert_eq!(fast[j], portable[j], "the vector and portable paths agree");
            }
        }
    }

    #[test]
    fn a_product_with_extra_streams_counts_them_again() {
        let mut rng = StdRng::seed_from_u64(5);
        for n in [1, 5, 16, 23] {
            let e = random(n, &[6, 6, 64, 32], 0.05, &mut rng);
            let step = random_step(&e, &mut rng);
            for extra in [vec![], vec![2], vec![3, 3], vec![0, 2, 2]] {
                assert!(e.unchecked_with(&extra), "moderate probabilities need no checks");
                for checked in [false, true] {
                    let mut out = [f64::NAN; MAX_STATES];
                    let offset = e.product_with(&step, &extra, !checked, 0..e.n, &mut out);
                    for j in 0..n {
                        let again: f64 = extra.iter().map(|&s| e.get(s, j, step[s] as usize).ln()).sum();
                        let want = ln_product(&e, &step, j) + again;
                        let got = out[j].ln() + offset;
                        assert!(
                            (got - want).abs() < 1e-12,
                            "{extra:?}, state {j} of {n}, checked {checked}"
                        );
                    }
                }
            }
        }
        // Counting a stream again can take a product below the floor that every stream
        // once stays above.
        let mut e = random(3, &[6, 6], 0.05, &mut rng);
        e.set_row(0, 0, &[1e-130, 0.2, 0.2, 0.2, 0.2, 0.2 - 1e-130]);
        e.refresh();
        assert!(e.unchecked && e.unchecked_with(&[]));
        assert!(!e.unchecked_with(&[0]));
    }

    #[test]
    fn products_that_would_underflow_are_checked_and_rescaled() {
        let mut rng = StdRng::seed_from_u64(2);
        // 120 streams of 200 symbols: products near 200^-120 = 1e-276, past the floor.
        let symbols = vec![200; 120];
        let e = random(7, &symbols, 0.01, &mut rng);
        assert!(!e.unchecked);
        for _ in 0..20 {
            let step = random_step(&e, &mut rng);
            let mut out = [0.0; MAX_STATES];
            let offset = e.product(&step, 0..e.n, &mut out);
            assert!(offset < -500.0, "rescaled: {offset}");
            for j in 0..7 {
                let want = ln_product(&e, &step, j);
                assert!((out[j].ln() + offset - want).abs() < 1e-9, "state {j}");
            }
        }
    }

    #[test]
    fn the_m_step_normalises_counts_and_sets_the_flag_as_a_refresh_would() {
        let mut rng = StdRng::seed_from_u64(3);
        for (streams, tiny) in [(3, 1.0), (40, 1e-9)] {
            let symbols: Vec<usize> = (0..streams).map(|s| 3 + s % 5).collect();
            let mut e = Emissions::uniform(6, &symbols);
            let mut counts = e.zeros();
            for (s, &k) in symbols.iter().enumerate() {
                for sym in 0..k {
                    let from = e.column_start(s, sym);
                    for j in 0..5 {
                        // State 5 is never visited; symbol 0 is rare everywhere.
                        counts[from + j] = rng.gen_range(0.5..2.0) * if sym == 0 { tiny } else { 1.0 };
                    }
                }
            }
            let mut updated = vec![0; streams];
            e.reestimate(&counts, 0.0, 1e-12, &mut updated);
            assert!(updated.iter().all(|&m| m == 0b11111), "states 0-4 re-estimated, 5 not");
            let flag = e.unchecked;
            e.refresh();
            assert_eq!(flag, e.unchecked, "{streams} streams");
            assert_eq!(flag, tiny == 1.0, "40 streams of 1e-9 are below the floor");
            for (s, &k) in symbols.iter().enumerate() {
                let row = e.row(s, 2);
                assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                let count = |sym: usize| counts[e.column_start(s, sym) + 2];
                let want = count(2) / (0..k).map(count).sum::<f64>();
                assert!(
                    (row[2] - want).abs() <= 2.0 * f64::EPSILON * want,
                    "{} vs {want}",
                    row[2]
                );
                assert_eq!(
                    e.row(s, 5),
                    vec![1.0 / k as f64; k],
                    "an unvisited row keeps its values"
                );
            }
        }
    }

    /// The M-step in registers (AVX-512, AVX2) gives the portable loop's tables (to an ulp or
    /// two: it multiplies by reciprocals), masks and underflow flag: states 1-20 (strides
    /// of one to five blocks of four), lumped columns, unvisited and barely visited rows,
    /// with and without a prior.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_m_step_in_registers_gives_the_portable_tables() {
        use super::super::register::{Avx2, Avx512, Register};
        type Kernel = unsafe fn(&mut Emissions, &[f64], f64, f64, &mut [u64]);
        let kernels: Vec<(&str, Kernel)> = [
            ("AVX-512", Avx512::available(), Emissions::reestimate_avx512 as Kernel),
            (
                "AVX2",
                Avx2::available(),
                Emissions::reestimate_avx2_registers as Kernel,
            ),
        ]
        .into_iter()
        .filter_map(|(name, available, kernel)| {
            if !available {
                eprintln!("no {name} on this CPU: the M-step in its registers is not tested");
            }
            available.then_some((name, kernel))
        })
        .collect();
        let mut rng = StdRng::seed_from_u64(17);
        for case in 0..200 {
            let n = 1 + case % 20;
            let symbols: Vec<usize> = (0..1 + case % 4).map(|_| rng.gen_range(1..12)).collect();
            let mut e = random(n, &symbols, 0.0, &mut rng);
            if case % 2 == 0 {
                e.lumped = symbols
                    .iter()
                    .map(|&k| rng.gen_range(0..3) * usize::from(k > 1))
                    .collect();
            }
            let mut counts = e.zeros();
            for (s, &k) in symbols.iter().enumerate() {
                for sym in 0..k {
                    let from = e.column_start(s, sym);
                    for j in 0..n {
                        counts[from + j] = match rng.gen_range(0..4) {
                            0 => 0.0,
                            1 => rng.gen_range(0.0..1e-11),
                            _ => rng.gen_range(0.0..3.0),
                        };
                    }
                }
            }
            let prior = [0.0, 0.1, 1e-3][case % 3];
            let mut portable = e.clone();
            let mut want = vec![0; symbols.len()];
            portable.reestimate_portable(&counts, prior, 1e-12, &mut want);
            for (name, kernel) in &kernels {
                let mut registers = e.clone();
                let mut got = vec![0; symbols.len()];
                // SAFETY: the CPU has the kernel's registers.
                unsafe { kernel(&mut registers, &counts, prior, 1e-12, &mut got) };
                assert_eq!(got, want, "{name}, case {case}: rows re-estimated");
                for (i, (x, y)) in registers.p.iter().zip(&portable.p).enumerate() {
                    assert!(
                        (x - y).abs() <= 4.0 * f64::EPSILON * y.abs(),
                        "{name}, case {case}, entry {i}: {x} vs {y}"
                    );
                }
                for (x, y) in registers.least.iter().zip(&portable.least) {
                    assert!(
                        (x - y).abs() <= 4.0 * f64::EPSILON * y,
                        "{name}, case {case}: least {x} vs {y}"
                    );
                }
                assert_eq!(registers.unchecked, portable.unchecked, "{name}, case {case}");
            }
        }
    }

    #[test]
    fn the_floor_follows_the_least_probability_of_each_stream() {
        let mut e = Emissions::uniform(3, &[4, 4]);
        assert!(e.unchecked);
        // One tiny probability in each stream: 1e-130 · 1e-130 is below 1e-250.
        e.set_row(0, 1, &[1e-130, 0.5, 0.25, 0.25 - 1e-130]);
        assert!(!e.unchecked, "changing a row clears the flag until a refresh");
        e.refresh();
        assert!(e.unchecked, "1e-130 alone is above the floor");
        e.set_row(1, 2, &[0.5, 1e-130, 0.25, 0.25 - 1e-130]);
        e.refresh();
        assert!(!e.unchecked);
        // Zeros make products exactly 0 and do not count.
        e.set_row(1, 2, &[0.5, 0.0, 0.25, 0.25]);
        e.refresh();
        assert!(e.unchecked);
        assert!(!e.select(&[0, 0]).unchecked, "selecting keeps the tables' values");
    }
}
