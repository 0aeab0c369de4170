//! The changes a bank goes through, as values: each is checked against the bank before it
//! is made (so that only a change that will apply is journaled), then applied. The store
//! journals them as they are; replaying the journal applies them again.

use serde::{Deserialize, Serialize};

use crate::core::hmm::DiscreteHmm;

use super::{check_name, Action, Bank, BankError, Revision, Segmentation, Trained};

/// One durable change to the bank.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Op {
    /// An example was added (or, by the drift safeguard, refused), with the model trained
    /// for it and the examples it removed.
    Learn {
        /// The gesture.
        gesture: String,
        /// The change.
        #[serde(flatten)]
        trained: Box<Trained>,
    },
    /// Examples were removed or restored, with the model that goes with them (undo, or a
    /// client removing an example).
    Revise {
        /// The gesture.
        gesture: String,
        /// The change.
        #[serde(flatten)]
        revision: Box<Revision>,
    },
    /// Learning from certain recognitions was switched, for the bank or one gesture.
    SetAutoLearn {
        /// The gesture; `None` for the bank's switch.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        gesture: Option<String>,
        /// On or off.
        on: bool,
    },
    /// How one stream, or every stream without a choice of its own, is cut into gestures
    /// was chosen (or, with no mode, the choice cleared).
    SetSegmentation {
        /// The stream; `None` for the server's choice.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        stream: Option<String>,
        /// The mode; `None` clears the choice.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        mode: Option<Segmentation>,
    },
    /// A gesture was renamed.
    Rename {
        /// Old name.
        from: String,
        /// New name.
        to: String,
    },
    /// A gesture was deleted.
    Delete {
        /// The gesture.
        gesture: String,
    },
    /// An action was bound or unbound.
    SetAction {
        /// The gesture.
        gesture: String,
        /// The action, or none.
        action: Option<Action>,
    },
    /// A model was replaced by a better one from batch training.
    ReplaceModel {
        /// The gesture.
        gesture: String,
        /// The model.
        hmm: Box<DiscreteHmm>,
    },
    /// Changes made as one, in order: all of them are in the bank after a crash, or none
    /// (an undo and the teaching of its take to another gesture, say).
    Batch {
        /// The changes.
        changes: Vec<Op>,
    },
}

impl Op {
    /// Checks, without changing the bank, that the change would apply: it is journaled only
    /// if it will.
    pub fn check(&self, bank: &Bank) -> Result<(), BankError> {
        let exists = |name: &str| {
            bank.find(name)
                .map(|_| ())
                .ok_or_else(|| BankError::NotFound(name.into()))
        };
        match self {
            Op::Learn { gesture, trained } => bank.check_trained(gesture, trained),
            Op::Revise { gesture, revision } => bank.check_revision(gesture, revision),
            Op::SetAutoLearn { gesture: None, .. } => Ok(()),
            Op::SetAutoLearn {
                gesture: Some(gesture), ..
            } => exists(gesture),
            Op::SetSegmentation { stream, mode } => bank.segmentation().check(stream.as_deref(), *mode),
            Op::Rename { from, to } => {
                exists(from)?;
                check_name(to)?;
                if from != to && bank.find(to).is_some() {
                    return Err(BankError::Exists(to.clone()));
                }
                Ok(())
            }
            Op::Delete { gesture } | Op::SetAction { gesture, .. } => exists(gesture),
            Op::ReplaceModel { gesture, hmm } => {
                exists(gesture)?;
                bank.check_model(hmm)
            }
            Op::Batch { changes } => {
                // Each change is checked against the bank the ones before it leave.
                let mut after = bank.clone();
                for op in changes {
                    op.check(&after)?;
                    op.clone().apply(&mut after)?;
                }
                Ok(())
            }
        }
    }

    /// Applies the change to a bank.
    pub fn apply(self, bank: &mut Bank) -> Result<(), BankError> {
        match self {
            Op::Learn { gesture, trained } => bank.apply_trained(&gesture, *trained).map(|_| ()),
            Op::Revise { gesture, revision } => bank.apply_revision(&gesture, *revision),
            Op::SetAutoLearn { gesture, on } => bank.set_auto_learn(gesture.as_deref(), on),
            Op::SetSegmentation { stream, mode } => bank.set_segmentation(stream.as_deref(), mode),
            Op::Rename { from, to } => bank.rename(&from, &to),
            Op::Delete { gesture } => bank.delete(&gesture).map(|_| ()),
            Op::SetAction { gesture, action } => bank.set_action(&gesture, action),
            Op::ReplaceModel { gesture, hmm } => bank.replace_model(&gesture, *hmm),
            Op::Batch { changes } => changes.into_iter().try_for_each(|op| op.apply(bank)),
        }
    }
}
