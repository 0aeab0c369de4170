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

    /// Series already scaled as the caller wants, (T, C) time-major, taken as they are.
    pub fn scaled(channels: usize, values: Vec<f64>) -> Self {
        Self { channels, values }
    }

    fn len(&self) -> usize {
        self.values.len() / self.channels
    }

    fn at(&self, t: usize) -> &[f64] {
        &self.values[t * self.channels..(t + 1) * self.channels]
    }
}

/// Candidates compared with the query at once, one per lane. Their recursions are
/// independent, so the CPU overlaps eight chains of dependent additions where one
/// candidate at a time leaves it waiting on each cell's predecessor, and the vector units
/// take four lanes an instruction.
const LANES: usize = 8;

/// Full (unconstrained) DTW distance with squared Euclidean local cost.
pub fn distance(a: &DtwSeries, b: &DtwSeries) -> f64 {
    distances_below(a, std::slice::from_ref(b), f64::INFINITY)[0].unwrap_or(f64::INFINITY)
}

/// The distances from `a` to up to [`LANES`] candidates (`None` for an empty one, and for
/// every one once all are sure to reach `bound` or more: every warping path crosses every
/// row, and costs are not negative, so once a whole row of the cost matrix is at `bound` or
/// above, so is the end). Each lane computes what one candidate alone would, to the bit.
fn distances_below(a: &DtwSeries, group: &[DtwSeries], bound: f64) -> [Option<f64>; LANES] {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { distances_below_avx2(a, group, bound) };
    }
    distances_below_portable(a, group, bound)
}

/// The portable loop compiled for AVX2: the four lanes in one register where the baseline
/// x86-64 target has two.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn distances_below_avx2(a: &DtwSeries, group: &[DtwSeries], bound: f64) -> [Option<f64>; LANES] {
    distances_below_portable(a, group, bound)
}

#[inline(always)]
fn distances_below_portable(a: &DtwSeries, group: &[DtwSeries], bound: f64) -> [Option<f64>; LANES] {
    debug_assert!(group.len() <= LANES);
    let (c, n) = (a.channels, a.len());
    let lens: [usize; LANES] = std::array::from_fn(|l| group.get(l).map_or(0, |b| b.len()));
    let m = lens.iter().copied().max().unwrap_or(0);
    let mut out = [None; LANES];
    if n == 0 || m == 0 {
        return out;
    }
    // (m, C) the candidates' values lane by lane, and a cost of infinity past each one's end
    // (its cells there are never read).
    let mut values = vec![[0.0; LANES]; m * c];
    let mut past_end = vec![[0.0; LANES]; m];
    for (l, &len) in lens.iter().enumerate() {
        for j in 0..m {
            if j < len {
                for (ch, &v) in group[l].at(j).iter().enumerate() {
                    values[j * c + ch][l] = v;
                }
            } else {
                past_end[j][l] = f64::INFINITY;
            }
        }
    }
    let mut prev = vec![[f64::INFINITY; LANES]; m + 1];
    let mut cur = prev.clone();
    prev[0] = [0.0; LANES];
    for i in 1..=n {
        cur[0] = [f64::INFINITY; LANES];
        let ai = a.at(i - 1);
        let mut row_min = [f64::INFINITY; LANES];
        for j in 1..=m {
            let mut cost = past_end[j - 1];
            for (x, y) in ai.iter().zip(&values[(j - 1) * c..j * c]) {
                for l in 0..LANES {
                    cost[l] += (x - y[l]) * (x - y[l]);
                }
            }
            let (diagonal, up, left) = (prev[j - 1], prev[j], cur[j - 1]);
            for l in 0..LANES {
                cur[j][l] = cost[l] + diagonal[l].min(up[l]).min(left[l]);
                row_min[l] = row_min[l].min(cur[j][l]);
            }
        }
        if row_min.iter().all(|&r| r >= bound) {
            return out;
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    for (l, &len) in lens.iter().enumerate() {
        if len > 0 {
            out[l] = Some(prev[len][l]);
        }
    }
    out
}

/// Index of the training series nearest to `query` (the first of equals). Candidates are
/// taken eight at a time (one per lane), in order, and a group is abandoned once none of
/// them can beat the nearest so far, which leaves the answer as it is.
pub fn nearest(query: &DtwSeries, train: &[DtwSeries]) -> usize {
    let mut best = (0, f64::INFINITY);
    for (g, group) in train.chunks(LANES).enumerate() {
        for (l, d) in distances_below(query, group, best.1).into_iter().enumerate() {
            match d {
                Some(d) if d < best.1 => best = (g * LANES + l, d),
                _ => {}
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

    /// A random query and 1 to `most` random candidates, each of 1-29 readings.
    fn query_and_candidates(rng: &mut rand_chacha::ChaCha8Rng, most: usize) -> (DtwSeries, Vec<DtwSeries>) {
        let draw = |rng: &mut rand_chacha::ChaCha8Rng| {
            let len = rng.gen_range(1..30);
            series(rng, len)
        };
        let query = draw(rng);
        let count = rng.gen_range(1..=most);
        (query, (0..count).map(|_| draw(rng)).collect())
    }

    #[test]
    fn abandoning_candidates_finds_the_brute_force_nearest() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..200 {
            // Up to three groups of lanes, so that later groups are abandoned too.
            let (query, train) = query_and_candidates(&mut rng, 3 * LANES);
            let d: Vec<f64> = train.iter().map(|t| textbook(&query, t)).collect();
            let brute = (0..d.len()).fold(0, |b, i| if d[i] < d[b] { i } else { b });
            assert_eq!(nearest(&query, &train), brute);
        }
    }

    /// The textbook recursion over the whole cost matrix, one candidate at a time.
    fn textbook(a: &DtwSeries, b: &DtwSeries) -> f64 {
        let (n, m, c) = (a.len(), b.len(), a.channels);
        let mut d = vec![vec![f64::INFINITY; m + 1]; n + 1];
        d[0][0] = 0.0;
        for i in 1..=n {
            for j in 1..=m {
                let cost: f64 = (0..c).map(|ch| (a.at(i - 1)[ch] - b.at(j - 1)[ch]).powi(2)).sum();
                d[i][j] = cost + d[i - 1][j - 1].min(d[i - 1][j]).min(d[i][j - 1]);
            }
        }
        d[n][m]
    }

    #[test]
    fn every_lane_gives_the_textbook_distance_to_the_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..100 {
            let (query, group) = query_and_candidates(&mut rng, LANES);
            let got = distances_below(&query, &group, f64::INFINITY);
            for (l, b) in group.iter().enumerate() {
                assert_eq!(got[l], Some(textbook(&query, b)), "lane {l}");
            }
            assert!(
                got[group.len()..].iter().all(Option::is_none),
                "absent lanes give nothing"
            );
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
        // Reaching the bound is enough to abandon; staying below it is not.
        let d = distance(&a, &b);
        assert_eq!(distances_below(&a, std::slice::from_ref(&b), d), [None; LANES]);
        assert_eq!(distances_below(&a, std::slice::from_ref(&b), d + 1e-9)[0], Some(d));
    }
}
