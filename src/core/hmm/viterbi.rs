//! The most likely state path (Viterbi, in the log domain).

use super::{pace, DiscreteHmm, Observations, MAX_STATES};

impl DiscreteHmm {
    /// The most likely state path and its log-probability (Viterbi, in the log domain).
    pub fn viterbi(&self, o: &Observations) -> (Vec<usize>, f64) {
        let n = self.n();
        let t_len = o.len();
        if t_len == 0 {
            return (Vec::new(), 0.0);
        }
        let ln = |p: f64| if p > 0.0 { p.ln() } else { f64::NEG_INFINITY };
        let mut e = [0.0f64; MAX_STATES];
        let mut delta = vec![f64::NEG_INFINITY; n];
        let mut back = vec![0usize; t_len * n];
        let pace = self.topology.pace_for(t_len);
        let open0 = pace::open(pace.as_ref(), 0, n);
        let offset = self.emissions(o.step(0), open0.clone(), &mut e);
        for j in open0 {
            delta[j] = ln(self.pi[j]) + ln(e[j]) + offset;
        }
        let mut next = vec![f64::NEG_INFINITY; n];
        for t in 1..t_len {
            let open = pace::open(pace.as_ref(), t, n);
            let offset = self.emissions(o.step(t), open.clone(), &mut e);
            for j in 0..n {
                if !open.contains(&j) {
                    (next[j], back[t * n + j]) = (f64::NEG_INFINITY, j);
                    continue;
                }
                let (mut best, mut arg) = (f64::NEG_INFINITY, j);
                for i in j.saturating_sub(self.topology.max_jump)..=j {
                    let v = delta[i] + ln(self.a[i * n + j]);
                    if v > best {
                        best = v;
                        arg = i;
                    }
                }
                next[j] = best + ln(e[j]) + offset;
                back[t * n + j] = arg;
            }
            std::mem::swap(&mut delta, &mut next);
        }
        let (mut state, mut best) = (0, f64::NEG_INFINITY);
        for j in 0..n {
            let v = delta[j] + ln(self.end[j]);
            if v > best {
                best = v;
                state = j;
            }
        }
        let mut path = vec![0; t_len];
        for t in (0..t_len).rev() {
            path[t] = state;
            state = back[t * n + state];
        }
        (path, best)
    }
}
