//! Read-only views of the bank and the counters: list, show, codebook, stats.

use serde_json::{json, Value};

use crate::core::recording::Recording;
use crate::protocol::{ErrorCode, GestureSummary, ProtoError, Role};

use super::{proto_err, Recognizer};

impl Recognizer {
    pub(super) fn summaries(&self) -> Vec<GestureSummary> {
        self.bank
            .gestures()
            .iter()
            .map(|g| GestureSummary {
                name: g.name.clone(),
                examples: g.examples.len(),
                states: g.hmm.n(),
                action: g.action.clone(),
            })
            .collect()
    }

    pub(super) fn show(&self, name: &str) -> Result<Value, ProtoError> {
        let g = self
            .bank
            .get(name)
            .ok_or_else(|| proto_err(ErrorCode::NotFound, format!("no gesture named {name:?}")))?;
        let examples: Vec<Value> = g
            .examples
            .iter()
            .enumerate()
            .map(|(i, e)| {
                json!({
                    "index": i,
                    "id": e.id,
                    "origin": e.origin,
                    "added_ms": e.added_ms,
                    "symbols": e.symbols.len(),
                    "readings": e.recording.as_deref().map(Recording::len),
                })
            })
            .collect();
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
        v["bank_generation"] = json!(self.store.generation());
        v["storage_failed"] = json!(self.store.failed());
        v["auto_learn"] = json!(self.config.auto_learn && self.bank.auto_learn());
        v["max_examples"] = json!(self.bank.learning().max_examples);
        v["drift_margin"] = json!(self.bank.learning().drift_margin);
        v["admit_margin"] = json!(self.bank.learning().admit_margin);
        v
    }
}
