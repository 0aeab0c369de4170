//! The Bakis band of A: the scoring forward pass's step over the w = jump + 1
//! transitions each state allows, not all N, and the band widths that the E-step shares.
//!
//! A band's width is either fixed at compile time ([`Fixed`]), so that its loops unroll,
//! or known only at run time (`usize`, for jumps wider than the fixed widths cover). Both
//! run the same code.

use std::ops::Range;

use super::MAX_STATES;

/// The widest band the fixed widths cover; wider ones run with a width known at run time.
pub(super) const MAX_FIXED: usize = 4;

/// The width of a transition band.
pub(super) trait Width: Copy {
    /// A state vector with room for N states and the band's padding (zeros where the band
    /// reaches past the states), no longer than it must be: a pass clears one per call.
    type Padded: AsMut<[f64]>;
    fn get(self) -> usize;
    fn padded(self) -> Self::Padded;
}

/// Evaluates `$body` with `$width` bound to the band width `$w` as a [`Width`]: fixed at
/// compile time up to [`MAX_FIXED`], known at run time beyond.
macro_rules! with_width {
    ($w:expr, |$width:ident| $body:expr) => {
        match $w {
            1 => {
                let $width = $crate::core::hmm::band::Fixed::<1>;
                $body
            }
            2 => {
                let $width = $crate::core::hmm::band::Fixed::<2>;
                $body
            }
            3 => {
                let $width = $crate::core::hmm::band::Fixed::<3>;
                $body
            }
            4 => {
                let $width = $crate::core::hmm::band::Fixed::<4>;
                $body
            }
            w => {
                let $width: usize = w;
                $body
            }
        }
    };
}
pub(super) use with_width;

/// A width fixed at compile time, at most [`MAX_FIXED`].
#[derive(Clone, Copy)]
pub(super) struct Fixed<const W: usize>;

impl<const W: usize> Width for Fixed<W> {
    type Padded = [f64; MAX_STATES + MAX_FIXED];
    #[inline(always)]
    fn get(self) -> usize {
        const { assert!(W >= 1 && W <= MAX_FIXED) };
        W
    }
    #[inline(always)]
    fn padded(self) -> Self::Padded {
        [0.0; MAX_STATES + MAX_FIXED]
    }
}

impl Width for usize {
    type Padded = [f64; 2 * MAX_STATES];
    #[inline(always)]
    fn get(self) -> usize {
        self
    }
    #[inline(always)]
    fn padded(self) -> Self::Padded {
        [0.0; 2 * MAX_STATES]
    }
}

/// One forward step in place: alpha_t(j) = e_t(j) Σ_i alpha_{t-1}(i) a_ij over the band,
/// with `into[j·w + k]` = a_{j-jump+k, j} (the incoming band) and state j at
/// `alpha[jump + j]`, zeros before. States outside `open` (see [`super::pace`]) are set to
/// zero. Returns Σ_j alpha_t(j).
#[inline(always)]
pub(super) fn forward<B: Width>(width: B, alpha: &mut [f64], into: &[f64], e: &[f64], open: Range<usize>) -> f64 {
    let w = width.get();
    let jump = w - 1;
    // The band only moves up, so the states above it were closed at the step before as
    // well and are zero already. Descending j updates alpha in place: state j reads only
    // states j-jump..=j, so those below the band are cleared once the open ones have read
    // them. The band and the emissions are cut to the open states up front and walked by
    // iterators: indexing them by j in the loop kept a bounds check per state and cost a
    // quarter of the instructions of a 5-state forward pass.
    let (into, e) = (&into[..open.end * w], &e[..open.end]);
    let mut sum = 0.0;
    for (j, (column, &e)) in into.chunks_exact(w).zip(e).enumerate().skip(open.start).rev() {
        let mut s = 0.0;
        for (a, b) in alpha[j..j + w].iter().zip(column) {
            s += a * b;
        }
        let v = s * e;
        alpha[jump + j] = v;
        sum += v;
    }
    alpha[jump..jump + open.start].fill(0.0);
    sum
}
