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
        self.append(t_ms, values, alpha, None);
    }

    /// Appends a reading as [`Self::push`] does and returns the weighted squared distance
    /// of its smoothed values from the `base`-th oldest reading's: the sum over channels,
    /// in order, of ((new - base) * weight)^2. One pass over the rows, so that the loads of
    /// the base row go out beside those of the newest row and the new slot: a stream's rows
    /// are mostly out of cache when its next reading comes.
    ///
    /// # Panics
    /// If the history is empty or full (indices would move), or `base` is not held.
    pub(super) fn push_measuring(
        &mut self,
        t_ms: f64,
        values: &[f64],
        alpha: f64,
        base: usize,
        weights: &[f64],
    ) -> f64 {
        assert!(
            self.len > 0 && self.len < self.max && base < self.len,
            "measuring from a reading held"
        );
        assert_eq!(weights.len(), self.channels, "a weight per channel");
        self.append(t_ms, values, alpha, Some((base, weights)))
    }

    fn append(&mut self, t_ms: f64, values: &[f64], alpha: f64, measure: Option<(usize, &[f64])>) -> f64 {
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
            self.len = 1;
            return 0.0;
        }
        let last = self.slot(self.len - 1);
        let base = measure.map_or(last, |(base, _)| self.slot(base));
        let (new_row, last_row, base_row) = rows(&mut self.smooth, c, new, last, base);
        let mut distance = 0.0;
        let rows = new_row.iter_mut().zip(last_row).zip(values);
        match measure {
            None => rows.for_each(|((new, &s), &v)| *new = ema(s, v, alpha)),
            Some((_, weights)) => {
                for (((new, &s), &v), (&b, &w)) in rows.zip(base_row.iter().zip(weights)) {
                    *new = ema(s, v, alpha);
                    let d = (*new - b) * w;
                    distance += d * d;
                }
            }
        }
        self.len += 1;
        distance
    }

    /// Asks the CPU to bring into cache what the next [`Self::push_measuring`] will read:
    /// the times, the newest smoothed row and the second oldest, usually the base (the
    /// segmenter keeps one reading from before the window, and at a steady rate the window
    /// has moved past it by the next reading). A stream's rows are mostly out of cache when
    /// its next reading comes; so the misses are waited on together rather than one after
    /// another (the base is only known once the times have come).
    pub(super) fn prefetch(&self) {
        if self.len == 0 {
            return;
        }
        let c = self.channels;
        prefetch(&self.times);
        prefetch(&self.smooth[self.slot(self.len - 1) * c..][..c]);
        if self.len > 1 {
            prefetch(&self.smooth[self.slot(1) * c..][..c]);
        }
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

/// `s` moved towards `v` by `alpha`: one step of the exponential moving average.
fn ema(s: f64, v: f64, alpha: f64) -> f64 {
    s + alpha * (v - s)
}

/// Of a (slots, c) table, the row of slot `new`, to be written, and those of slots `a` and
/// `b` (either may be the other), to be read; `new` is neither.
fn rows(table: &mut [f64], c: usize, new: usize, a: usize, b: usize) -> (&mut [f64], &[f64], &[f64]) {
    debug_assert!(new != a && new != b);
    let (below, rest) = table.split_at_mut(new * c);
    let (new_row, above) = rest.split_at_mut(c);
    let (below, above) = (&*below, &*above);
    let row = |slot: usize| {
        if slot < new {
            &below[slot * c..][..c]
        } else {
            &above[(slot - new - 1) * c..][..c]
        }
    };
    (new_row, row(a), row(b))
}

/// Prefetches every cache line of `data` (a hint: it changes no result).
fn prefetch(data: &[f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        const LINE: usize = 64;
        let start = data.as_ptr().cast::<i8>();
        // From the line of the first byte to that of the last.
        let lines = (start as usize % LINE + std::mem::size_of_val(data)).div_ceil(LINE);
        for line in 0..lines {
            // SAFETY: a prefetch reads nothing architecturally and cannot fault, whatever
            // the address; the pointer is never dereferenced.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(start.wrapping_add(line * LINE)) };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = data;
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
    fn measures_from_the_base_row_as_the_rows_say() {
        let weights = [0.5, 2.0, 1.0];
        let mut h = History::new(3, 40);
        h.push(0.0, &[1.0, 2.0, 3.0], 1.0);
        for t in 1..60 {
            let x = t as f64;
            let values = [x.sin() * 10.0, x * 0.5, -x];
            // Every base from the oldest to the newest, through wraps and growth.
            let base = t % h.len();
            let base_row = h.smooth(base).to_vec();
            let got = h.push_measuring(x, &values, 0.3, base, &weights);
            let new_row = h.smooth(h.len() - 1);
            let want: f64 = (0..3)
                .map(|ch| ((new_row[ch] - base_row[ch]) * weights[ch]).powi(2))
                .sum();
            assert_eq!(got.to_bits(), want.to_bits(), "reading {t}, base {base}");
            if h.len() > 5 + t % 20 {
                h.pop_front();
            }
        }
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
