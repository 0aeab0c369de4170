//! Scoring detections against the truth: a detection is right when its label is right and
//! it covers at least half of the true gesture (each gesture is found once at most).

use super::stream::Truth;

/// A gesture a spotter reported.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    /// The gesture it named.
    pub label: String,
    /// Where it says the gesture began, ms.
    pub start_ms: f64,
    /// Where it says the gesture ended, ms.
    pub end_ms: f64,
    /// When it was reported, ms of stream time.
    pub at_ms: f64,
}

/// The fraction of a true gesture a detection must cover.
pub const MIN_COVER: f64 = 0.5;

/// Detections scored against the truth.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tally {
    /// Detections made.
    pub detections: usize,
    /// Of them, right.
    pub correct: usize,
    /// Taught gestures in the truth.
    pub truths: usize,
    /// Of each right detection, ms from the gesture's true end to its report.
    pub latencies_ms: Vec<f64>,
}

impl Tally {
    /// Scores `detections` against `truth`.
    pub fn of(truth: &[Truth], detections: &[Detection]) -> Tally {
        let mut found = vec![false; truth.len()];
        let mut tally = Tally {
            detections: detections.len(),
            truths: truth.iter().filter(|t| t.label.is_some()).count(),
            ..Tally::default()
        };
        for d in detections {
            let hit = truth.iter().enumerate().position(|(i, t)| {
                !found[i]
                    && t.label.as_deref() == Some(d.label.as_str())
                    && t.overlap_ms(d.start_ms, d.end_ms) >= MIN_COVER * t.duration_ms()
            });
            if let Some(i) = hit {
                found[i] = true;
                tally.correct += 1;
                tally.latencies_ms.push(d.at_ms - truth[i].end_ms);
            }
        }
        tally
    }

    /// Tallies pooled.
    pub fn sum<'a>(all: impl Iterator<Item = &'a Tally>) -> Tally {
        all.fold(Tally::default(), |mut s, t| {
            s.detections += t.detections;
            s.correct += t.correct;
            s.truths += t.truths;
            s.latencies_ms.extend_from_slice(&t.latencies_ms);
            s
        })
    }

    /// Right detections over all detections (1 when there are none).
    pub fn precision(&self) -> f64 {
        if self.detections == 0 {
            1.0
        } else {
            self.correct as f64 / self.detections as f64
        }
    }

    /// Taught gestures found over all taught gestures.
    pub fn recall(&self) -> f64 {
        self.correct as f64 / self.truths.max(1) as f64
    }

    /// The harmonic mean of precision and recall.
    pub fn f1(&self) -> f64 {
        let (p, r) = (self.precision(), self.recall());
        if p + r == 0.0 {
            0.0
        } else {
            2.0 * p * r / (p + r)
        }
    }

    /// The `q` quantile of the latencies (nearest rank), ms; NaN when nothing was found.
    pub fn latency_ms(&self, q: f64) -> f64 {
        quantile(&self.latencies_ms, q)
    }
}

/// The `q`-quantile of `values` (nearest rank), or NaN when there are none.
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n => v[((q * n as f64).ceil() as usize).clamp(1, n) - 1],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(label: Option<&str>, start_ms: f64, end_ms: f64) -> Truth {
        Truth {
            label: label.map(str::to_string),
            start_ms,
            end_ms,
        }
    }

    fn det(label: &str, start_ms: f64, end_ms: f64, at_ms: f64) -> Detection {
        Detection {
            label: label.into(),
            start_ms,
            end_ms,
            at_ms,
        }
    }

    #[test]
    fn a_detection_counts_with_the_right_label_over_half_the_gesture_once() {
        let t = [
            truth(Some("a"), 0.0, 1000.0),
            truth(Some("b"), 1200.0, 2200.0),
            truth(None, 2400.0, 3000.0),
        ];
        let d = [
            det("a", 400.0, 1100.0, 1150.0),  // 600 of 1000 ms: right
            det("a", 0.0, 1000.0, 1300.0),    // "a" again: found already
            det("a", 1200.0, 2200.0, 2300.0), // wrong label
            det("b", 1800.0, 2250.0, 2350.0), // 400 of 1000 ms: too little
            det("b", 2400.0, 3000.0, 3100.0), // the untaught one
        ];
        let tally = Tally::of(&t, &d);
        assert_eq!((tally.detections, tally.correct, tally.truths), (5, 1, 2));
        assert_eq!(tally.latencies_ms, [150.0]);
        assert_eq!(tally.precision(), 0.2);
        assert_eq!(tally.recall(), 0.5);
        assert!((tally.f1() - 2.0 * 0.2 * 0.5 / 0.7).abs() < 1e-12);
    }

    #[test]
    fn latency_quantiles_are_nearest_rank() {
        let t = Tally {
            latencies_ms: vec![50.0, 10.0, 40.0, 30.0, 20.0],
            ..Tally::default()
        };
        assert_eq!(t.latency_ms(0.5), 30.0);
        assert_eq!(t.latency_ms(0.95), 50.0);
        assert_eq!(t.latency_ms(0.2), 10.0);
        assert!(Tally::default().latency_ms(0.5).is_nan());
    }

    #[test]
    fn quantiles_by_nearest_rank() {
        assert!(quantile(&[], 0.5).is_nan());
        assert_eq!(quantile(&[3.0, 1.0, 2.0], 0.5), 2.0);
        assert_eq!(quantile(&[3.0, 1.0, 2.0], 0.95), 3.0);
        assert_eq!(quantile(&[5.0], 0.0), 5.0);
    }
}
