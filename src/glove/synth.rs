//! Recorded gestures from the synthetic hand, made as the real path makes them: sampled at
//! the glove's rate with timing jitter, and quantised to the glove's 8-bit counts through
//! the default calibration.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::hand::{Performance, Performer, LETTERS, SENSORS};
use super::protocol::Calibration;
use crate::core::recording::Recording;

/// Sampling of a synthetic recording.
#[derive(Clone, Copy, Debug)]
pub struct Sampling {
    /// Readings per second.
    pub rate_hz: f64,
    /// Each reading's time is off by up to this much, ms.
    pub jitter_ms: f64,
}

impl Default for Sampling {
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            jitter_ms: 1.0,
        }
    }
}

/// One performance of `letter`, from rest to rest, as a recording with times from 0.
pub fn perform<R: Rng>(letter: &str, who: &Performer, sampling: Sampling, rng: &mut R) -> Recording {
    let p = Performance::new(letter, who, rng);
    sample(&p, sampling, rng)
}

/// What a fluid performance did, and when: a letter, or `None` for a movement that is no
/// letter.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Performed {
    /// The letter.
    pub letter: Option<String>,
    /// Its first reading's time, ms.
    pub start_ms: f64,
    /// Its last reading's time, ms.
    pub end_ms: f64,
}

/// Letters performed back to back, with no stillness between them, and after about one in
/// `no_letter_every` a movement that is no letter (none when 0): one recording, and what
/// was performed when.
pub fn fluid<R: Rng>(
    letters: &[&str],
    no_letter_every: usize,
    who: &Performer,
    sampling: Sampling,
    rng: &mut R,
) -> (Recording, Vec<Performed>) {
    let mut out = Recording::empty(SENSORS);
    let mut performed = Vec::new();
    let mut add = |p: Performance, letter: Option<String>, out: &mut Recording, rng: &mut R| {
        let take = sample(&p, sampling, rng);
        let offset = out.times().last().map_or(0.0, |t| t + 1000.0 / sampling.rate_hz);
        for (t, v) in take.readings() {
            out.push(t + offset, v);
        }
        performed.push(Performed {
            letter,
            start_ms: offset + take.times()[0],
            end_ms: offset + take.times()[take.len() - 1],
        });
    };
    for letter in letters {
        add(
            Performance::new(letter, who, rng),
            Some(letter.to_string()),
            &mut out,
            rng,
        );
        if no_letter_every > 0 && rng.gen_range(0..no_letter_every) == 0 {
            add(Performance::no_letter(who, rng), None, &mut out, rng);
        }
    }
    (out, performed)
}

/// Samples a planned performance as the glove would, with times from 0.
fn sample<R: Rng>(p: &Performance, sampling: Sampling, rng: &mut R) -> Recording {
    let calibration = Calibration::default_for(SENSORS);
    let period = 1000.0 / sampling.rate_hz;
    let mut rec = Recording::empty(SENSORS);
    let mut raw = Vec::with_capacity(SENSORS);
    let mut angles = Vec::with_capacity(SENSORS);
    let mut last_t = f64::NEG_INFINITY;
    let steps = (p.duration_ms / period).ceil() as usize;
    for i in 0..=steps {
        let t = (i as f64 * period + rng.gen_range(-sampling.jitter_ms..=sampling.jitter_ms)).max(0.0);
        if t <= last_t {
            continue;
        }
        last_t = t;
        let pose = p.at(t, rng);
        raw.clear();
        raw.extend((0..SENSORS).map(|s| calibration.raw(s, pose[s])));
        calibration.angles(&raw, &mut angles);
        rec.push(t, &angles);
    }
    rec
}

/// A labelled corpus: every letter performed `takes` times by each of `performers` people.
pub fn corpus(performers: usize, takes: usize, seed: u64) -> Vec<(String, Recording)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let people: Vec<Performer> = (0..performers).map(|_| Performer::random(&mut rng)).collect();
    let mut out = Vec::new();
    for who in &people {
        for _ in 0..takes {
            for letter in LETTERS {
                out.push((letter.to_string(), perform(letter, who, Sampling::default(), &mut rng)));
            }
        }
    }
    out
}
