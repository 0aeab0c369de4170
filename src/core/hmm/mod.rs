//! Discrete hidden Markov models λ = (A, B, π) with a Bakis (left-right) topology.
//!
//! Notation follows Rabiner: N states, T time steps, and for each of S independent
//! symbol streams an alphabet of K_s symbols. A multi-stream model (paper section 8)
//! shares one transition matrix and has one emission matrix per stream, so that
//! b_j(o_t) = Π_s B_s[j, o_t,s].
//!
//! Everything here is pure computation: no I/O, no logging.

use std::ops::Range;

use rand::Rng;
use serde::{Deserialize, Serialize};

mod alphabet;
mod band;
mod emissions;
mod estep;
mod forward;
mod lane;
mod ln_product;
mod observations;
mod pace;
#[cfg(target_arch = "x86_64")]
mod register;
mod topology;
mod train;
mod viterbi;

use alphabet::UsedSymbols;
use emissions::{Emissions, RESCALE_BELOW};
use train::Accumulator;

use forward::Extra;
pub use observations::Observations;
pub use topology::{Topology, END_PENALTY};

/// One quantised observation symbol.
pub type Symbol = u16;

/// The most states a model may have. Forward passes keep their state on the stack.
pub const MAX_STATES: usize = 64;

/// Errors from building, checking or training a model.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum HmmError {
    /// The model's sizes or probabilities are inconsistent.
    #[error("invalid model: {0}")]
    Invalid(String),
    /// An observation sequence does not fit the model.
    #[error("observation does not fit the model: {0}")]
    BadObservation(String),
    /// Training was given no sequences.
    #[error("no training sequences")]
    NoData,
}

/// Options for Baum-Welch re-estimation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainOptions {
    /// Stop after this many iterations.
    pub max_iterations: usize,
    /// Stop when the total log-likelihood improves by less than this (nats per sequence).
    pub tolerance: f64,
    /// Dirichlet pseudo-count added to every emission count, so that a model trained on one
    /// example still gives a finite likelihood to symbols it never saw. 0 is plain maximum
    /// likelihood.
    pub emission_prior: f64,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            max_iterations: 30,
            tolerance: 1e-4,
            emission_prior: 0.01,
        }
    }
}

/// What a Baum-Welch run did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainReport {
    /// Iterations run.
    pub iterations: usize,
    /// Total log-likelihood of the training sequences under the final model.
    pub log_likelihood: f64,
    /// Whether it stopped because the improvement fell below the tolerance.
    pub converged: bool,
}

impl TrainReport {
    /// The report of training that did not run.
    pub fn none() -> Self {
        Self {
            iterations: 0,
            log_likelihood: 0.0,
            converged: true,
        }
    }
}

/// A discrete HMM with a Bakis topology.
///
/// Internally the emission matrices are stored transposed (see `Emissions`), so that the
/// column of emission probabilities for one symbol is contiguous: the forward pass reads
/// one column per stream and time step. The serialised form uses the natural (N, K_s)
/// layout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "HmmFile", into = "HmmFile")]
pub struct DiscreteHmm {
    topology: Topology,
    /// (N, N) row-major transition matrix.
    a: Vec<f64>,
    /// (N) initial distribution.
    pi: Vec<f64>,
    /// B_s for every stream s.
    b: Emissions,
    /// (N) end weights from the topology.
    end: Vec<f64>,
    /// (N, w) the Bakis band of A, derived from `a` by [`Self::sync_band`]: entry (j, k) is
    /// a(j - jump + k, j), the transitions into j, zero where the source would be below 0.
    band: Vec<f64>,
}

/// Serialised form of a model, in Rabiner's layout.
#[derive(Serialize, Deserialize)]
struct HmmFile {
    topology: Topology,
    /// (N, N)
    a: Vec<Vec<f64>>,
    /// (N)
    pi: Vec<f64>,
    /// (S, N, K_s)
    b: Vec<Vec<Vec<f64>>>,
}

impl From<DiscreteHmm> for HmmFile {
    fn from(m: DiscreteHmm) -> Self {
        let n = m.n();
        HmmFile {
            topology: m.topology,
            a: m.a.chunks(n).map(<[f64]>::to_vec).collect(),
            pi: m.pi.clone(),
            b: (0..m.b.symbols().len())
                .map(|s| (0..n).map(|j| m.emission_row(s, j)).collect())
                .collect(),
        }
    }
}

impl TryFrom<HmmFile> for DiscreteHmm {
    type Error = HmmError;
    fn try_from(f: HmmFile) -> Result<Self, HmmError> {
        let n = f.topology.states;
        f.topology.check()?;
        if f.a.len() != n || f.a.iter().any(|r| r.len() != n) {
            return Err(HmmError::Invalid(format!("A is not {n}x{n}")));
        }
        if f.b.is_empty() {
            return Err(HmmError::Invalid("no emission matrix".into()));
        }
        let mut symbols = Vec::new();
        for (s, bs) in f.b.iter().enumerate() {
            let k = bs.first().map_or(0, Vec::len);
            if bs.len() != n || k == 0 || bs.iter().any(|r| r.len() != k) {
                return Err(HmmError::Invalid(format!("B[{s}] is not {n}xK")));
            }
            symbols.push(k);
        }
        let mut b = Emissions::uniform(n, &symbols);
        for (s, bs) in f.b.iter().enumerate() {
            for (j, row) in bs.iter().enumerate() {
                b.set_row(s, j, row);
            }
        }
        let mut model = DiscreteHmm {
            topology: f.topology,
            a: f.a.concat(),
            pi: f.pi,
            end: f.topology.end_weights(),
            b,
            band: Vec::new(),
        };
        model.sync();
        model.check()?;
        Ok(model)
    }
}

/// Tolerance for a probability row to count as summing to one.
const SUM_TOLERANCE: f64 = 1e-6;

/// Expected visits below which a row is left as it was rather than re-estimated from noise.
const MIN_VISITS: f64 = 1e-12;

impl DiscreteHmm {
    /// A model with uniform allowed transitions, starting in state 0, and uniform emissions.
    pub fn uniform(topology: Topology, symbols: &[usize]) -> Result<Self, HmmError> {
        topology.check()?;
        if symbols.is_empty() || symbols.iter().any(|&k| k == 0 || k > Symbol::MAX as usize + 1) {
            return Err(HmmError::Invalid(format!("bad alphabet sizes {symbols:?}")));
        }
        let n = topology.states;
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            // i itself and the forward moves allowed from it.
            let allowed = (i..n).take_while(|&j| topology.allows(i, j)).count();
            a[i * n + i..][..allowed].fill(1.0 / allowed as f64);
        }
        let mut pi = vec![0.0; n];
        pi[0] = 1.0;
        let mut m = Self {
            topology,
            a,
            pi,
            b: Emissions::uniform(n, symbols),
            end: topology.end_weights(),
            band: Vec::new(),
        };
        // Uniform tables know their bound already.
        m.sync_band();
        Ok(m)
    }

    /// A model with random allowed transitions and random emissions, starting in state 0.
    pub fn random<R: Rng>(topology: Topology, symbols: &[usize], rng: &mut R) -> Result<Self, HmmError> {
        let mut m = Self::uniform(topology, symbols)?;
        let n = m.n();
        for i in 0..n {
            let row = &mut m.a[i * n..(i + 1) * n];
            for (j, p) in row.iter_mut().enumerate() {
                if *p > 0.0 {
                    // Favour staying a little, as gestures dwell in each phase.
                    *p = rng.gen_range(0.1..1.0) + if j == i { 0.5 } else { 0.0 };
                }
            }
            normalize(row);
        }
        for (s, &k) in m.symbols().to_vec().iter().enumerate() {
            for j in 0..n {
                let mut row: Vec<f64> = (0..k).map(|_| rng.gen_range(0.01..1.0)).collect();
                normalize(&mut row);
                m.set_emission_row(s, j, &row);
            }
        }
        m.sync();
        Ok(m)
    }

    /// Initial estimate from uniform segmentation: each sequence is cut into N equal parts,
    /// part j is taken to be emitted by state j, and transitions follow the part lengths.
    pub fn from_segmentation(
        topology: Topology,
        symbols: &[usize],
        sequences: &[&Observations],
        emission_prior: f64,
    ) -> Result<Self, HmmError> {
        let mut m = Self::uniform(topology, symbols)?;
        if sequences.is_empty() {
            return Err(HmmError::NoData);
        }
        for o in sequences {
            m.check_observation(o)?;
        }
        let n = m.n();
        let mut stay = vec![0.0f64; n];
        let mut visits = vec![0.0f64; n];
        // (N, K_s) counts of one stream at a time, reused across streams.
        let mut counts = Vec::new();
        for (s, &k) in symbols.iter().enumerate() {
            counts.clear();
            counts.resize(n * k, emission_prior.max(1e-3));
            for o in sequences {
                let t_len = o.len();
                for t in 0..t_len {
                    let j = (t * n / t_len.max(1)).min(n - 1);
                    counts[j * k + o.step(t)[s] as usize] += 1.0;
                    if s == 0 {
                        visits[j] += 1.0;
                        if t + 1 < t_len && ((t + 1) * n / t_len).min(n - 1) == j {
                            stay[j] += 1.0;
                        }
                    }
                }
            }
            for (j, row) in counts.chunks_exact_mut(k).enumerate() {
                normalize(row);
                m.set_emission_row(s, j, row);
            }
        }
        for i in 0..n {
            // The forward moves allowed from i: i + 1 ..= i + moves.
            let moves = (i + 1..n).take_while(|&j| topology.allows(i, j)).count();
            if moves == 0 {
                continue;
            }
            // Stay with the observed dwell frequency (kept away from 0 and 1), and share
            // the rest among the forward moves, nearer ones first.
            let p_stay = ((stay[i] + 1.0) / (visits[i] + 2.0)).clamp(0.05, 0.95);
            let row = &mut m.a[i * n..(i + 1) * n];
            row.fill(0.0);
            row[i] = p_stay;
            let weight = |r: usize| 0.5f64.powi(r as i32);
            let total: f64 = (0..moves).map(weight).sum();
            for r in 0..moves {
                row[i + 1 + r] = (1.0 - p_stay) * weight(r) / total;
            }
        }
        m.sync();
        Ok(m)
    }

    /// Width of the transition band: jump + 1, at most N.
    fn band_width(&self) -> usize {
        self.topology.max_jump.min(self.n() - 1) + 1
    }

    /// Recomputes what is derived from the parameters after they changed: the band form of
    /// A and whether emission products need underflow checks.
    fn sync(&mut self) {
        self.b.refresh();
        self.sync_band();
    }

    /// Recomputes the band form of A after A changed.
    fn sync_band(&mut self) {
        let (n, w) = (self.n(), self.band_width());
        let jump = w - 1;
        // Every iteration of Baum-Welch comes here: reuse the allocation, and write each
        // entry once.
        self.band.resize(n * w, 0.0);
        for (j, row) in self.band.chunks_exact_mut(w).enumerate() {
            for (k, x) in row.iter_mut().enumerate() {
                // From state j + k - jump, none before state 0.
                *x = (j + k).checked_sub(jump).map_or(0.0, |i| self.a[i * n + j]);
            }
        }
    }

    /// Number of states N.
    pub fn n(&self) -> usize {
        self.topology.states
    }

    /// Alphabet size of each stream.
    pub fn symbols(&self) -> &[usize] {
        self.b.symbols()
    }

    /// The model's topology.
    pub fn topology(&self) -> Topology {
        self.topology
    }

    /// Transition probability a_ij.
    pub fn a(&self, i: usize, j: usize) -> f64 {
        self.a[i * self.n() + j]
    }

    /// Initial probability π_i.
    pub fn pi(&self, i: usize) -> f64 {
        self.pi[i]
    }

    /// Emission probability B_s[j, k].
    pub fn b(&self, stream: usize, state: usize, symbol: usize) -> f64 {
        self.b.get(stream, state, symbol)
    }

    /// Row j of B_s: the emission distribution of state j over stream s.
    pub fn emission_row(&self, stream: usize, state: usize) -> Vec<f64> {
        self.b.row(stream, state)
    }

    fn set_emission_row(&mut self, stream: usize, state: usize, row: &[f64]) {
        self.b.set_row(stream, state, row);
    }

    /// Checks shapes, stochasticity and the topology's zeros.
    pub fn check(&self) -> Result<(), HmmError> {
        let n = self.n();
        self.topology.check()?;
        let bad = |what: String| Err(HmmError::Invalid(what));
        if self.a.len() != n * n || self.pi.len() != n || self.end.len() != n {
            return bad("sizes disagree".into());
        }
        let prob_ok = |p: f64| p.is_finite() && (0.0..=1.0 + SUM_TOLERANCE).contains(&p);
        for i in 0..n {
            let row = &self.a[i * n..(i + 1) * n];
            if row.iter().any(|&p| !prob_ok(p)) || (row.iter().sum::<f64>() - 1.0).abs() > SUM_TOLERANCE {
                return bad(format!("row {i} of A is not a probability distribution"));
            }
            if row
                .iter()
                .enumerate()
                .any(|(j, &p)| p > 0.0 && !self.topology.allows(i, j))
            {
                return bad(format!("row {i} of A breaks the Bakis topology"));
            }
        }
        if self.pi.iter().any(|&p| !prob_ok(p)) || (self.pi.iter().sum::<f64>() - 1.0).abs() > SUM_TOLERANCE {
            return bad("pi is not a probability distribution".into());
        }
        for s in 0..self.symbols().len() {
            for j in 0..n {
                let row = self.emission_row(s, j);
                if row.iter().any(|&p| !prob_ok(p)) || (row.iter().sum::<f64>() - 1.0).abs() > SUM_TOLERANCE {
                    return bad(format!("row {j} of B[{s}] is not a probability distribution"));
                }
            }
        }
        Ok(())
    }

    /// The model of some of its streams alone: the same states and transitions, the other
    /// streams' emissions summed out (exact, as streams are independent given the state).
    ///
    /// # Panics
    /// If `streams` is empty or names a stream the model does not have.
    pub fn marginal(&self, streams: &[usize]) -> DiscreteHmm {
        assert!(!streams.is_empty(), "no streams kept");
        self.with_emissions(self.b.select(streams))
    }

    /// This model's transitions with other emission tables.
    fn with_emissions(&self, b: Emissions) -> DiscreteHmm {
        DiscreteHmm {
            topology: self.topology,
            a: self.a.clone(),
            pi: self.pi.clone(),
            b,
            end: self.end.clone(),
            band: self.band.clone(),
        }
    }

    /// Checks that `o` has this model's streams and only symbols of its alphabets.
    pub fn check_observation(&self, o: &Observations) -> Result<(), HmmError> {
        o.check_alphabet(self.symbols())
    }

    /// Emission probabilities b_j(o_t) of the open `states` for the observation at one
    /// time step, as `out[states]` · e^offset; returns the offset (see
    /// [`Emissions::product`]). Closed states' entries are stale or junk, but finite.
    #[inline]
    fn emissions(&self, step: &[Symbol], states: Range<usize>, out: &mut [f64]) -> f64 {
        self.b.product(step, states, out)
    }

    /// b_j(o_t) for the open `states`, as [`Self::emissions`] gives them, with the `extra`
    /// streams multiplied in again: a column of B for one stream and no extra, else the
    /// product in `buf`. Always inlined: left to the compiler it stayed a call per step,
    /// a tenth of the instructions of a short forward pass.
    #[inline(always)]
    fn emissions_at<'a>(
        &'a self,
        step: &[Symbol],
        extra: Option<Extra>,
        states: Range<usize>,
        buf: &'a mut [f64; MAX_STATES],
    ) -> (&'a [f64], f64) {
        let offset = match (extra, step) {
            (None, [sym]) => return (self.b.column(*sym), 0.0),
            (None, _) => self.emissions(step, states, buf),
            (Some(x), _) => self.b.product_with(step, x.streams, x.unchecked, states, buf),
        };
        (&buf[..self.n()], offset)
    }

    /// Re-estimates the model from `sequences` by multi-sequence Baum-Welch, starting from
    /// the current parameters. Zeros of A and π stay zero, so the topology is kept.
    ///
    /// With `emission_prior` = 0 this is maximum likelihood and the total log-likelihood never
    /// decreases from one iteration to the next; with a prior it is the MAP estimate.
    pub fn baum_welch(&mut self, sequences: &[&Observations], opts: &TrainOptions) -> Result<TrainReport, HmmError> {
        if sequences.is_empty() {
            return Err(HmmError::NoData);
        }
        for o in sequences {
            self.check_observation(o)?;
        }
        let used = UsedSymbols::of(sequences, self.symbols());
        if !used.worth_restricting() {
            return Ok(self.baum_welch_checked(sequences, opts).0);
        }
        let mut restricted = self.with_emissions(self.b.restrict(&used));
        let remapped: Vec<Observations> = sequences.iter().map(|o| used.remap(o)).collect();
        let remapped: Vec<&Observations> = remapped.iter().collect();
        let (report, updated) = restricted.baum_welch_checked(&remapped, opts);
        self.a = restricted.a;
        self.pi = restricted.pi;
        self.b.absorb(&restricted.b, &used, &updated);
        self.sync_band();
        Ok(report)
    }

    /// [`Self::baum_welch`] on sequences known to fit; also returns, per stream, the mask
    /// of the states whose emissions it re-estimated.
    fn baum_welch_checked(&mut self, sequences: &[&Observations], opts: &TrainOptions) -> (TrainReport, Vec<u64>) {
        // The E-step takes sequences side by side, in batches best of like lengths.
        let mut by_length = sequences.to_vec();
        by_length.sort_by_key(|o| o.len());
        let mut acc = Accumulator::new(self);
        let mut previous = f64::NEG_INFINITY;
        let mut report = TrainReport {
            iterations: 0,
            log_likelihood: previous,
            converged: false,
        };
        for iteration in 1..=opts.max_iterations {
            acc.begin();
            let total = acc.add_all(self, &by_length);
            report.log_likelihood = total;
            if total.is_finite() && previous.is_finite() && (total - previous) < opts.tolerance * sequences.len() as f64
            {
                report.converged = true;
                break;
            }
            acc.update(self, opts.emission_prior);
            report.iterations = iteration;
            previous = total;
        }
        if !report.converged {
            report.log_likelihood = self.total_log_likelihood(sequences);
        }
        (report, acc.updated)
    }

    /// Sum of ln P(O | λ) over the sequences.
    pub fn total_log_likelihood(&self, sequences: &[&Observations]) -> f64 {
        sequences.iter().map(|o| self.log_likelihood(o)).sum()
    }

    /// Blends each state's emission distribution of every stream s with its image under a
    /// row-stochastic (K_s, K_s) kernel, `kernels[s]`: B_s ← (1 - weight) B_s + weight B_s·K_s.
    /// A kernel over codeword distances spreads probability to symbols near the ones seen.
    ///
    /// # Panics
    /// If there is not one K_s×K_s kernel per stream.
    pub fn smooth_emissions(&mut self, kernels: &[Vec<f64>], weight: f64) {
        assert_eq!(kernels.len(), self.symbols().len(), "one kernel per stream");
        for (stream, kernel) in kernels.iter().enumerate() {
            self.b.smooth(stream, kernel, weight);
        }
        self.sync();
    }
}

/// Scales a non-negative vector to sum to one (left alone if it sums to zero).
pub(crate) fn normalize(v: &mut [f64]) {
    let s: f64 = v.iter().sum();
    if s >= f64::MIN_POSITIVE && s.is_finite() {
        // One division, not one per entry (each within an ulp of the quotient).
        let inv = 1.0 / s;
        v.iter_mut().for_each(|x| *x *= inv);
    } else if s > 0.0 && s < f64::MIN_POSITIVE {
        // A subnormal sum, whose reciprocal overflows.
        v.iter_mut().for_each(|x| *x /= s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, SeedableRng};

    #[test]
    fn observations_read_from_a_file_are_checked_as_new_checks_them() {
        let o = Observations::new(2, vec![1, 2, 3, 4]).unwrap();
        let text = serde_json::to_string(&o).unwrap();
        assert_eq!(serde_json::from_str::<Observations>(&text).unwrap(), o);
        for bad in [
            r#"{"streams":0,"symbols":[]}"#,
            r#"{"streams":0,"symbols":[1]}"#,
            r#"{"streams":2,"symbols":[1,2,3]}"#,
        ] {
            let err = serde_json::from_str::<Observations>(bad).unwrap_err().to_string();
            assert!(err.contains("do not split into"), "{bad}: {err}");
        }
    }

    #[test]
    fn normalize_scales_to_one_and_leaves_what_it_cannot_scale() {
        let mut v = vec![1.0, 2.0, 7.0];
        normalize(&mut v);
        for (x, want) in v.iter().zip([0.1, 0.2, 0.7]) {
            assert!((x - want).abs() <= 2.0 * f64::EPSILON * want, "{x} vs {want}");
        }
        // A subnormal sum, whose reciprocal would overflow to infinity.
        let tiny = f64::MIN_POSITIVE / 8.0;
        let mut v = vec![tiny, 3.0 * tiny];
        normalize(&mut v);
        assert_eq!(v, [0.25, 0.75]);
        for (mut v, what) in [(vec![0.0, 0.0], "zero"), (vec![f64::MAX, f64::MAX], "overflowing")] {
            let before = v.clone();
            normalize(&mut v);
            assert_eq!(v, before, "a {what} sum leaves the vector as it was");
        }
    }

    /// Training on tables restricted to the symbols in use gives the model that training
    /// on the whole tables gives: the oracle is the unrestricted loop itself.
    #[test]
    fn restricted_training_equals_training_on_the_whole_alphabet() {
        let mut rng = StdRng::seed_from_u64(11);
        let alphabet = [64, 6, 1];
        for (states, len, prior) in [(5, 9, 0.1), (5, 9, 0.0), (8, 3, 0.0), (8, 3, 0.01), (3, 30, 0.1)] {
            let topology = Topology {
                states,
                max_jump: 2,
                end_states: 0,
                pace: None,
            };
            let m = DiscreteHmm::random(topology, &alphabet, &mut rng).unwrap();
            let seqs: Vec<Observations> = (0..2)
                .map(|_| {
                    let symbols = (0..len)
                        .flat_map(|_| alphabet.map(|k| rng.gen_range(0..k as Symbol)))
                        .collect();
                    Observations::new(alphabet.len(), symbols).unwrap()
                })
                .collect();
            let refs: Vec<&Observations> = seqs.iter().collect();
            assert!(UsedSymbols::of(&refs, &alphabet).worth_restricting());
            let opts = TrainOptions {
                max_iterations: 6,
                tolerance: f64::NEG_INFINITY,
                emission_prior: prior,
            };
            let (mut whole, mut restricted) = (m.clone(), m.clone());
            let (want, _) = whole.baum_welch_checked(&refs, &opts);
            let got = restricted.baum_welch(&refs, &opts).unwrap();
            assert_eq!(got.iterations, want.iterations);
            assert!((got.log_likelihood - want.log_likelihood).abs() < 1e-9);
            let close = |x: f64, y: f64| (x - y).abs() <= 1e-12 * x.abs().max(1e-300);
            for i in 0..states {
                assert!(close(restricted.pi(i), whole.pi(i)));
                for j in 0..states {
                    assert!(close(restricted.a(i, j), whole.a(i, j)), "a[{i}][{j}]");
                }
                for (s, &k) in alphabet.iter().enumerate() {
                    for sym in 0..k {
                        let (x, y) = (restricted.b(s, i, sym), whole.b(s, i, sym));
                        assert!(
                            close(x, y),
                            "{states} states, prior {prior}: b{s}[{i}][{sym}] {x} vs {y}"
                        );
                    }
                }
            }
            // (8, 3) leaves states 5-7 unreached: without a prior they keep their rows.
            if states == 8 && prior == 0.0 {
                assert_eq!(restricted.emission_row(0, 7), m.emission_row(0, 7));
            }
            restricted.check().unwrap();
        }
    }

    /// The M-step writes each re-estimated row of A into the band form the forward pass
    /// reads as well: after training, the band is what deriving it from A gives.
    #[test]
    fn training_leaves_the_band_of_the_trained_transitions() {
        let mut rng = StdRng::seed_from_u64(12);
        for (states, max_jump, end_states) in [(5, 2, 0), (1, 1, 0), (7, 3, 2), (12, 1, 1)] {
            let topology = Topology {
                states,
                max_jump,
                end_states,
                pace: None,
            };
            let mut m = DiscreteHmm::random(topology, &[9], &mut rng).unwrap();
            let seqs: Vec<Observations> = (0..3)
                .map(|_| Observations::single((0..20).map(|_| rng.gen_range(0..9)).collect()))
                .collect();
            let refs: Vec<&Observations> = seqs.iter().collect();
            let before = m.band.clone();
            m.baum_welch(&refs, &TrainOptions::default()).unwrap();
            let mut derived = m.clone();
            derived.sync_band();
            assert_eq!(m.band, derived.band, "{states} states, jump {max_jump}");
            if states > 1 {
                assert_ne!(m.band, before, "training changed A");
            }
        }
    }
}
