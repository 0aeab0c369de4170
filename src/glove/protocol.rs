//! The CyberGlove serial protocol (CYBERGLOVE.md), both sides, as pure byte handling:
//! a record parser that resynchronises on the 0x00 terminator, record encoding for the
//! emulator, and the commands.

/// Stop streaming (^C).
pub const STOP: u8 = 0x03;
/// Re-initialise (^I).
pub const REINIT: u8 = 0x09;
/// Reboot (^R).
pub const REBOOT: u8 = 0x12;

/// One sample record.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Record {
    /// `G` (polled) or `S` (streamed).
    pub head: u8,
    /// Raw sensor bytes, 1..=255.
    pub values: Vec<u8>,
    /// The glove's own timestamp, when `D` is on.
    pub timestamp: Option<u32>,
    /// The status byte, when `U` is on (0x80 | 0x01 glove in | 0x02 switch | 0x04 light).
    pub status: Option<u8>,
}

/// What one 0x00-terminated frame turned out to be.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Frame {
    /// A good record.
    Record(Record),
    /// A record that reported an error: `s` sampling too fast, `g` glove unplugged.
    GloveError(u8),
    /// A reply to a command or query: the bytes before the terminator.
    Reply(Vec<u8>),
    /// A frame of the wrong length or with a bad head: truncated or garbage.
    Bad(usize),
}

/// Counts of what the parser saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ParseStats {
    /// Good records.
    pub records: u64,
    /// Truncated or garbled frames skipped.
    pub bad: u64,
    /// Error records (`e s`, `e g`).
    pub glove_errors: u64,
    /// Bytes dropped because a frame grew past any valid length.
    pub overflow_bytes: u64,
}

/// Incremental record parser for a glove of `sensors` sensors.
#[derive(Clone, Debug)]
pub struct RecordParser {
    sensors: usize,
    timestamp: bool,
    status: bool,
    buf: Vec<u8>,
    stats: ParseStats,
}

impl RecordParser {
    /// A parser for records of `sensors` values, with the timestamp (`D`) and status (`U`)
    /// options as set on the glove.
    pub fn new(sensors: usize, timestamp: bool, status: bool) -> Self {
        Self {
            sensors,
            timestamp,
            status,
            buf: Vec::with_capacity(64),
            stats: ParseStats::default(),
        }
    }

    /// Sensors per record.
    pub fn sensors(&self) -> usize {
        self.sensors
    }

    /// Counters so far.
    pub fn stats(&self) -> ParseStats {
        self.stats
    }

    fn record_len(&self) -> usize {
        1 + self.sensors + if self.timestamp { 5 } else { 0 } + usize::from(self.status)
    }

    /// Feeds bytes; calls `out` with every frame they complete.
    pub fn push(&mut self, bytes: &[u8], mut out: impl FnMut(Frame)) {
        // Longest legal frame: a record plus an error pair; beyond that it is garbage.
        let limit = self.record_len() + 3;
        for &b in bytes {
            if b != 0 {
                if self.buf.len() >= limit {
                    self.stats.overflow_bytes += 1;
                    continue;
                }
                self.buf.push(b);
                continue;
            }
            let frame = self.classify();
            self.buf.clear();
            match &frame {
                Frame::Record(_) => self.stats.records += 1,
                Frame::GloveError(_) => self.stats.glove_errors += 1,
                Frame::Bad(_) => self.stats.bad += 1,
                Frame::Reply(_) => {}
            }
            out(frame);
        }
    }

    fn classify(&self) -> Frame {
        let f = &self.buf[..];
        let n = self.record_len();
        // An error pair at the end: "e s" / "e g", with or without the space.
        let error = match f {
            [.., b'e', k @ (b's' | b'g')] | [.., b'e', b' ', k @ (b's' | b'g')] => Some(*k),
            _ => None,
        };
        if let Some(k) = error {
            return Frame::GloveError(k);
        }
        match f.first() {
            Some(b'G' | b'S') if f.len() == n => {
                let values = f[1..1 + self.sensors].to_vec();
                let mut at = 1 + self.sensors;
                let timestamp = self.timestamp.then(|| {
                    let t = decode_timestamp(&f[at..at + 5]);
                    at += 5;
                    t
                });
                let status = self.status.then(|| f[at]);
                Frame::Record(Record {
                    head: f[0],
                    values,
                    timestamp,
                    status,
                })
            }
            Some(b'?') | Some(b'T' | b'U' | b'D' | b'B' | b'M' | b'N' | b'P' | b'F' | b'J' | b'L' | b'W' | b'Y')
                if f.len() < n =>
            {
                Frame::Reply(f.to_vec())
            }
            Some(&REINIT) | Some(&REBOOT) => Frame::Reply(f.to_vec()),
            _ => Frame::Bad(f.len()),
        }
    }
}

/// Decodes the 5-byte timestamp: a flag byte, then 4 bytes (big-endian) each with its
/// lowest bit flipped where the flag's bit says so (to keep it from being 0).
pub fn decode_timestamp(b: &[u8]) -> u32 {
    let flags = b[0];
    (0..4).fold(0u32, |acc, i| {
        let byte = if flags & (1 << i) != 0 { b[1 + i] ^ 1 } else { b[1 + i] };
        (acc << 8) | byte as u32
    })
}

/// Encodes a timestamp as [`decode_timestamp`] reads it: no byte is 0.
pub fn encode_timestamp(t: u32) -> [u8; 5] {
    let mut out = [0u8; 5];
    let mut flags = 0x80u8; // never 0 itself
    for i in 0..4 {
        let byte = (t >> (8 * (3 - i))) as u8;
        if byte == 0 {
            flags |= 1 << i;
            out[1 + i] = 1;
        } else {
            out[1 + i] = byte;
        }
    }
    out[0] = flags;
    out
}

/// Encodes a record with its terminator. Values of 0 are raised to 1 (0 is the terminator).
pub fn encode_record(r: &Record) -> Vec<u8> {
    let mut out = Vec::with_capacity(r.values.len() + 8);
    out.push(r.head);
    out.extend(r.values.iter().map(|&v| v.max(1)));
    if let Some(t) = r.timestamp {
        out.extend_from_slice(&encode_timestamp(t));
    }
    if let Some(s) = r.status {
        out.push(s | 0x80);
    }
    out.push(0);
    out
}

/// Raw bytes to joint angles: angle_i = gain_i · (raw_i - offset_i), degrees.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Calibration {
    /// Degrees per count, per sensor.
    pub gain: Vec<f64>,
    /// The raw count of 0°, per sensor.
    pub offset: Vec<f64>,
}

/// Degrees per count of the default calibration.
pub const DEFAULT_GAIN: f64 = 0.6;
/// Raw count of 0° in the default calibration.
pub const DEFAULT_OFFSET: f64 = 40.0;

/// A calibration that cannot map this glove's readings.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// Not one gain and one offset per sensor.
    #[error("calibration must have {0} gains and offsets")]
    Sizes(usize),
    /// A gain of zero, or a value that is not finite.
    #[error("calibration gains must be finite and non-zero, offsets finite")]
    Values,
}

impl Calibration {
    /// The same gain and offset for every sensor: 0.6°/count, 0° at count 40 (so counts
    /// 1..255 span -23.4° to 129°).
    pub fn default_for(sensors: usize) -> Self {
        Self {
            gain: vec![DEFAULT_GAIN; sensors],
            offset: vec![DEFAULT_OFFSET; sensors],
        }
    }

    /// Checks sizes and values.
    pub fn check(&self, sensors: usize) -> Result<(), CalibrationError> {
        if self.gain.len() != sensors || self.offset.len() != sensors {
            return Err(CalibrationError::Sizes(sensors));
        }
        if self.gain.iter().chain(&self.offset).any(|x| !x.is_finite()) || self.gain.contains(&0.0) {
            return Err(CalibrationError::Values);
        }
        Ok(())
    }

    /// Joint angles of raw sensor bytes.
    pub fn angles(&self, raw: &[u8], out: &mut Vec<f64>) {
        out.clear();
        out.extend(
            raw.iter()
                .zip(self.gain.iter().zip(&self.offset))
                .map(|(&r, (g, o))| g * (r as f64 - o)),
        );
    }

    /// The raw byte for an angle (the emulator's side), clamped to 1..=255.
    pub fn raw(&self, sensor: usize, angle: f64) -> u8 {
        (angle / self.gain[sensor] + self.offset[sensor])
            .round()
            .clamp(1.0, 255.0) as u8
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(p: &mut RecordParser, bytes: &[u8]) -> Vec<Frame> {
        let mut out = Vec::new();
        p.push(bytes, |f| out.push(f));
        out
    }

    #[test]
    fn records_round_trip_with_options() {
        for (ts, st) in [(false, false), (true, false), (false, true), (true, true)] {
            let r = Record {
                head: b'S',
                values: (1..=22).collect(),
                timestamp: ts.then_some(0x0001_0200),
                status: st.then_some(0x81),
            };
            let mut p = RecordParser::new(22, ts, st);
            assert_eq!(parse(&mut p, &encode_record(&r)), vec![Frame::Record(r.clone())]);
        }
        assert_eq!(
            encode_record(&Record {
                head: b'G',
                values: vec![5; 18],
                timestamp: None,
                status: None
            })
            .len(),
            20
        );
    }

    #[test]
    fn resynchronises_after_truncation_and_garbage() {
        let good = encode_record(&Record {
            head: b'S',
            values: vec![100; 22],
            timestamp: None,
            status: None,
        });
        let mut stream = Vec::new();
        stream.extend_from_slice(&good[..10]); // truncated: a 0x00 arrives early
        stream.push(0);
        stream.extend_from_slice(b"\xff\xfe garbage \x01\x02");
        stream.push(0);
        stream.extend_from_slice(&good);
        stream.extend_from_slice(&[b'S', 7, 7, b'e', b'g', 0]);
        stream.extend_from_slice(&good);
        let mut p = RecordParser::new(22, false, false);
        let frames = parse(&mut p, &stream);
        let records = frames.iter().filter(|f| matches!(f, Frame::Record(_))).count();
        assert_eq!(records, 2);
        assert!(frames.contains(&Frame::GloveError(b'g')));
        let s = p.stats();
        assert_eq!((s.records, s.bad, s.glove_errors), (2, 2, 1));
    }

    #[test]
    fn frames_do_not_depend_on_chunking() {
        let good = encode_record(&Record {
            head: b'S',
            values: (10..32).collect(),
            timestamp: Some(77),
            status: None,
        });
        let mut stream = good.repeat(3);
        stream.extend_from_slice(&[b'?', b'S', 22, 0]);
        let mut whole = RecordParser::new(22, true, false);
        let expected = parse(&mut whole, &stream);
        for size in 1..stream.len() {
            let mut p = RecordParser::new(22, true, false);
            let mut got = Vec::new();
            for c in stream.chunks(size) {
                p.push(c, |f| got.push(f));
            }
            assert_eq!(got, expected);
        }
        assert_eq!(expected.last(), Some(&Frame::Reply(vec![b'?', b'S', 22])));
    }

    #[test]
    fn endless_garbage_stays_bounded() {
        let mut p = RecordParser::new(22, false, false);
        let junk = vec![0x55u8; 100_000];
        assert!(parse(&mut p, &junk).is_empty());
        assert!(p.buf.len() <= 30);
        assert!(p.stats().overflow_bytes > 99_000);
    }

    #[test]
    fn timestamps_never_contain_zero() {
        for t in [0u32, 1, 0x100, 0x0100_0000, u32::MAX, 0x00ff_00ff] {
            let e = encode_timestamp(t);
            assert!(e.iter().all(|&b| b != 0));
            assert_eq!(decode_timestamp(&e), t);
        }
    }

    #[test]
    fn calibration_inverts() {
        let c = Calibration::default_for(22);
        let mut out = Vec::new();
        c.angles(&[c.raw(0, 45.0)], &mut out);
        assert!((out[0] - 45.0).abs() <= DEFAULT_GAIN / 2.0);
        assert_eq!(c.raw(0, -1000.0), 1);
        assert_eq!(c.raw(0, 1000.0), 255);
    }
}
