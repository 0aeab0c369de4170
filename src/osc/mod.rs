//! OSC over UDP (`serve --osc-in`, `--osc-out`): readings from, and recognitions to, the
//! tools of interactive music and HCI (Wekinator, Max/MSP, Pure Data, TouchDesigner). Each
//! direction is a connection of the server's own, over a [`Transport`] of UDP datagrams:
//! the input's readings and the output's pushes go through exactly the code (hello, token,
//! limits, ownership of streams) that a TCP client's do.

pub mod codec;

use std::collections::HashMap;
use std::io;
use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use std::time::Duration;

use tokio::net::UdpSocket;
use tokio::sync::{mpsc, oneshot};
use tokio::time::Instant;

use crate::protocol::framing::LineFramer;
use crate::protocol::{reading_line, Request};
use crate::server::transport::{Inbound, Outbound, Transport};

/// An OSC direction asks the server for a new connection this long after its last ended.
const READMIT_AFTER: Duration = Duration::from_secs(1);

/// A silent direction says `ping` this often, so the idle timeout does not close it.
const KEEP_ALIVE: Duration = Duration::from_secs(60);

/// Most streams one OSC input follows (the server allows a connection fewer).
const MAX_STREAMS: usize = 1024;

/// Problems reported one by one; past these, one line in a thousand.
const REPORTED: u64 = 10;

/// Where OSC comes in.
#[derive(Debug)]
pub struct OscIn {
    /// The bound socket.
    pub socket: std::net::UdpSocket,
    /// Senders other than loopback whose packets are taken; all others are dropped.
    pub allow: Vec<IpAddr>,
    /// The stream of Wekinator's `/wek/inputs`.
    pub wek_stream: String,
}

/// The server's OSC: input, output, or both.
#[derive(Debug, Default)]
pub struct Osc {
    /// Readings as OSC messages.
    pub input: Option<OscIn>,
    /// Where classifications, queries and actions are sent as OSC messages.
    pub output: Option<SocketAddr>,
}

/// The hello an OSC direction's connection begins with, with the server's own token.
fn hello(name: &str, role: &str, token: Option<&str>) -> String {
    let session = format!("{:016x}", rand::random::<u64>());
    let mut line =
        serde_json::json!({"type":"hello","proto":1,"role":role,"name":name,"token":token,"session":session})
            .to_string();
    line.push('\n');
    line
}

/// Counts problems, reporting the first few and then one in a thousand.
#[derive(Default)]
struct Reports(u64);

impl Reports {
    fn note(&mut self) -> bool {
        self.0 += 1;
        self.0 <= REPORTED || self.0.is_multiple_of(1000)
    }
}

/// One connection's worth of the OSC input.
pub struct InputTransport {
    socket: Arc<UdpSocket>,
    allow: Arc<[IpAddr]>,
    wek_stream: String,
    hello: String,
    ended: oneshot::Sender<()>,
}

/// The input's reading side: datagrams to protocol lines.
pub struct InputReader {
    socket: Arc<UdpSocket>,
    allow: Arc<[IpAddr]>,
    wek_stream: String,
    hello: Option<String>,
    clock: Instant,
    /// Per stream: its last seq and time.
    streams: HashMap<String, (u64, f64)>,
    buf: Box<[u8]>,
    refused: Reports,
    malformed: Reports,
}

/// Where the server's answers to the input go: logged when they are errors.
pub struct Replies {
    errors: Reports,
    _ended: oneshot::Sender<()>,
}

impl Transport for InputTransport {
    type Reader = InputReader;
    type Writer = Replies;

    fn split(self) -> (InputReader, Replies) {
        let reader = InputReader {
            socket: self.socket,
            allow: self.allow,
            wek_stream: self.wek_stream,
            hello: Some(self.hello),
            clock: Instant::now(),
            streams: HashMap::new(),
            buf: vec![0u8; 65_536].into_boxed_slice(),
            refused: Reports::default(),
            malformed: Reports::default(),
        };
        let replies = Replies {
            errors: Reports::default(),
            _ended: self.ended,
        };
        (reader, replies)
    }
}

impl InputReader {
    fn allowed(&self, ip: IpAddr) -> bool {
        ip.is_loopback() || self.allow.contains(&ip)
    }

    /// The protocol lines for a packet's inputs.
    fn lines(&mut self, inputs: Vec<codec::Input>) -> String {
        let now = self.clock.elapsed().as_secs_f64() * 1e3;
        let mut out = String::new();
        for input in inputs {
            let stream = match &input {
                codec::Input::Reading { stream, .. } | codec::Input::Start(stream) | codec::Input::End(stream) => {
                    stream
                }
            };
            if !self.streams.contains_key(stream) && self.streams.len() >= MAX_STREAMS {
                if self.refused.note() {
                    tracing::warn!(stream = %stream, "OSC input follows {MAX_STREAMS} streams already; message dropped");
                }
                continue;
            }
            let (seq, last_t) = self.streams.entry(stream.clone()).or_insert((0, f64::NEG_INFINITY));
            match &input {
                codec::Input::Reading { values, .. } => {
                    // Several readings of one packet arrive at once: a hundredth of a ms
                    // apart, since a stream's times must increase.
                    *seq += 1;
                    *last_t = now.max(*last_t + 0.01);
                    out.push_str(&reading_line(stream, *seq, *last_t, values));
                }
                codec::Input::Start(_) => out.push_str(
                    &Request::Start {
                        stream: stream.clone(),
                        seq: Some(*seq),
                    }
                    .line(),
                ),
                codec::Input::End(_) => out.push_str(
                    &Request::End {
                        stream: stream.clone(),
                        seq: Some(*seq),
                    }
                    .line(),
                ),
            }
            out.push('\n');
        }
        out
    }
}

impl Inbound for InputReader {
    async fn read_into(&mut self, framer: &mut LineFramer) -> io::Result<bool> {
        if let Some(hello) = self.hello.take() {
            framer.push(hello.as_bytes());
            return Ok(true);
        }
        loop {
            let (n, from) = match tokio::time::timeout(KEEP_ALIVE, self.socket.recv_from(&mut self.buf)).await {
                Ok(got) => got?,
                Err(_) => {
                    framer.push(b"{\"type\":\"ping\"}\n");
                    return Ok(true);
                }
            };
            if !self.allowed(from.ip()) {
                if self.refused.note() {
                    tracing::warn!(%from, "OSC packet from a sender not allowed (--osc-allow); dropped");
                }
                continue;
            }
            let inputs = rosc::decoder::decode_udp(&self.buf[..n])
                .map_err(|e| format!("not an OSC packet ({e:?})"))
                .and_then(|(_, packet)| codec::inputs(&packet, &self.wek_stream));
            match inputs {
                Ok(inputs) => {
                    let lines = self.lines(inputs);
                    framer.push(lines.as_bytes());
                    return Ok(true);
                }
                Err(why) => {
                    if self.malformed.note() {
                        tracing::warn!(%from, %why, "OSC packet dropped");
                    }
                }
            }
        }
    }
}

impl Outbound for Replies {
    async fn write_lines(&mut self, lines: &[u8]) -> io::Result<()> {
        for line in lines.split(|&b| b == b'\n').filter(|l| !l.is_empty()) {
            let Ok(v) = serde_json::from_slice::<serde_json::Value>(line) else {
                continue;
            };
            if v["type"] == "error" && self.errors.note() {
                tracing::warn!(code = %v["code"], message = %v["message"], "the recognizer refused OSC input");
            }
        }
        Ok(())
    }

    async fn close(self) {}
}

/// One connection's worth of the OSC output.
pub struct OutputTransport {
    socket: Arc<UdpSocket>,
    target: SocketAddr,
    hello: String,
    ended: oneshot::Sender<()>,
}

/// The output's reading side: its hello and subscription, then a ping now and then.
pub struct OutputRequests {
    first: Option<String>,
}

/// The output's writing side: pushes to OSC messages.
pub struct OutputSender {
    socket: Arc<UdpSocket>,
    target: SocketAddr,
    failures: Reports,
    _ended: oneshot::Sender<()>,
}

impl Transport for OutputTransport {
    type Reader = OutputRequests;
    type Writer = OutputSender;

    fn split(self) -> (OutputRequests, OutputSender) {
        let subscribe = "{\"type\":\"subscribe\",\"topics\":[\"classified\",\"query\",\"action\"]}\n";
        let requests = OutputRequests {
            first: Some(format!("{}{subscribe}", self.hello)),
        };
        let sender = OutputSender {
            socket: self.socket,
            target: self.target,
            failures: Reports::default(),
            _ended: self.ended,
        };
        (requests, sender)
    }
}

impl Inbound for OutputRequests {
    async fn read_into(&mut self, framer: &mut LineFramer) -> io::Result<bool> {
        match self.first.take() {
            Some(lines) => framer.push(lines.as_bytes()),
            None => {
                tokio::time::sleep(KEEP_ALIVE).await;
                framer.push(b"{\"type\":\"ping\"}\n");
            }
        }
        Ok(true)
    }
}

impl Outbound for OutputSender {
    async fn write_lines(&mut self, lines: &[u8]) -> io::Result<()> {
        for line in lines.split(|&b| b == b'\n').filter(|l| !l.is_empty()) {
            let Ok(push) = serde_json::from_slice::<serde_json::Value>(line) else {
                continue;
            };
            let Some(message) = codec::message(&push) else { continue };
            let Ok(bytes) = rosc::encoder::encode(&rosc::OscPacket::Message(message)) else {
                continue;
            };
            // UDP: a listener that is not there (yet) is no reason to stop sending.
            if let Err(e) = self.socket.send_to(&bytes, self.target).await {
                if self.failures.note() {
                    tracing::warn!(target = %self.target, cause = %e, "cannot send OSC");
                }
            }
        }
        Ok(())
    }

    async fn close(self) {}
}

/// Offers the server a connection over `make`'s transport, and another each time the last
/// one ends (the server closed it: shutting down, or it was too slow), until the server
/// takes no more.
async fn keep_admitted<T>(
    make: impl Fn(oneshot::Sender<()>) -> T,
    admit: mpsc::Sender<(T, SocketAddr)>,
    peer: SocketAddr,
) {
    loop {
        let (ended, end) = oneshot::channel();
        if admit.send((make(ended), peer)).await.is_err() {
            return;
        }
        let _ = end.await;
        tokio::time::sleep(READMIT_AFTER).await;
    }
}

/// Runs the input: each of its connections is sent on `admit` for the server to serve.
pub async fn run_input(
    input: OscIn,
    token: Option<String>,
    admit: mpsc::Sender<(InputTransport, SocketAddr)>,
) -> io::Result<()> {
    input.socket.set_nonblocking(true)?;
    let socket = Arc::new(UdpSocket::from_std(input.socket)?);
    let peer = socket.local_addr()?;
    let allow: Arc<[IpAddr]> = input.allow.into();
    tracing::info!(%peer, "OSC in");
    let make = |ended| InputTransport {
        socket: Arc::clone(&socket),
        allow: Arc::clone(&allow),
        wek_stream: input.wek_stream.clone(),
        hello: hello("osc-in", "collector", token.as_deref()),
        ended,
    };
    keep_admitted(make, admit, peer).await;
    Ok(())
}

/// Runs the output to `target`.
pub async fn run_output(
    target: SocketAddr,
    token: Option<String>,
    admit: mpsc::Sender<(OutputTransport, SocketAddr)>,
) -> io::Result<()> {
    let bind: SocketAddr = match target {
        SocketAddr::V4(_) => ([0, 0, 0, 0], 0).into(),
        SocketAddr::V6(_) => (std::net::Ipv6Addr::UNSPECIFIED, 0).into(),
    };
    let socket = Arc::new(UdpSocket::bind(bind).await?);
    tracing::info!(%target, "OSC out");
    let make = |ended| OutputTransport {
        socket: Arc::clone(&socket),
        target,
        hello: hello("osc-out", "client", token.as_deref()),
        ended,
    };
    keep_admitted(make, admit, target).await;
    Ok(())
}
