//! What the server sends: replies and pushes, each encoded as one line.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::core::bank::{Action, Decision, Origin};

use super::reply::Reply;
use super::{ErrorCode, ProtoError, Topic};

/// One gesture's score, as sent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CandidateMsg {
    /// Gesture name.
    pub gesture: String,
    /// ln P(O | λ), each stream counted as often as its rank weight (see
    /// [`crate::core::bank::RankWeights`]).
    pub log_likelihood: f64,
    /// What candidates are ranked by: the log-likelihood less the breadth penalty (equal to
    /// it for gestures no broader than the bank's mean). Absent from older servers' lines.
    #[serde(default)]
    pub score: f64,
}

/// A gesture in a listing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GestureSummary {
    /// Name.
    pub name: String,
    /// Examples it was trained on.
    pub examples: usize,
    /// States of its HMM.
    pub states: usize,
    /// Its action.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action: Option<Action>,
}

/// Why the server asks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QueryReason {
    /// The best gestures are too close.
    Ambiguous,
    /// No known gesture fits.
    Unknown,
}

/// Where a gesture lies in its stream, in the stream's t_ms.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Span {
    /// Its first reading's time.
    pub start_ms: f64,
    /// Its last reading's time.
    pub end_ms: f64,
}

/// Everything the server sends. Replies carry "re" (the request's id); pushes carry "seq".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Message {
    /// Sent first on every connection.
    Hello {
        /// "gestured".
        server: String,
        /// The build's version.
        version: String,
        /// Protocol version.
        proto: u32,
        /// Longest line accepted, bytes.
        max_line: usize,
        /// Channels per reading the codebook expects.
        channels: usize,
        /// Whether a hello with a token must come first.
        auth_required: bool,
        /// Gestures in the bank.
        gestures: usize,
        /// Seconds after which an unanswered query expires.
        query_ttl_s: f64,
    },
    /// A request succeeded.
    Ok {
        /// The request's id.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        re: Option<Value>,
        /// Details, by request.
        #[serde(flatten)]
        detail: serde_json::Map<String, Value>,
    },
    /// A request failed.
    Error {
        /// Stable code.
        code: ErrorCode,
        /// For people.
        message: String,
        /// The request's id.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        re: Option<Value>,
        /// Whether the server closes the connection.
        #[serde(default)]
        fatal: bool,
    },
    /// A gesture was classified.
    Classified {
        /// Push sequence number.
        seq: u64,
        /// Stream it came from.
        stream: String,
        /// Best gesture, if the bank has any.
        gesture: Option<String>,
        /// Confidence V of the best gesture (null with fewer than two gestures).
        v: Option<f64>,
        /// What the server did.
        decision: Decision,
        /// Symbols in the gesture.
        symbols: usize,
        /// Best first, at most five.
        candidates: Vec<CandidateMsg>,
        /// Query id when the server asks about it.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        qid: Option<String>,
        /// Where the gesture lies in the stream: t_ms of its first and last reading.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        span: Option<Span>,
    },
    /// The server asks what a gesture was.
    Query {
        /// Push sequence number.
        seq: u64,
        /// Query id, for the answer.
        qid: String,
        /// Stream it came from.
        stream: String,
        /// Why it asks.
        reason: QueryReason,
        /// Its best guess.
        best: Option<String>,
        /// Best first, at most five.
        candidates: Vec<CandidateMsg>,
        /// Seconds until it expires.
        expires_s: f64,
        /// Where the gesture asked about lies in the stream (answering teaches from exactly
        /// these readings).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        span: Option<Span>,
    },
    /// A gesture was (re)trained.
    Learned {
        /// Push sequence number.
        seq: u64,
        /// The gesture.
        gesture: String,
        /// Examples it has now.
        examples: usize,
        /// Whether it is new.
        created: bool,
        /// Training time, ms.
        train_ms: f64,
        /// Where the example came from: confirmed, corrected, named, or auto (a certain
        /// recognition).
        origin: Origin,
        /// The example's id (for remove_example).
        example: u64,
        /// Stream the gesture came from.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        stream: Option<String>,
    },
    /// The drift safeguard fired: auto-added examples made the model explain the gesture's
    /// user-given examples worse, so they were dropped and the model retrained without them.
    Drift {
        /// Push sequence number.
        seq: u64,
        /// The gesture.
        gesture: String,
        /// The user-given examples' mean ln-likelihood per symbol before.
        reference: f64,
        /// What it would have fallen to.
        fit: f64,
        /// Auto-added examples dropped.
        dropped: usize,
    },
    /// A recognised gesture's action.
    Action {
        /// Push sequence number.
        seq: u64,
        /// The gesture.
        gesture: String,
        /// The action.
        action: Action,
        /// Stream it came from.
        stream: String,
    },
    /// An action's command did not reach its target (topic `action`).
    ActionFailed {
        /// Push sequence number.
        seq: u64,
        /// The gesture recognised.
        gesture: String,
        /// The command that was not delivered.
        command: String,
        /// Where it was to go (host:port); `None` when it had nowhere to go.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        target: Option<String>,
        /// Stream it came from.
        stream: String,
        /// Why, for a person.
        reason: String,
    },
    /// A stream's latest readings, thinned (topic `signal`).
    Signal {
        /// Push sequence number.
        seq: u64,
        /// The stream.
        stream: String,
        /// The readings' times, the stream's t_ms, oldest first.
        t_ms: Vec<f64>,
        /// One list of values per reading, rounded to hundredths.
        values: Vec<Vec<f64>>,
    },
    /// The bank changed otherwise.
    Bank {
        /// Push sequence number.
        seq: u64,
        /// What happened: renamed, deleted, bound, unbound, retrained.
        event: String,
        /// The gesture.
        gesture: String,
        /// Its new name, for renames.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        to: Option<String>,
    },
}

impl Message {
    /// The topic of a push; `None` for replies.
    pub fn topic(&self) -> Option<Topic> {
        match self {
            Message::Classified { .. } => Some(Topic::Classified),
            Message::Query { .. } => Some(Topic::Query),
            Message::Learned { .. } | Message::Drift { .. } => Some(Topic::Learned),
            Message::Action { .. } | Message::ActionFailed { .. } => Some(Topic::Action),
            Message::Bank { .. } => Some(Topic::Bank),
            Message::Signal { .. } => Some(Topic::Signal),
            _ => None,
        }
    }

    /// An error reply.
    pub fn error(re: Option<Value>, e: &ProtoError) -> Self {
        Message::Error {
            code: e.code,
            message: e.message.clone(),
            re,
            fatal: e.code.is_fatal(),
        }
    }

    /// An ok reply.
    pub fn ok(re: Option<Value>, reply: impl Into<Reply>) -> Self {
        Message::Ok {
            re,
            detail: reply.into().into_detail(),
        }
    }

    /// The fields of an `ok` reply as the reply type of the request it answers (see
    /// [`super::reply`]); `None` for other messages.
    pub fn ok_detail<T: DeserializeOwned>(&self) -> Option<Result<T, serde_json::Error>> {
        match self {
            Message::Ok { detail, .. } => Some(T::deserialize(serde_json::Value::Object(detail.clone()))),
            _ => None,
        }
    }

    /// The message as one line, with its newline.
    pub fn encode(&self) -> String {
        let mut s = serde_json::to_string(self).expect("messages serialise");
        s.push('\n');
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_encode_as_one_line() {
        let m = Message::ok(Some(Value::from(3)), super::super::Pong { pong: true });
        let line = m.encode();
        assert_eq!(line, "{\"type\":\"ok\",\"re\":3,\"pong\":true}\n");
        let back: Message = serde_json::from_str(&line).unwrap();
        assert_eq!(
            back.ok_detail::<super::super::Pong>().unwrap().unwrap(),
            super::super::Pong { pong: true }
        );
        let e = Message::error(None, &ProtoError::new(ErrorCode::SlowConsumer, "x"));
        assert!(e.encode().contains("\"fatal\":true"));
    }
}
