//! The bank of gesture models (paper section 3): per gesture a name, its HMM, its examples
//! and an optional action; scoring, the confidence V, and the decision to act or to ask.

use serde::{Deserialize, Serialize};

use super::encoder::Encoder;
use super::hmm::{DiscreteHmm, HmmError, Observations, TrainReport};
use super::model::{Kernels, ModelConfig};

mod breadth;
mod change;
mod decision;
mod file;
mod gesture;
mod learn;
mod recode;
mod segmentation;
mod streams;
pub use breadth::{COHORT_MAX, COHORT_PER_GESTURE};
pub use change::Op;
pub use decision::{best_index, confidence, Candidate, Classification, Decision, DecisionConfig};
use file::BankFile;
pub use file::{BANK_FORMAT, BANK_VERSION};
pub use gesture::{check_name, Action, ActionError, Example, Gesture, Origin, MAX_COMMAND, MAX_NAME_LEN};
use gesture::{mean_user_fit, per_symbol};
pub use learn::{Drift, LearningConfig, Refusal, Revision, Trained, Update};
pub use segmentation::{Segmentation, Segmentations, MAX_STREAM_CHOICES};
pub use streams::{FitModel, FitStreams, RankWeights};

/// Errors from changing or loading a bank.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BankError {
    /// A model that cannot be trained or is invalid.
    #[error(transparent)]
    Hmm(#[from] HmmError),
    /// No gesture of that name.
    #[error("no gesture named {0:?}")]
    NotFound(String),
    /// A name that is empty, too long or has characters other than letters, digits, '_',
    /// '-' and '.'.
    #[error("invalid gesture name {0:?}: use 1-64 letters, digits, '_', '-' or '.'")]
    BadName(String),
    /// A rename onto a name that exists.
    #[error("a gesture named {0:?} exists already")]
    Exists(String),
    /// An example that is empty or does not fit the bank's alphabet.
    #[error("bad example: {0}")]
    BadExample(String),
    /// A bank file of another format or version, or inconsistent.
    #[error("bad bank file: {0}")]
    File(String),
    /// One stream more would have a segmentation of its own than the bank keeps.
    #[error("{} streams have a segmentation of their own, the most the bank keeps; set the server's, or clear one with \"default\"", segmentation::MAX_STREAM_CHOICES)]
    TooManyStreamChoices,
}

/// What `learn` did.
#[derive(Clone, Debug, PartialEq)]
pub struct Learned {
    /// Index of the gesture.
    pub index: usize,
    /// Whether the gesture was created.
    pub created: bool,
    /// Examples it now has.
    pub examples: usize,
    /// Baum-Welch's report.
    pub report: TrainReport,
    /// Examples removed: evicted by the bound, or dropped by the drift safeguard.
    pub removed: Vec<u64>,
    /// Set when the drift safeguard fired (and the new example was not kept).
    pub drift: Option<Drift>,
    /// Set when the admission gate refused the example (and nothing changed).
    pub refused: Option<Refusal>,
}

/// The bank of gesture models over one alphabet.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "BankFile", into = "BankFile")]
pub struct Bank {
    model: ModelConfig,
    decision: DecisionConfig,
    /// Alphabet size of each stream.
    alphabet: Vec<usize>,
    /// The streams the unknown decision's fit test uses.
    fit_streams: FitStreams,
    /// The streams gestures are ranked by, with their weights.
    rank_weights: RankWeights,
    gestures: Vec<Gesture>,
    /// Emission smoothing kernels (derived from the encoder; not stored).
    kernels: Kernels,
    /// Whether certain recognitions add examples at all (each gesture can opt out too).
    auto_learn: bool,
    /// How streams are cut into gestures, where a client chose.
    segmentation: Segmentations,
    /// The id the next example gets.
    next_id: u64,
    /// The example bound and the safeguards (a run-time setting; not stored).
    learning: LearningConfig,
    /// Each gesture's breadth (derived from the models and examples; not stored). Kept up
    /// to date only when the breadth penalty is on.
    breadth: breadth::Breadth,
}

impl Bank {
    /// An empty bank for an alphabet. `distances` are each stream's (K, K) squared codeword
    /// distances, for emission smoothing.
    pub fn new(
        model: ModelConfig,
        decision: DecisionConfig,
        alphabet: &[usize],
        distances: &[&[f64]],
    ) -> Result<Self, BankError> {
        model.check()?;
        let kernels = model.kernels(distances, alphabet);
        Ok(Self {
            model,
            decision,
            alphabet: alphabet.to_vec(),
            fit_streams: FitStreams::default(),
            rank_weights: RankWeights::default(),
            gestures: Vec::new(),
            kernels,
            auto_learn: true,
            segmentation: Segmentations::default(),
            next_id: 1,
            learning: LearningConfig::default(),
            breadth: Default::default(),
        })
    }

    /// An empty bank for an encoder's symbols: its alphabet, its codeword distances for
    /// smoothing, the streams it marks as judging the fit and its streams' rank weights.
    pub fn for_encoder(model: ModelConfig, decision: DecisionConfig, encoder: &Encoder) -> Result<Self, BankError> {
        let mut bank = Self::new(model, decision, &encoder.alphabet(), &encoder.all_codeword_distances())?;
        bank.fit_streams = FitStreams::of(encoder);
        bank.rank_weights = RankWeights::of(encoder);
        Ok(bank)
    }

    /// The streams the unknown decision's fit test uses.
    pub fn fit_streams(&self) -> &FitStreams {
        &self.fit_streams
    }

    /// Sets the example bound and the drift safeguard.
    pub fn set_learning(&mut self, learning: LearningConfig) {
        self.learning = learning;
    }

    /// The example bound and the drift safeguard.
    pub fn learning(&self) -> &LearningConfig {
        &self.learning
    }

    /// Whether the bank's switch for learning from certain recognitions is on.
    pub fn auto_learn(&self) -> bool {
        self.auto_learn
    }

    /// Whether a certain recognition of gesture `index` should add an example: the bank's
    /// switch and the gesture's are both on.
    pub fn learns_from_recognition(&self, index: usize) -> bool {
        self.auto_learn && self.gestures[index].auto_learn
    }

    /// Switches learning from certain recognitions, for the bank (`None`) or one gesture.
    pub fn set_auto_learn(&mut self, gesture: Option<&str>, on: bool) -> Result<(), BankError> {
        match gesture {
            None => self.auto_learn = on,
            Some(name) => {
                let i = self.find(name).ok_or_else(|| BankError::NotFound(name.into()))?;
                self.gestures[i].auto_learn = on;
            }
        }
        Ok(())
    }

    /// How streams are cut into gestures, where a client chose.
    pub fn segmentation(&self) -> &Segmentations {
        &self.segmentation
    }

    /// Chooses how one stream, or with `None` every stream without a choice of its own, is
    /// cut into gestures; `mode` `None` clears the choice.
    pub fn set_segmentation(&mut self, stream: Option<&str>, mode: Option<Segmentation>) -> Result<(), BankError> {
        self.segmentation.set(stream, mode)
    }

    /// Rebuilds the smoothing kernels after loading (they are derived from the encoder).
    pub fn attach_distances(&mut self, distances: &[&[f64]]) {
        self.kernels = self.model.kernels(distances, &self.alphabet);
    }

    /// Alphabet size of each stream.
    pub fn alphabet(&self) -> &[usize] {
        &self.alphabet
    }

    /// The model configuration.
    pub fn model_config(&self) -> &ModelConfig {
        &self.model
    }

    /// The decision thresholds.
    pub fn decision_config(&self) -> &DecisionConfig {
        &self.decision
    }

    /// All gestures, in creation order.
    pub fn gestures(&self) -> &[Gesture] {
        &self.gestures
    }

    /// Number of gestures.
    pub fn len(&self) -> usize {
        self.gestures.len()
    }

    /// True when the bank has no gestures.
    pub fn is_empty(&self) -> bool {
        self.gestures.is_empty()
    }

    /// Index of the gesture named `name`.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.gestures.iter().position(|g| g.name == name)
    }

    /// The gesture named `name`.
    pub fn get(&self, name: &str) -> Option<&Gesture> {
        self.find(name).map(|i| &self.gestures[i])
    }

    /// Checks that `o` is a non-empty sequence over the bank's alphabet.
    pub fn check_observation(&self, o: &Observations) -> Result<(), BankError> {
        if o.is_empty() {
            return Err(BankError::BadExample("no symbols".into()));
        }
        o.check_alphabet(&self.alphabet)
            .map_err(|e| BankError::BadExample(e.to_string()))
    }

    /// ln P(O | λ) of every gesture, in bank order, with each stream counted as often as
    /// its rank weight (see [`RankWeights`]).
    ///
    /// # Panics
    /// If `o` does not fit the alphabet; see [`Self::check_observation`].
    pub fn log_likelihoods(&self, o: &Observations) -> Vec<f64> {
        self.gestures
            .iter()
            .map(|g| self.rank_weights.log_likelihood(&g.hmm, o))
            .collect()
    }

    /// The streams gestures are ranked by.
    pub fn rank_weights(&self) -> &RankWeights {
        &self.rank_weights
    }

    /// What gestures are ranked by, from their log-likelihoods for `o`: each less the
    /// breadth penalty × its excess breadth × the symbols of `o` (the log-likelihoods
    /// themselves when the penalty is off).
    pub fn scores(&self, o: &Observations, log_likelihoods: &[f64]) -> Vec<f64> {
        // Nats of penalty per nat of excess breadth (which is per symbol) for this take.
        let per_excess = self.decision.breadth_penalty * o.len() as f64;
        log_likelihoods
            .iter()
            .enumerate()
            .map(|(i, &ll)| {
                let excess = self.breadth.excess(i);
                if excess > 0.0 {
                    ll - per_excess * excess
                } else {
                    ll
                }
            })
            .collect()
    }

    /// The excess breadth of gesture `index`, nats per symbol (0 when the penalty is off).
    pub fn excess_breadth(&self, index: usize) -> f64 {
        self.breadth.excess(index)
    }

    /// Brings the breadths up to date after gesture `i`'s model (and perhaps its examples)
    /// changed.
    fn model_changed(&mut self, i: usize) {
        self.breadth.invalidate(i);
        self.refresh_breadth();
    }

    /// Brings the breadths up to date with the gestures; a no-op while the penalty is off.
    fn refresh_breadth(&mut self) {
        if self.decision.breadth_penalty > 0.0 {
            self.breadth.refresh(&self.gestures, &self.rank_weights);
        }
    }

    /// Scores `o` against every gesture, ranks them and decides.
    ///
    /// # Panics
    /// If `o` does not fit the alphabet; see [`Self::check_observation`].
    pub fn classify(&self, o: &Observations) -> Classification {
        let lls = self.log_likelihoods(o);
        let scores = self.scores(o, &lls);
        let mut candidates: Vec<Candidate> = lls
            .iter()
            .zip(&scores)
            .enumerate()
            .map(|(index, (&log_likelihood, &score))| Candidate {
                index,
                log_likelihood,
                score,
            })
            .collect();
        // A total order (indices differ), so the unstable sort (no buffer to allocate)
        // gives the same ranking as a stable one.
        candidates.sort_unstable_by(|a, b| b.score.total_cmp(&a.score).then(a.index.cmp(&b.index)));
        let Some(best) = candidates.first() else {
            return Classification {
                candidates,
                v: f64::INFINITY,
                decision: Decision::Unknown,
            };
        };
        let v = confidence(&scores, best.index);
        let gesture = &self.gestures[best.index];
        let decision = if gesture.fit_gap(o, &self.fit_streams) < -self.decision.unknown_margin {
            Decision::Unknown
        } else if v > self.decision.certain_v {
            Decision::Ambiguous
        } else {
            Decision::Certain
        };
        Classification {
            candidates,
            v,
            decision,
        }
    }

    /// Replaces a gesture's model (after batch retraining, or from a journal).
    pub fn replace_model(&mut self, name: &str, hmm: DiscreteHmm) -> Result<(), BankError> {
        let i = self.find(name).ok_or_else(|| BankError::NotFound(name.into()))?;
        self.check_model(&hmm)?;
        let g = &mut self.gestures[i];
        g.hmm = hmm;
        g.refresh_self_score(&self.fit_streams);
        self.model_changed(i);
        Ok(())
    }

    /// Batch-trains gesture `index` from random starts (paper section 7) without changing
    /// the bank; returns the candidate model if it explains the examples better than the
    /// current one.
    pub fn batch_candidate<R: rand::Rng>(&self, index: usize, rng: &mut R) -> Result<Option<DiscreteHmm>, BankError> {
        let g = &self.gestures[index];
        let current = g.hmm.total_log_likelihood(&g.observations());
        let hmm = self.batch_model(index, rng)?;
        Ok((hmm.total_log_likelihood(&g.observations()) > current).then_some(hmm))
    }

    /// A model for gesture `index` trained in batch on all its examples from the uniform
    /// segmentation and random starts, whether or not it beats the current one.
    pub fn batch_model<R: rand::Rng>(&self, index: usize, rng: &mut R) -> Result<DiscreteHmm, BankError> {
        let g = &self.gestures[index];
        let (hmm, _) = self
            .model
            .train_batch(&self.alphabet, g.hmm.n(), &g.observations(), &self.kernels, rng)?;
        Ok(hmm)
    }

    /// Retrains gesture `index` in batch from random starts (paper section 7) and keeps the
    /// new model only if it explains the examples better. Returns whether it was kept.
    pub fn retrain_batch<R: rand::Rng>(&mut self, index: usize, rng: &mut R) -> Result<bool, BankError> {
        match self.batch_candidate(index, rng)? {
            Some(hmm) => {
                let g = &mut self.gestures[index];
                g.hmm = hmm;
                g.refresh_self_score(&self.fit_streams);
                self.model_changed(index);
                Ok(true)
            }
            None => Ok(false),
        }
    }

    /// Renames a gesture.
    pub fn rename(&mut self, from: &str, to: &str) -> Result<(), BankError> {
        check_name(to)?;
        let i = self.find(from).ok_or_else(|| BankError::NotFound(from.into()))?;
        if from != to && self.find(to).is_some() {
            return Err(BankError::Exists(to.into()));
        }
        self.gestures[i].name = to.into();
        Ok(())
    }

    /// Deletes a gesture and returns it.
    pub fn delete(&mut self, name: &str) -> Result<Gesture, BankError> {
        let i = self.find(name).ok_or_else(|| BankError::NotFound(name.into()))?;
        let g = self.gestures.remove(i);
        self.breadth.remove(i);
        self.refresh_breadth();
        Ok(g)
    }

    /// Binds (or with `None` unbinds) a gesture's action.
    pub fn set_action(&mut self, name: &str, action: Option<Action>) -> Result<(), BankError> {
        let i = self.find(name).ok_or_else(|| BankError::NotFound(name.into()))?;
        self.gestures[i].action = action;
        Ok(())
    }
}
