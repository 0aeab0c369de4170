//! Learning: adding an example and retraining (paper section 4), the bound on examples per
//! gesture, the two safeguards for examples the bank adds itself (the admission gate and
//! the drift safeguard), and revising a gesture's examples (undo, removal).
//!
//! Every change is split in two: a pure `prepare_*` that trains and says what would change,
//! and an `apply_*` that changes the bank with no training. The server journals the prepared
//! change in between, so a replayed journal reproduces the bank exactly.

use serde::{Deserialize, Serialize};

use super::{check_name, mean_user_fit, Bank, BankError, Example, FitModel, Gesture, Learned, Origin};
use crate::core::hmm::{DiscreteHmm, Observations, TrainReport};
use crate::core::BadSetting;

/// The bound on examples per gesture and the drift safeguard.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LearningConfig {
    /// Most examples a gesture keeps (at least 2), so that training time and memory stay bounded on a
    /// bank taught for months. Past it, the oldest auto-added example goes first (the
    /// least trusted); with none, the oldest after the one that named the gesture (so the
    /// model follows how the user performs it now, anchored by its first example).
    pub max_examples: usize,
    /// Drift safeguard: when the gesture's model, with an auto-added example, explains its
    /// user-given examples worse than a model of those alone does (the reference: mean
    /// log-likelihood per symbol) by more than this many nats, the auto-added examples are
    /// dropped and the model retrained from the user-given ones. `None`: off.
    pub drift_margin: Option<f64>,
    /// When the safeguard fires, auto-added examples that the model retrained from the
    /// user-given ones explains within this many nats per symbol of the worst user-given
    /// example are kept; `None`: all are dropped.
    pub readmit_margin: Option<f64>,
    /// Admission gate: an auto-added example is refused unless a model of the gesture's
    /// user-given examples alone explains it within this many nats per symbol of the worst
    /// of them (the test of `readmit_margin`, made on every auto-added example as it
    /// comes); `None`: every one is admitted. At 3 (`gestured continual`, docs/ACCURACY.md) it
    /// refused almost only wrong examples and cost nothing where few were wrong; at 1 and
    /// 2 it gained more where many were wrong but refused right ones too, and cost
    /// CagliariMidAir3D up to .02 (at 1 NATOPS too) where few were. It guards against
    /// examples the recogniser's certainty did not vouch for (a model drifted by earlier
    /// ones); its own confident mistakes fit as well as right examples, and pass.
    pub admit_margin: Option<f64>,
}

impl Default for LearningConfig {
    fn default() -> Self {
        Self {
            max_examples: 40,
            drift_margin: Some(1.0),
            readmit_margin: Some(1.0),
            admit_margin: Some(3.0),
        }
    }
}

impl LearningConfig {
    /// Checks every setting's range.
    pub fn check(&self) -> Result<(), BadSetting> {
        if self.max_examples < 2 {
            return Err(BadSetting::new("max_examples", "at least 2", self.max_examples));
        }
        for (name, margin) in [
            ("drift_margin", self.drift_margin),
            ("readmit_margin", self.readmit_margin),
            ("admit_margin", self.admit_margin),
        ] {
            if let Some(m) = margin.filter(|m| !(m.is_finite() && *m >= 0.0)) {
                return Err(BadSetting::new(name, "a finite number, 0 or more, or null (off)", m));
            }
        }
        Ok(())
    }
}

/// The drift safeguard fired: what it saw and what it did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Drift {
    /// The user-given examples' mean log-likelihood per symbol before.
    pub reference: f64,
    /// What it would have become with the new example.
    pub fit: f64,
    /// Auto-added examples dropped (the new one included).
    pub dropped: usize,
}

/// The admission gate refused an auto-added example: nothing changes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Refusal {
    /// The example's ln-likelihood per symbol under the model of the user-given examples.
    pub fit: f64,
    /// The least it needed: the worst user-given example's, less the margin.
    pub floor: f64,
}

/// What learning changes in a gesture, as journaled and applied: no training needed to
/// apply it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trained {
    /// The example to add, with its id; `None` when the drift safeguard refused it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub example: Option<Example>,
    /// The gesture's model afterwards.
    pub hmm: DiscreteHmm,
    /// Ids of the examples it removes.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub removed: Vec<u64>,
    /// Set when the drift safeguard fired.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drift: Option<Drift>,
    /// The gesture's new drift reference; `None`: unchanged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<f64>,
}

/// A prepared change to one gesture: apply `trained` with [`Bank::apply_trained`].
#[derive(Clone, Debug, PartialEq)]
pub struct Update {
    /// The change.
    pub trained: Trained,
    /// Whether the gesture is new.
    pub created: bool,
    /// Baum-Welch's report.
    pub report: TrainReport,
    /// Set when the admission gate refused the example: then `trained` leaves the
    /// gesture as it was, and nothing need be journaled or applied.
    pub refused: Option<Refusal>,
}

/// How a model of a gesture's user-given examples alone judges other examples of it: by
/// their fit against the worst user-given example's, less a margin.
struct UserYardstick<'a> {
    model: FitModel<'a>,
    floor: f64,
}

impl UserYardstick<'_> {
    /// The example's fit, if it reaches the floor; its refusal otherwise.
    fn judge(&self, e: &Example) -> Result<f64, Refusal> {
        let fit = self.model.fit(&e.symbols);
        if fit >= self.floor {
            Ok(fit)
        } else {
            Err(Refusal { fit, floor: self.floor })
        }
    }
}

impl Bank {
    /// Adds an example to gesture `name`, creating the gesture if it is new, and retrains
    /// its model at once: a new gesture from uniform segmentation, a known one
    /// incrementally from its current model (paper section 4).
    pub fn learn(&mut self, name: &str, example: Example) -> Result<Learned, BankError> {
        let Update {
            trained,
            created,
            report,
            refused,
        } = self.prepare_learn(name, example)?;
        let (removed, drift) = (trained.removed.clone(), trained.drift.clone());
        let index = match refused {
            Some(_) => self.find(name).expect("only a known gesture's example is refused"),
            None => self.apply_trained(name, trained)?,
        };
        Ok(Learned {
            index,
            created,
            examples: self.gestures[index].examples.len(),
            report,
            removed,
            drift,
            refused,
        })
    }

    /// A bank holding only gesture `name` (if it has one), with this bank's settings and
    /// next example id: [`Self::prepare_learn`] on it gives what it would give on this bank,
    /// so training can run on another thread while this bank keeps classifying. Cheap: the
    /// examples' recordings are shared.
    pub fn detached(&self, name: &str) -> Bank {
        Bank {
            model: self.model.clone(),
            decision: self.decision,
            alphabet: self.alphabet.clone(),
            fit_streams: self.fit_streams.clone(),
            rank_weights: self.rank_weights.clone(),
            gestures: self.get(name).cloned().into_iter().collect(),
            kernels: self.kernels.clone(),
            auto_learn: self.auto_learn,
            // Training needs none of the streams' settings.
            segmentation: Default::default(),
            next_id: self.next_id,
            learning: self.learning,
            breadth: Default::default(),
        }
    }

    /// Trains what [`Self::learn`] would produce, without changing the bank. The example
    /// gets the bank's next id.
    pub fn prepare_learn(&self, name: &str, mut example: Example) -> Result<Update, BankError> {
        check_name(name)?;
        self.check_observation(&example.symbols)?;
        example.id = self.next_id;
        let Some(index) = self.find(name) else {
            let (hmm, report) = self
                .model
                .train_new(&self.alphabet, &[&example.symbols], &self.kernels)?;
            let reference = mean_user_fit(&hmm, std::iter::once(&example), &self.fit_streams);
            return Ok(Update {
                trained: Trained {
                    example: Some(example),
                    hmm,
                    removed: Vec::new(),
                    drift: None,
                    reference,
                },
                created: true,
                report,
                refused: None,
            });
        };
        let g = &self.gestures[index];
        if let (Origin::Auto, Some(margin)) = (example.origin, self.learning.admit_margin) {
            if let Some(refusal) = self.admission(g, &example, margin)? {
                return Ok(Update {
                    trained: Trained {
                        example: None,
                        hmm: g.hmm.clone(),
                        removed: Vec::new(),
                        drift: None,
                        reference: None,
                    },
                    created: false,
                    report: TrainReport::none(),
                    refused: Some(refusal),
                });
            }
        }
        let evicted = evictions(&g.examples, self.learning.max_examples);
        let kept: Vec<&Example> = g
            .examples
            .iter()
            .filter(|e| !evicted.contains(&e.id))
            .chain(std::iter::once(&example))
            .collect();
        let mut hmm = g.hmm.clone();
        let report = self.model.train_incremental(&mut hmm, &symbols(&kept), &self.kernels)?;
        if let Some(mut drift) = self.drift(g, &example, &hmm, &kept) {
            // Retrain from the user-given examples alone; then take back the auto-added ones
            // that this model explains about as well as the user's own (if so configured),
            // and drop the rest.
            let users: Vec<&Example> = kept.iter().copied().filter(|e| e.origin.is_user()).collect();
            let (mut hmm, mut report) = self.model.train_new(&self.alphabet, &symbols(&users), &self.kernels)?;
            let readmitted: Vec<&Example> = match self.learning.readmit_margin {
                None => Vec::new(),
                Some(margin) => {
                    let yardstick = self.user_yardstick(&hmm, &users, margin);
                    kept.iter()
                        .copied()
                        .filter(|e| !e.origin.is_user() && yardstick.judge(e).is_ok())
                        .collect()
                }
            };
            if !readmitted.is_empty() {
                let all: Vec<&Example> = users.iter().chain(&readmitted).copied().collect();
                report = self.model.train_incremental(&mut hmm, &symbols(&all), &self.kernels)?;
            }
            let keep = |e: &Example| e.origin.is_user() || readmitted.iter().any(|r| r.id == e.id);
            let removed = g
                .examples
                .iter()
                .filter(|e| evicted.contains(&e.id) || !keep(e))
                .map(|e| e.id)
                .collect();
            drift.dropped = kept.iter().filter(|e| !keep(e)).count();
            let trained_on: Vec<&Example> = users.iter().chain(&readmitted).copied().collect();
            let reference = self.reference_for(&hmm, &trained_on)?;
            return Ok(Update {
                trained: Trained {
                    example: keep(&example).then_some(example),
                    hmm,
                    removed,
                    drift: Some(drift),
                    reference,
                },
                created: false,
                report,
                refused: None,
            });
        }
        // A user-given example moves the reference; an auto-added one is measured against it.
        let reference = if example.origin.is_user() {
            self.reference_for(&hmm, &kept)?
        } else {
            None
        };
        Ok(Update {
            trained: Trained {
                example: Some(example),
                hmm,
                removed: evicted,
                drift: None,
                reference,
            },
            created: false,
            report,
            refused: None,
        })
    }

    /// The admission gate's verdict on `example` for gesture `g`: refused when a model of
    /// its user-given examples alone explains it worse than the worst of them by more than
    /// `margin` (a gesture with no user-given example admits anything).
    fn admission(&self, g: &Gesture, example: &Example, margin: f64) -> Result<Option<Refusal>, BankError> {
        let users: Vec<&Example> = g.examples.iter().filter(|e| e.origin.is_user()).collect();
        if users.is_empty() {
            return Ok(None);
        }
        let (hmm, _) = self.model.train_new(&self.alphabet, &symbols(&users), &self.kernels)?;
        Ok(self.user_yardstick(&hmm, &users, margin).judge(example).err())
    }

    /// Judges examples by `hmm`, a model of the user-given examples `users` alone: the
    /// floor is the worst of their fits, less `margin` nats per symbol.
    fn user_yardstick<'a>(&'a self, hmm: &'a DiscreteHmm, users: &[&Example], margin: f64) -> UserYardstick<'a> {
        let model = self.fit_streams.model(hmm);
        let worst = users
            .iter()
            .map(|e| model.fit(&e.symbols))
            .fold(f64::INFINITY, f64::min);
        UserYardstick {
            model,
            floor: worst - margin,
        }
    }

    /// The drift reference of a gesture with these examples, whose model `hmm` was just
    /// trained on them: how well a model of the user-given examples alone explains them
    /// (mean ln-likelihood per symbol). When every example is user-given, `hmm` is that
    /// model; otherwise one is trained.
    fn reference_for(&self, hmm: &DiscreteHmm, examples: &[&Example]) -> Result<Option<f64>, BankError> {
        if examples.iter().all(|e| e.origin.is_user()) {
            return Ok(mean_user_fit(hmm, examples.iter().copied(), &self.fit_streams));
        }
        let users: Vec<&Example> = examples.iter().copied().filter(|e| e.origin.is_user()).collect();
        if users.is_empty() {
            return Ok(None);
        }
        let (hmm, _) = self.model.train_new(&self.alphabet, &symbols(&users), &self.kernels)?;
        Ok(mean_user_fit(&hmm, users.into_iter(), &self.fit_streams))
    }

    /// Whether adding `example` (trained into `hmm` over `kept`) trips the drift safeguard.
    fn drift(&self, g: &Gesture, example: &Example, hmm: &DiscreteHmm, kept: &[&Example]) -> Option<Drift> {
        let margin = self.learning.drift_margin?;
        if example.origin.is_user() {
            return None;
        }
        let reference = g.reference?;
        let fit = mean_user_fit(hmm, kept.iter().copied(), &self.fit_streams)?;
        (reference - fit > margin).then(|| Drift {
            reference,
            fit,
            dropped: kept.iter().filter(|e| !e.origin.is_user()).count(),
        })
    }

    /// Checks, without changing the bank, that a prepared change would apply.
    pub fn check_trained(&self, name: &str, update: &Trained) -> Result<(), BankError> {
        check_name(name)?;
        if let Some(e) = &update.example {
            self.check_observation(&e.symbols)?;
        } else if self.find(name).is_none() {
            return Err(BankError::NotFound(name.into()));
        }
        self.check_model(&update.hmm)
    }

    /// Applies a prepared change (from [`Self::prepare_learn`] or a journal), creating the
    /// gesture if it is new. Returns its index.
    pub fn apply_trained(&mut self, name: &str, update: Trained) -> Result<usize, BankError> {
        self.check_trained(name, &update)?;
        let index = match self.find(name) {
            Some(i) => i,
            None => {
                self.gestures.push(Gesture {
                    name: name.to_string(),
                    hmm: update.hmm.clone(),
                    examples: Vec::new(),
                    action: None,
                    self_score: 0.0,
                    auto_learn: true,
                    reference: None,
                });
                self.gestures.len() - 1
            }
        };
        let g = &mut self.gestures[index];
        g.examples.retain(|e| !update.removed.contains(&e.id));
        if let Some(mut e) = update.example {
            if e.id == 0 {
                e.id = self.next_id;
            }
            self.next_id = self.next_id.max(e.id + 1);
            g.examples.push(e);
        }
        g.hmm = update.hmm;
        g.refresh_self_score(&self.fit_streams);
        if update.reference.is_some() {
            g.reference = update.reference;
        } else if g.reference.is_none() {
            g.reference = g.user_fit(&self.fit_streams);
        }
        self.model_changed(index);
        Ok(index)
    }

    /// Prepares removing example `id` from gesture `name` and retraining it from the
    /// examples left, from uniform segmentation (deterministic, so a journal replays it).
    pub fn prepare_removal(&self, name: &str, id: u64) -> Result<Revision, BankError> {
        let g = self.get(name).ok_or_else(|| BankError::NotFound(name.into()))?;
        if !g.examples.iter().any(|e| e.id == id) {
            return Err(BankError::BadExample(format!("{name:?} has no example {id}")));
        }
        let left: Vec<&Example> = g.examples.iter().filter(|e| e.id != id).collect();
        if left.is_empty() {
            return Err(BankError::BadExample(format!(
                "example {id} is {name:?}'s only one; delete the gesture instead"
            )));
        }
        let (hmm, _) = self.model.train_new(&self.alphabet, &symbols(&left), &self.kernels)?;
        Ok(Revision {
            remove: vec![id],
            add: Vec::new(),
            reference: self.reference_for(&hmm, &left)?,
            hmm,
        })
    }

    /// Checks that a revision would apply to gesture `name`.
    pub fn check_revision(&self, name: &str, r: &Revision) -> Result<(), BankError> {
        let g = self.get(name).ok_or_else(|| BankError::NotFound(name.into()))?;
        self.check_model(&r.hmm)?;
        for e in &r.add {
            self.check_observation(&e.symbols)?;
            if e.id == 0 || self.gestures.iter().flat_map(|g| &g.examples).any(|x| x.id == e.id) {
                return Err(BankError::BadExample(format!("example id {} is taken", e.id)));
            }
        }
        let left = g.examples.iter().filter(|e| !r.remove.contains(&e.id)).count() + r.add.len();
        if left == 0 {
            return Err(BankError::BadExample(format!("{name:?} would have no examples")));
        }
        Ok(())
    }

    /// Applies a revision: removes and restores examples (keeping them oldest first) and
    /// sets the model and reference it carries.
    pub fn apply_revision(&mut self, name: &str, r: Revision) -> Result<(), BankError> {
        self.check_revision(name, &r)?;
        let i = self.find(name).expect("checked");
        let g = &mut self.gestures[i];
        g.examples.retain(|e| !r.remove.contains(&e.id));
        for e in r.add {
            self.next_id = self.next_id.max(e.id + 1);
            g.examples.push(e);
        }
        g.examples.sort_by_key(|e| e.id);
        g.hmm = r.hmm;
        g.reference = r.reference;
        g.refresh_self_score(&self.fit_streams);
        self.model_changed(i);
        Ok(())
    }

    /// Checks that a model is over the bank's alphabet.
    pub(crate) fn check_model(&self, hmm: &DiscreteHmm) -> Result<(), BankError> {
        if hmm.symbols() == self.alphabet.as_slice() {
            Ok(())
        } else {
            Err(BankError::BadExample("model has another alphabet".into()))
        }
    }
}

/// A change to one gesture's examples with the model that goes with it: how undo and
/// removal are journaled and applied.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Revision {
    /// Ids of examples to remove.
    pub remove: Vec<u64>,
    /// Examples to put back (with their ids).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub add: Vec<Example>,
    /// The model afterwards.
    pub hmm: DiscreteHmm,
    /// The drift reference afterwards.
    pub reference: Option<f64>,
}

fn symbols<'a>(examples: &[&'a Example]) -> Vec<&'a Observations> {
    examples.iter().map(|e| &e.symbols).collect()
}

/// Ids to evict from `examples` so that one more fits within `max`.
fn evictions(examples: &[Example], max: usize) -> Vec<u64> {
    let excess = (examples.len() + 1).saturating_sub(max.max(2));
    let autos = examples.iter().filter(|e| e.origin == Origin::Auto);
    let users = examples.iter().skip(1).filter(|e| e.origin.is_user());
    autos.chain(users).take(excess).map(|e| e.id).collect()
}
