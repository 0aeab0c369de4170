//! The CyberGlove source: opens the serial port as the glove needs it, asks its sensor
//! count, starts it streaming (or polls it), and stamps each record when its terminator
//! arrives (monotonic clock), as joint angles.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::time::Instant;

use super::takes::TakeWriter;
use super::{CollectorConfig, Item, Shared};
use crate::glove::protocol::{Calibration, Frame, RecordParser, STOP};
use crate::protocol::{reading_line, Device};

/// A glove on a serial port.
#[derive(Clone, Debug)]
pub struct GloveSource {
    /// Serial device, e.g. /dev/ttyUSB0 (or an emulator's pty).
    pub port: PathBuf,
    /// Line speed.
    pub baud: u32,
    /// Samples per second asked of the glove.
    pub rate_hz: f64,
    /// Poll with `G` at the rate instead of streaming with `S`.
    pub poll: bool,
    /// Raw bytes to angles; `None` for the default.
    pub calibration: Option<Calibration>,
}

impl GloveSource {
    /// Defaults for a port: 115,200 baud, 100 readings a second, streaming.
    pub fn new(port: PathBuf) -> Self {
        Self {
            port,
            baud: 115_200,
            rate_hz: 100.0,
            poll: false,
            calibration: None,
        }
    }
}

/// What the glove declares in the collector's hello.
fn device(sensors: usize, rate_hz: f64) -> Device {
    Device {
        name: "cyberglove".into(),
        channels: channel_names(sensors),
        units: Some("deg".into()),
        rate_hz: Some(rate_hz),
    }
}

/// The 22-sensor glove's joint names, or s0, s1, ... for another count.
fn channel_names(sensors: usize) -> Vec<String> {
    let names = crate::glove::hand::SENSOR_NAMES;
    (0..sensors)
        .map(|i| match sensors == names.len() {
            true => names[i].to_string(),
            false => format!("s{i}"),
        })
        .collect()
}

/// Opens the port as a glove needs it: 8N1, raw, no flow control.
fn open_port(glove: &GloveSource) -> tokio_serial::Result<tokio_serial::SerialStream> {
    use tokio_serial::SerialPortBuilderExt;
    tokio_serial::new(glove.port.to_string_lossy(), glove.baud)
        .data_bits(tokio_serial::DataBits::Eight)
        .parity(tokio_serial::Parity::None)
        .stop_bits(tokio_serial::StopBits::One)
        .flow_control(tokio_serial::FlowControl::None)
        .timeout(Duration::from_millis(500))
        .open_native_async()
}
/// Asks the glove for its sensor count (`?S`); 18 or 22.
async fn query_sensors(port: &mut tokio_serial::SerialStream) -> anyhow::Result<usize> {
    port.write_all(&[STOP]).await?;
    tokio::time::sleep(Duration::from_millis(30)).await;
    // Drop whatever was streaming before.
    let mut junk = [0u8; 4096];
    while let Ok(Ok(n)) = tokio::time::timeout(Duration::from_millis(30), port.read(&mut junk)).await {
        if n == 0 {
            break;
        }
    }
    port.write_all(b"?S").await?;
    let mut reply = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(2);
    let mut byte = [0u8; 1];
    while Instant::now() < deadline {
        match tokio::time::timeout(Duration::from_millis(200), port.read(&mut byte)).await {
            Ok(Ok(1)) => {
                if byte[0] == 0 {
                    if let [.., b'?', b'S', n] = reply[..] {
                        return Ok(n as usize);
                    }
                    reply.clear();
                } else {
                    reply.push(byte[0]);
                }
            }
            Ok(Ok(_)) => anyhow::bail!("the port closed"),
            Ok(Err(e)) => return Err(e.into()),
            Err(_) => {}
        }
    }
    anyhow::bail!("no answer to ?S within 2 s: is a CyberGlove on this port?")
}

/// Sample period command: T w1 w2 with period = w1·w2 / 115200 s.
fn period_command(rate_hz: f64) -> [u8; 5] {
    let ticks = (115_200.0 / rate_hz.clamp(1.0, 1000.0)).round() as u32;
    let (w1, w2) = if ticks <= u16::MAX as u32 {
        (ticks as u16, 1u16)
    } else {
        ((ticks / 100) as u16, 100u16)
    };
    let a = w1.to_be_bytes();
    let b = w2.to_be_bytes();
    [b'T', a[0], a[1], b[0], b[1]]
}

/// The time of a record that arrived `behind` records before the last one of a read that
/// returned at `now_ms`: one sample period earlier for each, but always after `last_ms`, the
/// previous reading's time, so that times strictly increase.
fn stamp(now_ms: f64, behind: usize, period_ms: f64, last_ms: f64) -> f64 {
    (now_ms - behind as f64 * period_ms).max(last_ms + 0.01)
}

/// Reads the glove for good, reopening the port whenever it goes away.
pub(super) async fn read(glove: GloveSource, config: CollectorConfig, shared: Arc<Shared>) {
    let clock = Instant::now();
    let mut seq = 0u64;
    let mut last_t = f64::NEG_INFINITY;
    let mut backoff = Duration::from_millis(100);
    let mut angles = Vec::new();
    // The angles of the records of one read, one after another.
    let mut read_angles: Vec<f64> = Vec::new();
    let period_ms = 1e3 / glove.rate_hz.clamp(1.0, 1000.0);
    loop {
        let mut port = match open_port(&glove) {
            Ok(p) => p,
            Err(e) => {
                tracing::warn!(port = %glove.port.display(), cause = %e, "cannot open the glove's port; retrying");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(2));
                continue;
            }
        };
        shared.queue.lock().expect("queue").stats.port_opens += 1;
        let sensors = match query_sensors(&mut port).await {
            Ok(n) if n == 18 || n == 22 => n,
            Ok(n) => {
                tracing::warn!(sensors = n, "the glove reports an unusual sensor count; using it");
                n.max(1)
            }
            Err(e) => {
                tracing::warn!(port = %glove.port.display(), cause = %e, "glove not answering; retrying");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(Duration::from_secs(2));
                continue;
            }
        };
        backoff = Duration::from_millis(100);
        let calibration = glove
            .calibration
            .clone()
            .unwrap_or_else(|| Calibration::default_for(sensors));
        if let Err(e) = calibration.check(sensors) {
            tracing::error!(cause = %e, "calibration does not fit this glove");
            return;
        }
        shared.set_device(device(sensors, glove.rate_hz));
        let mut init = period_command(glove.rate_hz).to_vec();
        if !glove.poll {
            init.push(b'S');
        }
        if port.write_all(&init).await.is_err() {
            continue;
        }
        tracing::info!(port = %glove.port.display(), sensors, rate_hz = glove.rate_hz, "glove streaming");
        let mut parser = RecordParser::new(sensors, false, false);
        let mut takes = config
            .csv
            .as_ref()
            .map(|dir| TakeWriter::new(dir.clone(), &config.stream, channel_names(sensors)));
        let mut buf = [0u8; 4096];
        let mut poll = tokio::time::interval(Duration::from_secs_f64(1.0 / glove.rate_hz.clamp(1.0, 1000.0)));
        let mut counted = parser.stats();
        let cause = loop {
            tokio::select! {
                read = port.read(&mut buf) => match read {
                    Ok(0) => break "end of file".to_string(),
                    Ok(n) => {
                        // Stamped when the read returned: the last record's terminator has just
                        // arrived. Several records in one read mean this host was late to read
                        // them (the glove samples on its own clock), so the earlier ones are
                        // put back one sample period apart; never before the previous reading.
                        let now = clock.elapsed().as_secs_f64() * 1e3;
                        read_angles.clear();
                        parser.push(&buf[..n], |frame| {
                            if let Frame::Record(r) = frame {
                                calibration.angles(&r.values, &mut angles);
                                read_angles.extend_from_slice(&angles);
                            }
                        });
                        let records = read_angles.len() / sensors;
                        let mut items = Vec::with_capacity(records);
                        for (i, angles) in read_angles.chunks_exact(sensors).enumerate() {
                            seq += 1;
                            let t_ms = stamp(now, records - 1 - i, period_ms, last_t);
                            last_t = t_ms;
                            if let Some(w) = takes.as_mut() {
                                w.push(t_ms, angles);
                            }
                            items.push(Item { seq, line: reading_line(&config.stream, seq, t_ms, angles), reading: true });
                        }
                        let now_stats = parser.stats();
                        shared.enqueue(config.buffer, items, now_stats.bad - counted.bad, now_stats.glove_errors - counted.glove_errors);
                        counted = now_stats;
                    }
                    Err(e) => break e.to_string(),
                },
                _ = poll.tick(), if glove.poll => {
                    if port.write_all(b"G").await.is_err() {
                        break "write failed".to_string();
                    }
                }
            }
        };
        tracing::warn!(port = %glove.port.display(), %cause, "the glove went away (unplugged?); reopening");
        tokio::time::sleep(backoff).await;
    }
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn period_words_give_the_rate() {
        let t = period_command(100.0);
        let w1 = u16::from_be_bytes([t[1], t[2]]) as f64;
        let w2 = u16::from_be_bytes([t[3], t[4]]) as f64;
        assert!((w1 * w2 / 115_200.0 - 0.01).abs() < 1e-4);
        let t = period_command(1.0);
        let w1 = u16::from_be_bytes([t[1], t[2]]) as f64;
        let w2 = u16::from_be_bytes([t[3], t[4]]) as f64;
        assert!((w1 * w2 / 115_200.0 - 1.0).abs() < 1e-3);
    }

    #[test]
    fn records_read_together_are_put_back_a_period_apart_after_the_last_reading() {
        let times = |last: f64| -> Vec<f64> {
            let mut last = last;
            (0..3)
                .map(|i| {
                    last = stamp(100.0, 2 - i, 10.0, last);
                    last
                })
                .collect()
        };
        assert_eq!(times(50.0), [80.0, 90.0, 100.0]);
        // A previous reading later than the spacing allows: just after it, in order.
        let t = times(95.0);
        assert!(
            (t[0] - 95.01).abs() < 1e-9 && (t[1] - 95.02).abs() < 1e-9 && t[2] == 100.0,
            "{t:?}"
        );
        // A record alone is stamped when it arrived.
        assert_eq!(stamp(100.0, 0, 10.0, 99.0), 100.0);
    }
}
