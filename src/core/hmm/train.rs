//! Multi-sequence Baum-Welch: the expected counts of one iteration, gathered by the E-step
//! (`super::estep`), and the re-estimation from them (M-step).

use super::estep::Buffers;
use super::{normalize, DiscreteHmm, MIN_VISITS};

/// Expected counts gathered over sequences in one Baum-Welch iteration, with reusable
/// per-sequence work buffers.
pub(super) struct Accumulator<'s> {
    pub(super) n: usize,
    /// Width of the model's transition band, jump + 1.
    pub(super) w: usize,
    /// (N) expected starts.
    pub(super) pi: Vec<f64>,
    /// (N, w) expected transitions in band form: entry (i, d) counts i → i+d.
    pub(super) trans: Vec<f64>,
    /// Expected emissions, in the layout of the model's emission tables: the counts of one
    /// symbol are contiguous over the states, so a step adds one vector per stream.
    pub(super) emit: Vec<f64>,
    /// (N, w) the outgoing band of the model's A: entry (i, d) is a_{i,i+d}, zero past N.
    pub(super) out: Vec<f64>,
    /// The E-step's work buffers.
    pub(super) lanes: Buffers<'s>,
    /// Per stream, bit j set once the M-step has re-estimated state j's emissions.
    pub(super) updated: Vec<u64>,
}

impl Accumulator<'_> {
    pub(super) fn new(m: &DiscreteHmm) -> Self {
        let (n, w) = (m.n(), m.band_width());
        let mut out = vec![0.0; n * w];
        for (i, (out, a)) in out.chunks_exact_mut(w).zip(m.a.chunks_exact(n)).enumerate() {
            for (d, x) in out.iter_mut().enumerate() {
                *x = a.get(i + d).copied().unwrap_or(0.0);
            }
        }
        Self {
            n,
            w,
            pi: vec![0.0; n],
            trans: vec![0.0; n * w],
            emit: m.b.zeros(),
            out,
            lanes: Buffers::default(),
            updated: vec![0; m.symbols().len()],
        }
    }

    /// Starts an iteration on the parameters the accumulator was made with, or last
    /// wrote ([`Self::update`]).
    pub(super) fn begin(&mut self) {
        self.pi.fill(0.0);
        self.trans.fill(0.0);
        self.emit.fill(0.0);
        self.lanes.batches.rewind();
    }

    /// M-step: writes the re-estimated parameters into `m`. Rows with (next to) no expected
    /// visits keep their old values, so unvisited states stay well defined.
    pub(super) fn update(&mut self, m: &mut DiscreteHmm, prior: f64) {
        let n = self.n;
        if self.pi.iter().sum::<f64>() > MIN_VISITS {
            m.pi.copy_from_slice(&self.pi);
            normalize(&mut m.pi);
        }
        let (w, jump) = (self.w, self.w - 1);
        for i in 0..n {
            // The band's entries past N count nothing: their transitions are zero.
            let row = &mut self.trans[i * w..i * w + w.min(n - i)];
            let visits: f64 = row.iter().sum();
            if visits > MIN_VISITS {
                normalize(row);
                // Entries outside the band are zero and stay so. Row i of A is written in
                // its three forms here (A, the outgoing band, the incoming one) rather
                // than each derived from A again: those passes were 1.8% of the
                // instructions of BasicMotions' fits at k = 2.
                m.a[i * n + i..][..row.len()].copy_from_slice(row);
                self.out[i * w..][..row.len()].copy_from_slice(row);
                for (d, &p) in row.iter().enumerate() {
                    // Entry (j, k) of the incoming band is a_{j + k - jump, j}.
                    m.band[(i + d) * w + jump - d] = p;
                }
            }
        }
        // The emission tables refresh themselves.
        m.b.reestimate(&self.emit, prior, MIN_VISITS, &mut self.updated);
    }
}
