//! The wire protocol: one JSON object per line, both ways (proto/PROTOCOL.md). Message types,
//! decoding with a stable error code for every way a line can be wrong, and encoding.
//! Knows nothing of sockets or tokio.

pub mod framing;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::core::bank::{Action, Decision, Origin};

/// The protocol version this build speaks.
pub const PROTO_VERSION: u32 = 1;

/// Default longest line, in bytes.
pub const DEFAULT_MAX_LINE: usize = 64 * 1024;

/// Most values in one reading.
pub const MAX_CHANNELS: usize = 256;

/// Longest stream name or qid, in bytes.
pub const MAX_ID_LEN: usize = 64;

/// Stable error codes. The connection stays open after every one except those that
/// [`ErrorCode::is_fatal`] names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// The line is not JSON, or not a JSON object.
    BadJson,
    /// The line is not UTF-8.
    BadUtf8,
    /// No "type", or one this server does not know.
    UnknownType,
    /// A field is missing, of the wrong type, or unknown.
    BadField,
    /// A number that is out of range or not finite, or a list of the wrong length.
    BadValue,
    /// A reading whose channel count differs from the codebook's.
    WrongChannels,
    /// A gesture name that is empty, too long, or has characters outside [A-Za-z0-9_.-].
    BadLabel,
    /// No such gesture, query or stream.
    NotFound,
    /// A gesture of that name exists already.
    Exists,
    /// The query was answered already: the first answer won.
    AlreadyAnswered,
    /// The query expired before it was answered.
    QueryExpired,
    /// Undo found no recognition left to undo.
    NothingToUndo,
    /// The change could not be made durable; it was not made.
    StorageError,
    /// The line is longer than the limit; it was discarded.
    LineTooLong,
    /// The request needs a hello first, or the token is wrong. Fatal.
    Unauthorized,
    /// The client's protocol version is not supported. Fatal.
    UnsupportedProto,
    /// The server has as many connections as it takes. Fatal.
    ServerBusy,
    /// The client did not read its messages fast enough. Fatal.
    SlowConsumer,
    /// Nothing arrived for the idle timeout. Fatal.
    IdleTimeout,
    /// The server is shutting down. Fatal.
    ShuttingDown,
    /// A bug: the server could not do what it should have.
    Internal,
}

impl ErrorCode {
    /// Whether the server closes the connection after sending this error.
    pub fn is_fatal(self) -> bool {
        matches!(
            self,
            ErrorCode::Unauthorized
                | ErrorCode::UnsupportedProto
                | ErrorCode::ServerBusy
                | ErrorCode::SlowConsumer
                | ErrorCode::IdleTimeout
                | ErrorCode::ShuttingDown
        )
    }
}

/// A protocol error: a code and a message for humans.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{code:?}: {message}")]
pub struct ProtoError {
    /// The stable code.
    pub code: ErrorCode,
    /// What went wrong, for a person.
    pub message: String,
}

impl ProtoError {
    /// An error with a code and message.
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
        }
    }
}

/// Who a client is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// A glove collector: sends readings.
    Collector,
    /// A labelling client or script.
    Client,
}

/// What a client may subscribe to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Topic {
    /// `classified` pushes.
    Classified,
    /// `query` pushes.
    Query,
    /// `learned` pushes.
    Learned,
    /// `action` pushes.
    Action,
    /// `bank` pushes: renames, deletions, bindings, retraining.
    Bank,
}

impl Topic {
    /// Every topic.
    pub const ALL: [Topic; 5] = [
        Topic::Classified,
        Topic::Query,
        Topic::Learned,
        Topic::Action,
        Topic::Bank,
    ];
}

/// One reading inside a batch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReadingItem {
    /// Sequence number from the collector.
    pub seq: u64,
    /// Time of the reading, ms, monotonic.
    pub t_ms: f64,
    /// Joint angles.
    pub values: Vec<f64>,
}

/// A request from a client or collector. Every request may carry an "id", echoed as "re".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Request {
    /// Introduces the client; needed first when the server asks for a token.
    Hello {
        /// Protocol version.
        proto: u32,
        /// Collector or client.
        #[serde(default = "default_role")]
        role: Role,
        /// A name for logs.
        #[serde(default)]
        name: Option<String>,
        /// The shared token, where the server requires one.
        #[serde(default)]
        token: Option<String>,
        /// Wall-clock time at the collector, ms since the Unix epoch.
        #[serde(default)]
        wall_ms: Option<f64>,
        /// Ignored by the server (a server hello echoed back is harmless).
        #[serde(default, rename = "server")]
        _server: Option<Value>,
    },
    /// One reading of a glove stream.
    Reading {
        /// Stream name, e.g. "glove-1".
        stream: String,
        /// Sequence number.
        seq: u64,
        /// Time, ms.
        t_ms: f64,
        /// Joint angles, one per codebook channel.
        values: Vec<f64>,
    },
    /// Several readings of one stream.
    Readings {
        /// Stream name.
        stream: String,
        /// The readings, oldest first.
        items: Vec<ReadingItem>,
    },
    /// Ends the gesture under way on a stream (as if the hand had stopped).
    End {
        /// Stream name.
        stream: String,
    },
    /// A whole, already segmented gesture.
    Gesture {
        /// Stream name to report it under.
        #[serde(default = "default_stream")]
        stream: String,
        /// Reading times, ms.
        t_ms: Vec<f64>,
        /// One list of values per reading.
        values: Vec<Vec<f64>>,
    },
    /// The system's guess was right.
    Confirm {
        /// The query answered.
        qid: String,
    },
    /// The gesture was another known one.
    Correct {
        /// The query answered.
        qid: String,
        /// The right gesture.
        label: String,
    },
    /// The gesture is a new one.
    New {
        /// The query answered.
        qid: String,
        /// Its name.
        label: String,
        /// What to do when it is recognised.
        #[serde(default)]
        action: Option<Action>,
    },
    /// All gestures.
    List {},
    /// One gesture in detail.
    Show {
        /// Its name.
        gesture: String,
    },
    /// Renames a gesture.
    Rename {
        /// Current name.
        from: String,
        /// New name.
        to: String,
    },
    /// Deletes a gesture.
    Delete {
        /// Its name.
        gesture: String,
    },
    /// Binds an action.
    Bind {
        /// The gesture.
        gesture: String,
        /// The action.
        action: Action,
    },
    /// Removes a gesture's action.
    Unbind {
        /// The gesture.
        gesture: String,
    },
    /// Retrains a gesture in batch from random starts, keeping the better model.
    Retrain {
        /// The gesture.
        gesture: String,
    },
    /// The last recognition (or answer) was wrong: remove the example it added and restore
    /// the model; with a label, teach the gesture to that one instead.
    Undo {
        /// Only that stream's last recognition; any stream's by default.
        #[serde(default)]
        stream: Option<String>,
        /// The gesture it really was.
        #[serde(default)]
        label: Option<String>,
        /// `label` names a gesture not yet known: create it from the example, as the
        /// answer `new` does.
        #[serde(default)]
        new: bool,
        /// With `new`: what to do when the new gesture is recognised.
        #[serde(default)]
        action: Option<Action>,
    },
    /// Removes one example (by the id `show` lists) and retrains the gesture.
    RemoveExample {
        /// The gesture.
        gesture: String,
        /// The example's id.
        example: u64,
    },
    /// Switches learning from certain recognitions, for one gesture or the whole bank.
    AutoLearn {
        /// The gesture; the bank's switch when absent.
        #[serde(default)]
        gesture: Option<String>,
        /// On or off.
        on: bool,
    },
    /// What the codebook is.
    Codebook {},
    /// Server counters.
    Stats {},
    /// Liveness.
    Ping {},
    /// Chooses the pushes this connection gets (all, by default).
    Subscribe {
        /// The topics.
        topics: Vec<Topic>,
    },
}

fn default_role() -> Role {
    Role::Client
}

fn default_stream() -> String {
    "default".into()
}

impl Request {
    /// The type name, as on the wire.
    pub fn kind(&self) -> &'static str {
        match self {
            Request::Hello { .. } => "hello",
            Request::Reading { .. } => "reading",
            Request::Readings { .. } => "readings",
            Request::End { .. } => "end",
            Request::Gesture { .. } => "gesture",
            Request::Confirm { .. } => "confirm",
            Request::Correct { .. } => "correct",
            Request::New { .. } => "new",
            Request::List {} => "list",
            Request::Show { .. } => "show",
            Request::Rename { .. } => "rename",
            Request::Delete { .. } => "delete",
            Request::Bind { .. } => "bind",
            Request::Unbind { .. } => "unbind",
            Request::Retrain { .. } => "retrain",
            Request::Undo { .. } => "undo",
            Request::RemoveExample { .. } => "remove_example",
            Request::AutoLearn { .. } => "auto_learn",
            Request::Codebook {} => "codebook",
            Request::Stats {} => "stats",
            Request::Ping {} => "ping",
            Request::Subscribe { .. } => "subscribe",
        }
    }
}

/// Every request type, for "unknown type" messages.
pub const REQUEST_TYPES: [&str; 22] = [
    "hello",
    "reading",
    "readings",
    "end",
    "gesture",
    "confirm",
    "correct",
    "new",
    "list",
    "show",
    "rename",
    "delete",
    "bind",
    "unbind",
    "retrain",
    "undo",
    "remove_example",
    "auto_learn",
    "codebook",
    "stats",
    "ping",
    "subscribe",
];

/// A decoded line: the request and its id, if it had one.
#[derive(Clone, Debug, PartialEq)]
pub struct Envelope {
    /// The client's "id", to echo as "re".
    pub id: Option<Value>,
    /// The request.
    pub request: Request,
}

/// A `reading` line as a collector sends it (no newline), encoded from borrowed fields
/// rather than through a [`Request`]: it is made for every sample a glove takes.
pub fn reading_line(stream: &str, seq: u64, t_ms: f64, values: &[f64]) -> String {
    #[derive(Serialize)]
    #[serde(tag = "type", rename = "reading")]
    struct Line<'a> {
        stream: &'a str,
        seq: u64,
        t_ms: f64,
        values: &'a [f64],
    }
    serde_json::to_string(&Line {
        stream,
        seq,
        t_ms,
        values,
    })
    .expect("readings serialise")
}

/// Decodes one line. On error, also returns the id if the line was JSON with one, so that
/// the error can be matched to its request.
pub fn decode(line: &[u8]) -> Result<Envelope, (Option<Value>, ProtoError)> {
    decode_fast(line).map_or_else(|| decode_carefully(line), Ok)
}

/// The fast path for well-formed lines (readings above all): straight into the request
/// type, without building a JSON tree first. `None` for anything it is not sure of; the
/// careful path then finds the right error code.
fn decode_fast(line: &[u8]) -> Option<Envelope> {
    if let Some(reading) = decode_reading(line) {
        return Some(reading);
    }
    #[derive(Deserialize)]
    struct WithId {
        #[serde(default)]
        id: Option<Value>,
        #[serde(flatten)]
        request: Request,
    }
    let WithId { id, request } = serde_json::from_slice::<WithId>(line).ok()?;
    (id.as_ref().is_none_or(|v| v.is_string() || v.is_number()) && validate(&request).is_ok())
        .then_some(Envelope { id, request })
}

/// The fast path's fast path, for the line a collector sends 100 times a second per glove:
/// a plain struct, which serde decodes as the fields arrive, where the tagged enum behind
/// `flatten` buffers every value of the line first.
fn decode_reading(line: &[u8]) -> Option<Envelope> {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct ReadingLine<'a> {
        #[serde(rename = "type", borrow)]
        kind: &'a str,
        #[serde(default)]
        id: Option<Value>,
        stream: String,
        seq: u64,
        t_ms: f64,
        values: Vec<f64>,
    }
    let r: ReadingLine = serde_json::from_slice(line).ok()?;
    let request = Request::Reading {
        stream: r.stream,
        seq: r.seq,
        t_ms: r.t_ms,
        values: r.values,
    };
    (r.kind == "reading" && r.id.as_ref().is_none_or(|v| v.is_string() || v.is_number()) && validate(&request).is_ok())
        .then_some(Envelope { id: r.id, request })
}

/// Decodes a line step by step, so that whatever is wrong gets its own error code.
fn decode_carefully(line: &[u8]) -> Result<Envelope, (Option<Value>, ProtoError)> {
    let text = std::str::from_utf8(line).map_err(|e| (None, ProtoError::new(ErrorCode::BadUtf8, e.to_string())))?;
    let mut value: Value =
        serde_json::from_str(text).map_err(|e| (None, ProtoError::new(ErrorCode::BadJson, e.to_string())))?;
    let Some(object) = value.as_object_mut() else {
        return Err((
            None,
            ProtoError::new(ErrorCode::BadJson, "a message must be a JSON object"),
        ));
    };
    let id = object.remove("id");
    if let Some(bad) = id.as_ref().filter(|v| !(v.is_string() || v.is_number())) {
        return Err((
            None,
            ProtoError::new(
                ErrorCode::BadField,
                format!("id must be a string or a number, not {bad}"),
            ),
        ));
    }
    let fail = |code, message: String| Err((id.clone(), ProtoError::new(code, message)));
    match object.get("type") {
        None => return fail(ErrorCode::UnknownType, "missing \"type\"".into()),
        Some(Value::String(t)) if !REQUEST_TYPES.contains(&t.as_str()) => {
            return fail(
                ErrorCode::UnknownType,
                format!("unknown type {t:?}; known: {}", REQUEST_TYPES.join(", ")),
            )
        }
        Some(Value::String(_)) => {}
        Some(other) => {
            return fail(
                ErrorCode::UnknownType,
                format!("\"type\" must be a string, not {other}"),
            )
        }
    }
    let request: Request = match serde_json::from_value(value) {
        Ok(r) => r,
        Err(e) => return fail(ErrorCode::BadField, e.to_string()),
    };
    if let Err(e) = validate(&request) {
        return Err((id, e));
    }
    Ok(Envelope { id, request })
}

/// Range checks serde cannot express.
fn validate(r: &Request) -> Result<(), ProtoError> {
    let bad = |m: String| Err(ProtoError::new(ErrorCode::BadValue, m));
    let check_id = |what: &str, s: &str| {
        if s.is_empty() || s.len() > MAX_ID_LEN {
            return bad(format!("{what} must be 1-{MAX_ID_LEN} bytes"));
        }
        Ok(())
    };
    let check_values = |v: &[f64]| {
        if v.is_empty() || v.len() > MAX_CHANNELS {
            return bad(format!("a reading has 1-{MAX_CHANNELS} values, not {}", v.len()));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return bad("values must be finite numbers".into());
        }
        Ok(())
    };
    let check_time = |t: f64| {
        if !t.is_finite() || !(0.0..=1e15).contains(&t) {
            return bad(format!("t_ms must be a finite time in [0, 1e15], not {t}"));
        }
        Ok(())
    };
    match r {
        Request::Reading {
            stream, t_ms, values, ..
        } => {
            check_id("stream", stream)?;
            check_time(*t_ms)?;
            check_values(values)
        }
        Request::Readings { stream, items } => {
            check_id("stream", stream)?;
            if items.is_empty() || items.len() > 1000 {
                return bad("a batch has 1-1000 readings".into());
            }
            items.iter().try_for_each(|i| {
                check_time(i.t_ms)?;
                check_values(&i.values)
            })
        }
        Request::End { stream } => check_id("stream", stream),
        Request::Gesture { stream, t_ms, values } => {
            check_id("stream", stream)?;
            if t_ms.is_empty() || t_ms.len() != values.len() {
                return bad("a gesture needs as many t_ms as value lists, at least one".into());
            }
            t_ms.iter().try_for_each(|&t| check_time(t))?;
            values.iter().try_for_each(|v| check_values(v))
        }
        Request::Confirm { qid } | Request::Correct { qid, .. } | Request::New { qid, .. } => check_id("qid", qid),
        Request::Hello { proto, .. } if *proto == 0 => bad("proto must be at least 1".into()),
        _ => Ok(()),
    }
}

/// One gesture's score, as sent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CandidateMsg {
    /// Gesture name.
    pub gesture: String,
    /// ln P(O | λ).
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
            Message::Action { .. } => Some(Topic::Action),
            Message::Bank { .. } => Some(Topic::Bank),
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

    /// An ok reply with details.
    pub fn ok(re: Option<Value>, detail: Value) -> Self {
        let detail = match detail {
            Value::Object(m) => m,
            Value::Null => serde_json::Map::new(),
            other => {
                let mut m = serde_json::Map::new();
                m.insert("result".into(), other);
                m
            }
        };
        Message::Ok { re, detail }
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
    fn a_reading_line_decodes_to_its_request() {
        let line = reading_line("glove-1", 17, 1234.5, &[1.0, -2.25]);
        assert_eq!(
            line,
            r#"{"type":"reading","stream":"glove-1","seq":17,"t_ms":1234.5,"values":[1.0,-2.25]}"#
        );
        let e = decode(line.as_bytes()).unwrap();
        assert_eq!(
            e.request,
            Request::Reading {
                stream: "glove-1".into(),
                seq: 17,
                t_ms: 1234.5,
                values: vec![1.0, -2.25],
            }
        );
    }

    fn code(line: &str) -> ErrorCode {
        decode(line.as_bytes()).unwrap_err().1.code
    }

    #[test]
    fn decodes_the_documented_shapes() {
        let e = decode(br#"{"type":"reading","stream":"glove-1","seq":17,"t_ms":1234.5,"values":[1,2]}"#).unwrap();
        assert!(matches!(e.request, Request::Reading { seq: 17, .. }));
        let e = decode(br#"{"type":"correct","qid":"q7","label":"B","id":"a2"}"#).unwrap();
        assert_eq!(e.id, Some(Value::from("a2")));
        let e = decode(br#"{"type":"new","qid":"q7","label":"halt","action":{"command":"stop"}}"#).unwrap();
        assert!(matches!(e.request, Request::New { action: Some(_), .. }));
        let e = decode(br#"{"type":"hello","proto":1,"role":"collector","name":"x","token":"t"}"#).unwrap();
        assert!(matches!(
            e.request,
            Request::Hello {
                role: Role::Collector,
                ..
            }
        ));
        decode(br#"{"type":"list"}"#).unwrap();
    }

    #[test]
    fn well_formed_lines_take_the_fast_path() {
        let reading = br#"{"type":"reading","stream":"g","seq":1,"t_ms":0,"values":[1,2],"id":"r"}"#;
        assert!(decode_fast(reading).is_some());
        assert!(decode_fast(br#"{"type":"ping","extra":1}"#).is_none());
        assert!(decode_fast(br#"{"type":"ping","id":[1]}"#).is_none());
        assert_eq!(decode_fast(reading), decode_carefully(reading).ok());
    }

    #[test]
    fn readings_decode_as_the_careful_path_decodes_them() {
        let same = [
            &br#"{"type":"reading","stream":"g","seq":1,"t_ms":0,"values":[1,2],"id":"r"}"#[..],
            br#"{"values":[1.5e2,-2],"t_ms":12.25,"seq":9,"stream":"glove-1","type":"reading"}"#,
            br#"{"type":"reading","stream":"g\u0031","seq":1,"t_ms":0,"values":[1],"id":7}"#,
        ];
        for line in same {
            assert_eq!(
                decode_fast(line),
                decode_carefully(line).ok(),
                "{}",
                String::from_utf8_lossy(line)
            );
        }
        // Escaped in its type, another message, an extra field, a duplicate, a bad id or
        // a bad value: not for this path.
        for line in [
            &br#"{"type":"readin\u0067","stream":"g","seq":1,"t_ms":0,"values":[1]}"#[..],
            br#"{"type":"end","stream":"g"}"#,
            br#"{"type":"reading","stream":"g","seq":1,"t_ms":0,"values":[1],"x":1}"#,
            br#"{"type":"reading","stream":"g","seq":1,"seq":2,"t_ms":0,"values":[1]}"#,
            br#"{"type":"reading","stream":"g","seq":1,"t_ms":0,"values":[1],"id":[1]}"#,
            br#"{"type":"reading","stream":"g","seq":1,"t_ms":-1,"values":[1]}"#,
        ] {
            assert_eq!(decode_reading(line), None, "{}", String::from_utf8_lossy(line));
        }
    }

    #[test]
    fn every_bad_line_has_its_code() {
        assert_eq!(decode(b"\xff\xfe").unwrap_err().1.code, ErrorCode::BadUtf8);
        assert_eq!(code("not json"), ErrorCode::BadJson);
        assert_eq!(code("[1,2]"), ErrorCode::BadJson);
        assert_eq!(code(r#"{"id":1}"#), ErrorCode::UnknownType);
        assert_eq!(code(r#"{"type":"fly"}"#), ErrorCode::UnknownType);
        assert_eq!(code(r#"{"type":7}"#), ErrorCode::UnknownType);
        assert_eq!(code(r#"{"type":"confirm"}"#), ErrorCode::BadField);
        assert_eq!(code(r#"{"type":"confirm","qid":5}"#), ErrorCode::BadField);
        assert_eq!(code(r#"{"type":"ping","extra":1}"#), ErrorCode::BadField);
        assert_eq!(
            code(r#"{"type":"reading","stream":"s","seq":-1,"t_ms":0,"values":[1]}"#),
            ErrorCode::BadField
        );
        assert_eq!(
            code(r#"{"type":"reading","stream":"s","seq":1,"t_ms":-5,"values":[1]}"#),
            ErrorCode::BadValue
        );
        assert_eq!(
            code(r#"{"type":"reading","stream":"s","seq":1,"t_ms":0,"values":[]}"#),
            ErrorCode::BadValue
        );
        assert_eq!(
            code(r#"{"type":"reading","stream":"","seq":1,"t_ms":0,"values":[1]}"#),
            ErrorCode::BadValue
        );
        assert_eq!(
            code(r#"{"type":"reading","stream":"s","seq":1,"t_ms":1e400,"values":[1]}"#),
            ErrorCode::BadJson
        );
        assert_eq!(
            code(r#"{"type":"gesture","t_ms":[0,1],"values":[[1]]}"#),
            ErrorCode::BadValue
        );
        // The id comes back with the error when it can be read.
        let (id, _) = decode(br#"{"type":"confirm","id":"x9"}"#).unwrap_err();
        assert_eq!(id, Some(Value::from("x9")));
    }

    #[test]
    fn messages_encode_as_one_line() {
        let m = Message::ok(Some(Value::from(3)), serde_json::json!({"pong": true}));
        let line = m.encode();
        assert_eq!(line, "{\"type\":\"ok\",\"re\":3,\"pong\":true}\n");
        let e = Message::error(None, &ProtoError::new(ErrorCode::SlowConsumer, "x"));
        assert!(e.encode().contains("\"fatal\":true"));
    }
}
