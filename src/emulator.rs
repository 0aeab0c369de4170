//! `gestured emulate`: a CyberGlove on a pseudo-terminal. It answers the commands a real
//! glove answers, streams records at its own clock's period, and performs letters with the
//! synthetic hand (glove::hand) from a script, at random, or as told on stdin.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::mpsc;
use tokio::time::Instant;
use tokio_serial::SerialPort;

use crate::glove::hand::{Performance, Performer, Pose, LETTERS, REST, SENSORS};
use crate::glove::protocol::{encode_record, Calibration, Record, REBOOT, REINIT, STOP};

/// What the emulator is told to do, from the script or stdin (one JSON object per line).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Command {
    /// Perform a letter.
    Perform(String),
    /// Make a movement that is no letter (`{"no_letter":null}`).
    NoLetter(()),
    /// Keep still this long, ms.
    Pause(f64),
    /// Pull the glove's cable for this long, ms: the pty goes away and comes back.
    Unplug(f64),
    /// Send these bytes as they are (to test a reader against garbage).
    Garbage(Vec<u8>),
}

/// In fluid mode, one in this many random letters is followed by a movement that is no
/// letter.
pub const NO_LETTER_EVERY: usize = 5;

/// The longest pause or unplug a command may ask for, ms (an hour).
pub const MAX_COMMAND_MS: f64 = 3_600_000.0;

impl Command {
    /// Checks that a pause or unplug is a time from 0 to [`MAX_COMMAND_MS`]: a NaN, a
    /// negative or an unbounded one would otherwise reach a timer.
    pub fn check(&self) -> Result<(), CommandError> {
        match *self {
            Command::Pause(ms) | Command::Unplug(ms) if !(0.0..=MAX_COMMAND_MS).contains(&ms) => {
                Err(CommandError::Time(ms))
            }
            Command::Perform(ref letter) => check_letter(letter),
            _ => Ok(()),
        }
    }
}

/// A command the emulator cannot carry out.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CommandError {
    /// A pause or unplug of a time outside 0 to [`MAX_COMMAND_MS`].
    #[error("a pause or unplug must be 0-{MAX_COMMAND_MS} ms, not {0:?}")]
    Time(f64),
    /// A letter the hand cannot perform (and the upper-case one it can, if any).
    #[error("cannot perform {0:?}{hint}; the letters are {letters}", hint = .1.as_ref().map_or(String::new(), |u| format!(" (letters are upper case: {u})")), letters = LETTERS.join(" "))]
    Letter(String, Option<String>),
}

/// Refuses a letter the hand cannot perform, saying which it can.
pub fn check_letter(letter: &str) -> Result<(), CommandError> {
    if crate::glove::hand::shape(letter).is_some() {
        return Ok(());
    }
    let upper = Some(letter.to_uppercase()).filter(|u| crate::glove::hand::shape(u).is_some());
    Err(CommandError::Letter(letter.to_string(), upper))
}

/// One line of the emulator's event output, as JSON.
fn event(kind: &str, field: &str, value: impl serde::Serialize) -> String {
    let mut m = serde_json::Map::new();
    m.insert("event".into(), kind.into());
    m.insert(
        field.into(),
        serde_json::to_value(value).expect("plain values serialise"),
    );
    serde_json::Value::Object(m).to_string()
}

/// Emulator settings.
#[derive(Clone, Debug)]
pub struct EmulatorConfig {
    /// A symlink to the pty's path, kept pointing at it across unplugs.
    pub link: Option<PathBuf>,
    /// Letters to perform, in order.
    pub script: Vec<String>,
    /// Then this many random letters.
    pub random: usize,
    /// Seed of the performer and every performance.
    pub seed: u64,
    /// Stillness between letters, ms.
    pub pause_ms: f64,
    /// Sensors: 18 or 22 (only 22 performs letters).
    pub sensors: usize,
    /// Exit when the script is done (else keep still and keep answering).
    pub exit_when_done: bool,
    /// Perform the letters back to back, with no pause between them, and after about one in
    /// five random ones a movement that is no letter.
    pub fluid: bool,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            link: None,
            script: Vec::new(),
            random: 0,
            seed: 1,
            pause_ms: 1000.0,
            sensors: SENSORS,
            exit_when_done: false,
            fluid: false,
        }
    }
}

/// The glove's settable state.
struct Glove {
    streaming: bool,
    period: Duration,
    timestamps: bool,
    status: bool,
}

/// What the hand is doing.
struct Hand {
    performer: Performer,
    rng: ChaCha8Rng,
    queue: VecDeque<Command>,
    current: Option<(Performance, Instant, Option<String>)>,
    still_until: Instant,
    pose: Pose,
    /// Whether a reader has asked the glove for data: performances wait for it, or the
    /// first letters of a script would be performed to nobody.
    heard: bool,
}

impl Hand {
    /// A reader asked for data (a record, or streaming): the queued letters may begin,
    /// after a moment of rest for the reader to see.
    fn asked(&mut self) {
        if !self.heard {
            self.heard = true;
            self.still_until = self.still_until.max(Instant::now() + Duration::from_millis(500));
        }
    }

    /// The pose now, starting queued performances when the hand is free.
    fn pose(&mut self, now: Instant, events: &mut Vec<String>) -> Pose {
        loop {
            if let Some((p, start, letter)) = &self.current {
                let t = (now - *start).as_secs_f64() * 1e3;
                if t <= p.duration_ms {
                    self.pose = p.at(t, &mut self.rng);
                    return self.pose;
                }
                events.push(event("done", "letter", letter));
                self.current = None;
            }
            if now < self.still_until || !self.heard {
                break;
            }
            match self.queue.front() {
                Some(Command::Perform(letter)) => {
                    let letter = letter.clone();
                    self.queue.pop_front();
                    if crate::glove::hand::shape(&letter).is_none() {
                        events.push(event("error", "message", format!("unknown letter {letter:?}")));
                        continue;
                    }
                    let p = Performance::new(&letter, &self.performer, &mut self.rng);
                    events.push(event("perform", "letter", &letter));
                    self.current = Some((p, now, Some(letter)));
                }
                Some(Command::NoLetter(())) => {
                    self.queue.pop_front();
                    let p = Performance::no_letter(&self.performer, &mut self.rng);
                    events.push(event("perform", "letter", serde_json::Value::Null));
                    self.current = Some((p, now, None));
                }
                Some(Command::Pause(ms)) => {
                    self.still_until = now + Duration::from_secs_f64(ms.max(0.0) / 1e3);
                    self.queue.pop_front();
                }
                _ => break,
            }
        }
        // At rest: the performer's rest posture, with sensor noise.
        let mut pose = REST;
        for (i, p) in pose.iter_mut().enumerate() {
            *p += self.performer.offset[i] + self.performer.noise * (self.rng.gen::<f64>() - 0.5) * 2.0;
        }
        self.pose = pose;
        pose
    }
}

/// Runs the emulator until the script is done (when asked to exit then) or stdin closes
/// with nothing left to do. `commands` carries stdin's commands; `announce` gets the pty
/// path and events (JSON lines) for the user.
pub async fn run(
    config: EmulatorConfig,
    mut commands: mpsc::Receiver<Command>,
    announce: mpsc::UnboundedSender<String>,
) -> anyhow::Result<()> {
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let performer = Performer::random(&mut rng);
    let mut queue: VecDeque<Command> = VecDeque::new();
    let mut letters: Vec<String> = config.script.clone();
    letters.extend((0..config.random).map(|_| LETTERS[rng.gen_range(0..LETTERS.len())].to_string()));
    let scripted = config.script.len();
    for (i, l) in letters.into_iter().enumerate() {
        queue.push_back(Command::Perform(l));
        if !config.fluid {
            queue.push_back(Command::Pause(config.pause_ms));
        } else if i >= scripted && rng.gen_range(0..NO_LETTER_EVERY) == 0 {
            queue.push_back(Command::NoLetter(()));
        }
    }
    let mut hand = Hand {
        performer,
        rng,
        queue,
        current: None,
        still_until: Instant::now() + Duration::from_millis(500),
        pose: REST,
        heard: false,
    };
    let calibration = Calibration::default_for(config.sensors);
    let mut glove = Glove {
        streaming: false,
        period: Duration::from_millis(10),
        timestamps: false,
        status: false,
    };
    let started = Instant::now();
    loop {
        let (mut master, slave) = tokio_serial::SerialStream::pair()?;
        let path = slave.name().unwrap_or_default();
        if let Some(link) = &config.link {
            let _ = std::fs::remove_file(link);
            std::os::unix::fs::symlink(&path, link)?;
        }
        let _ = announce.send(event("pty", "path", &path));
        let unplug = serve_pty(
            &mut master,
            &config,
            &mut glove,
            &mut hand,
            &mut commands,
            &announce,
            &calibration,
            started,
        )
        .await?;
        // Dropping both ends makes the collector's reads fail, as a pulled cable would.
        drop(slave);
        drop(master);
        match unplug {
            Some(ms) => {
                let _ = announce.send(event("unplugged", "ms", ms));
                if let Some(link) = &config.link {
                    let _ = std::fs::remove_file(link);
                }
                tokio::time::sleep(Duration::from_secs_f64(ms.max(0.0) / 1e3)).await;
            }
            None => return Ok(()),
        }
    }
}

/// Serves one pty until an unplug (returns its length) or the end.
#[allow(clippy::too_many_arguments)]
async fn serve_pty(
    master: &mut tokio_serial::SerialStream,
    config: &EmulatorConfig,
    glove: &mut Glove,
    hand: &mut Hand,
    commands: &mut mpsc::Receiver<Command>,
    announce: &mpsc::UnboundedSender<String>,
    calibration: &Calibration,
    started: Instant,
) -> anyhow::Result<Option<f64>> {
    let mut buf = [0u8; 256];
    let mut pending: Vec<u8> = Vec::new();
    let mut next_sample = Instant::now();
    let mut events = Vec::new();
    let mut stdin_open = true;
    loop {
        if let Some(Command::Unplug(ms)) = hand.queue.front() {
            let ms = *ms;
            hand.queue.pop_front();
            return Ok(Some(ms));
        }
        if let Some(Command::Garbage(bytes)) = hand.queue.front() {
            let bytes = bytes.clone();
            hand.queue.pop_front();
            master.write_all(&bytes).await?;
        }
        let idle = hand.queue.is_empty() && hand.current.is_none() && Instant::now() >= hand.still_until;
        if idle && config.exit_when_done && !stdin_open {
            return Ok(None);
        }
        let wake = if glove.streaming {
            next_sample
        } else {
            Instant::now() + Duration::from_millis(50)
        };
        tokio::select! {
            read = master.read(&mut buf) => {
                match read {
                    Ok(0) | Err(_) => {
                        // No reader on the other end yet: wait and try again.
                        tokio::time::sleep(Duration::from_millis(20)).await;
                    }
                    Ok(n) => {
                        pending.extend_from_slice(&buf[..n]);
                        let replies = answer(&mut pending, glove, hand, calibration, started, &mut events);
                        master.write_all(&replies).await?;
                        // A polled record can start or end a letter too.
                        for e in events.drain(..) {
                            let _ = announce.send(e);
                        }
                    }
                }
            }
            cmd = commands.recv(), if stdin_open => match cmd {
                Some(c) => hand.queue.push_back(c),
                None => stdin_open = false,
            },
            _ = tokio::time::sleep_until(wake) => {
                if glove.streaming && Instant::now() >= next_sample {
                    next_sample += glove.period;
                    // Do not try to catch up after a stall: keep the period.
                    if next_sample < Instant::now() {
                        next_sample = Instant::now() + glove.period;
                    }
                    let bytes = record(b'S', glove, hand, calibration, started, &mut events);
                    master.write_all(&bytes).await?;
                } else {
                    hand.pose(Instant::now(), &mut events);
                }
                for e in events.drain(..) {
                    let _ = announce.send(e);
                }
                if idle && config.exit_when_done && hand.queue.is_empty() && !stdin_open {
                    return Ok(None);
                }
            }
        }
    }
}

fn record(
    head: u8,
    glove: &Glove,
    hand: &mut Hand,
    calibration: &Calibration,
    started: Instant,
    events: &mut Vec<String>,
) -> Vec<u8> {
    let pose = hand.pose(Instant::now(), events);
    let values: Vec<u8> = (0..calibration.gain.len())
        .map(|s| calibration.raw(s, pose[s.min(SENSORS - 1)]))
        .collect();
    let r = Record {
        head,
        values,
        timestamp: glove.timestamps.then(|| (started.elapsed().as_millis() as u32).max(1)),
        status: glove.status.then_some(0x81),
    };
    encode_record(&r)
}

/// Consumes complete commands from `pending` and returns the glove's replies; the events
/// of the hand's moves they sample go to `events`.
fn answer(
    pending: &mut Vec<u8>,
    glove: &mut Glove,
    hand: &mut Hand,
    calibration: &Calibration,
    started: Instant,
    events: &mut Vec<String>,
) -> Vec<u8> {
    let mut out = Vec::new();
    while let Some(&c) = pending.first() {
        // Bytes each command needs, including its letter.
        let need = match c {
            b'?' => 2,
            b'T' => 5,
            b'D' | b'U' | b'F' | b'J' | b'L' | b'W' | b'Y' | b'N' | b'B' => 2,
            b'M' | b'P' => 4,
            b'^' => 2,
            _ => 1,
        };
        if pending.len() < need {
            break;
        }
        let cmd: Vec<u8> = pending.drain(..need).collect();
        match cmd[0] {
            b'G' => {
                hand.asked();
                out.extend(record(b'G', glove, hand, calibration, started, events));
            }
            b'S' => {
                hand.asked();
                glove.streaming = true;
            }
            STOP => glove.streaming = false,
            b'^' if cmd[1] == b'c' || cmd[1] == b'C' => glove.streaming = false,
            b'?' => match cmd[1] {
                b'S' => out.extend_from_slice(&[b'?', b'S', calibration.gain.len() as u8, 0]),
                b'G' => out.extend_from_slice(&[b'?', b'G', 3, 0]),
                b'R' => out.extend_from_slice(&[b'?', b'R', 1, 0]),
                b'V' => out.extend_from_slice(b"?V2.0\0"),
                b'i' => out.extend_from_slice(b"?igestured emulated CyberGlove\0"),
                other => out.extend_from_slice(&[b'?', other, b'e', 0]),
            },
            b'T' => {
                let w1 = u16::from_be_bytes([cmd[1], cmd[2]]) as f64;
                let w2 = u16::from_be_bytes([cmd[3], cmd[4]]) as f64;
                let seconds = w1 * w2 / 115_200.0;
                if seconds > 0.0 {
                    glove.period = Duration::from_secs_f64(seconds.clamp(0.002, 10.0));
                }
                out.extend_from_slice(&[b'T', 0]);
            }
            b'D' => {
                glove.timestamps = cmd[1] != 0 && cmd[1] != b'0';
                out.extend_from_slice(&[b'D', 0]);
            }
            b'U' => {
                glove.status = cmd[1] != 0 && cmd[1] != b'0';
                out.extend_from_slice(&[b'U', 0]);
            }
            b'F' | b'J' | b'L' | b'W' | b'Y' | b'N' | b'B' | b'M' | b'P' => out.extend_from_slice(&[cmd[0], 0]),
            REINIT => out.extend_from_slice(&[REINIT, 0]),
            REBOOT => {
                glove.streaming = false;
                out.extend_from_slice(&[REBOOT, b'\r', b'\n', 0]);
            }
            _ => {} // unknown bytes are ignored, as a glove would
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_are_json_whatever_they_carry() {
        let letter = "Z\"}\n{\u{1}";
        for line in [
            event("error", "message", format!("unknown letter {letter:?}")),
            event("perform", "letter", letter),
            event("unplugged", "ms", 2.5),
        ] {
            let v: serde_json::Value = serde_json::from_str(&line).expect(&line);
            assert!(v["event"].is_string() && !line.contains('\n'), "{line}");
        }
    }

    #[test]
    fn pauses_and_unplugs_must_be_times_a_timer_can_take() {
        for ms in [0.0, 500.0, MAX_COMMAND_MS] {
            assert_eq!(Command::Pause(ms).check(), Ok(()));
            assert_eq!(Command::Unplug(ms).check(), Ok(()));
        }
        for ms in [f64::NAN, -1.0, f64::INFINITY, 1e300] {
            assert!(Command::Pause(ms).check().is_err(), "{ms}");
            assert!(Command::Unplug(ms).check().is_err(), "{ms}");
        }
    }

    #[test]
    fn a_letter_the_hand_cannot_perform_is_refused_with_a_hint() {
        assert_eq!(Command::Perform("A".into()).check(), Ok(()));
        let e = Command::Perform("Z".into()).check().unwrap_err();
        assert_eq!(e, CommandError::Letter("Z".into(), None));
        assert!(e.to_string().contains("the letters are A B C"), "{e}");
        let e = Command::Perform("w".into()).check().unwrap_err();
        assert_eq!(e, CommandError::Letter("w".into(), Some("W".into())));
        assert!(e.to_string().contains("upper case: W"), "{e}");
    }
}
