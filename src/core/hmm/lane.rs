//! A vector of f64 lanes, one sequence per lane, for the E-step ([`super::estep`]).
//!
//! LLVM does not vectorise the E-step's loops over lanes by itself (it unrolls them into
//! scalar code), so the lanes are a type: a plain f64 for one sequence, AVX2 registers for
//! four or eight, and arrays, whose loops the compiler may or may not vectorise, where the
//! CPU has no AVX2. Values are loaded from and stored to slices of `LANES` entries.

/// Lane-wise arithmetic on `L` f64 values, loaded from and stored to `[f64; L]`.
pub(super) trait Lanes<const L: usize>: Copy {
    fn zero() -> Self;
    fn splat(x: f64) -> Self;
    fn load(s: &[f64; L]) -> Self;
    fn store(self, s: &mut [f64; L]);
    fn add(self, other: Self) -> Self;
    fn mul(self, other: Self) -> Self;
    /// Each lane of `self` where that lane of `mask` is not zero, else zero.
    fn unless_zero(self, mask: Self) -> Self;
}

impl Lanes<1> for f64 {
    #[inline(always)]
    fn zero() -> Self {
        0.0
    }
    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn load(s: &[f64; 1]) -> Self {
        s[0]
    }
    #[inline(always)]
    fn store(self, s: &mut [f64; 1]) {
        s[0] = self;
    }
    #[inline(always)]
    fn add(self, other: Self) -> Self {
        self + other
    }
    #[inline(always)]
    fn mul(self, other: Self) -> Self {
        self * other
    }
    #[inline(always)]
    fn unless_zero(self, mask: Self) -> Self {
        if mask != 0.0 {
            self
        } else {
            0.0
        }
    }
}

/// `L` lanes in an array: the portable form.
#[derive(Clone, Copy)]
pub(super) struct Array<const L: usize>([f64; L]);

impl<const L: usize> Lanes<L> for Array<L> {
    #[inline(always)]
    fn zero() -> Self {
        Self([0.0; L])
    }
    #[inline(always)]
    fn splat(x: f64) -> Self {
        Self([x; L])
    }
    #[inline(always)]
    fn load(s: &[f64; L]) -> Self {
        Self(*s)
    }
    #[inline(always)]
    fn store(self, s: &mut [f64; L]) {
        *s = self.0;
    }
    #[inline(always)]
    fn add(self, other: Self) -> Self {
        Self(std::array::from_fn(|l| self.0[l] + other.0[l]))
    }
    #[inline(always)]
    fn mul(self, other: Self) -> Self {
        Self(std::array::from_fn(|l| self.0[l] * other.0[l]))
    }
    #[inline(always)]
    fn unless_zero(self, mask: Self) -> Self {
        Self(std::array::from_fn(|l| if mask.0[l] != 0.0 { self.0[l] } else { 0.0 }))
    }
}

#[cfg(target_arch = "x86_64")]
pub(super) use avx::Avx;

#[cfg(target_arch = "x86_64")]
mod avx {
    use std::arch::x86_64::*;

    use super::Lanes;

    /// `4 R` lanes in R AVX2 registers. Only to be used where the CPU has AVX2: code that
    /// uses it runs inside a function compiled for AVX2, which the methods inline into.
    // SAFETY (every intrinsic below): the type is only used where the CPU has AVX2, and
    // each load and store covers exactly the 4 R entries of its array.
    #[derive(Clone, Copy)]
    pub(in crate::core::hmm) struct Avx<const R: usize>([__m256d; R]);

    /// [`Lanes`] for `Avx<$r>`, which has `$l` = 4 `$r` lanes.
    macro_rules! avx_lanes {
        ($r:literal, $l:literal) => {
            impl Lanes<$l> for Avx<$r> {
                #[inline(always)]
                fn zero() -> Self {
                    Self([unsafe { _mm256_setzero_pd() }; $r])
                }
                #[inline(always)]
                fn splat(x: f64) -> Self {
                    Self([unsafe { _mm256_set1_pd(x) }; $r])
                }
                #[inline(always)]
                fn load(s: &[f64; $l]) -> Self {
                    Self(std::array::from_fn(|r| unsafe {
                        _mm256_loadu_pd(s.as_ptr().add(4 * r))
                    }))
                }
                #[inline(always)]
                fn store(self, s: &mut [f64; $l]) {
                    for r in 0..$r {
                        unsafe { _mm256_storeu_pd(s.as_mut_ptr().add(4 * r), self.0[r]) };
                    }
                }
                #[inline(always)]
                fn add(self, other: Self) -> Self {
                    Self(std::array::from_fn(|r| unsafe {
                        _mm256_add_pd(self.0[r], other.0[r])
                    }))
                }
                #[inline(always)]
                fn mul(self, other: Self) -> Self {
                    Self(std::array::from_fn(|r| unsafe {
                        _mm256_mul_pd(self.0[r], other.0[r])
                    }))
                }
                #[inline(always)]
                fn unless_zero(self, mask: Self) -> Self {
                    Self(std::array::from_fn(|r| unsafe {
                        let nonzero = _mm256_cmp_pd::<_CMP_NEQ_UQ>(mask.0[r], _mm256_setzero_pd());
                        _mm256_and_pd(self.0[r], nonzero)
                    }))
                }
            }
        };
    }
    avx_lanes!(1, 4);
    avx_lanes!(2, 8);
}
