//! Features of one analysis window (paper section 5, Figure 1 (d)-(f)).
//!
//! A window is W consecutive resampled frames of C channels. Each [`Feature`] gives a block
//! of values per channel; blocks are laid out feature by feature, channel by channel.

use std::sync::Arc;

use rustfft::{num_complex::Complex, Fft, FftPlanner};
use serde::{Deserialize, Serialize};

/// What to compute from each channel of a window.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Feature {
    /// The paper's feature: the power spectrum |X_k|²/W, k = 0..=W/2, of the
    /// Hamming-windowed channel.
    Spectrum,
    /// The signed mean of the window: where the channel is. The spectrum keeps only its
    /// square, and so cannot tell a move left from a move right.
    Mean,
    /// The least-squares slope of the window, per frame: where the channel is going.
    Slope,
}

impl Feature {
    /// Values per channel for a window of `w` frames.
    pub fn width(self, w: usize) -> usize {
        match self {
            Feature::Spectrum => w / 2 + 1,
            Feature::Mean | Feature::Slope => 1,
        }
    }
}

/// Computes window features; plans the FFT once and reuses its buffers.
pub struct WindowFeatures {
    window: usize,
    channels: usize,
    fft: Arc<dyn Fft<f64>>,
    hamming: Vec<f64>,
    buf: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
}

impl std::fmt::Debug for WindowFeatures {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WindowFeatures")
            .field("window", &self.window)
            .field("channels", &self.channels)
            .finish()
    }
}

impl Clone for WindowFeatures {
    fn clone(&self) -> Self {
        Self::new(self.window, self.channels)
    }
}

/// The symmetric Hamming window of length `w`: 0.54 - 0.46 cos(2πn/(w-1)).
pub fn hamming(w: usize) -> Vec<f64> {
    if w == 1 {
        return vec![1.0];
    }
    (0..w)
        .map(|n| 0.54 - 0.46 * (2.0 * std::f64::consts::PI * n as f64 / (w - 1) as f64).cos())
        .collect()
}

impl WindowFeatures {
    /// A feature computer for windows of `window` frames of `channels` channels.
    ///
    /// # Panics
    /// If `window` or `channels` is 0.
    pub fn new(window: usize, channels: usize) -> Self {
        assert!(window > 0 && channels > 0, "empty window");
        let fft = FftPlanner::new().plan_fft_forward(window);
        let scratch = vec![Complex::default(); fft.get_inplace_scratch_len()];
        Self {
            window,
            channels,
            fft,
            hamming: hamming(window),
            buf: vec![Complex::default(); window],
            scratch,
        }
    }

    /// Length of the vector [`Self::extract`] appends for `features`.
    pub fn dims(&self, features: &[Feature]) -> usize {
        features.iter().map(|f| f.width(self.window) * self.channels).sum()
    }

    /// Appends the features of one window to `out`. `frames` is (W, C), time-major, oldest
    /// first, given as two slices as a ring buffer holds it.
    ///
    /// # Panics
    /// If the two slices together are not W·C values.
    pub fn extract(&mut self, frames: (&[f64], &[f64]), features: &[Feature], out: &mut Vec<f64>) {
        let (w, c) = (self.window, self.channels);
        assert_eq!(frames.0.len() + frames.1.len(), w * c, "window has the wrong size");
        let at = |t: usize, ch: usize| {
            let i = t * c + ch;
            if i < frames.0.len() {
                frames.0[i]
            } else {
                frames.1[i - frames.0.len()]
            }
        };
        for feature in features {
            match feature {
                Feature::Spectrum => {
                    for ch in 0..c {
                        for t in 0..w {
                            self.buf[t] = Complex::new(at(t, ch) * self.hamming[t], 0.0);
                        }
                        // RustFFT does not normalise; dividing by W keeps the power
                        // independent of the window length.
                        self.fft.process_with_scratch(&mut self.buf, &mut self.scratch);
                        out.extend(self.buf[..=w / 2].iter().map(|x| x.norm_sqr() / w as f64));
                    }
                }
                Feature::Mean => {
                    for ch in 0..c {
                        out.push((0..w).map(|t| at(t, ch)).sum::<f64>() / w as f64);
                    }
                }
                Feature::Slope => {
                    let mid = (w as f64 - 1.0) / 2.0;
                    let denom: f64 = (0..w).map(|t| (t as f64 - mid).powi(2)).sum();
                    for ch in 0..c {
                        if denom == 0.0 {
                            out.push(0.0);
                            continue;
                        }
                        let num: f64 = (0..w).map(|t| (t as f64 - mid) * at(t, ch)).sum();
                        out.push(num / denom);
                    }
                }
            }
        }
    }
}
