//! Changes to the bank: journalled first, then applied, then told to the clients.

use std::time::Instant;

use crate::core::bank::{Action, Bank, Example, Op, Origin, Update};
use crate::protocol::reply::{DriftReport, Taught};
use crate::protocol::{ErrorCode, Message, ProtoError};
use crate::server::store::{Change, Durability};

use super::{bank_err, now_ms, proto_err, store_err, LearnedChange, Recognizer};

/// What learning one example gives: the reply, and what undo needs to put it back.
pub(super) type LearnResult = Result<(Taught, Option<LearnedChange>), ProtoError>;

/// Changes journalled in one record with a learn, so that a crash keeps all or none.
#[derive(Default)]
pub(super) struct Along {
    /// Changes before the learn, and the bank they leave (which the learn was prepared on).
    pub(super) before: Option<(Op, Bank)>,
    /// A change after it (binding a new gesture's action).
    pub(super) after: Option<Op>,
}

impl Recognizer {
    /// Trains, makes the change durable, applies it, and pushes `learned` (or `drift`, when
    /// the drift safeguard dropped the example; nothing, when the admission gate refused it).
    pub(super) fn learn(&mut self, label: &str, example: Example, stream: &str) -> LearnResult {
        self.learn_along(label, example, stream, Along::default(), |_| {})
    }

    /// [`Self::learn`] with other changes in the same journal record (see [`Along`]).
    pub(super) fn learn_along(
        &mut self,
        label: &str,
        example: Example,
        stream: &str,
        along: Along,
        announce: impl FnOnce(&mut Self),
    ) -> LearnResult {
        let t0 = Instant::now();
        let origin = example.origin;
        let base = along.before.as_ref().map_or(&self.bank, |(_, bank)| bank);
        if base.find(label).is_none() && base.len() >= self.config.max_gestures {
            return Err(proto_err(
                ErrorCode::BankFull,
                format!(
                    "the bank has {} gestures, the most it may (--max-gestures); delete one to make room",
                    base.len()
                ),
            ));
        }
        let update = base.prepare_learn(label, example).map_err(bank_err)?;
        let train_ms = t0.elapsed().as_secs_f64() * 1e3;
        self.commit_learn_along(label, update, None, origin, stream, train_ms, along, announce)
    }

    /// The change that binds a gesture's action, to go along with the learn that creates it.
    pub(super) fn binding(gesture: &str, action: Option<Action>) -> Along {
        Along {
            before: None,
            after: action.map(|action| Op::SetAction {
                gesture: gesture.to_string(),
                action: Some(action),
            }),
        }
    }

    /// Journals and applies a prepared learn, and tells the clients.
    pub(super) fn commit_learn(
        &mut self,
        label: &str,
        update: Update,
        record: Option<Change>,
        origin: Origin,
        stream: &str,
        train_ms: f64,
    ) -> LearnResult {
        self.commit_learn_along(
            label,
            update,
            record,
            origin,
            stream,
            train_ms,
            Along::default(),
            |_| {},
        )
    }

    /// [`Self::commit_learn`] with other changes in the same journal record; `announce`
    /// pushes what the changes before the learn did, once they are durable and before the
    /// learn's own push.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn commit_learn_along(
        &mut self,
        label: &str,
        update: Update,
        record: Option<Change>,
        origin: Origin,
        stream: &str,
        train_ms: f64,
        along: Along,
        announce: impl FnOnce(&mut Self),
    ) -> LearnResult {
        self.stats.train_ms_total += train_ms;
        if let Some(r) = update.refused {
            // Nothing changes, so nothing is journaled or pushed; only an auto-added
            // example is ever refused, and nobody waits on it.
            self.stats.auto_refused += 1;
            tracing::info!(gesture = %label, fit = r.fit, floor = r.floor, "admission gate: recognition not learned");
            let taught = Taught {
                gesture: label.to_string(),
                examples: self.bank.get(label).map_or(0, |g| g.examples.len()),
                created: false,
                train_ms,
                example: None,
                refused: Some(r),
                drift: None,
                stream: None,
            };
            return Ok((taught, None));
        }
        let base = along.before.as_ref().map_or(&self.bank, |(_, bank)| bank);
        let before = base.get(label).map(|g| {
            let removed = g
                .examples
                .iter()
                .filter(|e| update.trained.removed.contains(&e.id))
                .cloned()
                .collect();
            (g.hmm.clone(), g.reference, removed)
        });
        let example_id = update.trained.example.as_ref().map(|e| e.id);
        let drift = update.trained.drift.clone();
        let evicted = if drift.is_some() {
            0
        } else {
            update.trained.removed.len()
        };
        let after = update.trained.hmm.clone();
        let op = Op::Learn {
            gesture: label.to_string(),
            trained: Box::new(update.trained),
        };
        let batch = along.before.is_some() || along.after.is_some();
        let bound = along.after.is_some();
        let op = match batch {
            false => op,
            true => Op::Batch {
                changes: along
                    .before
                    .map(|(op, _)| op)
                    .into_iter()
                    .chain([op])
                    .chain(along.after)
                    .collect(),
            },
        };
        let record = record.filter(|_| !batch).unwrap_or_else(|| Change::new(&op));
        // An example learned from a recognition is acknowledged to nobody: it need not
        // wait for the disk.
        let durability = if origin == Origin::Auto {
            Durability::Soon
        } else {
            Durability::Now
        };
        self.change_recorded(op, &record, durability)?;
        announce(self);
        self.stats.evicted += evicted as u64;
        if !self.dirty.iter().any(|g| g == label) {
            self.dirty.push(label.to_string());
        }
        let examples = self.bank.get(label).map_or(0, |g| g.examples.len());
        let seq = self.next_seq();
        if let Some(d) = drift {
            self.stats.drift_resets += 1;
            let report = DriftReport {
                gesture: label.to_string(),
                drift: d.clone(),
                at_ms: now_ms(),
            };
            tracing::warn!(gesture = %label, reference = d.reference, fit = d.fit, dropped = d.dropped, "drift: retrained from user-given examples only");
            self.stats.last_drift = Some(report.clone());
            self.push(Message::Drift {
                seq,
                gesture: label.to_string(),
                reference: d.reference,
                fit: d.fit,
                dropped: d.dropped,
            });
            let taught = Taught {
                gesture: label.to_string(),
                examples,
                created: update.created,
                train_ms,
                example: None,
                refused: None,
                drift: Some(report),
                stream: None,
            };
            return Ok((taught, None));
        }
        let example = example_id.expect("kept unless drift");
        self.stats.learned += 1;
        if origin == Origin::Auto {
            self.stats.auto_learned += 1;
        }
        self.push(Message::Learned {
            seq,
            gesture: label.to_string(),
            examples,
            created: update.created,
            train_ms,
            origin,
            example,
            stream: Some(stream.to_string()),
        });
        if bound {
            self.bank_push("bound", label, None);
        }
        let taught = Taught {
            gesture: label.to_string(),
            examples,
            created: update.created,
            train_ms,
            example: Some(example),
            refused: None,
            drift: None,
            stream: None,
        };
        Ok((taught, Some(LearnedChange { example, before, after })))
    }

    /// Checks a change, journals it, then applies it: nothing is acknowledged that is not
    /// on disk, and nothing is journaled that would not apply.
    pub(super) fn change(&mut self, op: Op) -> Result<(), ProtoError> {
        let record = Change::new(&op);
        self.change_recorded(op, &record, Durability::Now)
    }

    /// [`Self::change`] with the op's journal record already made (by the trainer).
    fn change_recorded(&mut self, op: Op, record: &Change, durability: Durability) -> Result<(), ProtoError> {
        op.check(&self.bank).map_err(bank_err)?;
        if let Err(e) = self.store.append_change(record, durability) {
            self.stats.storage_errors += 1;
            tracing::error!(cause = %e, "could not make a change durable");
            return Err(store_err(e));
        }
        self.version += 1;
        if let Err(e) = op.apply(&mut self.bank) {
            // check() accepted it, so this is a bug; the journal and the bank now disagree
            // until restart, when the journal wins.
            tracing::error!(cause = %e, "a checked change did not apply");
            return Err(proto_err(ErrorCode::Internal, e.to_string()));
        }
        if self.store.wants_snapshot() {
            if let Err(e) = self.store.snapshot_in_background(self.bank.clone()) {
                tracing::error!(cause = %e, "could not start a snapshot; the journal still holds every change");
            }
        }
        Ok(())
    }

    pub(super) fn retrain(&mut self, index: usize) -> Result<bool, ProtoError> {
        self.stats.retrain_attempts += 1;
        let name = self.bank.gestures()[index].name.clone();
        let t0 = Instant::now();
        let candidate = self.bank.batch_candidate(index, &mut self.rng).map_err(bank_err)?;
        self.stats.train_ms_total += t0.elapsed().as_secs_f64() * 1e3;
        let Some(hmm) = candidate else { return Ok(false) };
        self.change(Op::ReplaceModel {
            gesture: name.clone(),
            hmm: Box::new(hmm),
        })?;
        self.stats.retrained += 1;
        self.bank_push("retrained", &name, None);
        Ok(true)
    }

    pub(super) fn rename_dirty(&mut self, from: &str, to: &str) {
        for g in &mut self.dirty {
            if g == from {
                *g = to.to_string();
            }
        }
    }

    pub(super) fn bank_push(&mut self, event: &str, gesture: &str, to: Option<String>) {
        let seq = self.next_seq();
        self.push(Message::Bank {
            seq,
            event: event.into(),
            gesture: gesture.into(),
            to,
        });
    }
}
