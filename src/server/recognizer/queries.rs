//! Confirmation queries: opening them, their expiry, and the answers that teach the bank.

use std::time::Instant;

use crate::core::bank::{Example, Origin};
use crate::core::hmm::Observations;
use crate::core::recording::Recording;
use crate::protocol::reply::Taught;
use crate::protocol::{ErrorCode, ProtoError};

use super::{bank_err, now_ms, proto_err, Recognizer, UndoEntry};

pub(super) struct PendingQuery {
    pub(super) stream: String,
    pub(super) best: Option<String>,
    pub(super) recording: Recording,
    pub(super) symbols: Observations,
    pub(super) opened: Instant,
}

/// How a query ended, remembered for a while to tell late answers why they failed.
#[derive(Clone, Copy)]
pub(super) enum Closed {
    Answered,
    Expired,
}

const CLOSED_MEMORY: usize = 1024;

impl Recognizer {
    pub(super) fn open_query(
        &mut self,
        stream: &str,
        best: Option<String>,
        recording: Recording,
        symbols: Observations,
    ) -> String {
        while self.queries.len() >= self.config.max_queries {
            let oldest = self
                .queries
                .iter()
                .min_by_key(|(_, q)| q.opened)
                .map(|(k, _)| k.clone())
                .expect("non-empty");
            self.close_query(&oldest, Closed::Expired);
        }
        let qid = format!("q{}", self.next_qid);
        self.next_qid += 1;
        self.queries.insert(
            qid.clone(),
            PendingQuery {
                stream: stream.to_string(),
                best,
                recording,
                symbols,
                opened: Instant::now(),
            },
        );
        qid
    }

    fn close_query(&mut self, qid: &str, how: Closed) -> Option<PendingQuery> {
        let q = self.queries.remove(qid)?;
        if matches!(how, Closed::Expired) {
            self.stats.expired += 1;
        }
        self.closed.insert(qid.to_string(), how);
        self.closed_order.push_back(qid.to_string());
        while self.closed_order.len() > CLOSED_MEMORY {
            if let Some(old) = self.closed_order.pop_front() {
                self.closed.remove(&old);
            }
        }
        Some(q)
    }

    /// Closes the queries open longer than the time to live.
    pub(super) fn expire_queries(&mut self) {
        let ttl = self.config.query_ttl;
        let expired: Vec<String> = self
            .queries
            .iter()
            .filter(|(_, q)| q.opened.elapsed() >= ttl)
            .map(|(k, _)| k.clone())
            .collect();
        for qid in expired {
            self.close_query(&qid, Closed::Expired);
        }
    }

    /// Confirm (`label` None), correct, or name a new gesture.
    pub(super) fn answer(
        &mut self,
        qid: &str,
        label: Option<String>,
        new: bool,
        action: Option<crate::core::bank::Action>,
    ) -> Result<Taught, ProtoError> {
        let Some(q) = self.queries.get(qid) else {
            return Err(match self.closed.get(qid) {
                Some(Closed::Answered) => proto_err(ErrorCode::AlreadyAnswered, format!("{qid} was answered already")),
                Some(Closed::Expired) => proto_err(ErrorCode::QueryExpired, format!("{qid} expired unanswered")),
                None => proto_err(ErrorCode::NotFound, format!("no query {qid}")),
            });
        };
        let (label, origin) = match (label, new) {
            (None, _) => match &q.best {
                Some(b) => (b.clone(), Origin::Confirmed),
                None => {
                    return Err(proto_err(
                        ErrorCode::NotFound,
                        "there is no guess to confirm (none was made, or it was deleted since); answer with \
                         correct or new and a label",
                    ))
                }
            },
            (Some(l), new) => {
                let origin = self.check_label(
                    Some(&l),
                    new,
                    ["answer with new to create it", "answer with correct to add to it"],
                )?;
                (l, origin)
            }
        };
        let example = Example::new(
            q.symbols.clone(),
            self.keeps_recordings().then(|| q.recording.clone()),
            origin,
            now_ms(),
        );
        let stream = q.stream.clone();
        let along = Self::binding(&label, action);
        let (mut taught, learned) = self.learn_along(&label, example, &stream, along, |_| {})?;
        let q = self.close_query(qid, Closed::Answered).expect("open query");
        self.stats.answered += 1;
        let ticket = self.next_ticket;
        self.next_ticket += 1;
        self.remember(UndoEntry {
            ticket,
            stream: q.stream.clone(),
            gesture: label.clone(),
            symbols: q.symbols,
            recording: q.recording,
            learned,
        });
        taught.stream = Some(q.stream);
        Ok(taught)
    }

    /// Checks the label a user gives an example: a known gesture's (`new` false: a
    /// correction) or a valid name not yet taken (`new`: the example names a gesture).
    /// Returns the origin the example gets; `hints` (how to create the gesture, how to add
    /// to it) go into the error messages.
    pub(super) fn check_label(&self, label: Option<&str>, new: bool, hints: [&str; 2]) -> Result<Origin, ProtoError> {
        let [create, add] = hints;
        let Some(l) = label else {
            return match new {
                true => Err(proto_err(ErrorCode::BadValue, "new needs a label")),
                false => Ok(Origin::Corrected),
            };
        };
        if !new {
            if self.bank.find(l).is_none() {
                return Err(proto_err(
                    ErrorCode::NotFound,
                    format!("no gesture named {l:?}; {create}"),
                ));
            }
            return Ok(Origin::Corrected);
        }
        if self.bank.find(l).is_some() {
            return Err(proto_err(ErrorCode::Exists, format!("{l:?} exists already; {add}")));
        }
        crate::core::bank::check_name(l).map_err(bank_err)?;
        Ok(Origin::Named)
    }
}
