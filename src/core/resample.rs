//! Streaming cubic resampling of irregularly timed multichannel readings to a fixed rate
//! (paper section 5, Figure 1 (c)).
//!
//! Each interval [t_i, t_i+1] is a cubic Hermite segment whose tangents are the
//! finite-difference slopes of the neighbouring readings (Catmull–Rom on non-uniform
//! times), so a segment needs only the readings either side of it. That keeps the
//! resampler a data filter: an output frame is emitted as soon as the reading after its
//! interval has arrived, and the output never depends on how the input was chunked.
//!
//! Output frames fall on t_0 + m·period for every m with t_0 + m·period ≤ t_last.

/// One input reading: its time in milliseconds and its channel values.
#[derive(Clone, Debug, PartialEq)]
struct Point {
    t: f64,
    v: Vec<f64>,
}

/// A streaming resampler for one gesture.
#[derive(Clone, Debug)]
pub struct Resampler {
    period_ms: f64,
    channels: usize,
    /// The last (up to) four readings: the interval between the middle two is emitted once
    /// the fourth arrives, as its right-hand tangent needs it.
    window: Vec<Point>,
    /// Index m of the next output time t_0 + m·period.
    next_m: u64,
    t0: f64,
    /// Readings dropped because their time did not increase.
    out_of_order: u64,
    out: Vec<f64>,
}

impl Resampler {
    /// A resampler to `rate_hz` for readings of `channels` values.
    ///
    /// # Panics
    /// If `rate_hz` is not positive and finite, or `channels` is 0.
    pub fn new(rate_hz: f64, channels: usize) -> Self {
        assert!(rate_hz.is_finite() && rate_hz > 0.0, "rate must be positive");
        assert!(channels > 0, "need at least one channel");
        Self {
            period_ms: 1000.0 / rate_hz,
            channels,
            window: Vec::with_capacity(4),
            next_m: 0,
            t0: 0.0,
            out_of_order: 0,
            out: vec![0.0; channels],
        }
    }

    /// Readings ignored because their time was not after the previous reading's.
    pub fn out_of_order(&self) -> u64 {
        self.out_of_order
    }

    /// Starts a new gesture, keeping the allocation.
    pub fn reset(&mut self) {
        self.window.clear();
        self.next_m = 0;
        self.out_of_order = 0;
    }

    /// Feeds one reading; calls `emit` with each output frame that became computable.
    ///
    /// # Panics
    /// If `values` does not have the resampler's channel count.
    pub fn push(&mut self, t_ms: f64, values: &[f64], mut emit: impl FnMut(&[f64])) {
        assert_eq!(values.len(), self.channels, "wrong channel count");
        if let Some(last) = self.window.last() {
            if t_ms.partial_cmp(&last.t) != Some(std::cmp::Ordering::Greater) {
                self.out_of_order += 1;
                return;
            }
        } else {
            self.t0 = t_ms;
            self.next_m = 1;
            emit(values);
        }
        if self.window.len() == 4 {
            // Reuse the oldest reading's buffer for the newest.
            self.window.rotate_left(1);
            let p = &mut self.window[3];
            p.t = t_ms;
            p.v.copy_from_slice(values);
        } else {
            self.window.push(Point {
                t: t_ms,
                v: values.to_vec(),
            });
        }
        match self.window.len() {
            // The first interval has no reading before it: its left tangent is one-sided.
            3 => self.emit_interval(0, 0, 1, 2, &mut emit),
            4 => self.emit_interval(0, 1, 2, 3, &mut emit),
            _ => {}
        }
    }

    /// Ends the gesture: emits the frames of the last interval.
    pub fn finish(&mut self, mut emit: impl FnMut(&[f64])) {
        let w = self.window.len();
        if w >= 2 {
            // The last interval has no reading after it: its right tangent is one-sided.
            let (b, c) = (w - 2, w - 1);
            self.emit_interval(b.saturating_sub(1), b, c, c, &mut emit);
        }
        self.reset();
    }

    /// Emits every output time in (t[b], t[c]] from the Hermite segment between readings
    /// b and c, with tangents from a..c at b and b..d at c.
    fn emit_interval(&mut self, a: usize, b: usize, c: usize, d: usize, emit: &mut impl FnMut(&[f64])) {
        let [pa, pb, pc, pd] = [a, b, c, d].map(|i| &self.window[i]);
        let h = pc.t - pb.t;
        loop {
            let t = self.t0 + self.next_m as f64 * self.period_ms;
            if t > pc.t {
                break;
            }
            let s = (t - pb.t) / h;
            let (s2, s3) = (s * s, s * s * s);
            let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
            let h10 = s3 - 2.0 * s2 + s;
            let h01 = -2.0 * s3 + 3.0 * s2;
            let h11 = s3 - s2;
            for ch in 0..self.channels {
                let m_b = (pc.v[ch] - pa.v[ch]) / (pc.t - pa.t);
                let m_c = (pd.v[ch] - pb.v[ch]) / (pd.t - pb.t);
                self.out[ch] = h00 * pb.v[ch] + h10 * h * m_b + h01 * pc.v[ch] + h11 * h * m_c;
            }
            emit(&self.out);
            self.next_m += 1;
        }
    }
}

/// Resamples a whole recording (time-major `values`, `channels` per reading) at once.
pub fn resample(t_ms: &[f64], values: &[f64], channels: usize, rate_hz: f64) -> Vec<f64> {
    let mut r = Resampler::new(rate_hz, channels);
    let mut out = Vec::new();
    for (t, v) in t_ms.iter().zip(values.chunks(channels)) {
        r.push(*t, v, |f| out.extend_from_slice(f));
    }
    r.finish(|f| out.extend_from_slice(f));
    out
}
