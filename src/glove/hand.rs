//! A synthetic hand: the paper's 14 sign-language letters as joint-angle shapes on the
//! 22-sensor CyberGlove, and a performer that makes them with human variation.
//!
//! A performance moves from the rest posture into the letter's shape, holds it, and goes
//! back, with stillness between letters. What varies, and how much (all seeded):
//!
//! - per performer: a posture offset on every sensor (±4°), a personal amplitude (±8%) and a
//!   personal tempo (±15%);
//! - per performance: duration of each phase (±30%), amplitude of each finger (±10%), each
//!   finger starting a little early or late (±60 ms), a small overshoot or undershoot of the
//!   held shape (±6°), and a slow drift while holding;
//! - per reading: sensor noise (σ = 0.8°) and the glove's 8-bit quantisation.
//!
//! Neighbouring letters are close on purpose (U and K differ mainly in spread and thumb,
//! E and M in the finger over the thumb, A and I in one finger), so that one example is not
//! always enough.

use rand::Rng;

/// Sensors of the 22-sensor glove, in wire order.
pub const SENSORS: usize = 22;

/// The paper's 14 letters.
pub const LETTERS: [&str; 14] = ["A", "B", "C", "D", "E", "F", "G", "I", "K", "L", "M", "U", "W", "Y"];

/// Sensor names in wire order (CYBERGLOVE.md).
pub const SENSOR_NAMES: [&str; SENSORS] = [
    "thumb_rotation",
    "thumb_mcp",
    "thumb_ip",
    "thumb_index_abduction",
    "index_mcp",
    "index_pip",
    "index_dip",
    "middle_mcp",
    "middle_pip",
    "middle_dip",
    "middle_index_abduction",
    "ring_mcp",
    "ring_pip",
    "ring_dip",
    "ring_middle_abduction",
    "pinky_mcp",
    "pinky_pip",
    "pinky_dip",
    "pinky_ring_abduction",
    "palm_arch",
    "wrist_pitch",
    "wrist_yaw",
];

/// Joint angles, degrees, in wire order.
pub type Pose = [f64; SENSORS];

/// The hand at rest: slightly curled, relaxed.
pub const REST: Pose = [
    20.0, 15.0, 10.0, 15.0, // thumb
    20.0, 25.0, 15.0, // index
    20.0, 25.0, 15.0, 8.0, // middle
    22.0, 28.0, 15.0, 8.0, // ring
    25.0, 30.0, 15.0, 10.0, // pinky
    10.0, 0.0, 0.0, // palm, wrist
];

/// Finger curled into a fist: MCP, PIP, DIP.
const FIST: [f64; 3] = [85.0, 100.0, 65.0];
/// Finger straight.
const STRAIGHT: [f64; 3] = [0.0, 5.0, 0.0];

#[allow(clippy::too_many_arguments)]
fn pose(
    thumb: [f64; 4],
    index: [f64; 3],
    middle: [f64; 3],
    ring: [f64; 3],
    pinky: [f64; 3],
    spread: [f64; 3],
    palm: f64,
    wrist: [f64; 2],
) -> Pose {
    [
        thumb[0], thumb[1], thumb[2], thumb[3], index[0], index[1], index[2], middle[0], middle[1], middle[2],
        spread[0], ring[0], ring[1], ring[2], spread[1], pinky[0], pinky[1], pinky[2], spread[2], palm, wrist[0],
        wrist[1],
    ]
}

/// The held shape of a letter, or `None` for a name that is not one of the 14.
pub fn shape(letter: &str) -> Option<Pose> {
    // Thumb: rotation, MCP, IP, thumb-index abduction.
    let thumb_across = [60.0, 45.0, 30.0, 10.0];
    let thumb_side = [10.0, 10.0, 5.0, 20.0];
    let p = match letter {
        "A" => pose(thumb_side, FIST, FIST, FIST, FIST, [0.0, 0.0, 0.0], 15.0, [0.0, 0.0]),
        "B" => pose(
            [70.0, 55.0, 35.0, 5.0],
            STRAIGHT,
            STRAIGHT,
            STRAIGHT,
            STRAIGHT,
            [0.0, 0.0, 0.0],
            5.0,
            [0.0, 0.0],
        ),
        "C" => pose(
            [40.0, 20.0, 30.0, 45.0],
            [40.0, 55.0, 35.0],
            [40.0, 55.0, 35.0],
            [40.0, 55.0, 35.0],
            [40.0, 55.0, 35.0],
            [5.0, 5.0, 5.0],
            25.0,
            [0.0, 10.0],
        ),
        "D" => pose(
            [50.0, 35.0, 35.0, 15.0],
            STRAIGHT,
            [55.0, 90.0, 50.0],
            [55.0, 90.0, 50.0],
            [55.0, 90.0, 50.0],
            [0.0, 0.0, 0.0],
            30.0,
            [0.0, 0.0],
        ),
        "E" => pose(
            [65.0, 50.0, 55.0, 5.0],
            [35.0, 100.0, 80.0],
            [35.0, 100.0, 80.0],
            [35.0, 100.0, 80.0],
            [35.0, 100.0, 80.0],
            [0.0, 0.0, 0.0],
            20.0,
            [0.0, 0.0],
        ),
        "F" => pose(
            [40.0, 30.0, 35.0, 25.0],
            [50.0, 60.0, 40.0],
            STRAIGHT,
            STRAIGHT,
            STRAIGHT,
            [15.0, 15.0, 15.0],
            15.0,
            [0.0, 0.0],
        ),
        "G" => pose(
            [10.0, 0.0, 0.0, 35.0],
            STRAIGHT,
            FIST,
            FIST,
            FIST,
            [0.0, 0.0, 0.0],
            10.0,
            [-10.0, 45.0],
        ),
        "I" => pose(
            thumb_across,
            FIST,
            FIST,
            FIST,
            STRAIGHT,
            [0.0, 0.0, 15.0],
            20.0,
            [0.0, 0.0],
        ),
        "K" => pose(
            [35.0, 15.0, 10.0, 30.0],
            STRAIGHT,
            STRAIGHT,
            FIST,
            FIST,
            [25.0, 0.0, 0.0],
            15.0,
            [0.0, 0.0],
        ),
        "L" => pose(
            [0.0, 0.0, 0.0, 75.0],
            STRAIGHT,
            FIST,
            FIST,
            FIST,
            [0.0, 0.0, 0.0],
            10.0,
            [0.0, 0.0],
        ),
        "M" => pose(
            [75.0, 60.0, 40.0, 0.0],
            [75.0, 85.0, 55.0],
            [75.0, 85.0, 55.0],
            [75.0, 85.0, 55.0],
            FIST,
            [0.0, 0.0, 0.0],
            25.0,
            [0.0, 0.0],
        ),
        "U" => pose(
            thumb_across,
            STRAIGHT,
            STRAIGHT,
            FIST,
            FIST,
            [0.0, 0.0, 0.0],
            15.0,
            [0.0, 0.0],
        ),
        "W" => pose(
            thumb_across,
            STRAIGHT,
            STRAIGHT,
            STRAIGHT,
            FIST,
            [15.0, 15.0, 0.0],
            15.0,
            [0.0, 0.0],
        ),
        "Y" => pose(
            [0.0, 0.0, 0.0, 65.0],
            FIST,
            FIST,
            FIST,
            STRAIGHT,
            [0.0, 0.0, 25.0],
            15.0,
            [0.0, 0.0],
        ),
        _ => return None,
    };
    Some(p)
}

/// Which finger each sensor belongs to (0 thumb .. 4 pinky, 5 palm and wrist), so that a
/// finger's joints move together.
const FINGER: [usize; SENSORS] = [0, 0, 0, 0, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5];

/// One person's way of making gestures.
#[derive(Clone, Debug)]
pub struct Performer {
    /// Added to every reading, degrees.
    pub offset: Pose,
    /// Scales how far the hand moves from rest.
    pub amplitude: f64,
    /// Scales how long each phase takes.
    pub tempo: f64,
    /// Sensor noise, degrees (σ).
    pub noise: f64,
}

impl Performer {
    /// A performer drawn at random.
    pub fn random<R: Rng>(rng: &mut R) -> Self {
        let mut offset = [0.0; SENSORS];
        offset.iter_mut().for_each(|o| *o = rng.gen_range(-4.0..4.0));
        Self {
            offset,
            amplitude: rng.gen_range(0.92..1.08),
            tempo: rng.gen_range(0.85..1.15),
            noise: 0.8,
        }
    }

    /// A performer with no offset, unit amplitude and tempo, and no noise.
    pub fn ideal() -> Self {
        Self {
            offset: [0.0; SENSORS],
            amplitude: 1.0,
            tempo: 1.0,
            noise: 0.0,
        }
    }
}

/// A planned performance of one letter: angles as a function of time from its start.
#[derive(Clone, Debug)]
pub struct Performance {
    rest: Pose,
    target: Pose,
    /// Per finger: time the move in starts, ms.
    start: [f64; 6],
    rise_ms: f64,
    hold_ms: f64,
    fall_ms: f64,
    drift: Pose,
    noise: f64,
    /// Total length, ms.
    pub duration_ms: f64,
}

/// Smooth 0 → 1 over [0, 1] (cosine ease), clamped outside.
fn ease(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    0.5 - 0.5 * (std::f64::consts::PI * x).cos()
}

impl Performance {
    /// Plans a performance of `letter` by `who`.
    ///
    /// # Panics
    /// If `letter` is not one of [`LETTERS`].
    pub fn new<R: Rng>(letter: &str, who: &Performer, rng: &mut R) -> Self {
        Self::towards(shape(letter).expect("one of the 14 letters"), who, rng)
    }

    /// Plans a movement that is no letter: to a pose halfway between two letters' shapes,
    /// each sensor from either at random, and back (what a hand does between signs, or
    /// fidgeting).
    pub fn no_letter<R: Rng>(who: &Performer, rng: &mut R) -> Self {
        let a = shape(LETTERS[rng.gen_range(0..LETTERS.len())]).expect("a letter");
        let b = shape(LETTERS[rng.gen_range(0..LETTERS.len())]).expect("a letter");
        let pose: Pose = std::array::from_fn(|i| {
            let w: f64 = rng.gen_range(0.2..0.8);
            REST[i] + w * (if rng.gen_bool(0.5) { a[i] } else { b[i] } - REST[i])
        });
        Self::towards(pose, who, rng)
    }

    fn towards<R: Rng>(shape: Pose, who: &Performer, rng: &mut R) -> Self {
        let mut rest = REST;
        let mut target = [0.0; SENSORS];
        let finger_amp: [f64; 6] = std::array::from_fn(|_| rng.gen_range(0.9..1.1));
        for i in 0..SENSORS {
            rest[i] += who.offset[i];
            let delta = (shape[i] - REST[i]) * who.amplitude * finger_amp[FINGER[i]];
            target[i] = rest[i] + delta + rng.gen_range(-6.0..6.0);
        }
        let phase = |base: f64, rng: &mut R| base * who.tempo * rng.gen_range(0.7..1.3);
        let rise_ms = phase(400.0, rng);
        let hold_ms = phase(300.0, rng);
        let fall_ms = phase(400.0, rng);
        let start: [f64; 6] = std::array::from_fn(|_| rng.gen_range(0.0..120.0));
        let drift: Pose = std::array::from_fn(|_| rng.gen_range(-3.0..3.0));
        let duration_ms = 120.0 + rise_ms + hold_ms + fall_ms + 120.0;
        Self {
            rest,
            target,
            start,
            rise_ms,
            hold_ms,
            fall_ms,
            drift,
            noise: who.noise,
            duration_ms,
        }
    }

    /// The hand at `t` ms after the start (noise included).
    pub fn at<R: Rng>(&self, t: f64, rng: &mut R) -> Pose {
        let mut out = [0.0; SENSORS];
        for i in 0..SENSORS {
            let t0 = self.start[FINGER[i]];
            let up = ease((t - t0) / self.rise_ms);
            let down = ease((t - t0 - self.rise_ms - self.hold_ms) / self.fall_ms);
            let hold = ((t - t0 - self.rise_ms) / self.hold_ms).clamp(0.0, 1.0);
            let level = up * (1.0 - down);
            let target = self.target[i] + self.drift[i] * hold;
            out[i] = self.rest[i] + (target - self.rest[i]) * level + self.noise * normal(rng);
        }
        out
    }
}

/// One draw from N(0, 1) by Box-Muller.
fn normal<R: Rng>(rng: &mut R) -> f64 {
    let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
    let u2: f64 = rng.gen::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn every_letter_has_a_distinct_shape() {
        let shapes: Vec<Pose> = LETTERS.iter().map(|l| shape(l).unwrap()).collect();
        for i in 0..shapes.len() {
            for j in 0..i {
                let d: f64 = shapes[i].iter().zip(&shapes[j]).map(|(a, b)| (a - b).abs()).sum();
                assert!(d > 40.0, "{} and {} are too alike ({d})", LETTERS[i], LETTERS[j]);
            }
        }
        assert!(shape("Z").is_none());
    }

    #[test]
    fn a_performance_starts_and_ends_at_rest_and_holds_the_shape() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let who = Performer::ideal();
        let p = Performance::new("L", &who, &mut rng);
        let begin = p.at(0.0, &mut rng);
        let end = p.at(p.duration_ms, &mut rng);
        let middle = p.at(120.0 + p.rise_ms + p.hold_ms / 2.0 + 60.0, &mut rng);
        for i in 0..SENSORS {
            assert!((begin[i] - REST[i]).abs() < 1e-9);
            assert!((end[i] - REST[i]).abs() < 1e-9);
        }
        // Thumb abduction is L's big move.
        assert!(middle[3] > 55.0, "{middle:?}");
    }
}
