//! What clients and collectors send: the requests, and a decoded line's envelope.

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::core::bank::{Action, Segmentation};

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
    /// `signal` pushes: every stream's readings, thinned, for plotting. Not among a new
    /// connection's topics: only a watcher that asks for it gets the traffic.
    Signal,
}

impl Topic {
    /// The topics a new connection gets: all but `signal`.
    pub const DEFAULT: [Topic; 5] = [
        Topic::Classified,
        Topic::Query,
        Topic::Learned,
        Topic::Action,
        Topic::Bank,
    ];
}

/// A mode a `segmentation` request may set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SegmentationChoice {
    /// Gestures end at stillness.
    Stillness,
    /// Taught gestures are spotted as they flow.
    Spotting,
    /// No choice of its own: a stream follows the server's, the server its command line.
    Default,
}

impl SegmentationChoice {
    /// The mode it sets; `None` clears the choice.
    pub fn mode(self) -> Option<Segmentation> {
        match self {
            SegmentationChoice::Stillness => Some(Segmentation::Stillness),
            SegmentationChoice::Spotting => Some(Segmentation::Spotting),
            SegmentationChoice::Default => None,
        }
    }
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
        /// A collector's run, the same on each of its reconnections: a collector that
        /// greets its stream (`name`) with another one has restarted, and its `seq` and
        /// clock begin again.
        #[serde(default)]
        session: Option<String>,
        /// A collector's device: its channels, units and rate. The readings of the streams
        /// the connection sends must have as many values as it has channels.
        #[serde(default)]
        device: Option<super::Device>,
        /// Refuse the connection unless the bank has no gestures: for scripts whose
        /// answers name the queries an empty bank numbers (`q1`, `q2`, …).
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        require_empty_bank: bool,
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
    /// Begins a gesture on a stream at its next reading, to be ended by `end` whatever the
    /// hand does (a push-to-talk button, for a device that is never still).
    Start {
        /// Stream name.
        stream: String,
        /// The seq of the reading before the gesture, from a collector that may resend the
        /// request after a reconnection: a start the stream has had is ignored.
        #[serde(default)]
        seq: Option<u64>,
    },
    /// Ends the gesture under way on a stream (as if the hand had stopped).
    End {
        /// Stream name.
        stream: String,
        /// The seq of the gesture's last reading, from a collector that may resend the
        /// request after a reconnection: an end at a seq the stream has ended at is ignored.
        #[serde(default)]
        seq: Option<u64>,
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
    /// The gestures, a page at a time.
    List {
        /// The first gesture's index.
        #[serde(default)]
        offset: usize,
        /// Most gestures in the reply (at most [`super::MAX_PAGE`]; the default).
        #[serde(default)]
        limit: Option<usize>,
    },
    /// One gesture in detail, its examples a page at a time.
    Show {
        /// Its name.
        gesture: String,
        /// The first example's index.
        #[serde(default)]
        offset: usize,
        /// Most examples in the reply (at most [`super::MAX_PAGE`]; the default).
        #[serde(default)]
        limit: Option<usize>,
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
    /// Chooses how a stream, or every stream without a choice of its own, is cut into
    /// gestures (durably); without `mode`, only says how they are.
    Segmentation {
        /// The stream; the server's choice when absent.
        #[serde(default)]
        stream: Option<String>,
        /// The mode to set.
        #[serde(default)]
        mode: Option<SegmentationChoice>,
    },
    /// One example's readings, thinned to at most `points`, for plotting.
    Example {
        /// The gesture.
        gesture: String,
        /// The example's id.
        example: u64,
        /// Most readings in the reply (default [`super::DEFAULT_EXAMPLE_POINTS`], at most
        /// [`super::MAX_EXAMPLE_POINTS`]).
        #[serde(default)]
        points: Option<usize>,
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
    /// The request as its line (without the newline).
    pub fn line(&self) -> String {
        serde_json::to_string(self).expect("a request serialises")
    }

    /// The request as its line (without the newline), with `id` when given.
    pub fn line_with_id(&self, id: Option<Value>) -> String {
        let Some(id) = id else { return self.line() };
        let mut v = serde_json::to_value(self).expect("a request serialises");
        v["id"] = id;
        v.to_string()
    }

    /// The type name, as on the wire.
    pub fn kind(&self) -> &'static str {
        match self {
            Request::Hello { .. } => "hello",
            Request::Reading { .. } => "reading",
            Request::Readings { .. } => "readings",
            Request::Start { .. } => "start",
            Request::End { .. } => "end",
            Request::Gesture { .. } => "gesture",
            Request::Confirm { .. } => "confirm",
            Request::Correct { .. } => "correct",
            Request::New { .. } => "new",
            Request::List { .. } => "list",
            Request::Show { .. } => "show",
            Request::Rename { .. } => "rename",
            Request::Delete { .. } => "delete",
            Request::Bind { .. } => "bind",
            Request::Unbind { .. } => "unbind",
            Request::Retrain { .. } => "retrain",
            Request::Undo { .. } => "undo",
            Request::RemoveExample { .. } => "remove_example",
            Request::AutoLearn { .. } => "auto_learn",
            Request::Segmentation { .. } => "segmentation",
            Request::Example { .. } => "example",
            Request::Codebook {} => "codebook",
            Request::Stats {} => "stats",
            Request::Ping {} => "ping",
            Request::Subscribe { .. } => "subscribe",
        }
    }
}

/// Every request type, for "unknown type" messages.
pub const REQUEST_TYPES: [&str; 25] = [
    "hello",
    "reading",
    "readings",
    "start",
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
    "segmentation",
    "example",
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
