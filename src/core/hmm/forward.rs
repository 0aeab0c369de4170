//! Scoring: the forward algorithm over the transition band, ln P(O | λ), and its weighted
//! form for streams that count more than once.

use super::band::{self, with_width, Width};
use super::emissions::RESCALE_BELOW;
#[cfg(target_arch = "x86_64")]
use super::estep;
use super::{pace, DiscreteHmm, Observations, MAX_STATES};

/// The streams a weighted forward pass counts again (see
/// [`DiscreteHmm::log_likelihood_weighted`]), and whether the product needs no checks.
#[derive(Clone, Copy)]
pub(super) struct Extra<'a> {
    pub(super) streams: &'a [usize],
    pub(super) unchecked: bool,
}

impl DiscreteHmm {
    /// ln P(O | λ) by the forward algorithm, rescaled lazily so that it never underflows.
    /// An empty sequence has likelihood 1; one the model cannot produce gives -∞.
    ///
    /// This is the recogniser's hot path: it walks only the Bakis band (N·(jump+1)
    /// multiply-adds per symbol, not N²) and takes a logarithm only when the forward
    /// variables have shrunk by `RESCALE_BELOW` (1e-50), not at every step.
    ///
    /// # Panics
    /// If `o` does not fit the model (see [`Self::check_observation`]); callers that take
    /// observations from outside check them first.
    pub fn log_likelihood(&self, o: &Observations) -> f64 {
        self.forward(o, None)
    }

    /// ln of the forward algorithm's value when each step's emission probability is the
    /// product over every stream once and over each stream of `extra` once more for each
    /// time it is named (a stream of weight 2 named once has its probabilities squared):
    /// how the bank ranks gestures with streams of a weight above 1. Not a probability
    /// unless `extra` is empty, when it is [`Self::log_likelihood`].
    ///
    /// # Panics
    /// As [`Self::log_likelihood`], and if a stream in `extra` is not the model's.
    pub fn log_likelihood_weighted(&self, o: &Observations, extra: &[usize]) -> f64 {
        if extra.is_empty() {
            return self.log_likelihood(o);
        }
        let streams = self.symbols().len();
        assert!(
            extra.iter().all(|&s| s < streams),
            "extra streams {extra:?} beyond the model's {streams}"
        );
        let unchecked = self.b.unchecked_with(extra);
        self.forward(
            o,
            Some(Extra {
                streams: extra,
                unchecked,
            }),
        )
    }

    pub(super) fn forward(&self, o: &Observations, extra: Option<Extra>) -> f64 {
        if o.is_empty() {
            return 0.0;
        }
        assert_eq!(
            o.streams(),
            self.symbols().len(),
            "observation streams differ from the model's"
        );
        #[cfg(target_arch = "x86_64")]
        {
            // One stream: the E-step's forward recursion, its states across registers.
            if extra.is_none() {
                if let Some(ll) = estep::log_likelihood(self, o) {
                    return ll;
                }
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2.
                return unsafe { self.forward_avx2(o, extra) };
            }
        }
        with_width!(self.band_width(), |width| self.forward_band(o, extra, width))
    }

    /// [`Self::forward_band`] compiled for AVX2: the same arithmetic.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    pub(super) fn forward_avx2(&self, o: &Observations, extra: Option<Extra>) -> f64 {
        with_width!(self.band_width(), |width| self.forward_band(o, extra, width))
    }

    /// The forward pass over the transition band (of a width fixed at compile time, so
    /// that the band's dot product unrolls, or not). Baum-Welch's E-step
    /// (`estep`) runs the same recursion over several sequences side by side.
    #[inline(always)]
    pub(super) fn forward_band<B: Width>(&self, o: &Observations, extra: Option<Extra>, width: B) -> f64 {
        let n = self.n();
        let jump = width.get() - 1;
        let band = &self.band[..n * width.get()];
        let mut padded = width.padded();
        let alpha = padded.as_mut();
        let mut e = [0.0f64; MAX_STATES];
        let pace = self.topology.pace_for(o.len());
        let open0 = pace::open(pace.as_ref(), 0, n);
        // Only the open states' emissions are worked out: the closed ones' forward
        // variables are zero whatever they are.
        let (e0, mut log_scale) = self.emissions_at(o.step(0), extra, open0.clone(), &mut e);
        for j in 0..n {
            alpha[jump + j] = if open0.contains(&j) { self.pi[j] * e0[j] } else { 0.0 };
        }
        let mut sum: f64 = alpha[jump..jump + n].iter().sum();
        for t in 1..o.len() {
            if sum < RESCALE_BELOW {
                if sum <= 0.0 {
                    return f64::NEG_INFINITY;
                }
                alpha[jump..jump + n].iter_mut().for_each(|x| *x /= sum);
                log_scale += sum.ln();
            }
            let open = pace::open(pace.as_ref(), t, n);
            let (et, offset) = self.emissions_at(o.step(t), extra, open.clone(), &mut e);
            log_scale += offset;
            sum = band::forward(width, alpha, band, et, open);
        }
        let end: f64 = alpha[jump..jump + n].iter().zip(&self.end).map(|(a, w)| a * w).sum();
        if end <= 0.0 {
            return f64::NEG_INFINITY;
        }
        log_scale + end.ln()
    }
}
