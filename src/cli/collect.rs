//! `gestured collect`: stream a CyberGlove, or another program's readings on stdin, to the
//! recognizer.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use gestured::collector::{self, CollectorConfig, GloveSource, LineFormat, LinesSource, Source};
use gestured::glove::protocol::Calibration;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Serial device of the glove (or the path `gestured emulate` prints).
    #[arg(long, conflicts_with = "stdin")]
    port: Option<PathBuf>,
    /// Read readings from stdin instead of a glove: CSV in the data-set layout (a header
    /// t_ms,<channel names>, then one row per reading) or JSON lines ({"t_ms":…,"values":[…]},
    /// t_ms optional). A blank line, a repeated header or {"end":true} ends a gesture,
    /// {"start":true} begins one; the collector exits once stdin ends and all is sent.
    #[arg(long)]
    stdin: bool,
    /// With --stdin: how the input is written.
    #[arg(long, value_enum, default_value_t = LineFormat::Auto, requires = "stdin")]
    format: LineFormat,
    /// With --stdin: the device's name, declared to the recognizer (streams may share one).
    #[arg(long, default_value = "stdin", requires = "stdin")]
    device: String,
    /// With --stdin: the channels' names, comma-separated, for JSON lines that do not
    /// declare them (a CSV header names them).
    #[arg(long, value_delimiter = ',', requires = "stdin")]
    channels: Option<Vec<String>>,
    /// With --stdin: the values' units, declared to the recognizer.
    #[arg(long, requires = "stdin")]
    units: Option<String>,
    /// With --stdin: the input is whole takes (data-set CSV files one after another): each
    /// header begins a gesture, which the next header or the input's end ends, still
    /// moments and all.
    #[arg(long, requires = "stdin")]
    takes: bool,
    /// Line speed.
    #[arg(long, default_value_t = 115_200)]
    baud: u32,
    /// Recognizer address.
    #[arg(long, default_value = "127.0.0.1:7878")]
    server: String,
    /// Stream name the readings carry.
    #[arg(long, default_value = "glove-1")]
    stream: String,
    /// Samples per second asked of the glove (default 100); with --stdin, the device's
    /// nominal rate, declared to the recognizer.
    #[arg(long)]
    rate: Option<f64>,
    /// Poll with G at the rate instead of letting the glove stream.
    #[arg(long)]
    poll: bool,
    /// Calibration file: {"gain":[…],"offset":[…]}, angle = gain·(raw − offset)
    /// (default: 0.6°/count, 0° at count 40, for every sensor).
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// Readings held while the recognizer is unreachable (the oldest are dropped, and
    /// counted, beyond it).
    #[arg(long, default_value_t = 60_000)]
    buffer: usize,
    /// Token for the recognizer's hello.
    #[arg(long, env = "GESTURED_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Also write every line sent (JSON lines) to this file, for `gestured replay` or nc.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Also cut the stream into gestures and write each as a CSV file here (the data-set
    /// layout of ../shared/data, class "unlabelled"), for `gestured codebook` and `eval`.
    #[arg(long, value_name = "DIR")]
    csv: Option<PathBuf>,
    /// Stop after sending this many readings (0: run until interrupted).
    #[arg(long, default_value_t = 0)]
    max_readings: u64,
    /// At start, give up (listing the serial ports there are) if the port cannot be opened
    /// within this many seconds; 0 waits for it for good. Once open, a glove that goes away
    /// is waited for always.
    #[arg(long, default_value_t = 10.0)]
    port_wait_s: f64,
}

/// The serial devices this machine has, for the message when the one named cannot be
/// opened: USB adapters, on-board ports and stable names under /dev/serial/by-id.
fn serial_ports() -> Vec<String> {
    let mut ports: Vec<String> = std::fs::read_dir("/dev/serial/by-id")
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path().display().to_string())
        .collect();
    if let Ok(dev) = std::fs::read_dir("/dev") {
        let mut tty: Vec<String> = dev
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with("ttyUSB") || n.starts_with("ttyACM"))
            .map(|n| format!("/dev/{n}"))
            .collect();
        tty.sort();
        ports.extend(tty);
    }
    ports
}

/// Opens and closes the port, retrying until `wait` has passed (`None`: for good).
fn wait_for_port(port: &std::path::Path, baud: u32, wait: Option<Duration>) -> anyhow::Result<()> {
    let start = Instant::now();
    let mut warned = false;
    loop {
        let error = match tokio_serial::new(port.to_string_lossy(), baud).open_native() {
            Ok(_) => return Ok(()),
            Err(e) => e,
        };
        if wait.is_some_and(|w| start.elapsed() >= w) {
            let ports = serial_ports();
            let there = match ports.is_empty() {
                true => "no serial ports found (is the glove's USB adapter plugged in?)".to_string(),
                false => format!("serial ports here: {}", ports.join(", ")),
            };
            anyhow::bail!(
                "cannot open {} ({error}) within {:.0} s; {there}. --port-wait-s 0 waits for it",
                port.display(),
                wait.unwrap_or_default().as_secs_f64()
            );
        }
        if !warned {
            eprintln!(
                "gestured collect: cannot open {} yet ({error}); waiting for it",
                port.display()
            );
            warned = true;
        }
        std::thread::sleep(Duration::from_millis(250));
    }
}

pub fn run(a: Args) -> anyhow::Result<()> {
    // Refused here, not by the recognizer reading by reading, nor by a panic in the timer.
    if let Some(rate) = a.rate.filter(|r| !(1.0..=1000.0).contains(r)) {
        anyhow::bail!("--rate must be 1-1000 samples per second (got {rate})");
    }
    let max_stream = gestured::protocol::MAX_ID_LEN;
    if a.stream.is_empty() || a.stream.len() > max_stream {
        anyhow::bail!("--stream must be 1-{max_stream} bytes (got {:?})", a.stream);
    }
    // Not clap's `required_unless_present`: a port from a settings file is a default, which
    // that rule does not count.
    let source = match (a.port.clone(), a.stdin) {
        (_, true) => Source::Lines(lines(&a)?),
        (Some(port), false) => Source::Glove(glove(port, &a)?),
        (None, false) => {
            anyhow::bail!("give --port PATH (a glove's serial port) or --stdin (readings from another program)")
        }
    };
    let mut config = CollectorConfig::new(source, a.server);
    config.stream = a.stream;
    config.buffer = a.buffer.max(1);
    config.token = a.token;
    config.record = a.record;
    config.csv = a.csv;
    config.max_readings = a.max_readings;
    // One device and one server: a single thread has all the work, and a reading handed
    // from the source's task to the socket task wakes no other thread.
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    runtime.block_on(async move {
        tokio::select! {
            stats = collector::run(config) => {
                let stats = stats?;
                eprintln!("gestured collect: {}", serde_json::to_string(&stats)?);
                Ok(())
            }
            _ = super::shutdown_signal() => Ok(()),
        }
    })
}

/// The glove on `port`, once it can be opened.
fn glove(port: PathBuf, a: &Args) -> anyhow::Result<GloveSource> {
    let calibration = match &a.calibration {
        None => None,
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
            let c: Calibration =
                serde_json::from_str(&text).with_context(|| format!("{} is not a calibration file", p.display()))?;
            Some(c)
        }
    };
    if !(a.port_wait_s.is_finite() && a.port_wait_s >= 0.0) {
        anyhow::bail!(
            "--port-wait-s must be a number of seconds, 0 or more (got {})",
            a.port_wait_s
        );
    }
    let wait = (a.port_wait_s > 0.0).then(|| Duration::from_secs_f64(a.port_wait_s));
    wait_for_port(&port, a.baud, wait)?;
    Ok(GloveSource {
        baud: a.baud,
        rate_hz: a.rate.unwrap_or(100.0),
        poll: a.poll,
        calibration,
        ..GloveSource::new(port)
    })
}

/// Stdin, with the device the flags declare checked as the recognizer would check it.
fn lines(a: &Args) -> anyhow::Result<LinesSource> {
    let source = LinesSource {
        format: a.format,
        device: a.device.clone(),
        channels: a.channels.clone(),
        units: a.units.clone(),
        rate_hz: a.rate,
        takes: a.takes,
    };
    let probe = gestured::protocol::Device {
        name: source.device.clone(),
        channels: source.channels.clone().unwrap_or_else(|| vec!["v0".into()]),
        units: source.units.clone(),
        rate_hz: source.rate_hz,
    };
    probe
        .check()
        .map_err(|e| anyhow::anyhow!("--device, --channels, --units: {e}"))?;
    Ok(source)
}
