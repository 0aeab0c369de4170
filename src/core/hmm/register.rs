//! The vector registers that the E-step with states across registers (`estep::states`)
//! and the one-stream M-step of the emissions run on: AVX-512 (eight f64 lanes, mask
//! registers, a two-register permute) and AVX2 with FMA (four lanes, masks as vectors,
//! shifts built from two shuffles). Each kernel is written once against [`Register`];
//! each type's methods are plain intrinsics, inlined into a function compiled for that
//! type's target features.

use std::arch::x86_64::*;
use std::ops::Range;

/// `L` f64 lanes of one register, states `L r .. L r + L` of register r of a state
/// vector. Only to be used where the CPU has the type's features ([`Register::available`]):
/// code that uses it runs inside a function compiled for them, which the methods inline
/// into.
// SAFETY (every intrinsic in the impls): the types are only used where the CPU has their
// features, and each load and store covers exactly the L entries of its array, or lanes
// under a mask that the caller vouches for.
pub(super) trait Register<const L: usize>: Copy {
    /// Which lanes an operation takes.
    type Mask: Copy;
    /// What [`Self::up`] and [`Self::down`] need (index registers, or nothing).
    type Shifts: Copy;
    /// The widest band a shift across two registers serves: jumps of up to L states.
    const MAX_WIDTH: usize = L + 1;

    /// Whether this CPU has the type's features.
    fn available() -> bool;
    fn zero() -> Self;
    fn splat(x: f64) -> Self;
    fn load(x: &[f64; L]) -> Self;
    fn store(self, x: &mut [f64; L]);
    /// The lanes of `mask` from `at`, zero in the others.
    ///
    /// # Safety
    /// Every lane in `mask` must be readable at `at`.
    unsafe fn load_masked(mask: Self::Mask, at: *const f64) -> Self;
    /// Adds the lanes of `mask` into the L values at `at`.
    ///
    /// # Safety
    /// Every lane in `mask` must be readable and writable at `at`.
    unsafe fn add_into(self, mask: Self::Mask, at: *mut f64);
    fn add(self, x: Self) -> Self;
    fn mul(self, x: Self) -> Self;
    fn div(self, x: Self) -> Self;
    /// self · x + y, rounded once.
    fn mul_add(self, x: Self, y: Self) -> Self;
    /// The larger of each pair of lanes.
    fn max(self, x: Self) -> Self;
    /// Σ of the lanes.
    fn sum(self) -> f64;
    /// The lanes of `mask`, zero in the others.
    fn keep(self, mask: Self::Mask) -> Self;
    /// The lanes that are not zero.
    fn nonzero(self) -> Self::Mask;
    /// Whether some lane is at least `limit`.
    fn any_at_least(self, limit: Self) -> bool;
    /// Stores the lanes of `mask` at `at`, leaving the others.
    ///
    /// # Safety
    /// Every lane in `mask` must be writable at `at`.
    unsafe fn store_masked(self, mask: Self::Mask, at: *mut f64);
    /// The smaller of each pair of lanes.
    fn min(self, x: Self) -> Self;
    /// The least lane.
    fn least(self) -> f64;
    /// Lane by lane, `a` where `mask` holds the lane, `b` elsewhere.
    fn select(mask: Self::Mask, a: Self, b: Self) -> Self;
    /// The lanes above, below and at most `x` (none of them where either is NaN).
    fn above(self, x: Self) -> Self::Mask;
    fn below(self, x: Self) -> Self::Mask;
    fn at_most(self, x: Self) -> Self::Mask;
    /// The lanes of register r that lie in `states`.
    fn mask(states: &Range<usize>, r: usize) -> Self::Mask;
    fn and(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    /// The lanes of `a` not in `b`.
    fn and_not(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    /// Bit i for lane i.
    fn bits(mask: Self::Mask) -> u32;
    fn shifts() -> Self::Shifts;
    /// `cur` shifted up by `s` ≤ L states: lane i takes state i - s, from `below` (the
    /// register of the states under `cur`'s) where i < s.
    fn up(shifts: &Self::Shifts, cur: Self, below: Self, s: usize) -> Self;
    /// `cur` shifted down by `d` ≤ L states: lane i takes state i + d, from `above` where
    /// i + d ≥ L.
    fn down(shifts: &Self::Shifts, cur: Self, above: Self, d: usize) -> Self;
}

/// Bits lo..hi of the L lanes of register r that lie in `states`.
#[inline(always)]
fn lane_bits(states: &Range<usize>, r: usize, lanes: usize) -> (u32, u32) {
    let lo = states.start.saturating_sub(lanes * r).min(lanes) as u32;
    let hi = states.end.saturating_sub(lanes * r).min(lanes) as u32;
    (lo.min(hi), hi)
}

/// Eight lanes in an AVX-512 register.
#[derive(Clone, Copy)]
pub(super) struct Avx512(__m512d);

/// The permutes that shift states by 0..=8 places across a pair of AVX-512 registers.
#[derive(Clone, Copy)]
pub(super) struct Permutes {
    up: [__m512i; 9],
    down: [__m512i; 9],
}

/// Lane i of `UP[s]` takes state i - s, from the register below where i < s (index bit 3
/// picks the second operand of `_mm512_permutex2var_pd`).
const UP: [[i64; 8]; 9] = shift_indices(true);
/// Lane i of `DOWN[d]` takes state i + d, from the register above where i + d ≥ 8.
const DOWN: [[i64; 8]; 9] = shift_indices(false);

const fn shift_indices(up: bool) -> [[i64; 8]; 9] {
    let mut idx = [[0; 8]; 9];
    let mut s = 0;
    while s < 9 {
        let mut i = 0;
        while i < 8 {
            // The state lane i takes, counted from the first lane of this register.
            let from = if up { i as i64 - s as i64 } else { i as i64 + s as i64 };
            idx[s][i] = if from < 0 {
                8 | (from + 8)
            } else if from >= 8 {
                8 | (from - 8)
            } else {
                from
            };
            i += 1;
        }
        s += 1;
    }
    idx
}

impl Register<8> for Avx512 {
    type Mask = __mmask8;
    type Shifts = Permutes;

    fn available() -> bool {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[inline(always)]
    fn zero() -> Self {
        Self(unsafe { _mm512_setzero_pd() })
    }
    #[inline(always)]
    fn splat(x: f64) -> Self {
        Self(unsafe { _mm512_set1_pd(x) })
    }
    #[inline(always)]
    fn load(x: &[f64; 8]) -> Self {
        Self(unsafe { _mm512_loadu_pd(x.as_ptr()) })
    }
    #[inline(always)]
    fn store(self, x: &mut [f64; 8]) {
        unsafe { _mm512_storeu_pd(x.as_mut_ptr(), self.0) }
    }
    #[inline(always)]
    unsafe fn load_masked(mask: __mmask8, at: *const f64) -> Self {
        Self(unsafe { _mm512_maskz_loadu_pd(mask, at) })
    }
    #[inline(always)]
    unsafe fn add_into(self, mask: __mmask8, at: *mut f64) {
        unsafe {
            if mask == !0 {
                _mm512_storeu_pd(at, _mm512_add_pd(_mm512_loadu_pd(at), self.0));
            } else {
                _mm512_mask_storeu_pd(at, mask, _mm512_add_pd(_mm512_maskz_loadu_pd(mask, at), self.0));
            }
        }
    }
    #[inline(always)]
    fn add(self, x: Self) -> Self {
        Self(unsafe { _mm512_add_pd(self.0, x.0) })
    }
    #[inline(always)]
    fn mul(self, x: Self) -> Self {
        Self(unsafe { _mm512_mul_pd(self.0, x.0) })
    }
    #[inline(always)]
    fn div(self, x: Self) -> Self {
        Self(unsafe { _mm512_div_pd(self.0, x.0) })
    }
    #[inline(always)]
    fn mul_add(self, x: Self, y: Self) -> Self {
        Self(unsafe { _mm512_fmadd_pd(self.0, x.0, y.0) })
    }
    #[inline(always)]
    fn max(self, x: Self) -> Self {
        Self(unsafe { _mm512_max_pd(self.0, x.0) })
    }
    #[inline(always)]
    fn sum(self) -> f64 {
        unsafe { _mm512_reduce_add_pd(self.0) }
    }
    #[inline(always)]
    fn keep(self, mask: __mmask8) -> Self {
        Self(unsafe { _mm512_maskz_mov_pd(mask, self.0) })
    }
    #[inline(always)]
    fn nonzero(self) -> __mmask8 {
        unsafe { _mm512_cmp_pd_mask::<_CMP_NEQ_OQ>(self.0, _mm512_setzero_pd()) }
    }
    #[inline(always)]
    fn any_at_least(self, limit: Self) -> bool {
        unsafe { _mm512_cmp_pd_mask::<_CMP_GE_OQ>(self.0, limit.0) != 0 }
    }
    #[inline(always)]
    fn mask(states: &Range<usize>, r: usize) -> __mmask8 {
        let (lo, hi) = lane_bits(states, r, 8);
        ((1u32 << hi) - (1u32 << lo)) as __mmask8
    }
    #[inline(always)]
    fn and(a: __mmask8, b: __mmask8) -> __mmask8 {
        a & b
    }
    #[inline(always)]
    fn and_not(a: __mmask8, b: __mmask8) -> __mmask8 {
        a & !b
    }
    #[inline(always)]
    fn bits(mask: __mmask8) -> u32 {
        u32::from(mask)
    }
    #[inline(always)]
    unsafe fn store_masked(self, mask: __mmask8, at: *mut f64) {
        unsafe { _mm512_mask_storeu_pd(at, mask, self.0) }
    }
    #[inline(always)]
    fn min(self, x: Self) -> Self {
        Self(unsafe { _mm512_min_pd(self.0, x.0) })
    }
    #[inline(always)]
    fn least(self) -> f64 {
        unsafe { _mm512_reduce_min_pd(self.0) }
    }
    #[inline(always)]
    fn select(mask: __mmask8, a: Self, b: Self) -> Self {
        Self(unsafe { _mm512_mask_mov_pd(b.0, mask, a.0) })
    }
    #[inline(always)]
    fn above(self, x: Self) -> __mmask8 {
        unsafe { _mm512_cmp_pd_mask::<_CMP_GT_OQ>(self.0, x.0) }
    }
    #[inline(always)]
    fn below(self, x: Self) -> __mmask8 {
        unsafe { _mm512_cmp_pd_mask::<_CMP_LT_OQ>(self.0, x.0) }
    }
    #[inline(always)]
    fn at_most(self, x: Self) -> __mmask8 {
        unsafe { _mm512_cmp_pd_mask::<_CMP_LE_OQ>(self.0, x.0) }
    }
    #[inline(always)]
    fn shifts() -> Permutes {
        let mut shifts = Permutes {
            up: [unsafe { _mm512_setzero_si512() }; 9],
            down: [unsafe { _mm512_setzero_si512() }; 9],
        };
        for s in 0..9 {
            unsafe {
                shifts.up[s] = _mm512_loadu_epi64(UP[s].as_ptr());
                shifts.down[s] = _mm512_loadu_epi64(DOWN[s].as_ptr());
            }
        }
        shifts
    }
    #[inline(always)]
    fn up(shifts: &Permutes, cur: Self, below: Self, s: usize) -> Self {
        if s == 0 {
            return cur;
        }
        Self(unsafe { _mm512_permutex2var_pd(cur.0, shifts.up[s], below.0) })
    }
    #[inline(always)]
    fn down(shifts: &Permutes, cur: Self, above: Self, d: usize) -> Self {
        if d == 0 {
            return cur;
        }
        Self(unsafe { _mm512_permutex2var_pd(cur.0, shifts.down[d], above.0) })
    }
}

/// Four lanes in an AVX2 register, with FMA.
#[derive(Clone, Copy)]
pub(super) struct Avx2(__m256d);

impl Avx2 {
    /// Lanes k..k + 4 of the eight of `lo` then `hi` (k ≤ 4). A shift by two lanes is one
    /// 128-bit permute; by one or three, that and an in-lane shuffle.
    #[inline(always)]
    fn window(lo: __m256d, hi: __m256d, k: usize) -> Self {
        Self(unsafe {
            let middle = _mm256_permute2f128_pd::<0x21>(lo, hi);
            match k {
                0 => lo,
                1 => _mm256_shuffle_pd::<0b0101>(lo, middle),
                2 => middle,
                3 => _mm256_shuffle_pd::<0b0101>(middle, hi),
                _ => hi,
            }
        })
    }

    /// A 4 × 4 block's rows as its columns: lane i of register j becomes lane j of
    /// register i (four unpacks and four 128-bit permutes; those of a result left unused
    /// are not computed).
    #[inline(always)]
    pub(super) fn transpose(x: [Self; 4]) -> [Self; 4] {
        unsafe {
            let (lo01, hi01) = (_mm256_unpacklo_pd(x[0].0, x[1].0), _mm256_unpackhi_pd(x[0].0, x[1].0));
            let (lo23, hi23) = (_mm256_unpacklo_pd(x[2].0, x[3].0), _mm256_unpackhi_pd(x[2].0, x[3].0));
            [
                Self(_mm256_permute2f128_pd::<0x20>(lo01, lo23)),
                Self(_mm256_permute2f128_pd::<0x20>(hi01, hi23)),
                Self(_mm256_permute2f128_pd::<0x31>(lo01, lo23)),
                Self(_mm256_permute2f128_pd::<0x31>(hi01, hi23)),
            ]
        }
    }

    /// The four values at `at`.
    ///
    /// # Safety
    /// They must be readable.
    #[inline(always)]
    pub(super) unsafe fn load_at(at: *const f64) -> Self {
        Self(unsafe { _mm256_loadu_pd(at) })
    }

    /// Lanes 0 and 1 from `low`, 2 and 3 from `high`.
    #[inline(always)]
    pub(super) fn halves(low: &[f64; 2], high: &[f64; 2]) -> Self {
        // SAFETY: both pairs are readable.
        Self(unsafe { _mm256_loadu2_m128d(high.as_ptr(), low.as_ptr()) })
    }

    /// Adds the lanes into the four values at `at`.
    ///
    /// # Safety
    /// They must be readable and writable.
    #[inline(always)]
    pub(super) unsafe fn add_at(self, at: *mut f64) {
        unsafe { _mm256_storeu_pd(at, _mm256_add_pd(_mm256_loadu_pd(at), self.0)) }
    }
}

impl Register<4> for Avx2 {
    /// The sign bit of each 64-bit lane.
    type Mask = __m256i;
    type Shifts = ();

    fn available() -> bool {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[inline(always)]
    fn zero() -> Self {
        Self(unsafe { _mm256_setzero_pd() })
    }
    #[inline(always)]
    fn splat(x: f64) -> Self {
        Self(unsafe { _mm256_set1_pd(x) })
    }
    #[inline(always)]
    fn load(x: &[f64; 4]) -> Self {
        Self(unsafe { _mm256_loadu_pd(x.as_ptr()) })
    }
    #[inline(always)]
    fn store(self, x: &mut [f64; 4]) {
        unsafe { _mm256_storeu_pd(x.as_mut_ptr(), self.0) }
    }
    #[inline(always)]
    unsafe fn load_masked(mask: __m256i, at: *const f64) -> Self {
        Self(unsafe { _mm256_maskload_pd(at, mask) })
    }
    #[inline(always)]
    unsafe fn add_into(self, mask: __m256i, at: *mut f64) {
        unsafe {
            if _mm256_movemask_pd(_mm256_castsi256_pd(mask)) == 0b1111 {
                _mm256_storeu_pd(at, _mm256_add_pd(_mm256_loadu_pd(at), self.0));
            } else {
                _mm256_maskstore_pd(at, mask, _mm256_add_pd(_mm256_maskload_pd(at, mask), self.0));
            }
        }
    }
    #[inline(always)]
    fn add(self, x: Self) -> Self {
        Self(unsafe { _mm256_add_pd(self.0, x.0) })
    }
    #[inline(always)]
    fn mul(self, x: Self) -> Self {
        Self(unsafe { _mm256_mul_pd(self.0, x.0) })
    }
    #[inline(always)]
    fn div(self, x: Self) -> Self {
        Self(unsafe { _mm256_div_pd(self.0, x.0) })
    }
    #[inline(always)]
    fn mul_add(self, x: Self, y: Self) -> Self {
        Self(unsafe { _mm256_fmadd_pd(self.0, x.0, y.0) })
    }
    #[inline(always)]
    fn max(self, x: Self) -> Self {
        Self(unsafe { _mm256_max_pd(self.0, x.0) })
    }
    #[inline(always)]
    fn sum(self) -> f64 {
        unsafe {
            let pairs = _mm_add_pd(_mm256_castpd256_pd128(self.0), _mm256_extractf128_pd::<1>(self.0));
            _mm_cvtsd_f64(_mm_add_sd(pairs, _mm_unpackhi_pd(pairs, pairs)))
        }
    }
    #[inline(always)]
    fn keep(self, mask: __m256i) -> Self {
        Self(unsafe { _mm256_and_pd(self.0, _mm256_castsi256_pd(mask)) })
    }
    #[inline(always)]
    fn nonzero(self) -> __m256i {
        unsafe { _mm256_castpd_si256(_mm256_cmp_pd::<_CMP_NEQ_OQ>(self.0, _mm256_setzero_pd())) }
    }
    #[inline(always)]
    fn any_at_least(self, limit: Self) -> bool {
        unsafe { _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(self.0, limit.0)) != 0 }
    }
    #[inline(always)]
    fn mask(states: &Range<usize>, r: usize) -> __m256i {
        let (lo, hi) = lane_bits(states, r, 4);
        let lane = |i: u32| if lo <= i && i < hi { -1i64 } else { 0 };
        unsafe { _mm256_setr_epi64x(lane(0), lane(1), lane(2), lane(3)) }
    }
    #[inline(always)]
    fn and(a: __m256i, b: __m256i) -> __m256i {
        unsafe { _mm256_and_si256(a, b) }
    }
    #[inline(always)]
    fn and_not(a: __m256i, b: __m256i) -> __m256i {
        // `andnot` negates its first operand.
        unsafe { _mm256_andnot_si256(b, a) }
    }
    #[inline(always)]
    fn bits(mask: __m256i) -> u32 {
        unsafe { _mm256_movemask_pd(_mm256_castsi256_pd(mask)) as u32 }
    }
    #[inline(always)]
    unsafe fn store_masked(self, mask: __m256i, at: *mut f64) {
        // A whole register's store where it can: AMD's Zen 3 takes a dozen cycles or
        // more for a masked one, which made them most of the M-step's time.
        unsafe {
            if _mm256_movemask_pd(_mm256_castsi256_pd(mask)) == 0b1111 {
                _mm256_storeu_pd(at, self.0);
            } else {
                _mm256_maskstore_pd(at, mask, self.0);
            }
        }
    }
    #[inline(always)]
    fn min(self, x: Self) -> Self {
        Self(unsafe { _mm256_min_pd(self.0, x.0) })
    }
    #[inline(always)]
    fn least(self) -> f64 {
        unsafe {
            let pairs = _mm_min_pd(_mm256_castpd256_pd128(self.0), _mm256_extractf128_pd::<1>(self.0));
            _mm_cvtsd_f64(_mm_min_sd(pairs, _mm_unpackhi_pd(pairs, pairs)))
        }
    }
    #[inline(always)]
    fn select(mask: __m256i, a: Self, b: Self) -> Self {
        Self(unsafe { _mm256_blendv_pd(b.0, a.0, _mm256_castsi256_pd(mask)) })
    }
    #[inline(always)]
    fn above(self, x: Self) -> __m256i {
        unsafe { _mm256_castpd_si256(_mm256_cmp_pd::<_CMP_GT_OQ>(self.0, x.0)) }
    }
    #[inline(always)]
    fn below(self, x: Self) -> __m256i {
        unsafe { _mm256_castpd_si256(_mm256_cmp_pd::<_CMP_LT_OQ>(self.0, x.0)) }
    }
    #[inline(always)]
    fn at_most(self, x: Self) -> __m256i {
        unsafe { _mm256_castpd_si256(_mm256_cmp_pd::<_CMP_LE_OQ>(self.0, x.0)) }
    }
    #[inline(always)]
    fn shifts() {}
    #[inline(always)]
    fn up(_: &(), cur: Self, below: Self, s: usize) -> Self {
        Self::window(below.0, cur.0, 4 - s)
    }
    #[inline(always)]
    fn down(_: &(), cur: Self, above: Self, d: usize) -> Self {
        Self::window(cur.0, above.0, d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every shift of every type against the states it should take: lane i of `up(s)`
    /// holds state i - s of the pair (below, cur), lane i of `down(d)` state i + d of (cur,
    /// above); and masks, sums and the lane tests on the lanes they name.
    fn check<const L: usize, V: Register<L>>() {
        if !V::available() {
            eprintln!("this CPU lacks a register type's features: not tested");
            return;
        }
        let pair = |from: f64| -> ([f64; L], [f64; L]) {
            (
                std::array::from_fn(|i| from + i as f64),
                std::array::from_fn(|i| from + (L + i) as f64),
            )
        };
        let stored = |v: V| {
            let mut x = [0.0; L];
            v.store(&mut x);
            x
        };
        let shifts = V::shifts();
        let (lo, hi) = pair(100.0);
        for s in 0..=L {
            let up = stored(V::up(&shifts, V::load(&hi), V::load(&lo), s));
            let want: [f64; L] = std::array::from_fn(|i| 100.0 + (L + i - s) as f64);
            assert_eq!(up, want, "up by {s}");
            let down = stored(V::down(&shifts, V::load(&lo), V::load(&hi), s));
            let want: [f64; L] = std::array::from_fn(|i| 100.0 + (i + s) as f64);
            assert_eq!(down, want, "down by {s}");
        }
        let ones = V::splat(1.0);
        for r in 0..3 {
            for start in 0..3 * L {
                for end in start..=3 * L {
                    let kept = stored(ones.keep(V::mask(&(start..end), r)));
                    let want: [f64; L] = std::array::from_fn(|i| f64::from((start..end).contains(&(L * r + i))));
                    assert_eq!(kept, want, "register {r} of states {start}..{end}");
                    let mut into = [1.0; L];
                    // SAFETY: the L entries of `into` are all readable and writable.
                    unsafe { ones.add_into(V::mask(&(start..end), r), into.as_mut_ptr()) };
                    assert_eq!(into, want.map(|w| 1.0 + w));
                    let loaded = stored(unsafe { V::load_masked(V::mask(&(start..end), r), lo.as_ptr()) });
                    assert_eq!(loaded, std::array::from_fn(|i| want[i] * lo[i]));
                }
            }
        }
        let x = V::load(&lo);
        assert_eq!(x.sum(), lo.iter().sum::<f64>());
        let mut sparse = lo;
        sparse[L / 2] = 0.0;
        assert_eq!(stored(x.keep(V::load(&sparse).nonzero())), sparse);
        assert_eq!(stored(x.max(V::splat(lo[L / 2]))), lo.map(|v| v.max(lo[L / 2])));
        assert!(x.any_at_least(V::splat(lo[L - 1])) && !x.any_at_least(V::splat(lo[L - 1] + 0.5)));
        let both = V::and(V::mask(&(0..L - 1), 0), V::mask(&(1..L), 0));
        assert_eq!(
            stored(ones.keep(both)),
            std::array::from_fn(|i| f64::from(i > 0 && i < L - 1))
        );
        assert_eq!(stored(x.mul_add(x, ones)), lo.map(|v| v * v + 1.0));
        // Comparisons, selection, minima and masked stores on the lanes they name.
        let middle = V::splat(lo[L / 2]);
        let lanes = |pick: fn(usize, usize) -> bool| (0..L).filter(|&i| pick(i, L / 2)).fold(0, |m, i| m | 1 << i);
        assert_eq!(V::bits(x.above(middle)), lanes(|i, m| i > m));
        assert_eq!(V::bits(x.below(middle)), lanes(|i, m| i < m));
        assert_eq!(V::bits(x.at_most(middle)), lanes(|i, m| i <= m));
        assert_eq!(
            V::bits(V::and_not(V::mask(&(0..L), 0), x.below(middle))),
            lanes(|i, m| i >= m)
        );
        assert_eq!(
            stored(V::select(x.below(middle), x, ones)),
            std::array::from_fn(|i| if i < L / 2 { lo[i] } else { 1.0 })
        );
        assert_eq!(stored(x.min(middle)), lo.map(|v| v.min(lo[L / 2])));
        let mut shuffled = lo;
        shuffled.swap(0, L - 1);
        assert_eq!(V::load(&shuffled).least(), lo[0]);
        let mut into = [-1.0; L];
        // SAFETY: the L entries of `into` are all writable.
        unsafe { x.store_masked(V::mask(&(1..L - 1), 0), into.as_mut_ptr()) };
        assert_eq!(
            into,
            std::array::from_fn(|i| if i > 0 && i < L - 1 { lo[i] } else { -1.0 })
        );
        assert_eq!(stored(x.div(V::splat(2.0)).add(V::zero())), lo.map(|v| v / 2.0));
    }

    #[test]
    fn registers_shift_mask_and_sum_their_lanes() {
        // SAFETY of running: `check` returns early where the CPU lacks the type.
        check::<8, Avx512>();
        check::<4, Avx2>();
    }
}
