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
        Self {
            n,
            w,
            pi: vec![0.0; n],
            trans: vec![0.0; n * w],
            emit: m.b.zeros(),
            out: vec![0.0; n * w],
            lanes: Buffers::default(),
            updated: vec![0; m.symbols().len()],
        }
    }

    /// Starts an iteration on the current parameters of `m`.
    pub(super) fn begin(&mut self, m: &DiscreteHmm) {
        self.pi.fill(0.0);
        self.trans.fill(0.0);
        self.emit.fill(0.0);
        self.lanes.batches.rewind();
        let n = self.n;
        for (i, (out, a)) in self.out.chunks_exact_mut(self.w).zip(m.a.chunks_exact(n)).enumerate() {
            for (d, x) in out.iter_mut().enumerate() {
                *x = a.get(i + d).copied().unwrap_or(0.0);
            }
        }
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
