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
    let (n, m) = (a.len(), b.len());
    if n == 0 || m == 0 {
        return f64::INFINITY;
    }
    let mut prev = vec![f64::INFINITY; m + 1];
    let mut cur = vec![f64::INFINITY; m + 1];
    prev[0] = 0.0;
    for i in 1..=n {
        cur[0] = f64::INFINITY;
        let ai = a.at(i - 1);
        for j in 1..=m {
            let cost: f64 = ai.iter().zip(b.at(j - 1)).map(|(x, y)| (x - y) * (x - y)).sum();
            cur[j] = cost + prev[j - 1].min(prev[j]).min(cur[j - 1]);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[m]
}

/// Index of the training series nearest to `query`.
pub fn nearest(query: &DtwSeries, train: &[DtwSeries]) -> usize {
    let mut best = (0, f64::INFINITY);
    for (i, t) in train.iter().enumerate() {
        let d = distance(query, t);
        if d < best.1 {
            best = (i, d);
        }
    }
    best.0
}
