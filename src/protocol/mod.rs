//! The wire protocol: one JSON object per line, both ways (proto/PROTOCOL.md). Message types,
//! decoding with a stable error code for every way a line can be wrong, and encoding.
//! Knows nothing of sockets or tokio.

pub mod framing;

mod codec;
mod device;
mod error;
mod message;
pub mod reply;
mod request;

pub use codec::{decode, reading_line};
pub use device::{Device, DeviceError, MAX_RATE_HZ};
pub use error::{ErrorCode, ProtoError};
pub use message::{CandidateMsg, GestureSummary, Message, QueryReason, Span};
pub use reply::{Counters, Pong, Reply};
pub use request::{Envelope, ReadingItem, Request, Role, SegmentationChoice, Topic, REQUEST_TYPES};

/// The protocol version this build speaks.
pub const PROTO_VERSION: u32 = 1;

/// Default longest line, in bytes.
pub const DEFAULT_MAX_LINE: usize = 64 * 1024;

/// Most values in one reading.
pub const MAX_CHANNELS: usize = 256;

/// Longest stream name or qid, in bytes.
pub const MAX_ID_LEN: usize = 64;

/// Most items (gestures of `list`, examples of `show`) in one reply.
pub const MAX_PAGE: usize = 100;

/// Most bytes of items in one reply: a page ends early rather than pass it (with at least
/// one item), so that no reply outgrows what a client may leave unread.
pub const MAX_PAGE_BYTES: usize = 256 * 1024;

/// Readings of an example in an `example` reply, unless the request says otherwise.
pub const DEFAULT_EXAMPLE_POINTS: usize = 100;

/// Most readings of an example in one reply (some 150 kB with 22 channels).
pub const MAX_EXAMPLE_POINTS: usize = 1000;
