//! Requests that edit a gesture as a whole: rename, delete, bind and unbind its action, its
//! switch for learning from recognitions, batch retraining. Each is journaled (through
//! [`Recognizer::change`]) before the recognizer's own bookkeeping follows it.

use crate::core::bank::{Action, Op};
use crate::protocol::reply::{AutoLearnSet, Named, Retrained};
use crate::protocol::{ErrorCode, ProtoError};

use super::{bank_err, proto_err, Recognizer};

impl Recognizer {
    pub(super) fn rename(&mut self, from: String, to: String) -> Result<Named, ProtoError> {
        let op = Op::Rename {
            from: from.clone(),
            to: to.clone(),
        };
        if from == to {
            // Nothing changes: no journal record and no `bank` push, just the answer a real
            // rename would get (and its errors, for a gesture that is not there).
            return op.check(&self.bank).map_err(bank_err).map(|()| Named { gesture: to });
        }
        self.change(op)?;
        self.rename_dirty(&from, &to);
        for e in self.undo.iter_mut().filter(|e| e.gesture == from) {
            e.gesture = to.clone();
        }
        for p in self.pending.iter_mut().filter(|p| p.gesture == from) {
            p.gesture = to.clone();
        }
        // An open query's guess is the gesture, not its old name: confirming it must add to
        // the renamed gesture, not create one under the old name.
        for q in self.queries.values_mut().filter(|q| q.best.as_ref() == Some(&from)) {
            q.best = Some(to.clone());
        }
        self.bank_push("renamed", &from, Some(to.clone()));
        Ok(Named { gesture: to })
    }

    pub(super) fn delete(&mut self, gesture: String) -> Result<Named, ProtoError> {
        self.change(Op::Delete {
            gesture: gesture.clone(),
        })?;
        self.dirty.retain(|g| g != &gesture);
        self.undo.retain(|e| e.gesture != gesture);
        self.pending.retain(|p| p.gesture != gesture);
        // A deleted guess is no guess: confirming it would bring the gesture back with one
        // example.
        for q in self.queries.values_mut().filter(|q| q.best.as_ref() == Some(&gesture)) {
            q.best = None;
        }
        self.bank_push("deleted", &gesture, None);
        Ok(Named { gesture })
    }

    /// Binds an action to a gesture, or with `None` unbinds it.
    pub(super) fn bind(&mut self, gesture: String, action: Option<Action>) -> Result<Named, ProtoError> {
        let event = if action.is_some() { "bound" } else { "unbound" };
        self.change(Op::SetAction {
            gesture: gesture.clone(),
            action,
        })?;
        self.bank_push(event, &gesture, None);
        Ok(Named { gesture })
    }

    /// Sets the switch for learning from recognitions of a gesture, or with `None` of the
    /// bank; says whether such learning is in force for it now.
    pub(super) fn set_auto_learn(&mut self, gesture: Option<String>, on: bool) -> Result<AutoLearnSet, ProtoError> {
        self.change(Op::SetAutoLearn {
            gesture: gesture.clone(),
            on,
        })?;
        let effective = match &gesture {
            Some(g) => self.bank.find(g).is_some_and(|i| self.bank.learns_from_recognition(i)),
            None => self.bank.auto_learn(),
        } && self.config.auto_learn;
        Ok(AutoLearnSet { gesture, on, effective })
    }

    pub(super) fn retrain_named(&mut self, gesture: String) -> Result<Retrained, ProtoError> {
        let i = self
            .bank
            .find(&gesture)
            .ok_or_else(|| proto_err(ErrorCode::NotFound, format!("no gesture named {gesture:?}")))?;
        let improved = self.retrain(i)?;
        Ok(Retrained { gesture, improved })
    }
}
