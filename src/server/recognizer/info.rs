//! Read-only views of the bank and the counters: list, show, codebook, stats.

use crate::core::recording::Recording;
use crate::protocol::reply::{CodebookInfo, CodebookStream, ExampleReadings, ExampleSummary, Listing, Shown, Stats};
use crate::protocol::{ErrorCode, GestureSummary, ProtoError, Role, DEFAULT_EXAMPLE_POINTS, MAX_PAGE, MAX_PAGE_BYTES};

use super::{proto_err, Recognizer};

/// Items `offset..` of `items`, as many as `limit` (at most [`MAX_PAGE`]) and
/// [`MAX_PAGE_BYTES`] allow, and the offset of the page after, if any.
fn page<T: serde::Serialize>(
    items: impl ExactSizeIterator<Item = T>,
    offset: usize,
    limit: Option<usize>,
) -> (Vec<T>, Option<usize>) {
    let total = items.len();
    let limit = limit.unwrap_or(MAX_PAGE).clamp(1, MAX_PAGE);
    let mut out = Vec::new();
    let mut bytes = 0;
    for item in items.skip(offset).take(limit) {
        let len = serde_json::to_vec(&item).map_or(0, |b| b.len());
        if !out.is_empty() && bytes + len > MAX_PAGE_BYTES {
            break;
        }
        bytes += len;
        out.push(item);
    }
    let end = offset.min(total) + out.len();
    (out, (end < total).then_some(end))
}

/// At most `most` of the indices `0..n`, spread evenly, the first and last among them.
pub(super) fn thin(n: usize, most: usize) -> Vec<usize> {
    if n <= most {
        return (0..n).collect();
    }
    let most = most.max(2);
    (0..most).map(|i| (i * (n - 1) + (most - 1) / 2) / (most - 1)).collect()
}

/// Values rounded to hundredths: a plot needs no more, and lines stay short.
pub(super) fn hundredths(values: &[f64]) -> Vec<f64> {
    values.iter().map(|v| (v * 100.0).round() / 100.0).collect()
}

impl Recognizer {
    pub(super) fn list(&self, offset: usize, limit: Option<usize>) -> Listing {
        let summaries = self.bank.gestures().iter().map(|g| GestureSummary {
            name: g.name.clone(),
            examples: g.examples.len(),
            states: g.hmm.n(),
            action: g.action.clone(),
        });
        let (gestures, next) = page(summaries, offset, limit);
        Listing {
            gestures,
            total: self.bank.len(),
            next,
        }
    }

    pub(super) fn show(&self, name: &str, offset: usize, limit: Option<usize>) -> Result<Shown, ProtoError> {
        let g = self
            .bank
            .get(name)
            .ok_or_else(|| proto_err(ErrorCode::NotFound, format!("no gesture named {name:?}")))?;
        let examples = g.examples.iter().enumerate().map(|(index, e)| ExampleSummary {
            index,
            id: e.id,
            origin: e.origin,
            added_ms: e.added_ms,
            symbols: e.symbols.len(),
            readings: e.recording.as_deref().map(Recording::len),
        });
        let (examples, next) = page(examples, offset, limit);
        Ok(Shown {
            gesture: g.name.clone(),
            states: g.hmm.n(),
            action: g.action.clone(),
            self_score: g.self_score,
            model: format!(
                "{:08x}",
                crc32fast::hash(&serde_json::to_vec(&g.hmm).expect("models serialise"))
            ),
            auto_learn: g.auto_learn,
            user_fit: g.user_fit(self.bank.fit_streams()),
            reference: g.reference,
            examples,
            examples_total: g.examples.len(),
            next,
        })
    }

    /// One example's readings, at most `points` of them spread evenly over it.
    pub(super) fn example(&self, name: &str, id: u64, points: Option<usize>) -> Result<ExampleReadings, ProtoError> {
        let g = self
            .bank
            .get(name)
            .ok_or_else(|| proto_err(ErrorCode::NotFound, format!("no gesture named {name:?}")))?;
        let e = g
            .examples
            .iter()
            .find(|e| e.id == id)
            .ok_or_else(|| proto_err(ErrorCode::NotFound, format!("{name:?} has no example {id}")))?;
        let rec = e.recording.as_deref();
        let n = rec.map_or(0, Recording::len);
        let chosen: Vec<(f64, &[f64])> = thin(n, points.unwrap_or(DEFAULT_EXAMPLE_POINTS))
            .into_iter()
            .filter_map(|i| rec.map(|r| r.reading(i)))
            .collect();
        Ok(ExampleReadings {
            gesture: g.name.clone(),
            example: e.id,
            origin: e.origin,
            added_ms: e.added_ms,
            readings: n,
            t_ms: chosen.iter().map(|r| r.0).collect(),
            values: chosen.iter().map(|r| hundredths(r.1)).collect(),
        })
    }

    pub(super) fn codebook_info(&self) -> CodebookInfo {
        let c = self.encoder.config();
        let streams: Vec<CodebookStream> = self
            .encoder
            .streams()
            .iter()
            .zip(c.codebook_specs(self.encoder.channels()))
            .map(|(s, spec)| CodebookStream {
                features: spec.features.clone(),
                size: s.codebook.len(),
                dim: s.codebook.dim(),
                distortion: s.distortion(),
                judges_fit: spec.judges_fit,
            })
            .collect();
        CodebookInfo {
            channels: self.encoder.channels(),
            resample_hz: c.resample_hz,
            window: c.window,
            hop: c.hop,
            normalization: c.normalization,
            streams,
            fitted_on: self.codebook_fitted_on(),
        }
    }

    pub(super) fn stats(&self) -> Stats {
        let learning = self.bank.learning();
        Stats {
            counters: self.stats.clone(),
            uptime_s: self.started.elapsed().as_secs_f64(),
            clients: self.clients.len(),
            collectors: self.clients.values().filter(|c| c.role == Role::Collector).count(),
            gestures_known: self.bank.len(),
            queries_open: self.queries.len(),
            streams: self.streams.len(),
            streams_spotted: self.streams_spotted(),
            segmentation: self.bank.segmentation().server_mode(self.config.segmentation),
            bank_generation: self.store.generation(),
            storage_failed: self.store.failed(),
            auto_learn: self.config.auto_learn && self.bank.auto_learn(),
            max_examples: learning.max_examples,
            drift_margin: learning.drift_margin,
            admit_margin: learning.admit_margin,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_keeps_the_ends_and_spreads_the_rest_evenly() {
        assert_eq!(thin(3, 10), vec![0, 1, 2]);
        assert_eq!(thin(0, 10), Vec::<usize>::new());
        assert_eq!(thin(11, 3), vec![0, 5, 10]);
        assert_eq!(thin(10, 2), vec![0, 9]);
        let t = thin(1000, 100);
        assert_eq!((t.len(), t[0], t[99]), (100, 0, 999));
        assert!(t.windows(2).all(|w| (10..=11).contains(&(w[1] - w[0]))), "{t:?}");
    }

    #[test]
    fn hundredths_round_half_away_from_zero() {
        assert_eq!(hundredths(&[1.234, -1.236, 40.0, 0.005]), vec![1.23, -1.24, 40.0, 0.01]);
    }
}
