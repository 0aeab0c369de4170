//! The stdin source: readings another program writes, one per line, as CSV in the data-set
//! layout (a header `t_ms,<channel names>`, then one row per reading) or as JSON lines
//! (`{"t_ms":12.5,"values":[...]}`, `t_ms` optional). A blank line, a repeated CSV header or
//! `{"end":true}` ends the gesture under way, and `{"start":true}` begins one, for devices
//! that are never still. With `takes`, the input is whole takes (data-set files one after
//! another): each CSV header begins a gesture that the next one, or the input's end, ends.

use std::sync::Arc;

use tokio::io::{AsyncBufRead, AsyncBufReadExt, AsyncReadExt};
use tokio::time::Instant;

use super::takes::TakeWriter;
use super::{CollectorConfig, Item, Shared};
use crate::protocol::{reading_line, Device, Request, MAX_CHANNELS};

/// Longest input line, bytes: a reading of 256 channels is a few kilobytes.
const MAX_LINE: usize = 64 * 1024;

/// Bad lines reported one by one; past these, only counted.
const REPORTED: u64 = 10;

/// How the input is written.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LineFormat {
    /// JSON lines if the first line is an object, else CSV.
    Auto,
    /// A header `t_ms,<channel names>`, then one row per reading.
    Csv,
    /// One object per line: `{"t_ms":…,"values":[…]}`, `{"end":true}`; a first line with
    /// `"channels"` declares the device.
    Json,
}

/// Readings from stdin.
#[derive(Clone, Debug)]
pub struct LinesSource {
    /// How they are written.
    pub format: LineFormat,
    /// The device's name, as declared in the hello.
    pub device: String,
    /// Channel names for JSON lines without a header (CSV's header names them).
    pub channels: Option<Vec<String>>,
    /// The values' units.
    pub units: Option<String>,
    /// Nominal readings per second: the spacing put between takes whose clocks restart.
    pub rate_hz: Option<f64>,
    /// Each CSV header begins a gesture (the input is whole takes), rather than only a
    /// repeated one ending the gesture under way.
    pub takes: bool,
}

impl LinesSource {
    /// Defaults: any format, a device called "stdin".
    pub fn new() -> Self {
        Self {
            format: LineFormat::Auto,
            device: "stdin".into(),
            channels: None,
            units: None,
            rate_hz: None,
            takes: false,
        }
    }
}

impl Default for LinesSource {
    fn default() -> Self {
        Self::new()
    }
}

/// What a line says.
#[derive(Clone, Debug, PartialEq)]
enum Parsed {
    /// The channels' names (a CSV header, or a JSON line with "channels").
    Header(Vec<String>),
    /// A reading, with its time if the line gave one.
    Reading(Option<f64>, Vec<f64>),
    /// The gesture under way ends.
    End,
    /// A gesture begins, whatever the hand does, until an end.
    Start,
}

/// Reads lines in one format, learning it (and the channels) from the first.
#[derive(Debug)]
struct Parser {
    format: LineFormat,
    /// A repeated CSV header begins a take rather than ending one.
    takes: bool,
    /// The CSV header's text: a line equal to it begins another take.
    header: Option<String>,
    /// Values per reading, once known.
    channels: Option<usize>,
    /// Whether anything but blank lines has been seen.
    started: bool,
}

impl Parser {
    fn new(format: LineFormat, channels: Option<usize>, takes: bool) -> Self {
        Self {
            format,
            takes,
            header: None,
            channels,
            started: false,
        }
    }

    fn parse(&mut self, line: &str) -> Result<Option<Parsed>, String> {
        let line = line.trim();
        if line.is_empty() {
            return Ok(self.started.then_some(Parsed::End));
        }
        let first = !self.started;
        self.started = true;
        if self.format == LineFormat::Auto {
            self.format = match line.starts_with('{') {
                true => LineFormat::Json,
                false => LineFormat::Csv,
            };
        }
        match self.format {
            LineFormat::Json => self.json(line, first).map(Some),
            _ => self.csv(line, first).map(Some),
        }
    }

    fn csv(&mut self, line: &str, first: bool) -> Result<Parsed, String> {
        if self.header.as_deref() == Some(line) {
            return Ok(match self.takes {
                true => Parsed::Start,
                false => Parsed::End,
            });
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if first {
            if fields[0] != "t_ms" || fields.len() < 2 {
                return Err(format!(
                    "a CSV begins with a header t_ms,<channel names>, not {:?}",
                    truncate(line)
                ));
            }
            let names: Vec<String> = fields[1..].iter().map(|s| s.to_string()).collect();
            self.check_count(names.len())?;
            self.header = Some(line.to_string());
            self.channels = Some(names.len());
            return Ok(Parsed::Header(names));
        }
        let numbers = fields
            .iter()
            .map(|f| f.parse::<f64>().ok().filter(|x| x.is_finite()))
            .collect::<Option<Vec<f64>>>()
            .ok_or_else(|| format!("not a row of finite numbers: {:?}", truncate(line)))?;
        let values = numbers[1..].to_vec();
        self.check_values(&values)?;
        Ok(Parsed::Reading(Some(numbers[0]), values))
    }

    fn json(&mut self, line: &str, first: bool) -> Result<Parsed, String> {
        let v: serde_json::Value =
            serde_json::from_str(line).map_err(|e| format!("not JSON ({e}): {:?}", truncate(line)))?;
        if v.get("end").and_then(serde_json::Value::as_bool) == Some(true) {
            return Ok(Parsed::End);
        }
        if v.get("start").and_then(serde_json::Value::as_bool) == Some(true) {
            return Ok(Parsed::Start);
        }
        if let Some(names) = v.get("channels") {
            if !first {
                return Err("the channels are declared once, on the first line".into());
            }
            let names: Vec<String> = serde_json::from_value(names.clone())
                .map_err(|_| "\"channels\" must be a list of names".to_string())?;
            self.check_count(names.len())?;
            self.channels = Some(names.len());
            return Ok(Parsed::Header(names));
        }
        let values: Vec<f64> = v
            .get("values")
            .and_then(|x| serde_json::from_value(x.clone()).ok())
            .ok_or_else(|| format!("a reading needs \"values\", a list of numbers: {:?}", truncate(line)))?;
        let t_ms = match v.get("t_ms") {
            None => None,
            Some(t) => Some(t.as_f64().ok_or("\"t_ms\" must be a number")?),
        };
        if self.channels.is_none() {
            self.check_count(values.len())?;
            self.channels = Some(values.len());
        }
        self.check_values(&values)?;
        Ok(Parsed::Reading(t_ms, values))
    }

    fn check_count(&self, n: usize) -> Result<(), String> {
        match (1..=MAX_CHANNELS).contains(&n) {
            true => Ok(()),
            false => Err(format!("a reading has 1-{MAX_CHANNELS} values, not {n}")),
        }
    }

    fn check_values(&self, values: &[f64]) -> Result<(), String> {
        let want = self.channels.unwrap_or(values.len());
        if values.len() != want {
            return Err(format!("{} values where the device has {want} channels", values.len()));
        }
        match values.iter().all(|x| x.is_finite()) {
            true => Ok(()),
            false => Err("values must be finite numbers".into()),
        }
    }
}

fn truncate(line: &str) -> &str {
    match line.char_indices().nth(60) {
        Some((i, _)) => &line[..i],
        None => line,
    }
}

/// Gives each reading a time on one clock that only goes forward: the input's own times
/// where it has them (a take whose clock starts again is put one period after the last
/// reading), else the time the line arrived.
#[derive(Debug)]
struct Clock {
    start: Instant,
    last: f64,
    offset: f64,
    period: f64,
}

impl Clock {
    fn new(rate_hz: Option<f64>) -> Self {
        Self {
            start: Instant::now(),
            last: f64::NEG_INFINITY,
            offset: 0.0,
            period: 1e3 / rate_hz.unwrap_or(100.0),
        }
    }

    fn stamp(&mut self, given: Option<f64>) -> f64 {
        let t = match given {
            Some(t) => {
                if t + self.offset <= self.last {
                    self.offset = self.last + self.period - t;
                }
                t + self.offset
            }
            None => (self.start.elapsed().as_secs_f64() * 1e3).max(self.last + 0.01),
        };
        self.last = t.max(0.0);
        self.last
    }
}

/// Reads stdin until it ends.
pub(super) async fn read(source: LinesSource, config: CollectorConfig, shared: Arc<Shared>) {
    let stdin = tokio::io::BufReader::new(tokio::io::stdin());
    read_from(stdin, source, config, shared).await;
}

async fn read_from(
    mut input: impl AsyncBufRead + Unpin,
    source: LinesSource,
    config: CollectorConfig,
    shared: Arc<Shared>,
) {
    let declared = source.channels.clone();
    let mut parser = Parser::new(source.format, declared.as_ref().map(Vec::len), source.takes);
    let mut clock = Clock::new(source.rate_hz);
    let mut writer: Option<TakeWriter> = None;
    let (mut seq, mut line_no, mut bad, mut since_end) = (0u64, 0u64, 0u64, 0usize);
    let mut buf = Vec::new();
    let mut named = false;
    loop {
        buf.clear();
        let more = match (&mut input).take(MAX_LINE as u64 + 1).read_until(b'\n', &mut buf).await {
            Ok(n) => n > 0,
            Err(e) => {
                tracing::error!(cause = %e, "cannot read stdin");
                false
            }
        };
        if !more {
            break;
        }
        line_no += 1;
        let parsed = match std::str::from_utf8(&buf) {
            Ok(_) if buf.len() > MAX_LINE => Err(format!("longer than {MAX_LINE} bytes")),
            Ok(text) => parser.parse(text),
            Err(_) => Err("not UTF-8".into()),
        };
        if buf.len() > MAX_LINE && !buf.ends_with(b"\n") {
            skip_line(&mut input).await;
        }
        let mut items = Vec::new();
        match parsed {
            Ok(None) => continue,
            Ok(Some(Parsed::Header(names))) => {
                if let Some(d) = &declared {
                    if d.len() != names.len() {
                        tracing::error!(
                            header = names.len(),
                            declared = d.len(),
                            "the input's header and --channels disagree"
                        );
                        break;
                    }
                }
                named = true;
                declare(&source, names, &config, &shared, &mut writer);
                if source.takes {
                    items.push(mark_item("start", &config.stream, seq));
                }
            }
            Ok(Some(Parsed::Start)) => {
                items.push(mark_item("start", &config.stream, seq));
                if let Some(w) = writer.as_mut() {
                    w.end();
                }
                since_end = 0;
            }
            Ok(Some(Parsed::Reading(t, values))) => {
                if !named {
                    let names = declared
                        .clone()
                        .unwrap_or_else(|| (0..values.len()).map(|i| format!("v{i}")).collect());
                    named = true;
                    declare(&source, names, &config, &shared, &mut writer);
                }
                seq += 1;
                since_end += 1;
                let t_ms = clock.stamp(t);
                if let Some(w) = writer.as_mut() {
                    w.push(t_ms, &values);
                }
                items.push(Item {
                    seq,
                    line: reading_line(&config.stream, seq, t_ms, &values),
                    reading: true,
                });
            }
            Ok(Some(Parsed::End)) => {
                if since_end > 0 {
                    items.push(mark_item("end", &config.stream, seq));
                    if let Some(w) = writer.as_mut() {
                        w.end();
                    }
                }
                since_end = 0;
            }
            Err(why) => {
                bad += 1;
                if bad <= REPORTED {
                    tracing::warn!(line = line_no, %why, "input line skipped");
                }
                shared.enqueue(config.buffer, Vec::new(), 1, 0);
                continue;
            }
        }
        shared.enqueue(config.buffer, items, 0, 0);
    }
    if since_end > 0 {
        shared.enqueue(config.buffer, vec![mark_item("end", &config.stream, seq)], 0, 0);
        if let Some(w) = writer.as_mut() {
            w.end();
        }
    }
    if bad > REPORTED {
        tracing::warn!(lines = bad, "input lines skipped in all");
    }
    shared.exhaust();
}

/// Reads to the end of an overlong line.
async fn skip_line(input: &mut (impl AsyncBufRead + Unpin)) {
    loop {
        let Ok(chunk) = input.fill_buf().await else { return };
        if chunk.is_empty() {
            return;
        }
        match chunk.iter().position(|&b| b == b'\n') {
            Some(i) => return input.consume(i + 1),
            None => {
                let n = chunk.len();
                input.consume(n);
            }
        }
    }
}

/// A `start` or `end` of the gesture on `stream` after the reading `seq`, which the server
/// ignores when resent after a reconnection.
fn mark_item(kind: &str, stream: &str, seq: u64) -> Item {
    let (stream, seq_) = (stream.to_string(), Some(seq));
    let request = match kind {
        "start" => Request::Start { stream, seq: seq_ },
        _ => Request::End { stream, seq: seq_ },
    };
    Item {
        seq,
        line: request.line(),
        reading: false,
    }
}

/// Declares the device, for the hello, and opens the `--csv` writer for its channels.
fn declare(
    source: &LinesSource,
    channels: Vec<String>,
    config: &CollectorConfig,
    shared: &Shared,
    writer: &mut Option<TakeWriter>,
) {
    *writer = config
        .csv
        .as_ref()
        .map(|dir| TakeWriter::new(dir.clone(), &config.stream, channels.clone()));
    tracing::info!(device = %source.device, channels = channels.len(), "reading stdin");
    shared.set_device(Device {
        name: source.device.clone(),
        channels,
        units: source.units.clone(),
        rate_hz: source.rate_hz,
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_all(format: LineFormat, text: &str) -> Vec<Result<Option<Parsed>, String>> {
        let mut p = Parser::new(format, None, false);
        text.lines().map(|l| p.parse(l)).collect()
    }

    #[test]
    fn a_data_set_csv_reads_as_its_header_then_readings_and_a_repeated_header_ends_a_take() {
        let got = parse_all(
            LineFormat::Auto,
            "t_ms,ax,ay\n0,1.5,-2\n10, 3 ,4e1\nt_ms,ax,ay\n0,1,1\n\n",
        );
        assert_eq!(
            got,
            vec![
                Ok(Some(Parsed::Header(vec!["ax".into(), "ay".into()]))),
                Ok(Some(Parsed::Reading(Some(0.0), vec![1.5, -2.0]))),
                Ok(Some(Parsed::Reading(Some(10.0), vec![3.0, 40.0]))),
                Ok(Some(Parsed::End)),
                Ok(Some(Parsed::Reading(Some(0.0), vec![1.0, 1.0]))),
                Ok(Some(Parsed::End)),
            ]
        );
    }

    #[test]
    fn as_whole_takes_a_repeated_header_begins_one_and_json_may_say_start() {
        let mut p = Parser::new(LineFormat::Csv, None, true);
        let got: Vec<_> = "t_ms,a\n0,1\nt_ms,a\n0,2".lines().map(|l| p.parse(l)).collect();
        assert_eq!(got[2], Ok(Some(Parsed::Start)));
        assert_eq!(
            parse_all(LineFormat::Json, "{\"start\":true}"),
            vec![Ok(Some(Parsed::Start))]
        );
    }

    #[test]
    fn bad_csv_lines_say_what_is_wrong() {
        let got = parse_all(LineFormat::Csv, "1,2,3");
        assert!(got[0].as_ref().unwrap_err().contains("header t_ms"), "{got:?}");
        let got = parse_all(LineFormat::Csv, "t_ms,a,b\n0,1\n0,1,x\n0,1,inf\n0,1,2");
        assert!(got[1].as_ref().unwrap_err().contains("1 values where the device has 2"));
        assert!(got[2].as_ref().unwrap_err().contains("finite numbers"));
        assert!(got[3].as_ref().unwrap_err().contains("finite numbers"));
        assert_eq!(got[4], Ok(Some(Parsed::Reading(Some(0.0), vec![1.0, 2.0]))));
    }

    #[test]
    fn json_lines_take_a_header_readings_with_or_without_times_and_ends() {
        let text = "{\"channels\":[\"x\",\"y\"]}\n{\"t_ms\":5,\"values\":[1,2]}\n{\"values\":[3,4]}\n{\"end\":true}\n{\"values\":[1]}\n{\"channels\":[\"z\"]}\n[1,2]";
        let got = parse_all(LineFormat::Auto, text);
        assert_eq!(got[0], Ok(Some(Parsed::Header(vec!["x".into(), "y".into()]))));
        assert_eq!(got[1], Ok(Some(Parsed::Reading(Some(5.0), vec![1.0, 2.0]))));
        assert_eq!(got[2], Ok(Some(Parsed::Reading(None, vec![3.0, 4.0]))));
        assert_eq!(got[3], Ok(Some(Parsed::End)));
        assert!(got[4].as_ref().unwrap_err().contains("2 channels"));
        assert!(got[5].as_ref().unwrap_err().contains("declared once"));
        assert!(got[6].as_ref().unwrap_err().contains("\"values\""));
        // Without a header the first reading sets the count.
        let got = parse_all(LineFormat::Json, "{\"values\":[1,2,3]}\n{\"values\":[1,2]}");
        assert!(got[0].is_ok() && got[1].is_err(), "{got:?}");
    }

    #[test]
    fn blank_lines_before_anything_end_nothing() {
        assert_eq!(parse_all(LineFormat::Auto, "\n\n"), vec![Ok(None), Ok(None)]);
    }

    #[test]
    fn the_clock_keeps_given_times_and_moves_a_restarted_take_past_the_last() {
        let mut c = Clock::new(Some(50.0));
        let got: Vec<f64> = [0.0, 20.0, 40.0, 0.0, 20.0].iter().map(|&t| c.stamp(Some(t))).collect();
        assert_eq!(got, [0.0, 20.0, 40.0, 60.0, 80.0]);
        // Arrival times after given ones still go forward.
        assert!(c.stamp(None) > 80.0);
    }
}
