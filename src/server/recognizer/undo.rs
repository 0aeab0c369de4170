//! Taking back a recognition or an answer, exactly where nothing has changed the gesture
//! since.

use crate::core::bank::{BankError, Example, Op, Revision};
use crate::core::hmm::{DiscreteHmm, Observations};
use crate::core::recording::Recording;
use crate::protocol::reply::{Removed, Restored, Undone};
use crate::protocol::{ErrorCode, ProtoError};

use super::{bank_err, now_ms, proto_err, Recognizer};

/// A recognition or answer that undo can take back.
pub(super) struct UndoEntry {
    /// Ties it to its example while that waits in the queue of examples to learn.
    pub(super) ticket: u64,
    pub(super) stream: String,
    /// The gesture it was taken for.
    pub(super) gesture: String,
    pub(super) symbols: Observations,
    pub(super) recording: Recording,
    /// What it changed, if it taught the gesture anything.
    pub(super) learned: Option<LearnedChange>,
}

/// What one learn changed, to put it back exactly.
pub(super) struct LearnedChange {
    pub(super) example: u64,
    /// The gesture's model and drift reference before, and the examples the learn removed;
    /// `None` if the learn created the gesture.
    pub(super) before: Option<(DiscreteHmm, Option<f64>, Vec<Example>)>,
    /// The model it produced: if the gesture still has it, nothing changed it since.
    pub(super) after: DiscreteHmm,
}

impl Recognizer {
    pub(super) fn remember(&mut self, entry: UndoEntry) {
        self.undo.push_back(entry);
        while self.undo.len() > self.config.undo_depth {
            self.undo.pop_front();
        }
    }

    /// Takes back the last recognition or answer (on `stream`, or on any): removes the
    /// example it added and puts the gesture back as it was (exactly, if nothing changed it
    /// since; otherwise retrained from the examples left). With `label`, the gesture is
    /// taught to that gesture instead, as a correction.
    pub(super) fn undo(
        &mut self,
        stream: Option<&str>,
        label: Option<String>,
        new: bool,
        action: Option<crate::core::bank::Action>,
    ) -> Result<Undone, ProtoError> {
        let origin = self.check_label(
            label.as_deref(),
            new,
            ["undo with new to create it", "undo without new to add to it"],
        )?;
        if action.is_some() && !new {
            return Err(proto_err(
                ErrorCode::BadValue,
                "action is for a new gesture; bind one to a known gesture",
            ));
        }
        let Some(at) = self.undo.iter().rposition(|e| stream.is_none_or(|s| e.stream == s)) else {
            return Err(proto_err(ErrorCode::NothingToUndo, "no recognition left to undo"));
        };
        let entry = self.undo.remove(at).expect("found");
        let take_back = match &entry.learned {
            Some(change) => match self.undo_op(&entry.gesture, change) {
                Ok(op) => op.map(|(op, how)| (op, how, change.example)),
                Err(e) => {
                    self.undo.insert(at, entry);
                    return Err(bank_err(e));
                }
            },
            None => None,
        };
        let cancelled = self.pending.iter().any(|p| p.ticket == entry.ticket);
        let restored = match (&take_back, cancelled) {
            (Some((_, how, _)), _) => *how,
            (None, true) => Restored::Cancelled,
            (None, false) => Restored::Nothing,
        };
        let removed = take_back.as_ref().map(|(_, _, example)| *example);
        let deleted = restored == Restored::Deleted;
        let mut undone = Undone {
            gesture: entry.gesture.clone(),
            stream: entry.stream.clone(),
            removed,
            restored,
            moved_to: None,
        };
        // Taken back, and then (with a label) taught elsewhere: one journal record, so that a
        // crash between the two cannot keep the removal alone.
        let done = match &label {
            None => take_back.map_or(Ok(None), |(op, _, _)| self.change(op).map(|()| None)),
            Some(label) => {
                let before = match take_back {
                    None => None,
                    Some((op, _, _)) => {
                        let mut after = self.bank.clone();
                        let applied = op.check(&after).and_then(|()| op.clone().apply(&mut after));
                        if let Err(e) = applied {
                            self.undo.insert(at, entry);
                            return Err(bank_err(e));
                        }
                        Some((op, after))
                    }
                };
                let example = Example::new(
                    entry.symbols.clone(),
                    self.keeps_recordings().then(|| entry.recording.clone()),
                    origin,
                    now_ms(),
                );
                let mut along = Self::binding(label, action);
                along.before = before;
                let (gesture, moved) = (entry.gesture.clone(), label.clone());
                self.learn_along(label, example, &entry.stream, along, |me| {
                    me.bank_push("undone", &gesture, Some(moved));
                })
                .map(|(learned, _)| Some(learned))
            }
        };
        let moved_to = match done {
            Ok(moved_to) => moved_to,
            Err(e) => {
                self.undo.insert(at, entry);
                return Err(e);
            }
        };
        if cancelled {
            // Not learned yet: it never will be.
            self.pending.retain(|p| p.ticket != entry.ticket);
        }
        if deleted {
            self.dirty.retain(|g| g != &entry.gesture);
            self.undo.retain(|e| e.gesture != entry.gesture);
        }
        self.stats.undone += 1;
        if moved_to.is_none() {
            self.bank_push("undone", &entry.gesture, None);
        }
        undone.moved_to = moved_to;
        Ok(undone)
    }

    /// The change that takes back `change` on `gesture`, and how. `None` if the example is
    /// gone already.
    fn undo_op(&self, gesture: &str, change: &LearnedChange) -> Result<Option<(Op, Restored)>, BankError> {
        let Some(g) = self.bank.get(gesture) else {
            return Ok(None);
        };
        if !g.examples.iter().any(|e| e.id == change.example) {
            return Ok(None);
        }
        let gesture = gesture.to_string();
        if g.examples.len() == 1 {
            return Ok(Some((Op::Delete { gesture }, Restored::Deleted)));
        }
        match &change.before {
            Some((hmm, reference, removed)) if g.hmm == change.after => {
                let revision = Revision {
                    remove: vec![change.example],
                    add: removed.clone(),
                    hmm: hmm.clone(),
                    reference: *reference,
                };
                Ok(Some((
                    Op::Revise {
                        gesture,
                        revision: Box::new(revision),
                    },
                    Restored::Exact,
                )))
            }
            _ => {
                let revision = self.bank.prepare_removal(&gesture, change.example)?;
                Ok(Some((
                    Op::Revise {
                        gesture,
                        revision: Box::new(revision),
                    },
                    Restored::Retrained,
                )))
            }
        }
    }

    pub(super) fn remove_example(&mut self, gesture: &str, id: u64) -> Result<Removed, ProtoError> {
        let revision = self.bank.prepare_removal(gesture, id).map_err(bank_err)?;
        self.change(Op::Revise {
            gesture: gesture.to_string(),
            revision: Box::new(revision),
        })?;
        let examples = self.bank.get(gesture).map_or(0, |g| g.examples.len());
        self.bank_push("example_removed", gesture, None);
        Ok(Removed {
            gesture: gesture.to_string(),
            removed: id,
            examples,
        })
    }
}
