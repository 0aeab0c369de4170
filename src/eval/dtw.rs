//! The baseline a practitioner would reach for: 1-nearest-neighbour dynamic time warping on
//! per-take z-normalised raw channels.

use crate::core::recording::Recording;

/// A take prepared for DTW: each channel z-normalised over the take, (T, C) time-major.
#[derive(Clone, Debug)]
pub struct DtwSeries {
    channels: usize,
    values: Vec<f64>,
}

impl DtwSeries {
    /// Z-normalises each channel of `r` over the take (a flat channel becomes zeros).
    pub fn new(r: &Recording) -> Self {
        let (c, n) = (r.channels(), r.len());
        let mut values = r.values().to_vec();
        for ch in 0..c {
            let mean = (0..n).map(|t| values[t * c + ch]).sum::<f64>() / n.max(1) as f64;
            let var = (0..n).map(|t| (values[t * c + ch] - mean).powi(2)).sum::<f64>() / n.max(1) as f64;
            let inv = if var > 1e-24 { 1.0 / var.sqrt() } else { 0.0 };
            for t in 0..n {
                values[t * c + ch] = (values[t * c + ch] - mean) * inv;
            }
        }
        Self { channels: c, values }
    }

    fn len(&self) -> usize {
        self.values.len() / self.channels
    }

    fn at(&self, t: usize) -> &[f64] {
        &self.values[t * self.channels..(t + 1) * self.channels]
    }
}

/// Full (unconstrained) DTW distance with squared Euclidean local cost.
pub fn distance(a: &DtwSeries, b: &DtwSeries) -> f64 {
    distance_below(a, b, f64::INFINITY).unwrap_or(f64::INFINITY)
}

/// [`distance`], or `None` as soon as it is sure to reach `bound` or more: every warping
/// path crosses every row, and costs are not negative, so once a whole row of the cost
/// matrix is at `bound` or above, so is the end.
fn distance_below(a: &DtwSeries, b: &DtwSeries, bound: f64) -> Option<f64> {
    let (n, m) = (a.len(), b.len());
    if n == 0 || m == 0 {
        return None;
    }
    let mut prev = vec![f64::INFINITY; m + 1];
    let mut cur = vec![f64::INFINITY; m + 1];
    prev[0] = 0.0;
    for i in 1..=n {
        cur[0] = f64::INFINITY;
        let ai = a.at(i - 1);
        let mut row_min = f64::INFINITY;
        for j in 1..=m {
            let cost: f64 = ai.iter().zip(b.at(j - 1)).map(|(x, y)| (x - y) * (x - y)).sum();
            cur[j] = cost + prev[j - 1].min(prev[j]).min(cur[j - 1]);
            row_min = row_min.min(cur[j]);
        }
        if row_min >= bound {
            return None;
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    Some(prev[m])
}

/// Index of the training series nearest to `query` (the first of equals). Candidates are
/// abandoned once they cannot beat the nearest so far, which leaves the answer as it is.
pub fn nearest(query: &DtwSeries, train: &[DtwSeries]) -> usize {
    let mut best = (0, f64::INFINITY);
    for (i, t) in train.iter().enumerate() {
        if let Some(d) = distance_below(query, t, best.1) {
            if d < best.1 {
                best = (i, d);
            }
        }
    }
    best.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn series(rng: &mut rand_chacha::ChaCha8Rng, len: usize) -> DtwSeries {
        let values: Vec<f64> = (0..len * 2).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let t = (0..len).map(|i| i as f64).collect();
        DtwSeries::new(&Recording::new(2, t, values).unwrap())
    }

    #[test]
    fn abandoning_candidates_finds_the_brute_force_nearest() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..200 {
            let len = rng.gen_range(1..30);
            let query = series(&mut rng, len);
            let mut train = Vec::new();
            for _ in 0..rng.gen_range(1..8) {
                let len = rng.gen_range(1..30);
                train.push(series(&mut rng, len));
            }
            let d: Vec<f64> = train.iter().map(|t| distance(&query, t)).collect();
            let brute = (0..d.len()).fold(0, |b, i| if d[i] < d[b] { i } else { b });
            assert_eq!(nearest(&query, &train), brute);
        }
    }

    #[test]
    fn a_hand_worked_distance() {
        // a = 0, 1, 2 and b = 0, 2 on one channel, before z-normalisation: after it, a is
        // (-1.2247, 0, 1.2247) and b is (-1, 1); the best path pairs (a0, b0), (a1, b0)
        // or (a1, b1), and (a2, b1).
        let one = |v: &[f64]| {
            DtwSeries::new(&Recording::new(1, (0..v.len()).map(|i| i as f64).collect(), v.to_vec()).unwrap())
        };
        let (a, b) = (one(&[0.0, 1.0, 2.0]), one(&[0.0, 2.0]));
        let s = 1.5f64.sqrt();
        let expected = (s - 1.0).powi(2) + 1.0 + (s - 1.0).powi(2);
        assert!((distance(&a, &b) - expected).abs() < 1e-12);
        assert_eq!(distance_below(&a, &b, expected), None);
    }
}
