//! The segmenter's recent readings: times, raw values and smoothed values of the last few
//! readings of one stream, oldest first, in one flat ring. A reading costs no allocation
//! once the ring has grown to the speed window, and a stream's whole history is three
//! contiguous blocks, so the server's hundreds of streams, each touched once per reading,
//! stay cheap to bring back into cache.

/// A ring of readings of a fixed channel count, holding at most `max` readings.
#[derive(Clone, Debug)]
pub(super) struct History {
    channels: usize,
    max: usize,
    /// Slots allocated (a power of two, at most `max` rounded up).
    cap: usize,
    /// Slot of the oldest reading.
    head: usize,
    len: usize,
    times: Vec<f64>,
    /// (cap, channels)
    raw: Vec<f64>,
    /// (cap, channels)
    smooth: Vec<f64>,
}

impl History {
    /// An empty history for readings of `channels` values, keeping at most `max` readings.
    pub(super) fn new(channels: usize, max: usize) -> Self {
        assert!(
            channels > 0 && max > 0,
            "a history holds at least one reading of one channel"
        );
        Self {
            channels,
            max,
            cap: 0,
            head: 0,
            len: 0,
            times: Vec::new(),
            raw: Vec::new(),
            smooth: Vec::new(),
        }
    }

    pub(super) fn len(&self) -> usize {
        self.len
    }

    fn slot(&self, i: usize) -> usize {
        debug_assert!(i < self.len);
        (self.head + i) & (self.cap - 1)
    }

    fn row(&self, i: usize) -> std::ops::Range<usize> {
        let s = self.slot(i) * self.channels;
        s..s + self.channels
    }

    /// Time of the i-th oldest reading.
    pub(super) fn time(&self, i: usize) -> f64 {
        self.times[self.slot(i)]
    }

    /// Raw values of the i-th oldest reading.
    pub(super) fn raw(&self, i: usize) -> &[f64] {
        &self.raw[self.row(i)]
    }

    /// Smoothed values of the i-th oldest reading.
    pub(super) fn smooth(&self, i: usize) -> &[f64] {
        &self.smooth[self.row(i)]
    }

    /// Appends a reading whose smoothed values move from the newest reading's towards
    /// `values` by `alpha` (or are `values` themselves when the history is empty). The
    /// oldest reading makes room when `max` are held.
    pub(super) fn push(&mut self, t_ms: f64, values: &[f64], alpha: f64) {
        assert_eq!(values.len(), self.channels, "wrong channel count");
        if self.len == self.max {
            self.pop_front();
        }
        if self.len == self.cap {
            self.grow();
        }
        let new = (self.head + self.len) & (self.cap - 1);
        let c = self.channels;
        self.times[new] = t_ms;
        self.raw[new * c..(new + 1) * c].copy_from_slice(values);
        if self.len == 0 {
            self.smooth[new * c..(new + 1) * c].copy_from_slice(values);
        } else {
            let last = self.slot(self.len - 1) * c;
            for ch in 0..c {
                let s = self.smooth[last + ch];
                self.smooth[new * c + ch] = s + alpha * (values[ch] - s);
            }
        }
        self.len += 1;
    }

    /// Drops the oldest reading.
    pub(super) fn pop_front(&mut self) {
        assert!(self.len > 0, "pop from an empty history");
        self.head = (self.head + 1) & (self.cap - 1);
        self.len -= 1;
    }

    /// Drops every reading (the allocation stays).
    pub(super) fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }

    /// Doubles the slots, moving the readings to the front in order.
    fn grow(&mut self) {
        let cap = (self.cap * 2).max(8);
        let c = self.channels;
        let mut times = vec![0.0; cap];
        let mut raw = vec![0.0; cap * c];
        let mut smooth = vec![0.0; cap * c];
        for i in 0..self.len {
            times[i] = self.time(i);
            raw[i * c..(i + 1) * c].copy_from_slice(self.raw(i));
            smooth[i * c..(i + 1) * c].copy_from_slice(self.smooth(i));
        }
        (self.cap, self.head, self.times, self.raw, self.smooth) = (cap, 0, times, raw, smooth);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_order_through_wrap_and_growth() {
        let mut h = History::new(2, 100);
        let mut oldest = 0;
        for t in 0..60 {
            h.push(t as f64, &[t as f64, -(t as f64)], 1.0);
            // Keep between 3 and 12 readings so that the ring wraps and grows.
            if h.len() > 3 + t % 10 {
                h.pop_front();
                oldest += 1;
            }
            for i in 0..h.len() {
                let want = (oldest + i) as f64;
                assert_eq!(h.time(i), want);
                assert_eq!(h.raw(i), &[want, -want]);
                assert_eq!(h.smooth(i), &[want, -want], "alpha 1 follows the values");
            }
        }
    }

    #[test]
    fn smooths_from_the_newest_reading() {
        let mut h = History::new(1, 10);
        h.push(0.0, &[4.0], 0.5);
        assert_eq!(h.smooth(0), &[4.0], "the first reading is its own smoothed value");
        h.push(1.0, &[0.0], 0.25);
        assert_eq!(h.smooth(1), &[3.0]);
        h.pop_front();
        h.push(2.0, &[5.0], 0.5);
        assert_eq!(h.smooth(1), &[4.0]);
        assert_eq!(h.raw(1), &[5.0]);
    }

    #[test]
    fn holds_at_most_max() {
        let mut h = History::new(1, 5);
        for t in 0..20 {
            h.push(t as f64, &[0.0], 1.0);
        }
        assert_eq!(h.len(), 5);
        assert_eq!((h.time(0), h.time(4)), (15.0, 19.0));
        h.clear();
        assert_eq!(h.len(), 0);
        h.push(30.0, &[1.0], 0.1);
        assert_eq!(h.smooth(0), &[1.0], "after clear a reading starts the smoothing afresh");
    }
}
