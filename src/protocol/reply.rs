//! The fields of each request's `ok` reply, as types. A reply names no kind on the wire (the
//! request's id says what it answers), so the server builds a [`Reply`] and a client decodes
//! the detail of [`super::Message::Ok`] into the type of the request it sent
//! ([`super::Message::ok_detail`]).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::core::bank::{Action, Drift, Origin, Refusal, Segmentation};
use crate::core::dsp::Feature;
use crate::core::features::Normalization;

use super::{GestureSummary, Topic};

/// `hello`: nothing.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Welcomed {}

/// `start`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Started {
    /// `false` for a resent one (its `seq` was seen).
    pub started: bool,
}

/// `end`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ended {
    /// Whether a gesture was under way.
    pub ended: bool,
}

/// `gesture`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Queued {
    /// The query it opened, if the server asks about it.
    pub qid: Option<String>,
}

/// What the drift safeguard did (in a [`Taught`] reply and in `stats`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DriftReport {
    /// The gesture.
    pub gesture: String,
    /// What it saw and dropped.
    #[serde(flatten)]
    pub drift: Drift,
    /// When, ms since the epoch.
    pub at_ms: u64,
}

/// `confirm`, `correct`, `new` (and an `undo`'s `moved_to`): the example taught.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Taught {
    /// The gesture taught.
    pub gesture: String,
    /// Its examples now.
    pub examples: usize,
    /// Whether the answer created it.
    pub created: bool,
    /// Training time, ms.
    pub train_ms: f64,
    /// The new example's id; `None` when it was not kept (the drift safeguard dropped it,
    /// or the admission gate refused it).
    pub example: Option<u64>,
    /// Set when the admission gate refused an auto-added example (never in a reply: only
    /// the server's own recognitions are refused).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refused: Option<Refusal>,
    /// Set when the drift safeguard fired: the model was retrained from the user-given
    /// examples alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drift: Option<DriftReport>,
    /// The stream the gesture came from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stream: Option<String>,
}

/// `list`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Listing {
    /// This page of gestures.
    pub gestures: Vec<GestureSummary>,
    /// Gestures in the bank.
    pub total: usize,
    /// The offset of the next page, if any.
    pub next: Option<usize>,
}

/// An example in a [`Shown`] reply.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExampleSummary {
    /// Its place among the gesture's examples.
    pub index: usize,
    /// Its id (for `remove_example` and `example`).
    pub id: u64,
    /// Where it came from.
    pub origin: Origin,
    /// When it was added, ms since the epoch.
    pub added_ms: u64,
    /// Its symbols.
    pub symbols: usize,
    /// Its readings, when kept.
    pub readings: Option<usize>,
}

/// `show`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Shown {
    /// The gesture.
    pub gesture: String,
    /// States of its HMM.
    pub states: usize,
    /// Its action.
    pub action: Option<Action>,
    /// Mean ln-likelihood per symbol of its examples.
    pub self_score: f64,
    /// A checksum of the model: it changes whenever the model does (so that a client can
    /// see that undo restored it).
    pub model: String,
    /// The gesture's own switch for learning from recognitions.
    pub auto_learn: bool,
    /// The user-given examples' mean ln-likelihood per symbol under the model.
    pub user_fit: Option<f64>,
    /// The drift safeguard's reference.
    pub reference: Option<f64>,
    /// This page of examples.
    pub examples: Vec<ExampleSummary>,
    /// Examples in all.
    pub examples_total: usize,
    /// The offset of the next page, if any.
    pub next: Option<usize>,
}

/// `rename` (the new name), `delete`, `bind`, `unbind`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Named {
    /// The gesture.
    pub gesture: String,
}

/// `retrain`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Retrained {
    /// The gesture.
    pub gesture: String,
    /// Whether a better model was found and kept.
    pub improved: bool,
}

/// How `undo` put a gesture back.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Restored {
    /// The model as it was before the example, exactly.
    Exact,
    /// Retrained without the example (it had changed since).
    Retrained,
    /// The example was the gesture's only one: the gesture is gone.
    Deleted,
    /// A recognition not learned yet: it never will be.
    Cancelled,
    /// Nothing was left to take back.
    Nothing,
}

/// `undo`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Undone {
    /// The gesture the recognition or answer went to.
    pub gesture: String,
    /// Its stream.
    pub stream: String,
    /// The example taken back, if one was.
    pub removed: Option<u64>,
    /// How.
    pub restored: Restored,
    /// With a label: where the take was taught instead.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moved_to: Option<Taught>,
}

/// `remove_example`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Removed {
    /// The gesture.
    pub gesture: String,
    /// The example's id.
    pub removed: u64,
    /// Its examples now.
    pub examples: usize,
}

/// `auto_learn`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AutoLearnSet {
    /// The gesture, or `None` for the bank.
    pub gesture: Option<String>,
    /// The switch as set.
    pub on: bool,
    /// Whether recognitions of it are learned now (the server's, the bank's and the
    /// gesture's switches all on).
    pub effective: bool,
}

/// `segmentation`: how streams are cut now.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Segmentations {
    /// For every stream without a choice of its own.
    pub server: Segmentation,
    /// What the command line says (in force where no client chose).
    pub command_line: Segmentation,
    /// The streams with a choice of their own.
    pub streams: BTreeMap<String, Segmentation>,
    /// The stream asked about.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stream: Option<String>,
    /// Its mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mode: Option<Segmentation>,
}

/// `example`: one example's readings, thinned.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExampleReadings {
    /// The gesture.
    pub gesture: String,
    /// The example's id.
    pub example: u64,
    /// Where it came from.
    pub origin: Origin,
    /// When it was added, ms since the epoch.
    pub added_ms: u64,
    /// Its readings in all.
    pub readings: usize,
    /// The times of those sent.
    pub t_ms: Vec<f64>,
    /// Their values, rounded to hundredths.
    pub values: Vec<Vec<f64>>,
}

/// One symbol stream of a [`CodebookInfo`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CodebookStream {
    /// What its vectors hold.
    pub features: Vec<Feature>,
    /// Code vectors.
    pub size: usize,
    /// Their dimension.
    pub dim: usize,
    /// Mean distortion on the vectors it was fitted on.
    pub distortion: f64,
    /// Whether its fit counts in the unknown decision.
    pub judges_fit: bool,
}

/// `codebook`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CodebookInfo {
    /// Channels per reading.
    pub channels: usize,
    /// Resampling rate, Hz.
    pub resample_hz: f64,
    /// Window of the short-time features, frames.
    pub window: usize,
    /// Hop, frames.
    pub hop: usize,
    /// How features are normalised.
    pub normalization: Normalization,
    /// Its symbol streams.
    pub streams: Vec<CodebookStream>,
    /// For a codebook the bank fitted itself: the examples it was fitted on (`None` for
    /// one the operator gave, or the embedded one).
    pub fitted_on: Option<usize>,
}

/// The counters that `stats` reports, kept by the server as it runs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Counters {
    /// Readings accepted.
    pub readings: u64,
    /// Readings refused (bad channel count, say).
    pub readings_refused: u64,
    /// Readings whose seq was not after the stream's last (resent after a reconnect).
    pub readings_duplicate: u64,
    /// Readings missing from seq gaps.
    pub readings_missing: u64,
    /// Gestures classified.
    pub gestures: u64,
    /// By decision.
    pub certain: u64,
    /// By decision.
    pub ambiguous: u64,
    /// By decision.
    pub unknown: u64,
    /// Queries answered.
    pub answered: u64,
    /// Queries expired.
    pub expired: u64,
    /// Examples learned.
    pub learned: u64,
    /// Of those, added automatically after a certain recognition.
    pub auto_learned: u64,
    /// Certain recognitions the admission gate did not learn: the model of the gesture's
    /// user-given examples found them too unlikely.
    pub auto_refused: u64,
    /// Certain recognitions not learned because too many waited (the recognizer was busy).
    pub auto_skipped: u64,
    /// Examples removed by the bound on examples per gesture.
    pub evicted: u64,
    /// Undos done.
    pub undone: u64,
    /// Times the drift safeguard dropped auto-added examples.
    pub drift_resets: u64,
    /// The last time it did.
    pub last_drift: Option<DriftReport>,
    /// Batch retrains that kept a better model.
    pub retrained: u64,
    /// Batch retrains tried (by request or while idle).
    pub retrain_attempts: u64,
    /// Changes refused because storage failed.
    pub storage_errors: u64,
    /// Codebooks the bank fitted from its own examples and went on with.
    pub codebook_fits: u64,
    /// Clients dropped for not reading.
    pub slow_consumers: u64,
    /// Gestures under way dropped because the server held its limit of readings.
    pub gestures_dropped: u64,
    /// Certain recognitions of a gesture with an action.
    pub actions: u64,
    /// Of those, commands written to their target.
    pub actions_delivered: u64,
    /// Of those, commands not delivered (each pushed as `action_failed`).
    pub actions_failed: u64,
    /// Total time spent training, ms.
    pub train_ms_total: f64,
    /// Total time spent encoding and scoring gestures, ms.
    pub classify_ms_total: f64,
}

/// `stats`: the counters and the server's state now.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// The counters.
    #[serde(flatten)]
    pub counters: Counters,
    /// Seconds since the server started.
    pub uptime_s: f64,
    /// Connections now.
    pub clients: usize,
    /// Of those, collectors.
    pub collectors: usize,
    /// Gestures in the bank.
    pub gestures_known: usize,
    /// Queries open.
    pub queries_open: usize,
    /// Streams followed.
    pub streams: usize,
    /// Of those, spotted.
    pub streams_spotted: usize,
    /// How streams without a choice of their own are cut.
    pub segmentation: Segmentation,
    /// The bank's snapshot generation.
    pub bank_generation: u64,
    /// Why storage failed, if it did (changes are refused until it recovers).
    pub storage_failed: Option<String>,
    /// Whether certain recognitions are learned (the server's and the bank's switches).
    pub auto_learn: bool,
    /// Most examples a gesture keeps.
    pub max_examples: usize,
    /// The drift safeguard's margin, nats per symbol (`None`: off).
    pub drift_margin: Option<f64>,
    /// The admission gate's margin, nats per symbol (`None`: off).
    pub admit_margin: Option<f64>,
}

/// `ping`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pong {
    /// Always true.
    pub pong: bool,
}

/// `subscribe`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Subscribed {
    /// The topics this connection now gets.
    pub topics: Vec<Topic>,
}

/// Any `ok` reply, as the server builds it. Each variant is the type of one request kind's
/// reply (see the table in proto/PROTOCOL.md).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
#[allow(missing_docs)]
pub enum Reply {
    Welcomed(Welcomed),
    Started(Started),
    Ended(Ended),
    Queued(Queued),
    Taught(Taught),
    Listing(Listing),
    Shown(Box<Shown>),
    Named(Named),
    Retrained(Retrained),
    Undone(Box<Undone>),
    Removed(Removed),
    AutoLearnSet(AutoLearnSet),
    Segmentations(Segmentations),
    ExampleReadings(ExampleReadings),
    CodebookInfo(CodebookInfo),
    Stats(Box<Stats>),
    Pong(Pong),
    Subscribed(Subscribed),
}

macro_rules! into_reply {
    ($($t:ident),*) => {$(
        impl From<$t> for Reply {
            fn from(r: $t) -> Self {
                Reply::$t(r)
            }
        }
    )*};
    (boxed $($t:ident),*) => {$(
        impl From<$t> for Reply {
            fn from(r: $t) -> Self {
                Reply::$t(Box::new(r))
            }
        }
    )*};
}

into_reply!(
    Welcomed,
    Started,
    Ended,
    Queued,
    Taught,
    Listing,
    Named,
    Retrained,
    Removed,
    AutoLearnSet,
    Segmentations,
    ExampleReadings,
    CodebookInfo,
    Pong,
    Subscribed
);
into_reply!(boxed Shown, Undone, Stats);

impl Reply {
    /// The reply's fields, as they go on the wire after `type` and `re`.
    pub fn into_detail(self) -> serde_json::Map<String, serde_json::Value> {
        match serde_json::to_value(self).expect("replies serialise") {
            serde_json::Value::Object(m) => m,
            other => unreachable!("a reply is an object, not {other}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_drift_report_is_flat_on_the_wire_as_before_it_had_a_type() {
        let report = DriftReport {
            gesture: "A".into(),
            drift: Drift {
                reference: -0.5,
                fit: -1.25,
                dropped: 3,
            },
            at_ms: 7,
        };
        let v = serde_json::to_value(&report).unwrap();
        assert_eq!(
            v,
            serde_json::json!({"gesture":"A","reference":-0.5,"fit":-1.25,"dropped":3,"at_ms":7})
        );
        assert_eq!(serde_json::from_value::<DriftReport>(v).unwrap(), report);
    }
}
