//! Baum-Welch's E-step over up to [`MAX_LANES`] sequences side by side, one in each lane
//! of every vector.
//!
//! A 5-state Bakis band has some 90 flops per step, too few to fill a vector across the
//! states and each step waits on the one before; across sequences the lanes are
//! independent, so each instruction of the forward and backward passes does the work of
//! L sequences. Lanes share the model; they differ in their symbols (the emissions are
//! gathered per lane once, before the passes) and their lengths: a lane past the end of
//! its sequence has emissions of zero, so its forward variables, and then its terms of
//! every expected count, are zero too. Closed states of a pace band get zero emissions
//! the same way.
//!
//! Each lane's arithmetic is the single-sequence recursion's, operation for operation:
//! only where the lanes' counts are summed, and where a rescaled variable is kept rather
//! than the unscaled one, can a last bit differ from running the sequences one by one.

use std::ops::Range;

mod columns;
#[cfg(target_arch = "x86_64")]
mod few_states;
#[cfg(target_arch = "x86_64")]
mod pairs;
#[cfg(target_arch = "x86_64")]
mod states;

#[cfg(target_arch = "x86_64")]
pub(super) use states::log_likelihood;

use super::band::{with_width, Width};
use super::lane::{Array, Lanes};
use super::pace;
use super::train::Accumulator;
use super::{DiscreteHmm, Observations, MAX_STATES, RESCALE_BELOW};

/// The most sequences an E-step takes side by side: eight f64 lanes fill an AVX-512
/// register, two AVX2 registers or four SSE2 ones.
pub(super) const MAX_LANES: usize = 8;

/// A step's posterior normaliser below which alpha_t and beta_t are brought back to sum 1
/// first. Each may have shrunk past RESCALE_BELOW (1e-50) before it is rescaled, and their
/// overlap is smaller still where the model explains the sequence badly; from sum 1 the
/// overlap alone has all of f64's range.
const NORM_BELOW: f64 = 1e-150;

/// Work buffers of the E-step, reused across batches and iterations. Each holds L lanes
/// per entry, entry-major; the E-step with states across registers (`states`) keeps one
/// sequence's emissions in `e` and its forward variables in `alpha`, (T, ⌈N / L⌉)
/// registers of L states each, its columns in `columns` and its rescaled steps in
/// `rescaled`.
#[derive(Default)]
pub(super) struct Buffers<'s> {
    /// (T, N) emissions: zero for closed states and past a lane's end.
    e: Vec<f64>,
    /// (T, jump + N) forward variables, `jump` zeros leading each row for the band's reads.
    alpha: Vec<f64>,
    /// (N + w) backward variables beta_t, zero past N.
    beta: Vec<f64>,
    /// (N + w) e_{t+1} ⊙ beta_{t+1}, zero past N.
    f: Vec<f64>,
    /// (N, w) expected transitions in band form, summed over the lanes at the end.
    xi: Vec<f64>,
    /// (N) one step's posteriors.
    gamma: Vec<f64>,
    /// Per step, the states open in any lane.
    open: Vec<Range<usize>>,
    /// (T, streams) for one sequence: where each step's column of each stream starts.
    columns: Vec<usize>,
    /// The columns of each batch of sequences side by side in `few_states` and `pairs`,
    /// kept from one E-step to the next.
    pub(super) batches: columns::Columns<'s>,
    /// (T) for one sequence: whether the forward pass rescaled alpha_t.
    rescaled: Vec<bool>,
}

impl<'s> Accumulator<'s> {
    /// Adds the expected counts of every sequence, one at a time in vector registers or
    /// [`MAX_LANES`] at a time side by side (which, is chosen below), in the order given
    /// (best by length for the lanes: a batch runs as long as its longest, and a pace band's open
    /// states, whose union over the lanes each step visits, follow each sequence's own
    /// diagonal); returns the sum of their log-likelihoods (-∞ if the model cannot produce
    /// one of them, which then adds none).
    pub(super) fn add_all(&mut self, m: &DiscreteHmm, sequences: &[&'s Observations]) -> f64 {
        // Where it can, a model of few states and one stream takes its sequences four to
        // a register, each state in a register of its own, and two left over share one
        // register's lanes with their forward and backward passes side by side; one left
        // over would cost a batch of two or four, more than one at a time with its states
        // across registers (the history of docs/BENCHMARKS.md has the timings).
        #[cfg(target_arch = "x86_64")]
        if sequences.len() >= 2 && few_states::takes(m) {
            let left = match sequences.len() % 4 {
                r @ 1..=2 => r,
                _ => 0,
            };
            let (four, left) = sequences.split_at(sequences.len() - left);
            let mut log_p = 0.0;
            if !four.is_empty() {
                log_p += few_states::add_all(self, m, four);
            }
            match left.len() {
                0 => {}
                2 => log_p += pairs::add_all(self, m, left),
                // One, which takes the choice below.
                _ => log_p += self.add_all(m, left),
            }
            return log_p;
        }
        // One sequence at a time with its states across registers is the faster
        // where there are too few sequences to fill the lanes, or one stream (whose
        // emissions it reads from the table as they stand); with many streams and eight
        // sequences or more, the lanes share each step's emission products and counts
        // (`cargo bench --bench scaling`: 4.5 against 4.8 ms at 20 examples).
        #[cfg(target_arch = "x86_64")]
        if m.symbols().len() == 1 || sequences.len() < MAX_LANES {
            if let Some(log_p) = states::try_add_all(self, m, sequences) {
                return log_p;
            }
        }
        self.add_all_lanes(m, sequences)
    }

    /// [`Self::add_all`] with sequences side by side in the lanes of vectors.
    fn add_all_lanes(&mut self, m: &DiscreteHmm, sequences: &[&Observations]) -> f64 {
        sequences
            .chunks(MAX_LANES)
            .map(|batch| with_width!(self.w, |width| self.add_batch(m, batch, width)))
            .sum()
    }

    /// One batch, in AVX2 registers where the CPU has them.
    fn add_batch<B: Width>(&mut self, m: &DiscreteHmm, batch: &[&Observations], width: B) -> f64 {
        if batch.len() == 1 {
            return self.add_lanes::<B, 1, f64>(m, batch, width);
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2.
            return unsafe { self.add_batch_avx2(m, batch, width) };
        }
        self.add_batch_portable(m, batch, width)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn add_batch_avx2<B: Width>(&mut self, m: &DiscreteHmm, batch: &[&Observations], width: B) -> f64 {
        use super::lane::Avx;
        if batch.len() <= 4 {
            self.add_lanes::<B, 4, Avx<1>>(m, batch, width)
        } else {
            self.add_lanes::<B, 8, Avx<2>>(m, batch, width)
        }
    }

    /// Lanes in arrays, for CPUs without AVX2.
    pub(super) fn add_batch_portable<B: Width>(&mut self, m: &DiscreteHmm, batch: &[&Observations], width: B) -> f64 {
        if batch.len() <= 4 {
            self.add_lanes::<B, 4, Array<4>>(m, batch, width)
        } else {
            self.add_lanes::<B, 8, Array<8>>(m, batch, width)
        }
    }

    /// The E-step of up to L sequences, sequence l in lane l.
    #[inline(always)]
    fn add_lanes<B: Width, const L: usize, V: Lanes<L>>(
        &mut self,
        m: &DiscreteHmm,
        batch: &[&Observations],
        width: B,
    ) -> f64 {
        debug_assert!(batch.len() <= L && L <= MAX_LANES);
        let (n, w) = (self.n, width.get());
        let jump = w - 1;
        let row = jump + n;
        let mut lens = [0usize; MAX_LANES];
        for (len, o) in lens.iter_mut().zip(batch) {
            *len = o.len();
        }
        let t_len = lens.iter().copied().max().unwrap_or(0);
        if t_len == 0 {
            return 0.0;
        }
        let Buffers {
            e,
            alpha,
            beta,
            f,
            xi,
            gamma,
            open,
            ..
        } = &mut self.lanes;
        let mut log_scale = gather_emissions::<L>(m, batch, t_len, e, open);
        let e = e.as_chunks::<L>().0;
        let load = |x: &[f64; L]| V::load(x);

        // Forward, keeping every step's variables for the backward pass.
        alpha.clear();
        alpha.resize(t_len * row * L, 0.0);
        let alpha = alpha.as_chunks_mut::<L>().0;
        let mut alive = [false; MAX_LANES];
        for (a, &len) in alive.iter_mut().zip(&lens) {
            *a = len > 0;
        }
        let mut sum = V::zero();
        for j in open[0].clone().rev() {
            let v = V::splat(m.pi[j]).mul(load(&e[j]));
            v.store(&mut alpha[jump + j]);
            sum = sum.add(v);
        }
        let into = &m.band[..n * w];
        let mut sums = [0.0f64; L];
        for t in 1..t_len {
            let (done, rest) = alpha.split_at_mut(t * row);
            let prev = &mut done[(t - 1) * row..];
            // A lane whose variables have grown small is rescaled; one whose sum is zero
            // before its end cannot be produced by the model. Lanes past their end have
            // sums of zero, so the check is cheap only until the first lane ends.
            sum.store(&mut sums);
            if sums.iter().any(|&s| s < RESCALE_BELOW) {
                rescale_forward(&mut prev[jump..], &sums, &lens, t, &mut alive, &mut log_scale);
            }
            let cur = &mut rest[..row];
            let et = &e[t * n..(t + 1) * n];
            sum = V::zero();
            // Slices cut to the open states once, so that the loop has no bounds checks.
            let Range { start: lo, end: hi } = open[t];
            let states = prev[lo..hi + jump]
                .windows(w)
                .zip(into[lo * w..hi * w].chunks_exact(w))
                .zip(cur[jump + lo..jump + hi].iter_mut().zip(&et[lo..hi]));
            for ((from, a), (c, ej)) in states.rev() {
                let v = band_dot::<L, V>(from, a).mul(load(ej));
                v.store(c);
                sum = sum.add(v);
            }
        }
        let mut log_p = 0.0;
        for l in 0..batch.len() {
            if lens[l] == 0 {
                continue;
            }
            let last = &alpha[(lens[l] - 1) * row + jump..][..n];
            let end: f64 = last.iter().zip(&m.end).map(|(a, w)| a[l] * w).sum();
            if !alive[l] || end <= 0.0 {
                alive[l] = false;
                log_p = f64::NEG_INFINITY;
            } else {
                log_p += log_scale[l] + end.ln();
            }
        }

        // Backward from the end weights, with the posteriors of each step taken on the
        // way: gamma_t(i) = alpha_t(i) beta_t(i) / norm_t and xi_t(i, j) = alpha_t(i) a_ij
        // e_{t+1}(j) beta_{t+1}(j) / norm_t, where norm_t = Σ_i alpha_t(i) beta_t(i) serves
        // both because beta_t is computed from beta_{t+1} as it stands. Beta is rescaled
        // by its own sum when it grows small (the forward scales would let it overflow in
        // states the forward pass cannot reach yet, and a left-right model has many), and
        // is zero where the emissions are: closed states cannot carry it.
        for (buf, len) in [
            (&mut *beta, n + w),
            (&mut *f, n + w),
            (&mut *xi, n * w),
            (&mut *gamma, n),
        ] {
            buf.clear();
            buf.resize(len * L, 0.0);
        }
        let (beta, f, xi, gamma) = (
            beta.as_chunks_mut::<L>().0,
            f.as_chunks_mut::<L>().0,
            xi.as_chunks_mut::<L>().0,
            gamma.as_chunks_mut::<L>().0,
        );
        let out = &self.out[..n * w];
        // One lane's posteriors; zero past N.
        let mut gamma_l = [0.0f64; MAX_STATES];
        let mut norms = [0.0f64; L];
        let mut invs = [0.0f64; L];
        for t in (0..t_len).rev() {
            let et = &e[t * n..(t + 1) * n];
            // States closed in every lane have beta zero, as their emissions are.
            let Range { start: lo, end: hi } = open[t];
            beta[..lo].fill([0.0; L]);
            beta[hi..n].fill([0.0; L]);
            let states = beta[lo..hi]
                .iter_mut()
                .zip(&et[lo..hi])
                .zip(f[lo..].windows(w).zip(out[lo * w..].chunks_exact(w)));
            for ((b, ei), (to, a)) in states {
                band_dot::<L, V>(to, a).unless_zero(load(ei)).store(b);
            }
            for l in 0..batch.len() {
                if t + 1 == lens[l] {
                    start_backward(&mut beta[..n], l, &m.end, et);
                }
            }
            let cur = &mut alpha[t * row + jump..][..n];
            let mut norm = V::zero();
            for (a, b) in cur.iter().zip(beta.iter()) {
                norm = norm.add(load(a).mul(load(b)));
            }
            norm.store(&mut norms);
            for l in 0..L {
                let active = t < lens[l] && alive[l];
                if active && norms[l] < NORM_BELOW {
                    norms[l] = restart(cur, &mut beta[..n], f, l);
                }
                // A subnormal normaliser would make 1 / norm infinite, and the counts NaN:
                // such a step (forward and backward disagree beyond f64's range) adds
                // nothing.
                invs[l] = if active && norms[l] >= f64::MIN_POSITIVE && norms[l].is_finite() {
                    1.0 / norms[l]
                } else {
                    0.0
                };
            }
            let inv = load(&invs);
            for ((g, a), b) in gamma.iter_mut().zip(cur.iter()).zip(beta.iter()) {
                load(a).mul(load(b)).mul(inv).store(g);
            }
            if t == 0 {
                for (p, g) in self.pi.iter_mut().zip(gamma.iter()) {
                    *p += g.iter().sum::<f64>();
                }
            }
            for (l, o) in batch.iter().enumerate() {
                if invs[l] != 0.0 {
                    // The lane's posteriors made contiguous once: a model may have dozens of
                    // streams, each of which adds them as whole vectors.
                    for (g, lanes) in gamma_l.iter_mut().zip(gamma.iter()) {
                        *g = lanes[l];
                    }
                    m.b.accumulate(&mut self.emit, o.step(t), &gamma_l);
                }
            }
            // f holds e_{t+1} ⊙ beta_{t+1}: zero at the last step of every lane.
            let Range { start: lo, end: hi } = open[t];
            let states = xi[lo * w..hi * w]
                .chunks_exact_mut(w)
                .zip(out[lo * w..hi * w].chunks_exact(w))
                .zip(f[lo..hi + jump].windows(w).zip(&cur[lo..hi]));
            for ((counts, a), (to, from)) in states {
                let wi = load(from).mul(inv);
                for ((c, &a), fd) in counts.iter_mut().zip(a).zip(to) {
                    load(c).add(wi.mul(V::splat(a)).mul(load(fd))).store(c);
                }
            }
            if t == 0 {
                break;
            }
            let mut total = V::zero();
            for b in beta[..n].iter() {
                total = total.add(load(b));
            }
            total.store(&mut sums);
            if sums.iter().any(|&s| s > 0.0 && s < RESCALE_BELOW) {
                rescale_backward(&mut beta[..n], &sums);
            }
            for ((fj, ej), bj) in f.iter_mut().zip(et).zip(beta.iter()) {
                load(ej).mul(load(bj)).store(fj);
            }
        }
        for (total, lanes) in self.trans.iter_mut().zip(xi.iter()) {
            *total += lanes.iter().sum::<f64>();
        }
        log_p
    }
}

/// Σ_d a_d x_d over one state's band, lane by lane: a step of the forward recursion (x the
/// previous variables, a the state's incoming transitions) or of the backward one (x = e ⊙
/// beta, a its outgoing transitions).
#[inline(always)]
fn band_dot<const L: usize, V: Lanes<L>>(x: &[[f64; L]], a: &[f64]) -> V {
    let mut s = V::zero();
    for (x, &a) in x.iter().zip(a) {
        s = s.add(V::load(x).mul(V::splat(a)));
    }
    s
}

/// Before step t: rescales the forward variables `prev` (of step t - 1) of each lane
/// still in its sequence whose sum has fallen below [`RESCALE_BELOW`], and marks a lane
/// dead whose sum is zero.
fn rescale_forward<const L: usize>(
    prev: &mut [[f64; L]],
    sums: &[f64; L],
    lens: &[usize; MAX_LANES],
    t: usize,
    alive: &mut [bool; MAX_LANES],
    log_scale: &mut [f64; MAX_LANES],
) {
    for l in 0..L {
        if t < lens[l] && alive[l] {
            if sums[l] <= 0.0 {
                alive[l] = false;
            } else if sums[l] < RESCALE_BELOW {
                log_scale[l] += sums[l].ln();
                // Divide rather than multiply by 1/sum: for a subnormal sum 1/sum overflows.
                prev.iter_mut().for_each(|x| x[l] /= sums[l]);
            }
        }
    }
}

/// Scales each lane of `beta` whose sum has fallen below [`RESCALE_BELOW`] to sum 1.
fn rescale_backward<const L: usize>(beta: &mut [[f64; L]], sums: &[f64; L]) {
    for (l, &s) in sums.iter().enumerate() {
        if s > 0.0 && s < RESCALE_BELOW {
            beta.iter_mut().for_each(|x| x[l] /= s);
        }
    }
}

/// Writes each lane's emissions at every step into `e` ((T, N) entries of L lanes; zero
/// for closed states and past the lane's end) and the states open in any lane at each step
/// into `open`; returns each lane's log-scale from rescaled products.
fn gather_emissions<const L: usize>(
    m: &DiscreteHmm,
    batch: &[&Observations],
    t_len: usize,
    e: &mut Vec<f64>,
    open: &mut Vec<Range<usize>>,
) -> [f64; MAX_LANES] {
    let n = m.n();
    e.clear();
    e.resize(t_len * n * L, 0.0);
    let e = e.as_chunks_mut::<L>().0;
    open.clear();
    open.resize(t_len, n..0);
    let mut log_scale = [0.0f64; MAX_LANES];
    let mut buf = [0.0f64; MAX_STATES];
    for (l, o) in batch.iter().enumerate() {
        let pace = m.topology.pace_for(o.len());
        let steps = e.chunks_exact_mut(n).zip(open.iter_mut()).take(o.len()).enumerate();
        if pace.is_none() && o.streams() == 1 {
            // Every state open, and each step's emissions a column of the one table.
            for (t, (et, union)) in steps {
                *union = 0..n;
                for (x, &p) in et.iter_mut().zip(m.b.column(o.step(t)[0])) {
                    x[l] = p;
                }
            }
            continue;
        }
        for (t, (et, union)) in steps {
            let states = pace::open(pace.as_ref(), t, n);
            let (column, offset) = m.emissions_at(o.step(t), None, states.clone(), &mut buf);
            log_scale[l] += offset;
            *union = union.start.min(states.start)..union.end.max(states.end);
            for (x, &p) in et[states.clone()].iter_mut().zip(&column[states]) {
                x[l] = p;
            }
        }
    }
    log_scale
}

/// Lane l's backward variables at its last step: its end weights where it may end,
/// scaled to sum 1.
fn start_backward<const L: usize>(beta: &mut [[f64; L]], l: usize, end: &[f64], e: &[[f64; L]]) {
    for ((b, &w), ej) in beta.iter_mut().zip(end).zip(e) {
        b[l] = if ej[l] != 0.0 { w } else { 0.0 };
    }
    normalize_lane(beta, l);
}

/// Brings lane l's alpha_t and beta_t back to sum 1 (and f, e_{t+1} ⊙ beta_{t+1}, by
/// beta's factor, which gives the transitions' terms their scale) before their overlap
/// underflows; returns the new normaliser.
#[cold]
fn restart<const L: usize>(alpha: &mut [[f64; L]], beta: &mut [[f64; L]], f: &mut [[f64; L]], l: usize) -> f64 {
    normalize_lane(alpha, l);
    if let Some(s) = normalize_lane(beta, l) {
        f.iter_mut().for_each(|x| x[l] /= s);
    }
    alpha.iter().zip(beta.iter()).map(|(a, b)| a[l] * b[l]).sum()
}

/// [`super::normalize`] for lane l: scales it to sum 1 and returns the sum it divided by,
/// or leaves it alone where it sums to zero or beyond f64's range.
fn normalize_lane<const L: usize>(v: &mut [[f64; L]], l: usize) -> Option<f64> {
    let s: f64 = v.iter().map(|x| x[l]).sum();
    (s > 0.0 && s.is_finite()).then(|| {
        v.iter_mut().for_each(|x| x[l] /= s);
        s
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::hmm::{Symbol, Topology};
    use rand::{rngs::StdRng, Rng, SeedableRng};

    /// One E-step's expected counts and log-likelihood: (pi, trans, emit, log_p).
    type Counts = (Vec<f64>, Vec<f64>, Vec<f64>, f64);

    fn counts_of(
        m: &DiscreteHmm,
        seqs: &[&Observations],
        add: impl for<'s> Fn(&mut Accumulator<'s>, &[&'s Observations]) -> f64,
    ) -> Counts {
        let mut acc = Accumulator::new(m);
        acc.begin();
        let log_p = add(&mut acc, seqs);
        (acc.pi, acc.trans, acc.emit, log_p)
    }

    fn assert_close(what: &str, a: &[f64], b: &[f64]) {
        assert_eq!(a.len(), b.len());
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                (x - y).abs() <= 1e-12 * x.abs().max(y.abs()).max(1e-3),
                "{what}[{i}]: {x} vs {y}"
            );
        }
    }

    /// A sequence of symbol 1 then symbol 2 under a model whose state 0 emits 1, state 1
    /// emits 2 (each at 1e-10, so that the variables shrink by 1e-10 a step and are
    /// rescaled at their own phases) and whose only way from one to the other is a
    /// transition of 1e-230: at the switch, a step's forward and backward variables overlap
    /// below f64's range unless they are brought back to sum 1 first (the restart), and
    /// the posteriors of that step would be lost. The oracle needs no kernel: a step's
    /// posteriors sum to 1, so the counts of emissions sum to the sequences' lengths, of
    /// transitions to one fewer each, of starts to the number of sequences.
    #[test]
    fn posteriors_survive_an_overlap_below_f64s_range() {
        let topology = Topology {
            states: 2,
            max_jump: 1,
            end_states: 0,
            pace: None,
        };
        let mut m = DiscreteHmm::random(topology, &[3], &mut StdRng::seed_from_u64(11)).unwrap();
        m.a.copy_from_slice(&[1.0 - 1e-230, 1e-230, 0.0, 1.0]);
        m.sync_band();
        m.pi.copy_from_slice(&[1.0, 0.0]);
        // Symbol 0, never seen, takes the rest of each state's share.
        m.b.set_row(0, 0, &[1.0 - 1e-10, 1e-10, 1e-300]);
        m.b.set_row(0, 1, &[1.0 - 1e-10, 1e-300, 1e-10]);
        // Every phase of the two rescalings at the switch.
        let seqs: Vec<Observations> = (1..=12)
            .flat_map(|ones| (1..=12).map(move |twos| [vec![1; ones], vec![2; twos]].concat()))
            .map(|symbols| Observations::new(1, symbols).unwrap())
            .collect();
        let refs: Vec<&Observations> = seqs.iter().collect();
        let mut kernels = vec![
            (
                "one by one",
                counts_of(&m, &refs, |acc, seqs| {
                    seqs.iter().map(|o| acc.add_all_lanes(&m, &[o])).sum()
                }),
            ),
            (
                "side by side",
                counts_of(&m, &refs, |acc, seqs| acc.add_all_lanes(&m, seqs)),
            ),
        ];
        #[cfg(target_arch = "x86_64")]
        for kind in states::kinds(&m) {
            let counts = counts_of(&m, &refs, |acc, seqs| states::add_all_on(kind, acc, &m, seqs));
            kernels.push((kind.name(), counts));
        }
        #[cfg(target_arch = "x86_64")]
        if few_states::takes(&m) {
            let counts = counts_of(&m, &refs, |acc, seqs| few_states::add_all(acc, &m, seqs));
            kernels.push(("four to a register", counts));
            let counts = counts_of(&m, &refs, |acc, seqs| pairs::add_all(acc, &m, seqs));
            kernels.push(("two to a register, both ways", counts));
        }
        let steps: usize = seqs.iter().map(|o| o.len()).sum();
        let close = |x: f64, want: usize| (x - want as f64).abs() <= 1e-9 * want as f64;
        for (what, (pi, trans, emit, log_p)) in &kernels {
            let sums = (
                pi.iter().sum::<f64>(),
                trans.iter().sum::<f64>(),
                emit.iter().sum::<f64>(),
            );
            assert!(
                close(sums.0, seqs.len()) && close(sums.1, steps - seqs.len()) && close(sums.2, steps),
                "{what}: starts, transitions, emissions sum to {sums:?}"
            );
            assert!(log_p.is_finite(), "{what}: {log_p}");
        }
    }

    /// Sequences side by side give the counts of the same sequences one at a time (one
    /// lane, plain f64), in AVX2 registers and in the portable arrays alike, and so does
    /// the E-step with each sequence's states across AVX-512 or AVX2 registers where the
    /// CPU has them; and the likelihood is the scoring forward pass's.
    #[test]
    fn lanes_give_the_counts_of_one_sequence_at_a_time() {
        let mut rng = StdRng::seed_from_u64(5);
        let mut registers = std::collections::HashMap::new();
        for case in 0..60 {
            // A large alphabet makes each step's probabilities small, so that long sequences
            // take the backward variables past f64's range unless they are rescaled.
            let alphabet: Vec<usize> = match case % 3 {
                0 => vec![5, 3, 2],
                1 => vec![60],
                _ => vec![7],
            };
            let topology = Topology {
                states: rng.gen_range(1..=12),
                max_jump: rng.gen_range(1..=5),
                end_states: rng.gen_range(0..=2),
                pace: if case % 2 == 0 {
                    Some(rng.gen_range(0.05..0.6))
                } else {
                    None
                },
            };
            let mut m = DiscreteHmm::random(topology, &alphabet, &mut rng).unwrap();
            if case % 5 == 0 {
                // Symbol 0 of stream 0 impossible: the sequences that have it add nothing.
                for j in 0..m.n() {
                    let mut row = m.b.row(0, j);
                    row[0] = 0.0;
                    m.b.set_row(0, j, &row);
                }
            }
            let count = rng.gen_range(1..=20);
            // Long sequences in some cases, so that the variables are rescaled.
            let longest = if case % 4 == 1 { 300 } else { 40 };
            let seqs: Vec<Observations> = (0..count)
                .map(|_| {
                    let len = rng.gen_range(1..=longest);
                    let symbols = (0..len)
                        .flat_map(|_| {
                            alphabet
                                .iter()
                                .map(|&k| rng.gen_range(0..k as Symbol))
                                .collect::<Vec<_>>()
                        })
                        .collect();
                    Observations::new(alphabet.len(), symbols).unwrap()
                })
                .collect();
            let refs: Vec<&Observations> = seqs.iter().collect();
            let one_by_one = counts_of(&m, &refs, |acc, seqs| {
                seqs.iter().map(|o| acc.add_all_lanes(&m, &[o])).sum()
            });
            let side_by_side = counts_of(&m, &refs, |acc, seqs| acc.add_all_lanes(&m, seqs));
            let portable = counts_of(&m, &refs, |acc, seqs| {
                seqs.chunks(MAX_LANES)
                    .map(|batch| with_width!(acc.w, |width| acc.add_batch_portable(&m, batch, width)))
                    .sum()
            });
            let scored: f64 = refs.iter().map(|o| m.log_likelihood(o)).sum();
            let same_log_p = |log_p: f64| {
                if scored.is_finite() {
                    (log_p - scored).abs() <= 1e-9 * scored.abs()
                } else {
                    log_p == scored
                }
            };
            let mut kernels = vec![
                ("one by one", one_by_one.clone()),
                ("side by side", side_by_side),
                ("portable", portable),
            ];
            #[cfg(target_arch = "x86_64")]
            for kind in states::kinds(&m) {
                *registers.entry(kind).or_insert(0) += 1;
                let counts = counts_of(&m, &refs, |acc, seqs| states::add_all_on(kind, acc, &m, seqs));
                kernels.push((kind.name(), counts));
            }
            for (what, counts) in &kernels {
                assert_close("pi", &one_by_one.0, &counts.0);
                assert_close("trans", &one_by_one.1, &counts.1);
                assert_close("emit", &one_by_one.2, &counts.2);
                assert!(same_log_p(counts.3), "case {case}, {what}: {} vs {scored}", counts.3);
            }
            // Some counts were added (not every sequence was impossible).
            if refs.iter().any(|o| m.log_likelihood(o).is_finite()) {
                assert!(
                    one_by_one.1.iter().sum::<f64>() + one_by_one.0.iter().sum::<f64>() > 0.0,
                    "case {case}"
                );
            }
        }
        // Each register type this CPU has took most models (the others are too wide).
        #[cfg(target_arch = "x86_64")]
        for (kind, available) in states::Kind::ALL.iter().map(|&k| (k, k.available())) {
            let ran = registers.get(&kind).copied().unwrap_or(0);
            if available {
                assert!(ran >= 25, "the E-step in {} ran on {ran} of 60 models", kind.name());
            } else {
                eprintln!(
                    "this CPU has no {}: the E-step in its registers is not tested",
                    kind.name()
                );
            }
        }
        let _ = registers;
    }

    /// Sequences four to a register, each state a register of its own, give the counts of
    /// the same sequences one at a time, and the likelihood of the scoring forward pass:
    /// on models of every size and band it takes, batches full and partial, sequences of
    /// lengths that differ within a batch (lanes ending at different steps) or all of one
    /// length, long ones (rescaled in both passes) and ones with a symbol the model cannot
    /// produce.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn four_to_a_register_give_the_counts_of_one_sequence_at_a_time() {
        let mut rng = StdRng::seed_from_u64(8);
        let mut ran = 0;
        for case in 0..80 {
            let alphabet = if case % 2 == 0 { 60 } else { 7 };
            let topology = Topology {
                states: rng.gen_range(2..=few_states::MAX_N),
                max_jump: rng.gen_range(1..=2),
                end_states: rng.gen_range(0..=2),
                pace: None,
            };
            let mut m = DiscreteHmm::random(topology, &[alphabet], &mut rng).unwrap();
            if case % 5 == 0 {
                for j in 0..m.n() {
                    let mut row = m.b.row(0, j);
                    row[0] = 0.0;
                    m.b.set_row(0, j, &row);
                }
            }
            if !few_states::takes(&m) {
                eprintln!("this CPU has no AVX2 and FMA: the E-step four to a register is not tested");
                return;
            }
            let longest = if case % 4 == 1 { 300 } else { 40 };
            // Every sequence of one length in some cases, short and long, as in
            // BasicMotions: the pairs' recursions take them unmasked.
            let one_length = (case % 4 == 2 || case % 8 == 5).then(|| rng.gen_range(1..=longest));
            let seqs: Vec<Observations> = (0..rng.gen_range(2..=13))
                .map(|_| {
                    let len = one_length.unwrap_or_else(|| rng.gen_range(1..=longest));
                    let symbols = (0..len).map(|_| rng.gen_range(0..alphabet as Symbol)).collect();
                    Observations::new(1, symbols).unwrap()
                })
                .collect();
            let mut refs: Vec<&Observations> = seqs.iter().collect();
            if case % 3 == 0 {
                // As Baum-Welch orders them.
                refs.sort_by_key(|o| o.len());
            }
            let one_by_one = counts_of(&m, &refs, |acc, seqs| {
                seqs.iter().map(|o| acc.add_all_lanes(&m, &[o])).sum()
            });
            let scored: f64 = refs.iter().map(|o| m.log_likelihood(o)).sum();
            let four = counts_of(&m, &refs, |acc, seqs| few_states::add_all(acc, &m, seqs));
            let two = counts_of(&m, &refs, |acc, seqs| pairs::add_all(acc, &m, seqs));
            for (what, counts) in [("four", four), ("two", two)] {
                assert_close("pi", &one_by_one.0, &counts.0);
                assert_close("trans", &one_by_one.1, &counts.1);
                assert_close("emit", &one_by_one.2, &counts.2);
                if scored.is_finite() {
                    assert!(
                        (counts.3 - scored).abs() <= 1e-9 * scored.abs(),
                        "case {case}, {what}: {} vs {scored}",
                        counts.3
                    );
                } else {
                    assert_eq!(counts.3, scored, "case {case}, {what}");
                }
            }
            ran += usize::from(scored.is_finite());
        }
        // Most cases had every sequence possible, so their counts were compared whole.
        assert!(ran >= 40, "{ran} of 80 cases");
    }

    /// The kernels with states across registers read the tables and add counts at the
    /// columns that symbols name, unchecked: a symbol outside its stream's alphabet, in
    /// the first stream or a later one, at the first step or the last, is refused before
    /// it is read, and scoring has no likelihood for it.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_register_kernels_refuse_a_symbol_outside_the_alphabet() {
        let mut rng = StdRng::seed_from_u64(3);
        let topology = Topology {
            states: 5,
            max_jump: 2,
            end_states: 0,
            pace: None,
        };
        for alphabet in [vec![6], vec![6, 4, 3]] {
            let m = DiscreteHmm::random(topology, &alphabet, &mut rng).unwrap();
            let streams = alphabet.len();
            let kinds = states::kinds(&m);
            if kinds.is_empty() {
                eprintln!("no register kind takes this model here: not tested");
                continue;
            }
            for (at, bad) in [(0, 0), (streams * 9 + streams - 1, streams - 1)] {
                let mut symbols: Vec<Symbol> = vec![0; 10 * streams];
                let fits = Observations::new(streams, symbols.clone()).unwrap();
                symbols[at] = alphabet[bad] as Symbol;
                let outside = Observations::new(streams, symbols).unwrap();
                assert!(m.check_observation(&outside).is_err());
                if streams == 1 {
                    assert!(states::log_likelihood(&m, &fits).is_some());
                    assert_eq!(states::log_likelihood(&m, &outside), None);
                }
                for &kind in &kinds {
                    let refs = [&fits, &outside];
                    let refused = std::panic::catch_unwind(|| {
                        counts_of(&m, &refs, |acc, seqs| states::add_all_on(kind, acc, &m, seqs))
                    });
                    assert!(
                        refused.is_err(),
                        "{} took symbol {} of stream {bad}",
                        kind.name(),
                        alphabet[bad]
                    );
                    counts_of(&m, &[&fits], |acc, seqs| states::add_all_on(kind, acc, &m, seqs));
                }
            }
        }
    }
}
