//! The logarithm of a product of many positive factors, kept without underflow and
//! without a logarithm per factor: the product is a binary exponent and a factor, and a
//! factor's exponent moves out by bit arithmetic, exactly. Baum-Welch multiplies its
//! rescaling sums so (a logarithm, a library call, inside the E-step's loops would make
//! the compiler keep their vector registers on the stack, every one being the caller's
//! to save), and the emission tables decide whether products need underflow checks so.

/// A factor below this has its exponent moved out before it is multiplied in: from 1 or
/// more, it cannot take the product below f64's range.
const SPLIT_BELOW: f64 = 1e-50;

/// The product's exponent moves out when it falls below this: from here a factor of
/// [`SPLIT_BELOW`] or more cannot underflow it.
const PRODUCT_BELOW: f64 = 1e-200;

/// ln of a product of positive factors.
#[derive(Clone, Copy, Debug)]
pub(super) struct LnProduct {
    exponent: i64,
    product: f64,
}

impl LnProduct {
    /// The empty product, 1.
    pub(super) fn new() -> Self {
        Self {
            exponent: 0,
            product: 1.0,
        }
    }

    /// Multiplies in `x`, positive and finite (subnormals included).
    #[inline]
    pub(super) fn mul(&mut self, x: f64) {
        let x = if x < SPLIT_BELOW { self.take_exponent(x) } else { x };
        self.product *= x;
        if self.product < PRODUCT_BELOW {
            self.product = self.take_exponent(self.product);
        }
    }

    /// Moves x's binary exponent into `exponent`; returns x's significand, in [1, 2).
    #[inline]
    fn take_exponent(&mut self, x: f64) -> f64 {
        debug_assert!(x > 0.0 && x.is_finite());
        // A subnormal's significand has leading zeros: scaled by 2^64 it is normal.
        let (x, shift) = if x < f64::MIN_POSITIVE {
            (x * 2f64.powi(64), 64)
        } else {
            (x, 0)
        };
        let bits = x.to_bits();
        let biased = ((bits >> 52) & 0x7ff) as i64;
        self.exponent += biased - 1023 - shift;
        f64::from_bits((bits & !(0x7ff << 52)) | (1023 << 52))
    }

    /// ln of the product.
    pub(super) fn value(&self) -> f64 {
        self.exponent as f64 * std::f64::consts::LN_2 + self.product.ln()
    }

    /// Whether ln of the product is at least `ln_floor`: without a logarithm where no
    /// exponent moved out and the floor lies below [`PRODUCT_BELOW`], which the product
    /// then has not left.
    pub(super) fn at_least(&self, ln_floor: f64) -> bool {
        (self.exponent == 0 && ln_floor <= PRODUCT_BELOW.ln()) || self.value() >= ln_floor
    }
}

impl FromIterator<f64> for LnProduct {
    fn from_iter<I: IntoIterator<Item = f64>>(factors: I) -> Self {
        let mut product = Self::new();
        for x in factors {
            product.mul(x);
        }
        product
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};

    /// The product's logarithm is the sum of its factors' logarithms, for factors from
    /// subnormal to 1 and up to a thousand of them.
    #[test]
    fn ln_product_is_the_sum_of_logarithms() {
        let mut rng = StdRng::seed_from_u64(8);
        for case in 0..2_000 {
            let mut product = LnProduct::new();
            let mut want = 0.0f64;
            for _ in 0..rng.gen_range(1..=1000) {
                let x = match case % 3 {
                    0 => rng.gen_range(1e-3..1.0),
                    1 => 10f64.powf(-rng.gen_range(0.0..80.0)),
                    _ => 10f64
                        .powf(-rng.gen_range(0.0..315.0))
                        .max(f64::MIN_POSITIVE * f64::EPSILON),
                };
                product.mul(x);
                want += x.ln();
            }
            let got = product.value();
            assert!(
                (got - want).abs() <= 1e-12 * want.abs().max(1.0),
                "case {case}: {got} vs {want}"
            );
        }
    }
}
