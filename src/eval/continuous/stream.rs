//! Continuous streams made of takes: one after another with no stillness, each joined to
//! the next by a short movement from its last posture to the next one's first.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::core::recording::Recording;

/// Where a gesture is in a continuous stream.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// Its label; `None` for a movement that no one taught (it must be rejected).
    pub label: Option<String>,
    /// Its first reading's time, ms.
    pub start_ms: f64,
    /// Its last reading's time, ms.
    pub end_ms: f64,
}

impl Truth {
    /// How long it lasts, ms.
    pub fn duration_ms(&self) -> f64 {
        self.end_ms - self.start_ms
    }

    /// How much of it `[from_ms, to_ms]` covers, ms.
    pub fn overlap_ms(&self, from_ms: f64, to_ms: f64) -> f64 {
        (self.end_ms.min(to_ms) - self.start_ms.max(from_ms)).max(0.0)
    }
}

/// A continuous recording and where its gestures are.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Continuous {
    /// The readings.
    pub recording: Recording,
    /// Its gestures in order.
    pub truth: Vec<Truth>,
}

/// The shortest and longest joining movement, ms.
pub const JOIN_MS: (f64, f64) = (100.0, 400.0);

/// The median time between a take's readings, ms (10 ms for a take of one reading).
fn interval_ms(r: &Recording) -> f64 {
    let mut d: Vec<f64> = r.times().windows(2).map(|w| w[1] - w[0]).collect();
    d.sort_by(f64::total_cmp);
    d.get(d.len() / 2).copied().filter(|&x| x > 0.0).unwrap_or(10.0)
}

/// Joins `takes` (each with its label, or `None`) into one stream: between two takes, a
/// movement lasting a random time in [`JOIN_MS`] eases from the last reading of one to the
/// first of the next, sampled at the first one's median interval.
///
/// # Panics
/// If the takes do not all have one channel count.
pub fn join<R: Rng>(takes: &[(&Recording, Option<String>)], rng: &mut R) -> Continuous {
    let channels = takes.first().map_or(1, |(r, _)| r.channels());
    let mut out = Recording::empty(channels);
    let mut truth = Vec::new();
    let mut value = vec![0.0; channels];
    for (i, (take, label)) in takes.iter().enumerate() {
        assert_eq!(take.channels(), channels, "takes of one channel count");
        if take.is_empty() {
            continue;
        }
        let first_t = take.times()[0];
        let offset = match out.times().last() {
            None => -first_t,
            Some(&last_t) => {
                let prev = &takes[i - 1].0;
                let step = interval_ms(prev);
                let join = rng.gen_range(JOIN_MS.0..=JOIN_MS.1).max(step);
                let from = out.reading(out.len() - 1).1.to_vec();
                let to = take.reading(0).1;
                let mut t = step;
                while t < join {
                    // Smoothstep: the hand speeds up and slows down as a real one does.
                    let s = t / join;
                    let w = s * s * (3.0 - 2.0 * s);
                    for ((v, a), b) in value.iter_mut().zip(&from).zip(to) {
                        *v = a + (b - a) * w;
                    }
                    out.push(last_t + t, &value);
                    t += step;
                }
                last_t + join - first_t
            }
        };
        for (t, v) in take.readings() {
            out.push(t + offset, v);
        }
        truth.push(Truth {
            label: label.clone(),
            start_ms: first_t + offset,
            end_ms: take.times()[take.len() - 1] + offset,
        });
    }
    Continuous { recording: out, truth }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn take(t0: f64, values: &[f64]) -> Recording {
        let t = (0..values.len()).map(|i| t0 + 50.0 * i as f64).collect();
        Recording::new(1, t, values.to_vec()).expect("valid")
    }

    #[test]
    fn takes_are_joined_by_a_movement_that_eases_from_one_to_the_next() {
        let (a, b) = (take(0.0, &[0.0, 1.0, 2.0]), take(500.0, &[10.0, 11.0]));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let c = join(&[(&a, Some("a".into())), (&b, None)], &mut rng);
        let t = c.recording.times();
        assert!(t.windows(2).all(|w| w[1] > w[0]), "time goes forward: {t:?}");
        assert_eq!(c.truth[0].start_ms, 0.0);
        assert_eq!(c.truth[0].end_ms, 100.0);
        let join_ms = c.truth[1].start_ms - c.truth[0].end_ms;
        assert!((JOIN_MS.0..=JOIN_MS.1).contains(&join_ms), "{join_ms}");
        assert_eq!(c.truth[1].end_ms - c.truth[1].start_ms, 50.0);
        assert_eq!(c.truth[1].label, None);
        // The joining readings rise from 2 to 10, every 50 ms.
        let joining: Vec<f64> = c
            .recording
            .readings()
            .filter(|(t, _)| *t > 100.0 && *t < c.truth[1].start_ms)
            .map(|(_, v)| v[0])
            .collect();
        assert_eq!(joining.len(), ((join_ms - 1e-9) / 50.0).floor() as usize);
        assert!(joining.windows(2).all(|w| w[1] > w[0]) && joining.iter().all(|&v| v > 2.0 && v < 10.0));
        assert_eq!(c.recording.len(), 5 + joining.len());
    }
}
