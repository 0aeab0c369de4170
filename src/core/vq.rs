//! Vector quantisation (paper section 5, Figure 1 (g)): a codebook of K vectors, the
//! nearest codeword in L2, and the LBG algorithm (Linde, Buzo and Gray 1980) that trains it.

use serde::{Deserialize, Serialize};

use super::hmm::Symbol;

/// The largest codebook: symbols are 16-bit.
pub const MAX_CODEBOOK: usize = 4096;

/// Errors from training or loading a codebook.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum VqError {
    /// No training vectors.
    #[error("no training vectors")]
    NoData,
    /// Training data or codewords do not have the stated dimension.
    #[error("vectors have {got} values, expected a multiple of {dim}")]
    Dimension {
        /// Expected dimension.
        dim: usize,
        /// Length found.
        got: usize,
    },
    /// A codebook size outside 1..=MAX_CODEBOOK.
    #[error("codebook size {0} is outside 1..={MAX_CODEBOOK}")]
    Size(usize),
    /// A value that is not finite.
    #[error("non-finite value in {0}")]
    NotFinite(&'static str),
}

/// A set of K codewords of dimension D.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "CodebookFile", into = "CodebookFile")]
pub struct Codebook {
    dim: usize,
    /// (K, D) row-major.
    words: Vec<f64>,
    /// The same codewords laid out for the search.
    columns: Columns,
}

#[derive(Serialize, Deserialize)]
struct CodebookFile {
    dim: usize,
    /// (K, D)
    words: Vec<Vec<f64>>,
}

impl From<Codebook> for CodebookFile {
    fn from(c: Codebook) -> Self {
        CodebookFile {
            dim: c.dim,
            words: c.words.chunks(c.dim).map(<[f64]>::to_vec).collect(),
        }
    }
}

impl TryFrom<CodebookFile> for Codebook {
    type Error = VqError;
    fn try_from(f: CodebookFile) -> Result<Self, VqError> {
        if let Some(row) = f.words.iter().find(|r| r.len() != f.dim) {
            return Err(VqError::Dimension {
                dim: f.dim,
                got: row.len(),
            });
        }
        Codebook::new(f.dim, f.words.concat())
    }
}

impl Codebook {
    /// A codebook from (K, D) row-major codewords.
    pub fn new(dim: usize, words: Vec<f64>) -> Result<Self, VqError> {
        if dim == 0 || !words.len().is_multiple_of(dim) {
            return Err(VqError::Dimension { dim, got: words.len() });
        }
        let k = words.len() / dim;
        if k == 0 || k > MAX_CODEBOOK {
            return Err(VqError::Size(k));
        }
        if words.iter().any(|x| !x.is_finite()) {
            return Err(VqError::NotFinite("codewords"));
        }
        let columns = Columns::new(&words, dim);
        Ok(Self { dim, words, columns })
    }

    /// Number of codewords K.
    pub fn len(&self) -> usize {
        self.words.len() / self.dim
    }

    /// Always false: a codebook has at least one codeword.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Dimension D.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Codeword k.
    pub fn word(&self, k: usize) -> &[f64] {
        &self.words[k * self.dim..(k + 1) * self.dim]
    }

    /// The index of the codeword nearest to `v` in L2, and the squared distance to it.
    ///
    /// # Panics
    /// If `v` does not have dimension D.
    pub fn quantize(&self, v: &[f64]) -> (Symbol, f64) {
        assert_eq!(v.len(), self.dim, "vector has the wrong dimension");
        self.columns.nearest(v)
    }

    /// (K, K) squared distances between codewords.
    pub fn distances2(&self) -> Vec<f64> {
        let k = self.len();
        let mut d = vec![0.0; k * k];
        for i in 0..k {
            for j in 0..i {
                let v = dist2(self.word(i), self.word(j));
                d[i * k + j] = v;
                d[j * k + i] = v;
            }
        }
        d
    }
}

#[inline]
fn dist2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Codewords whose distances [`Columns::nearest`] takes side by side: four AVX2 registers,
/// four chains of dependent additions (eight codewords measured the same on LBG and up to
/// 15% slower preprocessing, `cargo bench --bench core -- "lbg|preprocess"`).
const BLOCK: usize = 16;

/// Codewords laid out for the nearest-codeword search: dimension-major, (D, K') with K
/// rounded up to whole blocks of [`BLOCK`], so that one dimension of a block's codewords
/// is one contiguous load. The padding is +∞: its distances are +∞, never nearer.
#[derive(Clone, Debug, PartialEq)]
struct Columns {
    dim: usize,
    /// K.
    len: usize,
    /// K', a multiple of BLOCK.
    stride: usize,
    /// (D, K')
    values: Vec<f64>,
}

impl Columns {
    fn new(words: &[f64], dim: usize) -> Self {
        let k = words.len() / dim;
        let stride = k.div_ceil(BLOCK) * BLOCK;
        let mut values = vec![f64::INFINITY; dim * stride];
        for (c, word) in words.chunks_exact(dim).enumerate() {
            for (d, &x) in word.iter().enumerate() {
                values[d * stride + c] = x;
            }
        }
        Self {
            dim,
            len: k,
            stride,
            values,
        }
    }

    /// The index of the codeword nearest to `v` in L2 (the first of equals), and the
    /// squared distance to it.
    fn nearest(&self, v: &[f64]) -> (Symbol, f64) {
        debug_assert_eq!(v.len(), self.dim);
        if let [x] = v {
            // One-channel codebooks (a few words each, dozens per frame): no blocks at all.
            let mut best = (0, f64::INFINITY);
            for (k, &w) in self.values[..self.len].iter().enumerate() {
                let d = (w - x) * (w - x);
                if d < best.1 {
                    best = (k as Symbol, d);
                }
            }
            return best;
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2.
            return unsafe { self.nearest_avx2(v) };
        }
        self.nearest_portable(v)
    }

    /// The portable loop compiled for AVX2: each block's sixteen distances in four
    /// registers where the baseline x86-64 target needs eight of two lanes.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn nearest_avx2(&self, v: &[f64]) -> (Symbol, f64) {
        self.nearest_portable(v)
    }

    /// Each codeword's distance is summed over the dimensions in order, a subtraction, a
    /// multiplication and an addition each (no fused multiply-add), as [`dist2`] does: the
    /// distances, and the codeword chosen, are the same as one codeword at a time.
    #[inline(always)]
    fn nearest_portable(&self, v: &[f64]) -> (Symbol, f64) {
        let mut best = (0, f64::INFINITY);
        for from in (0..self.stride).step_by(BLOCK) {
            let mut d = [0.0f64; BLOCK];
            for (row, &x) in self.values.chunks_exact(self.stride).zip(v) {
                let w: &[f64; BLOCK] = row[from..from + BLOCK].try_into().expect("a whole block");
                for c in 0..BLOCK {
                    let diff = w[c] - x;
                    d[c] += diff * diff;
                }
            }
            for (c, &d) in d.iter().enumerate() {
                if d < best.1 {
                    best = ((from + c) as Symbol, d);
                }
            }
        }
        best
    }
}

/// Per-dimension affine normalisation (x - mean) / std, fitted with the codebook.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scaler {
    /// (D)
    pub mean: Vec<f64>,
    /// (D), every entry positive.
    pub std: Vec<f64>,
}

impl Scaler {
    /// Fits the mean and standard deviation of each dimension of (n, D) `data`. Dimensions
    /// that do not vary get std 1, so they pass through centred.
    pub fn fit(data: &[f64], dim: usize) -> Result<Self, VqError> {
        if dim == 0 || !data.len().is_multiple_of(dim) {
            return Err(VqError::Dimension { dim, got: data.len() });
        }
        let n = data.len() / dim;
        if n == 0 {
            return Err(VqError::NoData);
        }
        let mut mean = vec![0.0; dim];
        for row in data.chunks_exact(dim) {
            mean.iter_mut().zip(row).for_each(|(m, x)| *m += x);
        }
        mean.iter_mut().for_each(|m| *m /= n as f64);
        let mut var = vec![0.0; dim];
        for row in data.chunks_exact(dim) {
            for ((v, x), m) in var.iter_mut().zip(row).zip(&mean) {
                *v += (x - m) * (x - m);
            }
        }
        let std = var
            .iter()
            .map(|v| {
                let s = (v / n as f64).sqrt();
                if s > 1e-12 && s.is_finite() {
                    s
                } else {
                    1.0
                }
            })
            .collect();
        if mean.iter().any(|m: &f64| !m.is_finite()) {
            return Err(VqError::NotFinite("training data"));
        }
        Ok(Self { mean, std })
    }

    /// Normalises `v` in place.
    pub fn apply(&self, v: &mut [f64]) {
        for ((x, m), s) in v.iter_mut().zip(&self.mean).zip(&self.std) {
            *x = (*x - m) / s;
        }
    }

    /// Checks sizes and values of a loaded scaler.
    pub fn check(&self, dim: usize) -> Result<(), VqError> {
        if self.mean.len() != dim || self.std.len() != dim {
            return Err(VqError::Dimension {
                dim,
                got: self.mean.len().max(self.std.len()),
            });
        }
        if self.mean.iter().chain(&self.std).any(|x| !x.is_finite()) || self.std.iter().any(|&s| s <= 0.0) {
            return Err(VqError::NotFinite("scaler"));
        }
        Ok(())
    }
}

/// Options for LBG training.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LbgOptions {
    /// Target number of codewords K.
    pub size: usize,
    /// Lloyd iterations at most, per codebook size.
    pub max_iterations: usize,
    /// Stop the Lloyd iterations when distortion falls by less than this fraction.
    pub tolerance: f64,
    /// A split moves each new codeword this many cell standard deviations from the old one.
    pub split_distance: f64,
}

impl Default for LbgOptions {
    fn default() -> Self {
        Self {
            size: 64,
            max_iterations: 50,
            tolerance: 1e-4,
            split_distance: 0.2,
        }
    }
}

/// The distortion reached at one codebook size.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LbgStage {
    /// Codewords after this split.
    pub size: usize,
    /// Mean squared distance of a training vector to its codeword.
    pub distortion: f64,
    /// Lloyd iterations run at this size.
    pub iterations: usize,
}

/// Trains a codebook by LBG: start from the centroid, split codewords in two, and refine by
/// Lloyd iterations, until the codebook has `opts.size` words. When K is not a power of two
/// the last round splits only the cells with the largest distortion. An empty cell takes
/// the training vector farthest from its codeword in the most distorted cell.
///
/// `data` is (n, D) row-major. Training is deterministic. `progress` is called after every
/// size with the stage reached.
pub fn train_lbg(
    data: &[f64],
    dim: usize,
    opts: &LbgOptions,
    mut progress: impl FnMut(&LbgStage),
) -> Result<(Codebook, Vec<LbgStage>), VqError> {
    if dim == 0 || !data.len().is_multiple_of(dim) {
        return Err(VqError::Dimension { dim, got: data.len() });
    }
    if opts.size == 0 || opts.size > MAX_CODEBOOK {
        return Err(VqError::Size(opts.size));
    }
    let n = data.len() / dim;
    if n == 0 {
        return Err(VqError::NoData);
    }
    if data.iter().any(|x| !x.is_finite()) {
        return Err(VqError::NotFinite("training data"));
    }
    let mut lloyd = Lloyd::new(data, dim);
    let mut words: Vec<f64> = vec![0.0; dim];
    for row in data.chunks_exact(dim) {
        words.iter_mut().zip(row).for_each(|(w, x)| *w += x / n as f64);
    }
    let mut stages = Vec::new();
    let first = lloyd.refine(&mut words, opts);
    progress(&first);
    stages.push(first);
    while words.len() / dim < opts.size {
        let k = words.len() / dim;
        let splits = k.min(opts.size - k);
        lloyd.assign(&words);
        let spread = lloyd.cell_spread(k);
        // Split the cells with the largest total distortion first.
        let mut order: Vec<usize> = (0..k).collect();
        order.sort_by(|&a, &b| {
            lloyd.cell_distortion[b]
                .total_cmp(&lloyd.cell_distortion[a])
                .then(a.cmp(&b))
        });
        for &cell in &order[..splits] {
            let base = words[cell * dim..(cell + 1) * dim].to_vec();
            let delta: Vec<f64> = spread[cell * dim..(cell + 1) * dim]
                .iter()
                .map(|s| opts.split_distance * s.max(1e-9))
                .collect();
            for d in 0..dim {
                words[cell * dim + d] = base[d] + delta[d];
            }
            words.extend(base.iter().zip(&delta).map(|(b, d)| b - d));
        }
        let stage = lloyd.refine(&mut words, opts);
        progress(&stage);
        stages.push(stage);
    }
    Ok((Codebook::new(dim, words)?, stages))
}

/// Work buffers for Lloyd iterations over one training set.
struct Lloyd<'a> {
    data: &'a [f64],
    dim: usize,
    assignment: Vec<usize>,
    distance: Vec<f64>,
    cell_distortion: Vec<f64>,
}

impl<'a> Lloyd<'a> {
    fn new(data: &'a [f64], dim: usize) -> Self {
        let n = data.len() / dim;
        Self {
            data,
            dim,
            assignment: vec![0; n],
            distance: vec![0.0; n],
            cell_distortion: Vec::new(),
        }
    }

    /// Assigns every vector to its nearest codeword; returns the mean distortion.
    fn assign(&mut self, words: &[f64]) -> f64 {
        let k = words.len() / self.dim;
        let columns = Columns::new(words, self.dim);
        self.cell_distortion = vec![0.0; k];
        let mut total = 0.0;
        for (i, v) in self.data.chunks_exact(self.dim).enumerate() {
            let (sym, d) = columns.nearest(v);
            self.assignment[i] = sym as usize;
            self.distance[i] = d;
            self.cell_distortion[sym as usize] += d;
            total += d;
        }
        total / self.assignment.len() as f64
    }

    /// Per-cell, per-dimension standard deviation (K, D) of the current assignment.
    fn cell_spread(&self, k: usize) -> Vec<f64> {
        let dim = self.dim;
        let mut sum = vec![0.0; k * dim];
        let mut sq = vec![0.0; k * dim];
        let mut count = vec![0usize; k];
        for (v, &c) in self.data.chunks_exact(dim).zip(&self.assignment) {
            count[c] += 1;
            for d in 0..dim {
                sum[c * dim + d] += v[d];
                sq[c * dim + d] += v[d] * v[d];
            }
        }
        (0..k * dim)
            .map(|i| {
                let n = count[i / dim].max(1) as f64;
                let m = sum[i] / n;
                (sq[i] / n - m * m).max(0.0).sqrt()
            })
            .collect()
    }

    /// Lloyd iterations from `words` until distortion settles.
    fn refine(&mut self, words: &mut [f64], opts: &LbgOptions) -> LbgStage {
        let (dim, k) = (self.dim, words.len() / self.dim);
        let mut distortion = self.assign(words);
        let mut iterations = 0;
        while iterations < opts.max_iterations {
            iterations += 1;
            let mut sum = vec![0.0; k * dim];
            let mut count = vec![0usize; k];
            for (v, &c) in self.data.chunks_exact(dim).zip(&self.assignment) {
                count[c] += 1;
                sum[c * dim..(c + 1) * dim].iter_mut().zip(v).for_each(|(s, x)| *s += x);
            }
            for c in 0..k {
                if count[c] > 0 {
                    for d in 0..dim {
                        words[c * dim + d] = sum[c * dim + d] / count[c] as f64;
                    }
                } else if let Some(far) = self.farthest_in_worst_cell() {
                    // Empty cell: move it onto the worst-coded vector, and stop that vector
                    // from seeding another empty cell in this pass.
                    words[c * dim..(c + 1) * dim].copy_from_slice(&self.data[far * dim..(far + 1) * dim]);
                    let cell = self.assignment[far];
                    self.cell_distortion[cell] -= self.distance[far];
                    self.distance[far] = 0.0;
                }
            }
            let next = self.assign(words);
            let improved = distortion - next;
            distortion = next;
            if distortion == 0.0 || improved <= opts.tolerance * distortion {
                break;
            }
        }
        LbgStage {
            size: k,
            distortion,
            iterations,
        }
    }

    fn farthest_in_worst_cell(&self) -> Option<usize> {
        let worst = (0..self.cell_distortion.len())
            .max_by(|&a, &b| self.cell_distortion[a].total_cmp(&self.cell_distortion[b]))?;
        if self.cell_distortion[worst] <= 0.0 {
            return None;
        }
        (0..self.assignment.len())
            .filter(|&i| self.assignment[i] == worst)
            .max_by(|&a, &b| self.distance[a].total_cmp(&self.distance[b]))
    }
}
