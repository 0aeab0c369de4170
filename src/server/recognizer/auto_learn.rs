//! Learning from certain recognitions: the queue of examples waiting to be learned and the
//! jobs that train them on the trainer thread.

use crate::core::bank::{Example, Origin};
use crate::core::hmm::Observations;
use crate::core::recording::Recording;
use crate::server::trainer::{Done, Job, Trainer};

use super::{bank_err, now_ms, LearnResult, Recognizer, UndoEntry};

/// An example from a certain recognition, waiting to be learned by the trainer thread (or,
/// without one, when the recognizer has nothing else to do): classification never waits
/// for training.
pub(super) struct PendingAuto {
    pub(super) ticket: u64,
    pub(super) gesture: String,
    pub(super) stream: String,
    pub(super) example: Example,
}

/// At most this many recognitions wait to be learned; past it the oldest is skipped (and
/// counted): under sustained overload the bank keeps classifying and learns what it can.
const MAX_PENDING_AUTO: usize = 256;

/// What a training job carries back: the example's undo ticket and stream, and the bank's
/// version it was trained against.
pub(super) struct JobTag {
    pub(super) ticket: u64,
    pub(super) stream: String,
    pub(super) version: u64,
}

impl Recognizer {
    /// Paper section 3, step 3: a certain recognition becomes an example of the gesture,
    /// unless the server, the bank or the gesture is set not to learn from recognitions.
    /// Either way it is remembered for undo.
    pub(super) fn learn_recognised(&mut self, index: usize, stream: &str, recording: Recording, symbols: Observations) {
        let name = self.bank.gestures()[index].name.clone();
        let ticket = self.next_ticket;
        self.next_ticket += 1;
        if self.config.auto_learn && self.bank.learns_from_recognition(index) {
            let example = Example::new(
                symbols.clone(),
                self.keeps_recordings().then(|| recording.clone()),
                Origin::Auto,
                now_ms(),
            );
            if self.pending.len() >= MAX_PENDING_AUTO {
                self.pending.pop_front();
                self.stats.auto_skipped += 1;
            }
            self.pending.push_back(PendingAuto {
                ticket,
                gesture: name.clone(),
                stream: stream.to_string(),
                example,
            });
        }
        self.remember(UndoEntry {
            ticket,
            stream: stream.to_string(),
            gesture: name,
            symbols,
            recording,
            learned: None,
        });
    }

    /// Learns every recognition waiting to be learned, the one the trainer is working on
    /// first (the run loop hands them to the trainer; callers driving [`Self::handle`]
    /// themselves call this).
    pub fn learn_pending(&mut self) {
        if let Some(done) = self.trainer.as_mut().and_then(Trainer::wait) {
            self.finish_job(done);
        }
        while self.learn_one_pending() {}
    }

    /// Whether gesture `name` takes examples from its recognitions.
    pub(super) fn learns_from_recognition(&self, name: &str) -> bool {
        self.config.auto_learn
            && self
                .bank
                .find(name)
                .is_some_and(|i| self.bank.learns_from_recognition(i))
    }

    /// The oldest waiting recognition whose gesture still learns from recognitions.
    fn next_pending(&mut self) -> Option<PendingAuto> {
        while let Some(p) = self.pending.pop_front() {
            if self.learns_from_recognition(&p.gesture) {
                return Some(p);
            }
        }
        None
    }

    /// Learns the oldest waiting recognition here; whether there was one.
    pub(super) fn learn_one_pending(&mut self) -> bool {
        let Some(p) = self.next_pending() else {
            return false;
        };
        let result = self.learn(&p.gesture, p.example, &p.stream);
        self.learned_recognition(&p.gesture, p.ticket, result);
        true
    }

    /// Hands the oldest waiting recognition to the trainer, if it is idle.
    pub(super) fn start_job(&mut self) {
        if !self.trainer.as_ref().is_some_and(Trainer::idle) {
            return;
        }
        let Some(p) = self.next_pending() else { return };
        let job = Job {
            bank: self.bank.detached(&p.gesture),
            gesture: p.gesture,
            example: p.example,
            tag: JobTag {
                ticket: p.ticket,
                stream: p.stream,
                version: self.version,
            },
        };
        if let Err(job) = self.trainer.as_mut().expect("checked").submit(job) {
            tracing::error!("the training thread is gone; learning from recognitions here");
            self.trainer = None;
            self.requeue(job.tag, job.gesture, job.example);
        }
    }

    /// Puts a recognition handed to the trainer back at the head of the queue.
    fn requeue(&mut self, tag: JobTag, gesture: String, example: Example) {
        self.pending.push_front(PendingAuto {
            ticket: tag.ticket,
            gesture,
            stream: tag.stream,
            example,
        });
    }

    /// Journals and applies what the trainer made, if the bank is still the one it trained
    /// from; otherwise the example waits to be trained again.
    pub(super) fn finish_job(&mut self, done: Done<JobTag>) {
        if done.tag.version != self.version {
            self.requeue(done.tag, done.gesture, done.example);
            return;
        }
        let JobTag { ticket, stream, .. } = done.tag;
        let result = done.update.map_err(bank_err).and_then(|update| {
            self.commit_learn(&done.gesture, update, done.record, Origin::Auto, &stream, done.train_ms)
        });
        self.learned_recognition(&done.gesture, ticket, result);
    }

    /// Records what learning recognition `ticket` changed, for undo.
    fn learned_recognition(&mut self, gesture: &str, ticket: u64, result: LearnResult) {
        match result {
            Ok((_, change)) => {
                if let Some(e) = self.undo.iter_mut().find(|e| e.ticket == ticket) {
                    e.learned = change;
                }
            }
            Err(e) => tracing::warn!(%gesture, cause = %e.message, "could not learn from a recognition"),
        }
    }
}
