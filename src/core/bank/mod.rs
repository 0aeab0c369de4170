//! The bank of gesture models (paper section 3): per gesture a name, its HMM, its examples
//! and an optional action; scoring, the confidence V, and the decision to act or to ask.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::encoder::Encoder;
use super::hmm::{DiscreteHmm, HmmError, Observations, TrainReport};
use super::model::{Kernels, ModelConfig};
use super::recording::Recording;

mod breadth;
mod learn;
mod recode;
mod segmentation;
mod streams;
pub use breadth::{COHORT_MAX, COHORT_PER_GESTURE};
pub use learn::{Drift, LearningConfig, Refusal, Revision, Trained, Update};
pub use segmentation::{Segmentation, Segmentations, MAX_STREAM_CHOICES};
pub use streams::{FitModel, FitStreams, RankWeights};

/// Format tag of a bank file.
pub const BANK_FORMAT: &str = "gestured-bank";
/// Current version of the bank file format.
pub const BANK_VERSION: u32 = 1;

/// Longest gesture name, in bytes.
pub const MAX_NAME_LEN: usize = 64;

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

/// Where an example came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Origin {
    /// A user confirmed the system's guess.
    Confirmed,
    /// A user corrected the guess to this gesture.
    Corrected,
    /// A user named it as a new gesture.
    Named,
    /// Added automatically after a certain recognition.
    Auto,
    /// Loaded from a data set or by a tool.
    Imported,
}

impl Origin {
    /// Whether a person vouched for the example (everything but [`Origin::Auto`]): these
    /// are the ground truth the drift safeguard measures the model against.
    pub fn is_user(self) -> bool {
        self != Origin::Auto
    }
}

/// What to do when a gesture is recognised: a command line for a target (a robot
/// controller, say). The bank only stores it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Action {
    /// The command line to send.
    pub command: String,
    /// Where to send it; `None` means the configured default endpoint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target: Option<String>,
}

/// The longest action command, in bytes.
pub const MAX_COMMAND: usize = 1024;

impl Action {
    /// Checks that the action can be sent as it is meant: a command of one non-empty line
    /// of at most [`MAX_COMMAND`] bytes with no control characters (it goes to the robot as
    /// one line, and a line break inside would make it two commands, or a terminal's escape
    /// could act on the robot's console), and a target, if any, of the form host:port with
    /// a port of 1-65535.
    pub fn check(&self) -> Result<(), String> {
        let control = |c: char| c.is_control() || c == '\u{2028}' || c == '\u{2029}';
        if self.command.trim().is_empty() || self.command.contains(control) {
            return Err(format!(
                "an action's command must be one line, not empty, with no control characters (got {:?})",
                self.command
            ));
        }
        if self.command.len() > MAX_COMMAND {
            return Err(format!(
                "an action's command may have at most {MAX_COMMAND} bytes (got {})",
                self.command.len()
            ));
        }
        if let Some(target) = &self.target {
            let port = target
                .rsplit_once(':')
                .filter(|(host, _)| !host.is_empty() && !host.contains(char::is_whitespace));
            if !port.is_some_and(|(_, p)| p.parse::<u16>().is_ok_and(|p| p > 0)) {
                return Err(format!("an action's target must be host:port, not {target:?}"));
            }
        }
        Ok(())
    }
}

/// One example of a gesture.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Example {
    /// Unique in its bank, increasing with time; 0 until the bank assigns one.
    #[serde(default)]
    pub id: u64,
    /// Its symbols under the bank's encoder.
    pub symbols: Observations,
    /// The raw readings, kept so that a new codebook can re-encode the example (shared:
    /// they are the bulk of a bank, and copies of a bank are taken to train and to write
    /// snapshots off the recognizer's thread).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording: Option<Arc<Recording>>,
    /// Where it came from.
    pub origin: Origin,
    /// When it was added, in milliseconds since the Unix epoch (given by the caller).
    pub added_ms: u64,
}

impl Example {
    /// An example without an id yet: the bank gives it one when it learns it.
    pub fn new(symbols: Observations, recording: Option<Recording>, origin: Origin, added_ms: u64) -> Self {
        Self {
            id: 0,
            symbols,
            recording: recording.map(Arc::new),
            origin,
            added_ms,
        }
    }
}

/// A gesture: its name, model, examples and action.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gesture {
    /// Unique name.
    pub name: String,
    /// The model scored for recognition.
    pub hmm: DiscreteHmm,
    /// Every example it was trained on, oldest first.
    pub examples: Vec<Example>,
    /// Performed when the gesture is recognised with certainty.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action: Option<Action>,
    /// Lowest log-likelihood per symbol of its own examples: the yardstick for "unknown".
    pub self_score: f64,
    /// Whether certain recognitions of it add examples (when the bank's switch is on too).
    #[serde(default = "crate::core::yes")]
    pub auto_learn: bool,
    /// The drift safeguard's reference: the mean log-likelihood per symbol of its
    /// user-given examples under a model trained on them alone, as of the last one added.
    /// `None` in banks written before it existed (then: their fit under the current model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<f64>,
}

impl Gesture {
    /// How far `o` fits this gesture's model above (+) or below (-) the worst of its own
    /// examples, in nats per symbol over the fit streams. Below minus the unknown margin,
    /// the bank says unknown.
    pub fn fit_gap(&self, o: &Observations, streams: &FitStreams) -> f64 {
        streams.fit(&self.hmm, o) - self.self_score
    }

    fn refresh_self_score(&mut self, streams: &FitStreams) {
        let model = streams.model(&self.hmm);
        self.self_score = self
            .examples
            .iter()
            .map(|e| model.fit(&e.symbols))
            .fold(f64::INFINITY, f64::min);
    }

    fn observations(&self) -> Vec<&Observations> {
        self.examples.iter().map(|e| &e.symbols).collect()
    }

    /// Mean log-likelihood per symbol of its user-given examples under its model; `None`
    /// when it has none.
    pub fn user_fit(&self, streams: &FitStreams) -> Option<f64> {
        mean_user_fit(&self.hmm, self.examples.iter(), streams)
    }
}

fn mean_user_fit<'a>(
    hmm: &DiscreteHmm,
    examples: impl Iterator<Item = &'a Example>,
    streams: &FitStreams,
) -> Option<f64> {
    let model = streams.model(hmm);
    let (sum, n) = examples
        .filter(|e| e.origin.is_user())
        .map(|e| model.fit(&e.symbols))
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| sum / n as f64)
}

fn per_symbol(ll: f64, len: usize) -> f64 {
    ll / len.max(1) as f64
}

/// When the bank acts and when it asks.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DecisionConfig {
    /// Certain only when V ≤ this (V = -1: the best model is ten times likelier than all
    /// others together). Above it, the bank asks: ambiguous.
    pub certain_v: f64,
    /// Unknown when the best log-likelihood per symbol falls this many nats below the
    /// worst of that gesture's own examples.
    pub unknown_margin: f64,
    /// Gestures are ranked by ln P(O | λ) less this × T × how far the model's breadth
    /// (its mean log-likelihood per symbol of other gestures' examples) exceeds the
    /// bank's mean (see [`Bank::scores`]); 0 ranks by likelihood alone (the paper).
    #[serde(default)]
    pub breadth_penalty: f64,
}

impl Default for DecisionConfig {
    fn default() -> Self {
        Self {
            certain_v: -1.0,
            unknown_margin: 2.0,
            breadth_penalty: 0.0,
        }
    }
}

/// The bank's verdict on one gesture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Decision {
    /// Act on it.
    Certain,
    /// Ask: the best gestures are too close.
    Ambiguous,
    /// Ask: no known gesture explains it well.
    Unknown,
}

impl Decision {
    /// The name on the wire and on screen.
    pub fn as_str(self) -> &'static str {
        match self {
            Decision::Certain => "certain",
            Decision::Ambiguous => "ambiguous",
            Decision::Unknown => "unknown",
        }
    }
}

/// One gesture's score.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    /// Index in the bank.
    pub index: usize,
    /// ln P(O | λ), each stream counted as often as its rank weight.
    pub log_likelihood: f64,
    /// What it is ranked by: the log-likelihood less the breadth penalty.
    pub score: f64,
}

/// A scored and decided observation.
#[derive(Clone, Debug, PartialEq)]
pub struct Classification {
    /// All gestures, best first.
    pub candidates: Vec<Candidate>,
    /// V of the best gesture: log10 of the others' total likelihood over the best's;
    /// -∞ when there is only one gesture.
    pub v: f64,
    /// What to do.
    pub decision: Decision,
}

impl Classification {
    /// Index of the best gesture, if the bank has any.
    pub fn best(&self) -> Option<usize> {
        self.candidates.first().map(|c| c.index)
    }
}

/// The index of the highest of `scores`, the lowest index among equals (as
/// [`Bank::classify`] ranks them); `None` if there are none.
pub fn best_index(scores: &[f64]) -> Option<usize> {
    (0..scores.len()).max_by(|&a, &b| scores[a].total_cmp(&scores[b]).then(b.cmp(&a)))
}

/// The paper's confidence V = log10(Σ_{i≠c} P_i / P_c) from natural-log likelihoods,
/// computed in the log domain. V < 0 means gesture `c` beats all others together.
pub fn confidence(log_likelihoods: &[f64], c: usize) -> f64 {
    let pc = log_likelihoods[c];
    let others = log_likelihoods
        .iter()
        .enumerate()
        .filter(|&(i, _)| i != c)
        .map(|(_, &l)| l);
    let m = others.clone().fold(f64::NEG_INFINITY, f64::max);
    if m == f64::NEG_INFINITY {
        return f64::NEG_INFINITY;
    }
    if pc == f64::NEG_INFINITY {
        return f64::INFINITY;
    }
    let sum: f64 = others.map(|l| (l - m).exp()).sum();
    (m + sum.ln() - pc) / std::f64::consts::LN_10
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

#[derive(Serialize, Deserialize)]
struct BankFile {
    format: String,
    version: u32,
    model: ModelConfig,
    decision: DecisionConfig,
    alphabet: Vec<usize>,
    #[serde(default, skip_serializing_if = "FitStreams::is_all")]
    fit_streams: FitStreams,
    #[serde(default, skip_serializing_if = "RankWeights::is_plain")]
    rank_weights: RankWeights,
    gestures: Vec<Gesture>,
    #[serde(default = "crate::core::yes")]
    auto_learn: bool,
    #[serde(default, skip_serializing_if = "Segmentations::is_empty")]
    segmentation: Segmentations,
    #[serde(default)]
    next_id: u64,
}

impl From<Bank> for BankFile {
    fn from(b: Bank) -> Self {
        BankFile {
            format: BANK_FORMAT.into(),
            version: BANK_VERSION,
            model: b.model,
            decision: b.decision,
            alphabet: b.alphabet,
            fit_streams: b.fit_streams,
            rank_weights: b.rank_weights,
            gestures: b.gestures,
            auto_learn: b.auto_learn,
            segmentation: b.segmentation,
            next_id: b.next_id,
        }
    }
}

impl TryFrom<BankFile> for Bank {
    type Error = BankError;
    fn try_from(mut f: BankFile) -> Result<Self, BankError> {
        if f.format != BANK_FORMAT {
            return Err(BankError::File(format!(
                "format is {:?}, not {BANK_FORMAT:?}",
                f.format
            )));
        }
        if f.version != BANK_VERSION {
            return Err(BankError::File(format!(
                "version {} is not supported (this build reads {BANK_VERSION})",
                f.version
            )));
        }
        f.model.check()?;
        f.fit_streams.check(f.alphabet.len())?;
        f.rank_weights.check(f.alphabet.len())?;
        let mut seen = std::collections::HashSet::new();
        for g in &f.gestures {
            check_name(&g.name)?;
            if !seen.insert(g.name.as_str()) {
                return Err(BankError::File(format!("gesture {:?} appears twice", g.name)));
            }
            // Models were checked as they were deserialised; the alphabet must agree too.
            if g.hmm.symbols() != f.alphabet.as_slice() {
                return Err(BankError::File(format!("gesture {:?} has another alphabet", g.name)));
            }
            if g.examples.is_empty() {
                return Err(BankError::File(format!("gesture {:?} has no examples", g.name)));
            }
            for e in &g.examples {
                g.hmm
                    .check_observation(&e.symbols)
                    .map_err(|err| BankError::File(format!("gesture {:?}: {err}", g.name)))?;
            }
        }
        // Banks written before examples had ids get them now, in their stored order.
        let mut next_id = f.next_id.max(1);
        let mut ids = std::collections::HashSet::new();
        for e in f.gestures.iter().flat_map(|g| &g.examples) {
            if e.id != 0 && !ids.insert(e.id) {
                return Err(BankError::File(format!("example id {} appears twice", e.id)));
            }
            next_id = next_id.max(e.id + 1);
        }
        for e in f.gestures.iter_mut().flat_map(|g| &mut g.examples) {
            if e.id == 0 {
                e.id = next_id;
                next_id += 1;
            }
        }
        for g in &mut f.gestures {
            if g.reference.is_none() {
                g.reference = g.user_fit(&f.fit_streams);
            }
        }
        let mut bank = Bank {
            model: f.model,
            decision: f.decision,
            alphabet: f.alphabet,
            fit_streams: f.fit_streams,
            rank_weights: f.rank_weights,
            gestures: f.gestures,
            kernels: None,
            auto_learn: f.auto_learn,
            segmentation: f.segmentation,
            next_id,
            learning: LearningConfig::default(),
            breadth: Default::default(),
        };
        bank.refresh_breadth();
        Ok(bank)
    }
}

/// Checks a gesture name: 1-64 bytes of ASCII letters, digits, '_', '-' and '.'.
pub fn check_name(name: &str) -> Result<(), BankError> {
    let ok = !name.is_empty()
        && name.len() <= MAX_NAME_LEN
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b"_-.".contains(&b));
    if ok {
        Ok(())
    } else {
        Err(BankError::BadName(name.into()))
    }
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
