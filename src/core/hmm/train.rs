//! Multi-sequence Baum-Welch: the expected counts of one iteration (E-step) and the
//! re-estimation from them (M-step).

use super::{normalize, DiscreteHmm, Observations, MAX_STATES, MIN_VISITS, RESCALE_BELOW};

/// Expected counts gathered over sequences in one Baum-Welch iteration, with reusable
/// per-sequence work buffers.
pub(super) struct Accumulator {
    n: usize,
    /// (N) expected starts.
    pi: Vec<f64>,
    /// (N, N) expected transitions.
    trans: Vec<f64>,
    /// Expected emissions, in the layout of the model's emission tables: the counts of one
    /// symbol are contiguous over the states, so a step adds one vector per stream.
    emit: Vec<f64>,
    /// (T, N) scaled forward variables.
    alpha: Vec<f64>,
    /// (T, N) scaled backward variables.
    beta: Vec<f64>,
    /// (T, N) emission probabilities.
    e: Vec<f64>,
    /// (T) scale factors.
    c: Vec<f64>,
    /// (T) Σ_i alpha_t(i) beta_t(i), the posteriors' normaliser at each step.
    norm: Vec<f64>,
    /// Per stream, bit j set once the M-step has re-estimated state j's emissions.
    pub(super) updated: Vec<u64>,
}

impl Accumulator {
    pub(super) fn new(m: &DiscreteHmm) -> Self {
        let n = m.n();
        Self {
            n,
            pi: vec![0.0; n],
            trans: vec![0.0; n * n],
            emit: m.b.zeros(),
            alpha: Vec::new(),
            beta: Vec::new(),
            e: Vec::new(),
            c: Vec::new(),
            norm: Vec::new(),
            updated: vec![0; m.symbols().len()],
        }
    }

    pub(super) fn clear(&mut self) {
        self.pi.fill(0.0);
        self.trans.fill(0.0);
        self.emit.fill(0.0);
    }

    /// Adds one sequence's expected counts; returns its log-likelihood.
    pub(super) fn add(&mut self, m: &DiscreteHmm, o: &Observations) -> f64 {
        let (n, t_len) = (self.n, o.len());
        if t_len == 0 {
            return 0.0;
        }
        let jump = m.topology.max_jump;
        self.alpha.resize(t_len * n, 0.0);
        self.beta.resize(t_len * n, 0.0);
        // Each step's product writes a whole stride, past its own N entries into the next
        // step's (rewritten next), so the last needs room beyond T·N.
        self.e.resize(t_len * n + m.b.stride(), 0.0);
        self.c.resize(t_len, 0.0);
        // A step's emission scale is common to all states, so it cancels from the
        // posteriors and only the log-likelihood needs it.
        let mut log_p = 0.0;
        for t in 0..t_len {
            log_p += m.emissions(o.step(t), &mut self.e[t * n..]);
        }
        // Forward, normalised to sum 1 at each step. The scale factors' product is taken to
        // the log domain only when it has shrunk by RESCALE_BELOW, not at every step.
        let mut scale = 1.0;
        for t in 0..t_len {
            let (done, rest) = self.alpha.split_at_mut(t * n);
            let cur = &mut rest[..n];
            let e = &self.e[t * n..(t + 1) * n];
            if t == 0 {
                for j in 0..n {
                    cur[j] = m.pi[j] * e[j];
                }
            } else {
                let prev = &done[(t - 1) * n..];
                for j in 0..n {
                    let mut s = 0.0;
                    for i in j.saturating_sub(jump)..j + 1 {
                        s += prev[i] * m.a[i * n + j];
                    }
                    cur[j] = s * e[j];
                }
            }
            let c: f64 = cur.iter().sum();
            if c <= 0.0 || !c.is_finite() {
                return f64::NEG_INFINITY;
            }
            cur.iter_mut().for_each(|x| *x /= c);
            self.c[t] = c;
            scale *= c;
            if scale < RESCALE_BELOW {
                log_p += scale.ln();
                scale = 1.0;
            }
        }
        log_p += scale.ln();
        let last = &self.alpha[(t_len - 1) * n..];
        let z: f64 = last.iter().zip(&m.end).map(|(a, w)| a * w).sum();
        if z <= 0.0 {
            return f64::NEG_INFINITY;
        }
        log_p += z.ln();
        // Backward, normalised at each step by its own sum. (Reusing the forward scale
        // factors lets beta overflow in states the forward pass cannot reach yet, and a
        // left-right model has many.) Posteriors are then normalised per time step.
        self.beta[(t_len - 1) * n..].copy_from_slice(&m.end);
        normalize(&mut self.beta[(t_len - 1) * n..]);
        for t in (0..t_len - 1).rev() {
            let (head, tail) = self.beta.split_at_mut((t + 1) * n);
            let next = &tail[..n];
            let cur = &mut head[t * n..];
            let e = &self.e[(t + 1) * n..(t + 2) * n];
            for i in 0..n {
                let a = &m.a[i * n..(i + 1) * n];
                let mut s = 0.0;
                for j in i..(i + jump + 1).min(n) {
                    s += a[j] * e[j] * next[j];
                }
                cur[i] = s;
            }
            normalize(cur);
        }
        // gamma_t(i) ∝ alpha_t(i) beta_t(i); xi_t(i,j) ∝ alpha_t(i) a_ij e_{t+1}(j) beta_{t+1}(j).
        // The xi normaliser needs no pass of its own: since alpha_{t+1}(j) c_{t+1} =
        // Σ_i alpha_t(i) a_ij e_{t+1}(j), it is c_{t+1} Σ_j alpha_{t+1}(j) beta_{t+1}(j).
        self.norm.clear();
        for t in 0..t_len {
            let al = &self.alpha[t * n..(t + 1) * n];
            let be = &self.beta[t * n..(t + 1) * n];
            self.norm.push(al.iter().zip(be).map(|(a, b)| a * b).sum());
        }
        // Zero past N, as `accumulate` wants it.
        let mut gamma = [0.0f64; MAX_STATES];
        for t in 0..t_len {
            let norm = self.norm[t];
            if norm <= 0.0 || !norm.is_finite() {
                continue;
            }
            let al = &self.alpha[t * n..(t + 1) * n];
            let be = &self.beta[t * n..(t + 1) * n];
            let inv = 1.0 / norm;
            for i in 0..n {
                gamma[i] = al[i] * be[i] * inv;
            }
            if t == 0 {
                self.pi.iter_mut().zip(&gamma).for_each(|(p, g)| *p += g);
            }
            m.b.accumulate(&mut self.emit, o.step(t), &gamma);
            if t + 1 < t_len {
                let total = self.c[t + 1] * self.norm[t + 1];
                if total <= 0.0 || !total.is_finite() {
                    continue;
                }
                let w = 1.0 / total;
                let e = &self.e[(t + 1) * n..(t + 2) * n];
                let be_next = &self.beta[(t + 1) * n..(t + 2) * n];
                for i in 0..n {
                    let (a, trans) = (&m.a[i * n..(i + 1) * n], &mut self.trans[i * n..(i + 1) * n]);
                    let ai = al[i] * w;
                    for j in i..(i + jump + 1).min(n) {
                        trans[j] += ai * a[j] * e[j] * be_next[j];
                    }
                }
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
        for i in 0..n {
            let row = &self.trans[i * n..(i + 1) * n];
            if row.iter().sum::<f64>() > MIN_VISITS {
                m.a[i * n..(i + 1) * n].copy_from_slice(row);
                normalize(&mut m.a[i * n..(i + 1) * n]);
            }
        }
        m.b.reestimate(&self.emit, prior, MIN_VISITS, &mut self.updated);
    }
}
