//! Multi-sequence Baum-Welch: the expected counts of one iteration (E-step) and the
//! re-estimation from them (M-step).

use super::band::{self, with_width, Width};
use super::pace;
use super::{normalize, DiscreteHmm, Observations, MAX_STATES, MIN_VISITS, RESCALE_BELOW};

/// A step's posterior normaliser below which alpha_t and beta_t are brought back to sum 1
/// first. Each may have shrunk past RESCALE_BELOW (1e-50) before it is rescaled, and their
/// overlap is smaller still where the model explains the sequence badly; from sum 1 the
/// overlap alone has all of f64's range.
const NORM_BELOW: f64 = 1e-150;

/// Expected counts gathered over sequences in one Baum-Welch iteration, with reusable
/// per-sequence work buffers.
pub(super) struct Accumulator {
    n: usize,
    /// Width of the model's transition band, jump + 1.
    w: usize,
    /// (N) expected starts.
    pi: Vec<f64>,
    /// (N, w) expected transitions in band form: entry (i, d) counts i → i+d.
    trans: Vec<f64>,
    /// Expected emissions, in the layout of the model's emission tables: the counts of one
    /// symbol are contiguous over the states, so a step adds one vector per stream.
    emit: Vec<f64>,
    /// (N, w) the outgoing band of the model's A: entry (i, d) is a_{i,i+d}, zero past N.
    out: Vec<f64>,
    /// (T, N) forward variables as the forward pass hands them over, each step at its own
    /// scale (the pass rescales before the next step, when they have grown small).
    alpha: Vec<f64>,
    /// (T, N) emission probabilities, for sequences of more than one stream.
    e: Vec<f64>,
    /// Per stream, bit j set once the M-step has re-estimated state j's emissions.
    pub(super) updated: Vec<u64>,
}

impl Accumulator {
    pub(super) fn new(m: &DiscreteHmm) -> Self {
        let (n, w) = (m.n(), m.band_width());
        Self {
            n,
            w,
            pi: vec![0.0; n],
            trans: vec![0.0; n * w],
            emit: m.b.zeros(),
            out: vec![0.0; n * w],
            alpha: Vec::new(),
            e: Vec::new(),
            updated: vec![0; m.symbols().len()],
        }
    }

    /// Starts an iteration on the current parameters of `m`.
    pub(super) fn begin(&mut self, m: &DiscreteHmm) {
        self.pi.fill(0.0);
        self.trans.fill(0.0);
        self.emit.fill(0.0);
        let (n, w) = (self.n, self.w);
        for i in 0..n {
            for d in 0..w {
                self.out[i * w + d] = if i + d < n { m.a[i * n + i + d] } else { 0.0 };
            }
        }
    }

    /// Adds one sequence's expected counts; returns its log-likelihood.
    pub(super) fn add(&mut self, m: &DiscreteHmm, o: &Observations) -> f64 {
        with_width!(self.w, |width| self.add_band(m, o, width))
    }

    fn add_band<B: Width>(&mut self, m: &DiscreteHmm, o: &Observations, width: B) -> f64 {
        let (n, t_len) = (self.n, o.len());
        if t_len == 0 {
            return 0.0;
        }
        self.alpha.resize(t_len * n, 0.0);
        // Forward, keeping each step's variables for the backward pass, and its emissions
        // where they are a product over streams (one stream's are a column of its table).
        let single = o.streams() == 1;
        if !single {
            self.e.resize(t_len * n, 0.0);
        }
        let (alpha, emissions) = (&mut self.alpha, &mut self.e);
        let log_p = m.forward_band(o, None, width, |t, e, a| {
            if !single {
                emissions[t * n..(t + 1) * n].copy_from_slice(e);
            }
            alpha[t * n..(t + 1) * n].copy_from_slice(a);
        });
        if !log_p.is_finite() {
            return log_p;
        }
        // Backward from the end weights, with the posteriors of each step taken on the
        // way: gamma_t(i) = alpha_t(i) beta_t(i) / norm_t and xi_t(i, j) = alpha_t(i) a_ij
        // e_{t+1}(j) beta_{t+1}(j) / norm_t, where norm_t = Σ_i alpha_t(i) beta_t(i) serves
        // both because beta_t is computed from beta_{t+1} as it stands. Beta is rescaled
        // by its own sum when it grows small (the forward scales would let it overflow in
        // states the forward pass cannot reach yet, and a left-right model has many).
        let pace = m.topology.pace_for(t_len);
        let mut beta = [0.0f64; MAX_STATES];
        for j in pace::open(pace.as_ref(), t_len - 1, n) {
            beta[j] = m.end[j];
        }
        normalize(&mut beta[..n]);
        // f = e_{t+1} ⊙ beta_{t+1}, zero past N for the band.
        let mut f = width.padded();
        let f = f.as_mut();
        // Zero past N, as `accumulate` wants it.
        let mut gamma = [0.0f64; MAX_STATES];
        for t in (0..t_len).rev() {
            let last = t + 1 == t_len;
            if !last {
                band::backward(width, f, &self.out, &mut beta[..n], pace::open(pace.as_ref(), t, n));
            }
            let al = &mut self.alpha[t * n..(t + 1) * n];
            let be = &mut beta[..n];
            let mut norm: f64 = al.iter().zip(be.iter()).map(|(a, b)| a * b).sum();
            if norm < NORM_BELOW {
                // Alpha and beta are both allowed to shrink, and their overlap can be
                // small too: start again from both at sum 1 before it underflows.
                normalize(al);
                // f as beta_t: it gives the transitions' terms their scale.
                let s: f64 = be.iter().sum();
                if s > 0.0 && s.is_finite() {
                    be.iter_mut().for_each(|x| *x /= s);
                    f.iter_mut().for_each(|x| *x /= s);
                }
                norm = al.iter().zip(be.iter()).map(|(a, b)| a * b).sum();
            }
            // A subnormal normaliser would make 1 / norm infinite, and the counts NaN: such
            // a step (forward and backward disagree beyond f64's range) adds nothing.
            if norm >= f64::MIN_POSITIVE && norm.is_finite() {
                let inv = 1.0 / norm;
                for i in 0..n {
                    gamma[i] = al[i] * be[i] * inv;
                }
                if t == 0 {
                    self.pi.iter_mut().zip(gamma.iter()).for_each(|(p, g)| *p += g);
                }
                m.b.accumulate(&mut self.emit, o.step(t), &gamma);
                if !last {
                    band::transitions(width, f, &self.out, &mut self.trans, |i| al[i] * inv);
                }
            }
            if t == 0 {
                break;
            }
            if be.iter().sum::<f64>() < RESCALE_BELOW {
                normalize(be);
            }
            let e = if single {
                m.b.column(o.step(t)[0])
            } else {
                &self.e[t * n..(t + 1) * n]
            };
            for j in 0..n {
                f[j] = e[j] * be[j];
            }
        }
        log_p
    }

    /// M-step: writes the re-estimated parameters into `m`. Rows with (next to) no expected
    /// visits keep their old values, so unvisited states stay well defined.
    pub(super) fn update(&mut self, m: &mut DiscreteHmm, prior: f64) {
        self.update_parameters(m, prior);
        // The emission tables refreshed themselves.
        m.sync_band();
    }

    fn update_parameters(&mut self, m: &mut DiscreteHmm, prior: f64) {
        let n = self.n;
        if self.pi.iter().sum::<f64>() > MIN_VISITS {
            m.pi.copy_from_slice(&self.pi);
            normalize(&mut m.pi);
        }
        let w = self.w;
        for i in 0..n {
            // The band's entries past N count nothing: their transitions are zero.
            let row = &self.trans[i * w..i * w + w.min(n - i)];
            let visits: f64 = row.iter().sum();
            if visits > MIN_VISITS {
                // Entries outside the band are zero and stay so.
                let a = &mut m.a[i * n + i..i * n + i + row.len()];
                a.copy_from_slice(row);
                normalize(a);
            }
        }
        m.b.reestimate(&self.emit, prior, MIN_VISITS, &mut self.updated);
    }
}
