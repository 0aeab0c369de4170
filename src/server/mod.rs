//! `gestured serve`: the TCP line-protocol service around the recognizer (paper section 6).
//!
//! - [`run`] accepts connections (bounded by a semaphore) until `shutdown` resolves.
//! - Each connection has a reader task (framing, decoding, auth, forwarding requests) and
//!   a writer task (draining the client's bounded outbound queue).
//! - One [`recognizer::Recognizer`] thread owns the bank and does all fsync and the training
//!   that a reply waits for; learning from recognitions runs on a trainer thread beside it.
//! - [`store`] keeps the bank durable (snapshots written on a thread of their own); [`actions`] forwards actions to a robot endpoint.

pub mod actions;
pub mod auth;
pub mod codebooks;
pub mod outbox;
mod priority;
pub mod recognizer;
pub mod store;
mod trainer;
pub mod transport;

use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use tokio::net::TcpListener;
use tokio::sync::{mpsc, watch, Notify, Semaphore};
use tokio::task::JoinSet;

use crate::core::bank::Bank;
use crate::core::config::Config;
use crate::core::encoder::Encoder;
use crate::protocol::framing::{Frame, LineFramer};
use crate::protocol::{decode, ErrorCode, Message, ProtoError, Request, PROTO_VERSION};
use recognizer::{ClientHandle, Event, Recognizer, RecognizerConfig};
use store::{Store, StoreError};
use transport::{Inbound, Outbound, Tcp, Transport};

/// Default port.
pub const DEFAULT_PORT: u16 = 7878;

/// Server settings.
#[derive(Clone, Debug)]
pub struct ServerConfig {
    /// Where the bank lives.
    pub bank_dir: PathBuf,
    /// Snapshot after this many changes.
    pub snapshot_every: usize,
    /// Longest line accepted.
    pub max_line: usize,
    /// Most connections at once; one more is told `server_busy`.
    pub max_connections: usize,
    /// Bytes queued for a client before it counts as not reading and is dropped.
    pub send_queue_bytes: usize,
    /// A connection silent this long is closed (`None`: never).
    pub idle_timeout: Option<Duration>,
    /// A write to a client that takes longer than this closes it.
    pub write_timeout: Duration,
    /// The shared token clients must give in hello (`None`: no hello needed); at least
    /// [`auth::MIN_TOKEN_LEN`] bytes.
    pub token: Option<String>,
    /// With a token: a connection that has not said hello this long after connecting is closed.
    pub hello_timeout: Duration,
    /// With a token: most connections waiting to say hello (they do not count against
    /// `max_connections`); one more closes the one waiting longest.
    pub max_unauthenticated: usize,
    /// Where actions go when they name no target.
    pub action_endpoint: Option<String>,
    /// The other targets a client's action may name (host:port, as written).
    pub action_targets: Vec<String>,
    /// The recognizer's own settings.
    pub recognizer: RecognizerConfig,
}

impl ServerConfig {
    /// Defaults for a bank directory.
    pub fn new(bank_dir: PathBuf) -> Self {
        Self {
            bank_dir,
            snapshot_every: 100,
            max_line: crate::protocol::DEFAULT_MAX_LINE,
            max_connections: 1024,
            send_queue_bytes: 1 << 20,
            idle_timeout: Some(Duration::from_secs(600)),
            write_timeout: Duration::from_secs(10),
            token: None,
            hello_timeout: Duration::from_secs(5),
            max_unauthenticated: 64,
            action_endpoint: None,
            action_targets: Vec::new(),
            recognizer: RecognizerConfig::default(),
        }
    }

    /// Where actions may go.
    pub fn targets(&self) -> actions::Targets {
        actions::Targets {
            default: self.action_endpoint.clone(),
            allowed: self.action_targets.clone(),
        }
    }
}

/// The bank directory's default: `$XDG_DATA_HOME/gestured/bank`, else
/// `~/.local/share/gestured/bank`, else `./gestured-bank`.
pub fn default_bank_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("XDG_DATA_HOME").filter(|d| !d.is_empty()) {
        return PathBuf::from(d).join("gestured/bank");
    }
    if let Some(h) = std::env::var_os("HOME").filter(|d| !d.is_empty()) {
        return PathBuf::from(h).join(".local/share/gestured/bank");
    }
    PathBuf::from("gestured-bank")
}

struct Shared {
    config: ServerConfig,
    events: mpsc::Sender<Event>,
    /// One for each connection the server serves, taken at accept or, with a token, at a
    /// good hello.
    permits: Arc<Semaphore>,
    /// With a token: the connections that have not said hello yet.
    waiting: auth::Waiting,
    throttle: auth::Throttle,
}

/// How long a wrong token's answer waits, and how far apart an address's checks are after one.
const GUESS_INTERVAL: Duration = Duration::from_millis(200);

/// What [`open`] loaded.
pub struct Opened {
    /// The recognizer, ready to run.
    pub recognizer: Recognizer,
    /// Gestures loaded.
    pub gestures: usize,
    /// Channels of the codebook in force.
    pub channels: usize,
    /// For a codebook the bank fitted itself, the examples it was fitted on.
    pub fitted_on: Option<usize>,
    /// What loading found.
    pub report: store::LoadReport,
}

/// Loads (or creates) the bank and builds the recognizer. A bank that fitted its own
/// codebook is loaded with it, unless the operator gave a codebook (`fit_codebook` off):
/// then a bank of another codebook is refused, as always.
pub fn open(
    encoder: Arc<Encoder>,
    model: &Config,
    config: &ServerConfig,
    actions: Option<mpsc::Sender<recognizer::ActionLine>>,
) -> anyhow::Result<Opened> {
    let dir = &config.bank_dir;
    let context = || format!("cannot open the bank in {}", dir.display());
    let (encoder, own, (store, bank, report)) = match open_store(&encoder, model, config) {
        Err(StoreError::OtherCodebook(d, theirs, ours)) if config.recognizer.fit_codebook => {
            let Some(own) = codebooks::read(dir, theirs).with_context(context)? else {
                return Err(anyhow::Error::new(StoreError::OtherCodebook(d, theirs, ours)).context(context()));
            };
            let fitted = Arc::new(own.encoder);
            let opened = open_store(&fitted, model, config).with_context(context)?;
            (fitted, Some(own.fitted_on), opened)
        }
        opened => (encoder, None, opened.with_context(context)?),
    };
    let mut rconfig = config.recognizer.clone();
    rconfig.max_line = config.max_line;
    rconfig.auth_required = config.token.is_some();
    rconfig.targets = config.targets();
    rconfig.preprocess = model.preprocess.clone();
    Ok(Opened {
        gestures: bank.len(),
        channels: encoder.channels(),
        fitted_on: own,
        recognizer: Recognizer::new(rconfig, encoder, own, bank, store, actions),
        report,
    })
}

fn open_store(
    encoder: &Arc<Encoder>,
    model: &Config,
    config: &ServerConfig,
) -> Result<(Store, Bank, store::LoadReport), StoreError> {
    Store::open(
        &config.bank_dir,
        codebooks::fingerprint_of(encoder),
        config.snapshot_every,
        || Bank::for_encoder(model.model.clone(), model.decision, encoder).expect("checked config"),
        |b| b.attach_distances(&encoder.all_codeword_distances()),
    )
}

/// A loaded server, not yet listening: the bank is read (and locked) before any client can
/// connect, so that a server that cannot start never accepts one.
pub struct Server {
    config: ServerConfig,
    opened: Opened,
    actions: mpsc::Receiver<recognizer::ActionLine>,
    http: Option<TcpListener>,
    osc: crate::osc::Osc,
}

impl Server {
    /// Loads (or creates) the bank and builds the recognizer.
    pub fn load(encoder: Arc<Encoder>, model: &Config, config: ServerConfig) -> anyhow::Result<Self> {
        if let Some(token) = &config.token {
            auth::check_token(token)?;
        }
        let (action_tx, actions) = mpsc::channel(256);
        let opened = open(encoder, model, &config, Some(action_tx))?;
        tracing::info!(
            gestures = opened.gestures,
            replayed = opened.report.replayed,
            skipped = opened.report.skipped,
            truncated = opened.report.truncated_bytes,
            dir = %config.bank_dir.display(),
            "bank loaded"
        );
        for bad in &opened.report.bad_snapshots {
            tracing::warn!(snapshot = %bad, "skipped a damaged snapshot");
        }
        Ok(Self {
            config,
            opened,
            actions,
            http: None,
            osc: Default::default(),
        })
    }

    /// Also serves the web page and its WebSocket (the same protocol) on `listener`.
    pub fn with_http(mut self, listener: TcpListener) -> Self {
        self.http = Some(listener);
        self
    }

    /// Also takes readings, and sends recognitions, as OSC over UDP.
    pub fn with_osc(mut self, osc: crate::osc::Osc) -> Self {
        self.osc = osc;
        self
    }

    /// Gestures in the loaded bank.
    pub fn gestures(&self) -> usize {
        self.opened.gestures
    }

    /// What was loaded.
    pub fn opened(&self) -> &Opened {
        &self.opened
    }

    /// Serves on `listener` until `shutdown` resolves, then closes every connection and
    /// writes a snapshot. Returns the bank as it was at the end.
    pub async fn serve(self, listener: TcpListener, shutdown: impl Future<Output = ()>) -> anyhow::Result<Bank> {
        serve(self, listener, shutdown).await
    }
}

/// Loads the bank, then serves until `shutdown` resolves (see [`Server`]).
pub async fn run(
    listener: TcpListener,
    encoder: Arc<Encoder>,
    model: &Config,
    config: ServerConfig,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<Bank> {
    Server::load(encoder, model, config)?.serve(listener, shutdown).await
}

async fn serve(server: Server, listener: TcpListener, shutdown: impl Future<Output = ()>) -> anyhow::Result<Bank> {
    let Server {
        config,
        opened,
        actions: action_rx,
        http,
        osc,
    } = server;
    let (events, rx) = mpsc::channel(4096);
    let targets = config.targets();
    // A weak sender: the forwarder, detached, must not keep the recognizer alive.
    let report = {
        let events = events.downgrade();
        move |outcome| {
            let Some(events) = events.upgrade() else { return };
            if let Err(e) = events.try_send(Event::ActionDone(outcome)) {
                // The recognizer is that far behind: say so here rather than wait on it.
                tracing::warn!(cause = %e, "an action's outcome could not be reported to clients");
            }
        }
    };
    tokio::spawn(actions::forward(targets, action_rx, report));
    let recognizer = opened.recognizer;
    let thread = std::thread::Builder::new()
        .name("recognizer".into())
        .spawn({
            let waker = events.downgrade();
            move || recognizer.run(rx, waker)
        })
        .context("cannot start the recognizer thread")?;
    // Spawned tasks live in JoinSets, which abort them when dropped: should this future be
    // cancelled, none goes on by itself (the ticker would keep the recognizer alive).
    let mut ticker = JoinSet::new();
    {
        let events = events.clone();
        ticker.spawn(async move {
            let mut every = tokio::time::interval(Duration::from_millis(200));
            loop {
                every.tick().await;
                if events.send(Event::Tick).await.is_err() {
                    break;
                }
            }
        });
    }
    let permits = Arc::new(Semaphore::new(config.max_connections));
    let shared = Arc::new(Shared {
        config: config.clone(),
        events: events.clone(),
        permits: Arc::clone(&permits),
        waiting: auth::Waiting::new(config.max_unauthenticated),
        throttle: auth::Throttle::new(GUESS_INTERVAL),
    });
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut next_client = 1;
    let mut tasks = JoinSet::new();
    // The web layer hands each upgraded WebSocket over here, to be admitted and served
    // exactly as a TCP connection is.
    let (web_tx, mut web_rx) = mpsc::channel(64);
    // The web and OSC layers' tasks.
    let mut layers = JoinSet::new();
    if let Some(http) = http {
        let gate = crate::web::Gate::new(config.token.is_some(), config.max_line, web_tx);
        layers.spawn(crate::web::serve(http, config.max_connections, gate));
    } else {
        drop(web_tx);
    }
    // The OSC directions hand over a connection of their own the same way.
    let (osc_in_tx, mut osc_in_rx) = mpsc::channel(1);
    let (osc_out_tx, mut osc_out_rx) = mpsc::channel(1);
    if let Some(input) = osc.input {
        let token = config.token.clone();
        layers.spawn(async move {
            if let Err(e) = crate::osc::run_input(input, token, osc_in_tx).await {
                tracing::error!(cause = %e, "OSC input stopped");
            }
        });
    }
    if let Some(target) = osc.output {
        let token = config.token.clone();
        layers.spawn(async move {
            if let Err(e) = crate::osc::run_output(target, token, osc_out_tx).await {
                tracing::error!(cause = %e, "OSC output stopped");
            }
        });
    }
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            accepted = listener.accept() => {
                let (socket, peer) = match accepted {
                    Ok(x) => x,
                    Err(e) => {
                        // Out of file descriptors, say: wait a moment rather than spin.
                        tracing::error!(cause = %e, "accept failed");
                        tokio::time::sleep(Duration::from_millis(50)).await;
                        continue;
                    }
                };
                let _ = socket.set_nodelay(true);
                admit(&mut tasks, Tcp(socket), peer, next_client, &shared, &stop_rx);
                next_client += 1;
            }
            Some((socket, peer)) = web_rx.recv() => {
                admit(&mut tasks, socket, peer, next_client, &shared, &stop_rx);
                next_client += 1;
            }
            Some((osc, peer)) = osc_in_rx.recv() => {
                admit(&mut tasks, osc, peer, next_client, &shared, &stop_rx);
                next_client += 1;
            }
            Some((osc, peer)) = osc_out_rx.recv() => {
                admit(&mut tasks, osc, peer, next_client, &shared, &stop_rx);
                next_client += 1;
            }
            _ = &mut shutdown => break,
        }
        // Reap finished connections so the set does not grow.
        while tasks.try_join_next().is_some() {}
    }
    tracing::info!("shutting down");
    drop(listener);
    let _ = stop_tx.send(true);
    layers.abort_all();
    let drain = async { while tasks.join_next().await.is_some() {} };
    if tokio::time::timeout(Duration::from_secs(5), drain).await.is_err() {
        tracing::warn!("some connections did not close in 5 s");
    }
    ticker.abort_all();
    let _ = events.send(Event::Shutdown).await;
    drop(events);
    drop(shared);
    let bank = tokio::task::spawn_blocking(move || thread.join())
        .await
        .context("recognizer thread")?
        .map_err(|_| anyhow::anyhow!("the recognizer thread panicked"))?;
    Ok(bank)
}

/// Starts serving a new connection, or refuses it when the server is full.
fn admit<T: Transport>(
    tasks: &mut JoinSet<()>,
    socket: T,
    peer: SocketAddr,
    client: u64,
    shared: &Arc<Shared>,
    stop: &watch::Receiver<bool>,
) {
    // With a token, a connection takes its permit at its hello: until then it waits among
    // at most `max_unauthenticated`.
    let admitted = match &shared.config.token {
        Some(_) => Ok(Admitted::Waiting(shared.waiting.admit(client))),
        None => Arc::clone(&shared.permits).try_acquire_owned().map(Admitted::Served),
    };
    match admitted {
        Ok(admitted) => {
            tasks.spawn(connection(
                socket,
                peer,
                client,
                Arc::clone(shared),
                admitted,
                stop.clone(),
            ));
        }
        Err(_) => {
            tasks.spawn(refuse(
                socket,
                ProtoError::new(ErrorCode::ServerBusy, "too many connections; try again later"),
            ));
        }
    }
}

/// Tells a connection why it is refused, then closes it.
async fn refuse<T: Transport>(socket: T, e: ProtoError) {
    let (_, mut writer) = socket.split();
    let line = Message::error(None, &e).encode();
    let sent = tokio::time::timeout(Duration::from_secs(1), writer.write_lines(line.as_bytes())).await;
    if matches!(sent, Ok(Ok(()))) {
        writer.close().await;
    }
}

/// Where a new connection stands.
enum Admitted {
    /// Served: it holds one of `max_connections`.
    Served(tokio::sync::OwnedSemaphorePermit),
    /// Waiting to say hello with the token; told if it is closed to make room.
    Waiting(Arc<Notify>),
}

/// Why a connection ends.
enum Close {
    Eof,
    /// A fatal error, with the id of the request that caused it.
    Fatal(ProtoError, Option<serde_json::Value>),
    /// Refused by the recognizer, whose reply is queued.
    Finished,
    Killed,
}

/// How long a connection the recognizer refused goes on reading (and discarding) after its
/// last reply is written: closing with unread bytes would reset the connection, and the
/// peer (`nc < transcript`) could lose that reply.
const LINGER: Duration = Duration::from_secs(1);

async fn connection<T: Transport>(
    socket: T,
    peer: SocketAddr,
    client: u64,
    shared: Arc<Shared>,
    admitted: Admitted,
    stop: watch::Receiver<bool>,
) {
    let (permit, evicted) = match admitted {
        Admitted::Served(permit) => (Some(permit), None),
        Admitted::Waiting(notice) => (None, Some(notice)),
    };
    serve_connection(socket, peer, client, &shared, permit, evicted, stop).await;
    shared.waiting.leave(client);
}

async fn serve_connection<T: Transport>(
    socket: T,
    peer: SocketAddr,
    client: u64,
    shared: &Shared,
    mut permit: Option<tokio::sync::OwnedSemaphorePermit>,
    evicted: Option<Arc<Notify>>,
    mut stop: watch::Receiver<bool>,
) {
    let config = &shared.config;
    let (mut reader, writer) = socket.split();
    let (tx, rx) = outbox::outbox(config.send_queue_bytes);
    let (kill, finish) = (Arc::new(Notify::new()), Arc::new(Notify::new()));
    let mut authed = config.token.is_none();
    let handle = ClientHandle::new(tx.clone(), Arc::clone(&kill), Arc::clone(&finish), authed);
    if shared.events.send(Event::Connect { client, handle }).await.is_err() {
        return;
    }
    tracing::debug!(client, %peer, "connected");
    let mut write_task = JoinSet::new();
    write_task.spawn(write_loop(writer, rx, config.write_timeout));
    let mut framer = LineFramer::new(config.max_line);
    // One idle timer and one kill and stop listener for the connection's life, not one per
    // read: at a reading every 10 ms from each glove, per-read ones were 7% of the CPU.
    let idle = config.idle_timeout.unwrap_or(Duration::MAX);
    let mut last_read = tokio::time::Instant::now();
    let idle_timer = tokio::time::sleep(idle);
    tokio::pin!(idle_timer);
    let killed = kill.notified();
    tokio::pin!(killed);
    let finished = finish.notified();
    tokio::pin!(finished);
    let stopping = stop.changed();
    tokio::pin!(stopping);
    let hello_by = tokio::time::Instant::now() + config.hello_timeout;
    let hello_deadline = tokio::time::sleep_until(hello_by);
    tokio::pin!(hello_deadline);
    let evicted = evicted.unwrap_or_default();
    let made_room = evicted.notified();
    tokio::pin!(made_room);
    // Errors found here go through the recognizer too, so that every reply keeps its
    // request's place in line.
    let reply = |e: ProtoError, re| Event::Reply {
        client,
        message: Message::error(re, &e),
    };
    let close = 'conn: loop {
        tokio::select! {
            // The read first: woken by a reading, the loop polls nothing else before it.
            // The other branches are polled whenever the read waits, and tokio's
            // cooperative budget makes even a flooded socket's read wait after some 128
            // operations of one poll of the task, so a flood cannot starve them.
            biased;
            read = reader.read_into(&mut framer) => {
                last_read = tokio::time::Instant::now();
                match read {
                    Err(e) => {
                        tracing::debug!(client, cause = %e, "read failed");
                        break Close::Eof;
                    }
                    Ok(false) => break Close::Eof,
                    Ok(true) => {}
                }
                while let Some(frame) = framer.next_frame() {
                    let line = match frame {
                        Frame::TooLong => {
                            if !authed {
                                break 'conn Close::Fatal(ProtoError::new(ErrorCode::Unauthorized, "say hello with the token first"), None);
                            }
                            let e = ProtoError::new(ErrorCode::LineTooLong, format!("line longer than {} bytes; discarded", config.max_line));
                            if shared.events.send(reply(e, None)).await.is_err() { break 'conn Close::Eof; }
                            continue;
                        }
                        Frame::Line(l) => l,
                    };
                    if line.iter().all(u8::is_ascii_whitespace) {
                        continue;
                    }
                    let envelope = match decode(line) {
                        Ok(e) => e,
                        // Before its hello a connection gets no answer but the one that closes it.
                        Err((re, _)) if !authed => {
                            break 'conn Close::Fatal(ProtoError::new(ErrorCode::Unauthorized, "say hello with the token first"), re);
                        }
                        Err((re, e)) => {
                            if shared.events.send(reply(e, re)).await.is_err() { break 'conn Close::Eof; }
                            continue;
                        }
                    };
                    if let Request::Hello { proto, token, role, .. } = &envelope.request {
                        if *proto != PROTO_VERSION {
                            break 'conn Close::Fatal(ProtoError::new(ErrorCode::UnsupportedProto, format!("this server speaks proto {PROTO_VERSION}, not {proto}")), envelope.id);
                        }
                        if let (Some(expected), false) = (&config.token, authed) {
                            let matches = || token.as_deref().is_some_and(|t| auth::token_matches(expected, t));
                            let good = match shared.throttle.check(peer.ip(), hello_by, matches).await {
                                Ok(good) => good,
                                Err(wait) => break 'conn Close::Fatal(ProtoError::new(ErrorCode::Unauthorized, format!("too many wrong tokens from {}; try again in {:.1} s", peer.ip(), wait.as_secs_f64())), envelope.id),
                            };
                            if !good {
                                // Slow down guessing on this connection too.
                                tokio::time::sleep(GUESS_INTERVAL).await;
                                break 'conn Close::Fatal(ProtoError::new(ErrorCode::Unauthorized, "wrong or missing token"), envelope.id);
                            }
                            match Arc::clone(&shared.permits).try_acquire_owned() {
                                Ok(p) => permit = Some(p),
                                Err(_) => break 'conn Close::Fatal(ProtoError::new(ErrorCode::ServerBusy, "too many connections; try again later"), envelope.id),
                            }
                            shared.waiting.leave(client);
                        }
                        authed = true;
                        let _ = shared.events.send(Event::Hello { client, role: *role }).await;
                    } else if !authed {
                        break 'conn Close::Fatal(ProtoError::new(ErrorCode::Unauthorized, "say hello with the token first"), envelope.id);
                    }
                    let event = Event::Request { client, id: envelope.id, request: envelope.request };
                    if shared.events.send(event).await.is_err() {
                        break 'conn Close::Fatal(ProtoError::new(ErrorCode::ShuttingDown, "the server is stopping"), None);
                    }
                }
            }
            _ = &mut idle_timer, if config.idle_timeout.is_some() => {
                // It fires once per idle period; reads since then move it on.
                match last_read.checked_add(idle) {
                    Some(at) if at > tokio::time::Instant::now() => idle_timer.as_mut().reset(at),
                    _ => break Close::Fatal(ProtoError::new(ErrorCode::IdleTimeout, format!("nothing received for {} s", idle.as_secs())), None),
                }
            }
            _ = &mut hello_deadline, if !authed => break Close::Fatal(ProtoError::new(ErrorCode::Unauthorized, format!("no hello with the token within {} s of connecting", config.hello_timeout.as_secs_f64())), None),
            _ = &mut made_room, if !authed => break Close::Fatal(ProtoError::new(ErrorCode::ServerBusy, "too many connections waiting to say hello; the one waiting longest is closed"), None),
            _ = &mut killed => break Close::Killed,
            // The recognizer refused it for good and queued its last reply: flush, close.
            _ = &mut finished => break Close::Finished,
            _ = &mut stopping => break Close::Fatal(ProtoError::new(ErrorCode::ShuttingDown, "the server is stopping"), None),
        }
    };
    if let Close::Fatal(e, re) = &close {
        tracing::debug!(client, code = ?e.code, "closing");
        let _ = shared.events.send(reply(e.clone(), re.clone())).await;
    }
    // The recognizer drops its sender on Disconnect, after every reply queued before it;
    // the writer then drains the queue and closes.
    let _ = shared.events.send(Event::Disconnect { client }).await;
    drop(tx);
    match close {
        Close::Eof | Close::Fatal(..) | Close::Finished => {
            if tokio::time::timeout(config.write_timeout, write_task.join_next())
                .await
                .is_err()
            {
                tracing::debug!(client, "gave up flushing to a closing client");
            }
            if matches!(close, Close::Finished) {
                let drain = async {
                    while let Ok(true) = reader.read_into(&mut framer).await {
                        while framer.next_frame().is_some() {}
                    }
                };
                let _ = tokio::time::timeout(LINGER, drain).await;
            }
        }
        Close::Killed => {
            // Its queue is full: it is not reading. Drop what is queued.
            tracing::debug!(client, "closing a slow consumer");
            write_task.abort_all();
        }
    }
    drop(permit);
}

/// Most bytes of queued lines written in one go.
const WRITE_BATCH: usize = 64 * 1024;

async fn write_loop<W: Outbound>(mut writer: W, mut rx: outbox::Inbox, timeout: Duration) {
    let mut batch = Vec::with_capacity(WRITE_BATCH);
    while rx.recv_batch(&mut batch, WRITE_BATCH).await {
        match tokio::time::timeout(timeout, writer.write_lines(&batch)).await {
            Ok(Ok(())) => rx.written(batch.len()),
            _ => return,
        }
        batch.clear();
    }
    writer.close().await;
}
