//! Lee and Kim's threshold model: an ergodic HMM over copies of every state of every
//! gesture model. Each copy keeps its emissions and its self-transition a_ii and spreads
//! the rest, 1 - a_ii, equally over the other M - 1 states.
//!
//! Its Viterbi step costs O(M), not O(M²): the best way into state j from another state is
//! the best of all sources but j's own, so the two best sources suffice.

use super::ln;

/// The threshold model's Viterbi column.
#[derive(Clone, Debug)]
pub(super) struct Threshold {
    /// (M) ln a_ii.
    stay: Vec<f64>,
    /// (M) ln((1 - a_ii) / (M - 1)).
    leave: Vec<f64>,
    /// ln(1 / M): entering any state, at the start or from a gesture's end.
    enter: f64,
    /// (M) best path score into each state, relative to the best.
    delta: Vec<f64>,
}

impl Threshold {
    /// The threshold model over states with these self-transitions.
    pub(super) fn new(self_loops: &[f64]) -> Self {
        let m = self_loops.len();
        let others = (m.max(2) - 1) as f64;
        Self {
            stay: self_loops.iter().map(|&a| ln(a)).collect(),
            // A single state has nowhere to go: it stays.
            leave: self_loops
                .iter()
                .map(|&a| {
                    if m > 1 {
                        ln((1.0 - a) / others)
                    } else {
                        f64::NEG_INFINITY
                    }
                })
                .collect(),
            enter: -(m as f64).ln(),
            delta: vec![f64::NEG_INFINITY; m],
        }
    }

    /// ln(1 / M), what entering the model costs.
    pub(super) fn entry(&self) -> f64 {
        self.enter
    }

    /// One step with the emissions `emit` (ln b of every state); `exit` is the best
    /// score of a gesture path ending at the step before. Returns the best score, by which
    /// every score is then lowered so that the best is 0.
    pub(super) fn step(&mut self, exit: f64, emit: &[f64], first: bool) -> f64 {
        let (mut top, mut second, mut arg) = (f64::NEG_INFINITY, f64::NEG_INFINITY, usize::MAX);
        for (i, (d, l)) in self.delta.iter().zip(&self.leave).enumerate() {
            let v = d + l;
            if v > top {
                (second, top, arg) = (top, v, i);
            } else if v > second {
                second = v;
            }
        }
        let entry = if first { self.enter } else { exit + self.enter };
        let mut best = f64::NEG_INFINITY;
        for (j, ((d, s), e)) in self.delta.iter_mut().zip(&self.stay).zip(emit).enumerate() {
            let other = if j == arg { second } else { top };
            let v = (*d + s).max(other).max(entry) + e;
            *d = v;
            best = best.max(v);
        }
        self.delta.iter_mut().for_each(|d| *d -= best);
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same step by brute force over every (i, j) pair.
    fn brute(delta: &[f64], a_self: &[f64], exit: f64, emit: &[f64]) -> Vec<f64> {
        let m = delta.len();
        (0..m)
            .map(|j| {
                let mut best = exit - (m as f64).ln();
                for i in 0..m {
                    let a = if i == j {
                        a_self[i]
                    } else {
                        (1.0 - a_self[i]) / (m - 1) as f64
                    };
                    best = best.max(delta[i] + a.ln());
                }
                best + emit[j]
            })
            .collect()
    }

    #[test]
    fn a_step_matches_the_full_ergodic_recursion() {
        let a_self = [0.6, 0.9, 0.3, 0.5, 0.75];
        let mut th = Threshold::new(&a_self);
        let emits = [
            [-1.0, -2.0, -0.5, -3.0, -1.5],
            [-0.2, -4.0, -1.0, -0.1, -2.5],
            [-3.0, -0.3, -0.3, -2.0, -0.7],
            [-1.1, -1.2, -1.3, -1.4, -1.5],
        ];
        let exits = [f64::NEG_INFINITY, -0.5, -7.0, 0.3];
        let mut delta = vec![f64::NEG_INFINITY; 5];
        for (t, (emit, &exit)) in emits.iter().zip(&exits).enumerate() {
            let want = if t == 0 {
                emit.iter().map(|e| e - 5f64.ln()).collect()
            } else {
                brute(&delta, &a_self, exit, emit)
            };
            let best = th.step(exit, emit, t == 0);
            let top = want.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert!((best - top).abs() < 1e-12, "step {t}: best {best} vs {top}");
            for (got, w) in th.delta.iter().zip(&want) {
                assert!((got - (w - top)).abs() < 1e-12, "step {t}: {got} vs {}", w - top);
            }
            delta = want.iter().map(|w| w - top).collect();
        }
    }
}
