//! How one gesture's HMM is shaped, trained and smoothed: the part of the configuration
//! that turns example symbol sequences into a model.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::hmm::{DiscreteHmm, HmmError, Observations, Topology, TrainOptions, TrainReport, MAX_STATES};

/// How many states a new gesture's model gets.
// Unknown fields are refused here, as a tagged enum's cannot be reported as ignored.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "rule", deny_unknown_fields)]
pub enum StateRule {
    /// Always this many (the paper used 5).
    Fixed {
        /// States N.
        states: usize,
    },
    /// One state per `frames_per_state` symbols of the first example, within bounds, so that
    /// long gestures get the states to describe them.
    PerFrames {
        /// Symbols per state.
        frames_per_state: f64,
        /// Fewest states.
        min: usize,
        /// Most states.
        max: usize,
    },
}

impl StateRule {
    /// States for a gesture whose example has `len` symbols.
    pub fn states(&self, len: usize) -> usize {
        match *self {
            StateRule::Fixed { states } => states,
            StateRule::PerFrames {
                frames_per_state,
                min,
                max,
            } => ((len as f64 / frames_per_state).round() as usize).clamp(min, max),
        }
    }
}

/// Spreads each state's emission probability to codewords near the ones it emitted, so that
/// a model trained on one or two examples still gives a fair likelihood to a new
/// performance whose windows fall in neighbouring cells. The blend weight shrinks as
/// examples accumulate: weight / examples^decay.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Smoothing {
    /// Blend weight with one example; 0 turns smoothing off.
    pub weight: f64,
    /// How fast the weight falls with the number of examples.
    pub decay: f64,
    /// Kernel width, in units of each codeword's distance to its nearest neighbour.
    pub width: f64,
}

impl Smoothing {
    /// No smoothing.
    pub const OFF: Smoothing = Smoothing {
        weight: 0.0,
        decay: 0.0,
        width: 1.0,
    };

    /// The blend weight for a gesture with `examples` examples.
    pub fn weight_for(&self, examples: usize) -> f64 {
        if self.weight <= 0.0 {
            return 0.0;
        }
        (self.weight / (examples.max(1) as f64).powf(self.decay)).clamp(0.0, 1.0)
    }

    /// The row-stochastic (K, K) kernel for codewords with squared distances `d2` (K, K):
    /// K[i, j] ∝ exp(-d²_ij / (2 (width · nn_i)²)), nn_i the distance from i to its nearest
    /// other codeword.
    pub fn kernel(&self, d2: &[f64], k: usize) -> Vec<f64> {
        let mut kernel = vec![0.0; k * k];
        for i in 0..k {
            let row = &d2[i * k..(i + 1) * k];
            let nn2 = (0..k)
                .filter(|&j| j != i && row[j] > 0.0)
                .map(|j| row[j])
                .fold(f64::INFINITY, f64::min);
            let out = &mut kernel[i * k..(i + 1) * k];
            if !nn2.is_finite() {
                out[i] = 1.0;
                continue;
            }
            let denom = 2.0 * self.width * self.width * nn2;
            for j in 0..k {
                out[j] = (-row[j] / denom).exp();
            }
            super::hmm::normalize(out);
        }
        kernel
    }
}

/// How gesture models are built and trained.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// States of a new model.
    pub states: StateRule,
    /// Bakis jump: moves to the same state or up to this many ahead (the paper used 2).
    pub max_jump: usize,
    /// Sequences should end in one of the last this-many states (0: anywhere).
    pub end_states: usize,
    /// Paths keep within this fraction of the states of the diagonal (see
    /// [`Topology::pace`]); absent: no such band, as in the paper.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pace: Option<f64>,
    /// Baum-Welch options.
    pub train: TrainOptions,
    /// Emission smoothing over neighbouring codewords.
    pub smoothing: Smoothing,
    /// Random starts tried by batch retraining.
    pub restarts: usize,
}

/// Smoothing kernels of an alphabet, one per stream; `None` where smoothing is off.
pub type Kernels = Option<Vec<Vec<f64>>>;

impl ModelConfig {
    /// Checks ranges.
    pub fn check(&self) -> Result<(), HmmError> {
        let bad = |s: &str| Err(HmmError::Invalid(s.into()));
        let (lo, hi) = match self.states {
            StateRule::Fixed { states } => (states, states),
            StateRule::PerFrames {
                min,
                max,
                frames_per_state,
            } => {
                if !(frames_per_state.is_finite() && frames_per_state > 0.0) {
                    return bad("frames_per_state must be positive");
                }
                (min, max)
            }
        };
        if lo == 0 || lo > hi || hi > MAX_STATES {
            return bad("states must be within 1..=64");
        }
        if self.max_jump == 0 {
            return bad("max_jump must be at least 1");
        }
        Topology::check_pace(self.pace)?;
        let s = &self.smoothing;
        if !(s.weight.is_finite() && (0.0..=1.0).contains(&s.weight) && s.decay.is_finite() && s.width > 0.0) {
            return bad("smoothing weight must be in [0, 1] and width positive");
        }
        if !(self.train.emission_prior.is_finite() && self.train.emission_prior >= 0.0) {
            return bad("emission_prior must be non-negative");
        }
        Ok(())
    }

    fn topology(&self, len: usize) -> Topology {
        Topology {
            states: self.states.states(len),
            max_jump: self.max_jump,
            end_states: self.end_states,
            pace: self.pace,
        }
    }

    /// Builds smoothing kernels from each stream's codeword distances.
    pub fn kernels(&self, distances: &[&[f64]], alphabet: &[usize]) -> Kernels {
        (self.smoothing.weight > 0.0).then(|| {
            distances
                .iter()
                .zip(alphabet)
                .map(|(d, &k)| self.smoothing.kernel(d, k))
                .collect()
        })
    }

    /// A new model trained on `examples`: initialised by uniform segmentation, refined by
    /// Baum-Welch, smoothed.
    pub fn train_new(
        &self,
        alphabet: &[usize],
        examples: &[&Observations],
        kernels: &Kernels,
    ) -> Result<(DiscreteHmm, TrainReport), HmmError> {
        let first = examples.first().ok_or(HmmError::NoData)?;
        let mut hmm = DiscreteHmm::from_segmentation(
            self.topology(first.len()),
            alphabet,
            examples,
            self.train.emission_prior,
        )?;
        let report = hmm.baum_welch(examples, &self.train)?;
        self.smooth(&mut hmm, examples.len(), kernels);
        Ok((hmm, report))
    }

    /// The paper's incremental update: Baum-Welch on all accumulated examples, starting from
    /// the current model.
    pub fn train_incremental(
        &self,
        hmm: &mut DiscreteHmm,
        examples: &[&Observations],
        kernels: &Kernels,
    ) -> Result<TrainReport, HmmError> {
        let report = hmm.baum_welch(examples, &self.train)?;
        self.smooth(hmm, examples.len(), kernels);
        Ok(report)
    }

    /// Batch training from the uniform segmentation and `restarts` random starts; returns the
    /// model that explains the examples best (before smoothing).
    pub fn train_batch<R: Rng>(
        &self,
        alphabet: &[usize],
        states: usize,
        examples: &[&Observations],
        kernels: &Kernels,
        rng: &mut R,
    ) -> Result<(DiscreteHmm, TrainReport), HmmError> {
        let topology = Topology {
            states,
            ..self.topology(0)
        };
        let mut best = DiscreteHmm::from_segmentation(topology, alphabet, examples, self.train.emission_prior)?;
        let mut best_report = best.baum_welch(examples, &self.train)?;
        for _ in 0..self.restarts {
            let mut m = DiscreteHmm::random(topology, alphabet, rng)?;
            let r = m.baum_welch(examples, &self.train)?;
            if r.log_likelihood > best_report.log_likelihood {
                best = m;
                best_report = r;
            }
        }
        self.smooth(&mut best, examples.len(), kernels);
        Ok((best, best_report))
    }

    fn smooth(&self, hmm: &mut DiscreteHmm, examples: usize, kernels: &Kernels) {
        let weight = self.smoothing.weight_for(examples);
        if let (Some(kernels), true) = (kernels, weight > 0.0) {
            hmm.smooth_emissions(kernels, weight);
        }
    }
}
