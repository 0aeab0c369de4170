//! Read-only views of the bank and the counters: list, show, codebook, stats.

use serde_json::{json, Value};

use crate::core::recording::Recording;
use crate::protocol::{ErrorCode, GestureSummary, ProtoError, Role, MAX_PAGE, MAX_PAGE_BYTES};

use super::{proto_err, Recognizer};

/// Items `offset..` of `items`, as many as `limit` (at most [`MAX_PAGE`]) and
/// [`MAX_PAGE_BYTES`] allow, and the offset of the page after, if any.
fn page<T: serde::Serialize>(
    items: impl ExactSizeIterator<Item = T>,
    offset: usize,
    limit: Option<usize>,
) -> (Vec<Value>, Option<usize>) {
    let total = items.len();
    let limit = limit.unwrap_or(MAX_PAGE).clamp(1, MAX_PAGE);
    let mut out = Vec::new();
    let mut bytes = 0;
    for item in items.skip(offset).take(limit) {
        let v = serde_json::to_value(item).expect("items serialise");
        let len = serde_json::to_vec(&v).map_or(0, |b| b.len());
        if !out.is_empty() && bytes + len > MAX_PAGE_BYTES {
            break;
        }
        bytes += len;
        out.push(v);
    }
    let end = offset.min(total) + out.len();
    (out, (end < total).then_some(end))
}

impl Recognizer {
    pub(super) fn list(&self, offset: usize, limit: Option<usize>) -> Value {
        let summaries = self.bank.gestures().iter().map(|g| GestureSummary {
            name: g.name.clone(),
            examples: g.examples.len(),
            states: g.hmm.n(),
            action: g.action.clone(),
        });
        let (gestures, next) = page(summaries, offset, limit);
        json!({ "gestures": gestures, "total": self.bank.len(), "next": next })
    }

    pub(super) fn show(&self, name: &str, offset: usize, limit: Option<usize>) -> Result<Value, ProtoError> {
        let g = self
            .bank
            .get(name)
            .ok_or_else(|| proto_err(ErrorCode::NotFound, format!("no gesture named {name:?}")))?;
        let examples = g.examples.iter().enumerate().map(|(i, e)| {
            json!({
                "index": i,
                "id": e.id,
                "origin": e.origin,
                "added_ms": e.added_ms,
                "symbols": e.symbols.len(),
                "readings": e.recording.as_deref().map(Recording::len),
            })
        });
        let (examples, next) = page(examples, offset, limit);
        Ok(json!({
            "gesture": g.name,
            "states": g.hmm.n(),
            "action": g.action,
            "self_score": g.self_score,
            // Changes whenever the model does: lets a client see that undo restored it.
            "model": format!("{:08x}", crc32fast::hash(&serde_json::to_vec(&g.hmm).expect("models serialise"))),
            "auto_learn": g.auto_learn,
            "user_fit": g.user_fit(self.bank.fit_streams()),
            "reference": g.reference,
            "examples": examples,
            "examples_total": g.examples.len(),
            "next": next,
        }))
    }

    pub(super) fn codebook_info(&self) -> Value {
        let c = self.encoder.config();
        let streams: Vec<Value> = self
            .encoder
            .streams()
            .iter()
            .zip(c.codebook_specs(self.encoder.channels()))
            .map(|(s, spec)| json!({ "features": spec.features, "size": s.codebook.len(), "dim": s.codebook.dim(), "distortion": s.distortion(), "judges_fit": spec.judges_fit }))
            .collect();
        json!({
            "channels": self.encoder.channels(),
            "resample_hz": c.resample_hz,
            "window": c.window,
            "hop": c.hop,
            "normalization": c.normalization,
            "streams": streams,
        })
    }

    pub(super) fn stats_json(&self) -> Value {
        let mut v = serde_json::to_value(&self.stats).expect("stats serialise");
        v["uptime_s"] = json!(self.started.elapsed().as_secs_f64());
        v["clients"] = json!(self.clients.len());
        v["collectors"] = json!(self.clients.values().filter(|c| c.role == Role::Collector).count());
        v["gestures_known"] = json!(self.bank.len());
        v["queries_open"] = json!(self.queries.len());
        v["streams"] = json!(self.streams.len());
        v["streams_spotted"] = json!(self.streams_spotted());
        v["segmentation"] = json!(self.bank.segmentation().server_mode(self.config.segmentation).as_str());
        v["bank_generation"] = json!(self.store.generation());
        v["storage_failed"] = json!(self.store.failed());
        v["auto_learn"] = json!(self.config.auto_learn && self.bank.auto_learn());
        v["max_examples"] = json!(self.bank.learning().max_examples);
        v["drift_margin"] = json!(self.bank.learning().drift_margin);
        v["admit_margin"] = json!(self.bank.learning().admit_margin);
        v
    }
}
