//! A stream's noise level, for a motion threshold in the stream's own terms: how fast the
//! stream seems to move in its stiller seconds (minimum statistics, as speech detectors
//! track the noise floor). Each block of readings gives its 90th-percentile speed, so a
//! quantised sensor's occasional flicker counts and a lone spike does not; the highest of a
//! second's blocks is that second's noise; and the level is the 10th percentile of the
//! last minute's seconds, not their minimum, which over hundreds of seconds finds the one
//! that happened not to flicker at all.

/// Length of a block, ms.
const BLOCK_MS: f64 = 200.0;

/// Blocks in a second.
const WINDOW: usize = 5;

/// Seconds' noise values kept (one a block: a minute).
const KEPT: usize = 300;

/// The quantile of the kept seconds taken as the level.
const QUANTILE: f64 = 0.1;

/// Fewest readings a block needs: a percentile of one or two says little.
const MIN_BLOCK: usize = 5;

/// Most speeds kept for one block (a fast sensor's block is sampled, not kept whole, so
/// memory stays bounded whatever the rate).
const MAX_BLOCK: usize = 256;

/// The noise level of one stream.
#[derive(Clone, Debug, Default)]
pub(super) struct NoiseFloor {
    block_start: Option<f64>,
    speeds: Vec<f64>,
    /// The last blocks' 90th-percentile speeds, oldest first.
    recent: std::collections::VecDeque<f64>,
    /// The last minute's seconds' noise, oldest first.
    seconds: std::collections::VecDeque<f64>,
    level: Option<f64>,
}

impl NoiseFloor {
    /// Takes the speed measured at `t_ms`.
    pub(super) fn observe(&mut self, t_ms: f64, speed: f64) {
        let start = *self.block_start.get_or_insert(t_ms);
        // A block is at least BLOCK_MS and MIN_BLOCK readings long, so that a slow sensor's
        // blocks are longer, not ignored.
        if t_ms - start >= BLOCK_MS && self.speeds.len() >= MIN_BLOCK {
            let at = self.speeds.len() * 9 / 10;
            let high = *self.speeds.select_nth_unstable_by(at, f64::total_cmp).1;
            if self.recent.len() == WINDOW {
                self.recent.pop_front();
            }
            self.recent.push_back(high);
            if self.recent.len() == WINDOW {
                if self.seconds.len() == KEPT {
                    self.seconds.pop_front();
                }
                self.seconds.push_back(self.recent.iter().copied().fold(0.0, f64::max));
                let mut sorted: Vec<f64> = self.seconds.iter().copied().collect();
                let at = ((sorted.len() - 1) as f64 * QUANTILE).round() as usize;
                self.level = Some(*sorted.select_nth_unstable_by(at, f64::total_cmp).1);
            }
            self.speeds.clear();
            self.block_start = Some(t_ms);
        }
        if self.speeds.len() < MAX_BLOCK && speed.is_finite() {
            self.speeds.push(speed);
        }
    }

    /// The noise level in speed units, once a whole second has been seen.
    pub(super) fn level(&self) -> Option<f64> {
        self.level
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Feeds `speed(i)` for `count` readings `step` ms apart from reading `from`; the next.
    fn feed(n: &mut NoiseFloor, from: usize, count: usize, step: f64, speed: impl Fn(usize) -> f64) -> usize {
        for i in from..from + count {
            n.observe(i as f64 * step, speed(i));
        }
        from + count
    }

    /// Still: 0.5, flickering to 2.0 one reading in five, and a spike one in twenty.
    fn still(i: usize) -> f64 {
        match i % 20 {
            3 => 1e6,
            j if j % 5 == 0 => 2.0,
            _ => 0.5,
        }
    }

    #[test]
    fn the_level_is_the_noise_of_the_stiller_seconds_of_the_last_minute() {
        let mut n = NoiseFloor::default();
        let at = feed(&mut n, 0, 90, 10.0, still);
        assert_eq!(n.level(), None, "not a second yet");
        // 10 s still, then 30 s moving: a quarter of the minute was still.
        let at = feed(&mut n, at, 1000, 10.0, still);
        assert_eq!(n.level(), Some(2.0), "the flicker counts, the spike does not");
        let at = feed(&mut n, at, 3000, 10.0, |_| 9.0);
        assert_eq!(
            n.level(),
            Some(2.0),
            "moving seconds do not raise it while a tenth is still"
        );
        // A minute of motion: the still seconds are forgotten.
        feed(&mut n, at, 6000, 10.0, |_| 9.0);
        assert_eq!(n.level(), Some(9.0));
    }

    #[test]
    fn slow_sensors_get_longer_blocks_and_fast_ones_bounded_memory() {
        let mut n = NoiseFloor::default();
        // 10 Hz: two readings in 200 ms, so a block is five readings; a second is 2.5 s.
        let at = feed(&mut n, 0, 26, 100.0, |_| 1.0);
        assert_eq!(n.level(), Some(1.0));
        // 10 kHz: a block's speeds are capped.
        let mut fast = NoiseFloor::default();
        feed(&mut fast, at, 20_000, 0.1, |_| 2.0);
        assert!(fast.speeds.len() <= MAX_BLOCK);
        assert_eq!(fast.level(), Some(2.0));
    }
}
