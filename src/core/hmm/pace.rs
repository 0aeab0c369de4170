//! Keeping pace: an optional global constraint on the state paths of a left-right model,
//! the HMM's counterpart of the band that DTW puts around the diagonal (Sakoe and Chiba).
//!
//! A Bakis chain may dwell in any state for as long as it likes, so a model of one gesture
//! can explain another's take by lingering in the states that fit it and racing through
//! the rest: a single stroke is a part of a square. Performances of one gesture vary in
//! speed, but rarely by that much, so a paced model lets a path be at step t of T only
//! within `radius` states of the diagonal t (N - 1) / (T - 1), where the radius is a
//! fraction of N. The constraint holds in training as in scoring, so Baum-Welch is EM over
//! the paths the band allows.

use std::ops::Range;

/// The least radius, in states: at least three states stay open at every step.
const MIN_RADIUS: f64 = 1.5;

/// The states a path may occupy at each step of one sequence.
#[derive(Clone, Copy, Debug)]
pub(super) struct Pace {
    n: usize,
    jump: usize,
    /// States the diagonal advances per step.
    slope: f64,
    radius: f64,
}

impl Pace {
    /// For a sequence of `t_len` steps through `n` states that may move `jump` ahead, with
    /// a band of `fraction` × n states either side of the diagonal; `None` where no band is
    /// set (every state is open at every step).
    pub(super) fn new(fraction: Option<f64>, n: usize, jump: usize, t_len: usize) -> Option<Pace> {
        let fraction = fraction?;
        let slope = if t_len > 1 {
            (n - 1) as f64 / (t_len - 1) as f64
        } else {
            0.0
        };
        Some(Pace {
            n,
            jump,
            slope,
            radius: (fraction * n as f64).max(MIN_RADIUS),
        })
    }

    /// The open states at step `t`. Where the diagonal runs ahead of what the chain can
    /// reach (a model of more states than the sequence can cross), the band's lower edge
    /// waits at the furthest reachable state, so every sequence keeps a path, and a finite
    /// likelihood.
    #[inline]
    pub(super) fn states(&self, t: usize) -> Range<usize> {
        let centre = t as f64 * self.slope;
        let lo = (centre - self.radius).ceil().max(0.0) as usize;
        let hi = ((centre + self.radius).floor() as usize).min(self.n - 1);
        lo.min(self.jump.saturating_mul(t)).min(hi)..hi + 1
    }
}

/// The open states at step `t` under `pace`, all `n` without one.
#[inline]
pub(super) fn open(pace: Option<&Pace>, t: usize, n: usize) -> Range<usize> {
    pace.map_or(0..n, |p| p.states(t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_the_diagonal_within_the_radius() {
        // 11 states over 21 steps: the diagonal advances half a state a step; radius 0.3
        // × 11 = 3.3 states.
        let p = Pace::new(Some(0.3), 11, 2, 21).unwrap();
        assert_eq!(p.states(0), 0..4);
        assert_eq!(p.states(10), 2..9, "centre 5");
        assert_eq!(p.states(20), 7..11, "centre 10, the last state");
        assert!(Pace::new(None, 11, 2, 21).is_none());
        assert_eq!(open(None, 7, 11), 0..11);
    }

    #[test]
    fn never_narrower_than_three_states() {
        let p = Pace::new(Some(0.01), 20, 2, 20).unwrap();
        assert_eq!(p.states(10), 9..12, "centre 10, radius 1.5");
    }

    #[test]
    fn waits_where_the_diagonal_outruns_the_chain() {
        // 40 states in 5 steps: the diagonal moves 9.75 states a step, the chain 2.
        let p = Pace::new(Some(0.1), 40, 2, 5).unwrap();
        for t in 0..5 {
            let s = p.states(t);
            assert!(
                s.start <= 2 * t && 2 * t < s.end,
                "step {t}: {s:?} misses state {}",
                2 * t
            );
        }
    }
}
