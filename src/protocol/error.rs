//! Stable error codes, and the error every refused line gets.

use serde::{Deserialize, Serialize};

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
    /// A reading would start a stream beyond the server's limit of streams it follows (or a
    /// `segmentation` request would give one stream more a mode of its own than the bank keeps).
    TooManyStreams,
    /// Readings (or a collector's hello) for a stream that another connection owns.
    StreamOwned,
    /// The server held more readings of gestures under way than it may, and dropped the
    /// largest gesture under way, this stream's.
    TooManyReadings,
    /// The bank has as many gestures as it may; a new one is refused.
    BankFull,
    /// A hello that requires an empty bank, on a bank with gestures. Fatal, so that the
    /// lines sent after it (a transcript's teaching) change nothing.
    BankNotEmpty,
    /// A reading whose `seq` jumps implausibly far past the stream's last.
    BadSeq,
    /// A gesture of that name exists already.
    Exists,
    /// An action names a target that the server's operator did not allow.
    TargetNotAllowed,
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
                | ErrorCode::BankNotEmpty
        )
    }
}

/// The code as on the wire (`not_found`).
impl std::fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match serde_json::to_value(self) {
            Ok(serde_json::Value::String(s)) => f.write_str(&s),
            _ => write!(f, "{self:?}"),
        }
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

    /// The same error after part of a request was done and made durable: `done` goes
    /// first, so that nobody sends the request again.
    pub fn after(self, done: &str) -> Self {
        Self {
            message: format!("{done}: {}", self.message),
            ..self
        }
    }
}
