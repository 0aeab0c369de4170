//! The recognizer: sole owner of the bank, the encoder and every stream's segmenter. It runs
//! on a thread of its own, takes [`Event`]s from the connections, and answers through each
//! client's bounded outbound queue. Training and fsync happen here, off the async runtime.

use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use tokio::sync::{mpsc, Notify};

use crate::core::bank::{Bank, BankError, LearningConfig, Segmentation};
use crate::core::encoder::{Encoder, Preprocessor};
use crate::core::features::PreprocessConfig;
use crate::core::segment::{ChannelScales, SegmenterConfig};
use crate::protocol::reply::{Ended, Started, Welcomed};
use crate::protocol::{Counters, ErrorCode, Message, Pong, ProtoError, ReadingItem, Reply, Request, Role, Topic};

pub use super::actions::ActionLine;
use super::actions::{Outcome, Targets};
use super::store::{Store, StoreError};
use super::trainer::Trainer;

mod auto_learn;
mod changes;
mod codebook;
mod connections;
mod edits;
mod fair;
mod info;
mod queries;
mod signal;
mod streams;
mod undo;

use auto_learn::{JobTag, PendingAuto};
use changes::LearnResult;
use queries::{Closed, PendingQuery};
use streams::StreamState;
pub use streams::MAX_SEQ_GAP;
use undo::{LearnedChange, UndoEntry};

/// A connection's number.
pub type ClientId = u64;

/// What the recognizer needs to reach a client.
#[derive(Debug)]
pub struct ClientHandle {
    /// Outbound lines, bounded in bytes: when it is full the client is too slow and is
    /// dropped.
    pub tx: super::outbox::Outbox,
    /// Wakes the connection to close it at once, dropping what is queued.
    pub kill: Arc<Notify>,
    /// Wakes the connection to close it once what is queued is written.
    pub finish: Arc<Notify>,
    /// Refused for good: its requests still queued are dropped unanswered.
    pub closing: bool,
    /// Pushes it wants: none until it may have them (said hello with the token, where one
    /// is needed).
    pub topics: HashSet<Topic>,
    /// Whether it may see pushes and streams: from connect without a token, else from a
    /// hello with it.
    pub authed: bool,
    /// Collector or client.
    pub role: Role,
    /// The run a collector named in its hello: a stream its readings start belongs to it.
    pub session: Option<String>,
}

impl ClientHandle {
    /// A new connection's: every topic once `authed`, a client until its hello says otherwise.
    pub fn new(tx: super::outbox::Outbox, kill: Arc<Notify>, finish: Arc<Notify>, authed: bool) -> Self {
        Self {
            tx,
            kill,
            finish,
            closing: false,
            topics: Self::topics(authed),
            authed,
            role: Role::Client,
            session: None,
        }
    }

    fn topics(authed: bool) -> HashSet<Topic> {
        match authed {
            true => Topic::DEFAULT.into_iter().collect(),
            false => HashSet::new(),
        }
    }
}

/// Input to the recognizer.
#[derive(Debug)]
pub enum Event {
    /// A connection opened.
    Connect {
        /// Its number.
        client: ClientId,
        /// How to reach it.
        handle: ClientHandle,
    },
    /// A connection said hello.
    Hello {
        /// Its number.
        client: ClientId,
        /// Its role.
        role: Role,
    },
    /// A connection closed.
    Disconnect {
        /// Its number.
        client: ClientId,
    },
    /// A decoded request.
    Request {
        /// From whom.
        client: ClientId,
        /// Its id.
        id: Option<Value>,
        /// The request.
        request: Request,
    },
    /// A reply the connection made itself (a line that did not decode, say), sent through
    /// here so that replies keep the order of the requests.
    Reply {
        /// To whom.
        client: ClientId,
        /// The message.
        message: Message,
    },
    /// Time passes: expire queries, retrain when idle.
    Tick,
    /// The trainer thread finished a job.
    Trained,
    /// An action was delivered to its target, or could not be.
    ActionDone(Outcome),
    /// Write a final snapshot and stop.
    Shutdown,
}

/// Recognizer settings.
#[derive(Clone, Debug)]
pub struct RecognizerConfig {
    /// How gestures are cut from streams.
    pub segmenter: SegmenterConfig,
    /// Unanswered queries expire after this.
    pub query_ttl: Duration,
    /// At most this many open queries; the oldest expires first.
    pub max_queries: usize,
    /// Retrain in batch after this long without readings (and fit a bank's own codebook
    /// on every example taught).
    pub idle_retrain_after: Duration,
    /// Retrain changed gestures in batch from random starts when idle, keeping a model
    /// only if it explains the examples better.
    pub batch_retrain: bool,
    /// Seed for batch retraining's random starts.
    pub seed: u64,
    /// Keep raw readings with each example, so a new codebook can re-encode it.
    pub keep_recordings: bool,
    /// Longest line, for the hello.
    pub max_line: usize,
    /// Whether clients must say hello with a token first, for the hello.
    pub auth_required: bool,
    /// Learn from certain recognitions (the bank and each gesture have switches too).
    pub auto_learn: bool,
    /// Most of one core the trainer thread may use (0-1]. On a machine with no core to
    /// spare, training at full speed even at the lowest priority slows classification
    /// (cache, memory and the scheduler are shared); measured in docs/BENCHMARKS.md.
    pub learn_cpu: f64,
    /// The example bound and the safeguards (drift, admission gate).
    pub learning: LearningConfig,
    /// Recognitions and answers remembered for undo.
    pub undo_depth: usize,
    /// Most streams followed at once (each has a segmenter, and may hold a gesture of up
    /// to `segmenter.max_readings` readings); a reading that would start one more is
    /// refused with `too_many_streams`.
    pub max_streams: usize,
    /// A stream with no reading for this long is forgotten, with any gesture it had begun.
    pub stream_idle: Duration,
    /// Where actions may go: a client's action may name only these.
    pub targets: Targets,
    /// Most streams one connection may own.
    pub max_streams_per_connection: usize,
    /// A stream whose owner has gone is forgotten after this long without readings (its
    /// collector run may reconnect and go on meanwhile).
    pub orphan_idle: Duration,
    /// Most readings held, over all streams, for gestures under way; past it, the stream
    /// whose reading passed it loses its gesture under way (`too_many_readings`).
    pub max_held_readings: usize,
    /// Most gestures in the bank; a new one past it is refused (`bank_full`).
    pub max_gestures: usize,
    /// How streams are cut into gestures where no `segmentation` request chose (the bank
    /// keeps what requests chose).
    pub segmentation: Segmentation,
    /// No codebook was given: a device whose channels the codebook does not take, declared
    /// to an empty bank, gets a codebook fitted from its own examples.
    pub fit_codebook: bool,
    /// The preprocessing such a codebook is fitted with.
    pub preprocess: PreprocessConfig,
}

impl Default for RecognizerConfig {
    fn default() -> Self {
        Self {
            segmenter: SegmenterConfig::default(),
            query_ttl: Duration::from_secs(120),
            max_queries: 100,
            idle_retrain_after: Duration::from_secs(2),
            batch_retrain: true,
            seed: 1,
            keep_recordings: true,
            max_line: crate::protocol::DEFAULT_MAX_LINE,
            auth_required: false,
            auto_learn: true,
            learn_cpu: 0.25,
            learning: LearningConfig::default(),
            undo_depth: 64,
            max_streams: 1024,
            stream_idle: Duration::from_secs(600),
            targets: Targets::default(),
            max_streams_per_connection: 16,
            orphan_idle: Duration::from_secs(60),
            max_held_readings: 1 << 18,
            max_gestures: 1000,
            segmentation: Segmentation::Stillness,
            fit_codebook: false,
            preprocess: crate::core::config::Preset::Default.config().preprocess,
        }
    }
}

/// The recognizer's state.
pub struct Recognizer {
    config: RecognizerConfig,
    encoder: Arc<Encoder>,
    preprocessor: Preprocessor,
    /// The encoder's channel scales, one copy for every stream's segmenter.
    scales: ChannelScales,
    bank: Bank,
    store: Store,
    streams: HashMap<String, StreamState>,
    /// Readings the streams' segmenters hold for gestures under way, all together.
    held: usize,
    queries: HashMap<String, PendingQuery>,
    closed: HashMap<String, Closed>,
    closed_order: VecDeque<String>,
    clients: HashMap<ClientId, ClientHandle>,
    next_qid: u64,
    push_seq: u64,
    /// Whether any client wants `signal` pushes (see [`signal`]).
    signal_watched: bool,
    stats: Counters,
    started: Instant,
    last_reading: Instant,
    /// Gestures changed since their last batch retrain.
    dirty: Vec<String>,
    rng: ChaCha8Rng,
    actions: Option<mpsc::Sender<ActionLine>>,
    undo: VecDeque<UndoEntry>,
    pending: VecDeque<PendingAuto>,
    next_ticket: u64,
    /// Trains examples from recognitions off this thread; set by [`Self::run`].
    trainer: Option<Trainer<JobTag>>,
    /// Counts the changes to the bank, so that a model trained on a copy is applied only
    /// to the bank it was trained from.
    version: u64,
    /// Set when the bank fits its own codebook.
    own: Option<codebook::Own>,
    /// Wakes the run loop from another thread (set by [`Self::run`]).
    wake: Option<Arc<dyn Fn() + Send + Sync>>,
}

fn now_ms() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as u64)
}

fn proto_err(code: ErrorCode, m: impl Into<String>) -> ProtoError {
    ProtoError::new(code, m)
}

fn bank_err(e: BankError) -> ProtoError {
    let code = match &e {
        BankError::NotFound(_) => ErrorCode::NotFound,
        BankError::BadName(_) => ErrorCode::BadLabel,
        BankError::Exists(_) => ErrorCode::Exists,
        BankError::BadExample(_) => ErrorCode::BadValue,
        BankError::TooManyStreamChoices => ErrorCode::TooManyStreams,
        BankError::Hmm(_) | BankError::File(_) => ErrorCode::Internal,
    };
    proto_err(code, e.to_string())
}

fn store_err(e: StoreError) -> ProtoError {
    proto_err(ErrorCode::StorageError, format!("not saved, so not changed: {e}"))
}

impl Recognizer {
    /// A recognizer over a loaded bank and its store.
    pub fn new(
        config: RecognizerConfig,
        encoder: Arc<Encoder>,
        fitted_on: Option<usize>,
        bank: Bank,
        store: Store,
        actions: Option<mpsc::Sender<ActionLine>>,
    ) -> Self {
        let mut bank = bank;
        bank.set_learning(config.learning);
        let chosen = bank.segmentation();
        if !chosen.is_empty() {
            tracing::info!(
                server = chosen.server_mode(config.segmentation).as_str(),
                streams = chosen.streams.len(),
                "segmentation as clients chose it, kept with the bank (a segmentation request with mode \"default\" gives the command line's back)"
            );
        }
        let dirty = bank.gestures().iter().map(|g| g.name.clone()).collect();
        Self {
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            preprocessor: encoder.preprocessor(),
            scales: ChannelScales::new(encoder.channel_scale()),
            config,
            encoder,
            bank,
            store,
            streams: HashMap::new(),
            held: 0,
            queries: HashMap::new(),
            closed: HashMap::new(),
            closed_order: VecDeque::new(),
            clients: HashMap::new(),
            next_qid: 1,
            push_seq: 0,
            signal_watched: false,
            stats: Counters::default(),
            started: Instant::now(),
            last_reading: Instant::now(),
            dirty,
            actions,
            undo: VecDeque::new(),
            pending: VecDeque::new(),
            next_ticket: 1,
            trainer: None,
            version: 0,
            own: fitted_on.map(codebook::Own::new),
            wake: None,
        }
    }

    /// Runs until `Shutdown` arrives or every sender is gone, then writes a snapshot.
    /// `waker` lets the trainer thread wake it when a job is done.
    pub fn run(mut self, mut events: mpsc::Receiver<Event>, waker: mpsc::WeakSender<Event>) -> Bank {
        let wake = Arc::new(move || {
            if let Some(tx) = waker.upgrade() {
                // A full queue needs no wake-up: the loop looks for results between events.
                let _ = tx.try_send(Event::Trained);
            }
        });
        self.wake = Some(wake.clone());
        match Trainer::spawn(self.config.learn_cpu, move || wake()) {
            Ok(t) => self.trainer = Some(t),
            Err(e) => tracing::warn!(cause = %e, "no training thread; learning from recognitions when idle"),
        }
        let mut waiting = fair::Fair::default();
        let mut senders_gone = false;
        loop {
            if let Some(done) = self.trainer.as_mut().and_then(Trainer::try_done) {
                self.finish_job(done);
            }
            self.start_job();
            self.refit_codebook(false);
            while !senders_gone && waiting.len() < fair::AHEAD {
                match events.try_recv() {
                    Ok(event) => waiting.push(event),
                    Err(mpsc::error::TryRecvError::Empty) => break,
                    Err(mpsc::error::TryRecvError::Disconnected) => senders_gone = true,
                }
            }
            let event = match waiting.pop() {
                Some(event) => event,
                None if senders_gone => break,
                None => {
                    // Nothing waiting and no trainer: learn from a recognition, then look again.
                    if self.trainer.is_none() && self.learn_one_pending() {
                        continue;
                    }
                    match events.blocking_recv() {
                        Some(event) => event,
                        None => break,
                    }
                }
            };
            if matches!(event, Event::Shutdown) {
                break;
            }
            self.handle(event);
        }
        self.learn_pending();
        if let Err(e) = self.store.snapshot(&self.bank) {
            tracing::error!(cause = %e, "final snapshot failed; the journal still holds every change");
        }
        self.bank
    }

    /// Handles one event.
    pub fn handle(&mut self, event: Event) {
        match event {
            Event::Connect { client, handle } => {
                self.clients.insert(client, handle);
                let hello = Message::Hello {
                    server: "gestured".into(),
                    version: env!("CARGO_PKG_VERSION").into(),
                    proto: crate::protocol::PROTO_VERSION,
                    max_line: self.config.max_line,
                    channels: self.encoder.channels(),
                    auth_required: self.config.auth_required,
                    gestures: self.bank.len(),
                    query_ttl_s: self.config.query_ttl.as_secs_f64(),
                };
                self.send(client, &hello);
            }
            Event::Hello { client, role } => {
                // Sent only after the token was checked.
                if let Some(c) = self.clients.get_mut(&client) {
                    c.role = role;
                    if !c.authed {
                        c.authed = true;
                        c.topics = ClientHandle::topics(true);
                    }
                }
            }
            Event::Disconnect { client } => {
                self.clients.remove(&client);
                self.watch_signals();
            }
            Event::Request { client, id, request } => {
                if self.clients.get(&client).is_some_and(|c| c.closing) {
                    return;
                }
                // A request whose answer involves the bank's models or examples sees (and
                // classifies with) every recognition before it learned. Readings, and the
                // requests that read no model, do not wait: under load the queue of
                // recognitions to learn can hold seconds of training.
                if !matches!(
                    request,
                    Request::Reading { .. }
                        | Request::Readings { .. }
                        | Request::Start { .. }
                        | Request::End { .. }
                        | Request::Hello { .. }
                        | Request::Ping {}
                        | Request::Stats {}
                        | Request::Codebook {}
                        | Request::Subscribe { .. }
                ) {
                    self.learn_pending();
                }
                if let Some(reply) = self.request(client, id.clone(), request) {
                    let msg = match reply {
                        Ok(detail) => Message::ok(id, detail),
                        Err(e) => Message::error(id, &e),
                    };
                    self.send(client, &msg);
                }
            }
            Event::Reply { client, message } => self.send(client, &message),
            Event::Tick => self.tick(),
            Event::ActionDone(outcome) => self.action_done(outcome),
            Event::Trained | Event::Shutdown => {}
        }
    }

    /// Sends to one client; a full queue drops the client.
    fn send(&mut self, client: ClientId, msg: &Message) {
        let line: Arc<str> = msg.encode().into();
        self.send_line(client, line);
    }

    fn send_line(&mut self, client: ClientId, line: Arc<str>) {
        let Some(c) = self.clients.get(&client) else { return };
        if !c.tx.send(line) {
            // Full (or closed): this client does not keep up. Drop it; nobody else waits.
            if let Some(c) = self.clients.remove(&client) {
                self.stats.slow_consumers += 1;
                c.kill.notify_one();
                tracing::warn!(client, "dropping a client that does not read its messages");
            }
        }
    }

    /// Pushes to every client subscribed to the message's topic.
    fn push(&mut self, msg: Message) {
        let topic = msg.topic().expect("pushes have topics");
        let line: Arc<str> = msg.encode().into();
        let targets: Vec<ClientId> = self
            .clients
            .iter()
            .filter(|(_, c)| c.topics.contains(&topic))
            .map(|(&id, _)| id)
            .collect();
        for id in targets {
            self.send_line(id, Arc::clone(&line));
        }
    }

    fn next_seq(&mut self) -> u64 {
        self.push_seq += 1;
        self.push_seq
    }

    /// Answers a request: `None` for readings (no reply unless they are refused). One
    /// handler per kind, each in the module that owns what it touches.
    fn request(&mut self, client: ClientId, _id: Option<Value>, request: Request) -> Option<Result<Reply, ProtoError>> {
        if let Err(e) = self.check_target(&request) {
            return Some(Err(e));
        }
        let result = match request {
            Request::Reading {
                stream,
                seq,
                t_ms,
                values,
            } => {
                return self
                    .readings(client, &stream, &[ReadingItem { seq, t_ms, values }])
                    .err()
                    .map(Err)
            }
            Request::Readings { stream, items } => return self.readings(client, &stream, &items).err().map(Err),
            Request::Start { stream, seq } => self
                .start(client, &stream, seq)
                .map(|started| Started { started }.into()),
            Request::End { stream, seq } => self.end(client, &stream, seq).map(|ended| Ended { ended }.into()),
            Request::Gesture { stream, t_ms, values } => self.whole_gesture(&stream, t_ms, values).map(Reply::from),
            Request::Confirm { qid } => self.answer(&qid, None, false, None).map(Reply::from),
            Request::Correct { qid, label } => self.answer(&qid, Some(label), false, None).map(Reply::from),
            Request::New { qid, label, action } => self.answer(&qid, Some(label), true, action).map(Reply::from),
            Request::List { offset, limit } => Ok(self.list(offset, limit).into()),
            Request::Show { gesture, offset, limit } => self.show(&gesture, offset, limit).map(Reply::from),
            Request::Rename { from, to } => self.rename(from, to).map(Reply::from),
            Request::Delete { gesture } => self.delete(gesture).map(Reply::from),
            Request::Bind { gesture, action } => self.bind(gesture, Some(action)).map(Reply::from),
            Request::Unbind { gesture } => self.bind(gesture, None).map(Reply::from),
            Request::Retrain { gesture } => self.retrain_named(gesture).map(Reply::from),
            Request::Undo {
                stream,
                label,
                new,
                action,
            } => self.undo(stream.as_deref(), label, new, action).map(Reply::from),
            Request::RemoveExample { gesture, example } => self.remove_example(&gesture, example).map(Reply::from),
            Request::AutoLearn { gesture, on } => self.set_auto_learn(gesture, on).map(Reply::from),
            Request::Segmentation { stream, mode } => self.segmentation(stream, mode).map(Reply::from),
            Request::Example {
                gesture,
                example,
                points,
            } => self.example(&gesture, example, points).map(Reply::from),
            Request::Codebook {} => Ok(self.codebook_info().into()),
            Request::Stats {} => Ok(self.stats().into()),
            Request::Ping {} => Ok(Pong { pong: true }.into()),
            Request::Subscribe { topics } => Ok(self.subscribe(client, topics).into()),
            Request::Hello {
                role,
                name,
                session,
                device,
                require_empty_bank,
                ..
            } => self
                .hello(client, role, name, session, device, require_empty_bank)
                .map(|()| Welcomed {}.into()),
        };
        Some(result)
    }

    /// Refuses a request whose action names a target the operator did not allow.
    fn check_target(&self, request: &Request) -> Result<(), ProtoError> {
        let action = match request {
            Request::Bind { action, .. } => Some(action),
            Request::New { action, .. } | Request::Undo { action, .. } => action.as_ref(),
            _ => None,
        };
        match action.and_then(|a| a.target.as_deref()) {
            Some(target) if !self.config.targets.allows(target) => Err(proto_err(
                ErrorCode::TargetNotAllowed,
                format!("the server sends actions only to the endpoints its operator allowed (--action-target), not {target:?}"),
            )),
            _ => Ok(()),
        }
    }

    fn tick(&mut self) {
        self.push_signals();
        self.expire_queries();
        self.forget_idle_streams();
        let idle = self.last_reading.elapsed() >= self.config.idle_retrain_after;
        self.refit_codebook(idle);
        // While nobody is gesturing, try batch training from random starts on one changed
        // gesture per tick (paper section 7); keep it only if it explains the examples better.
        if idle && self.config.batch_retrain && self.store.failed().is_none() {
            if let Some(name) = self.dirty.pop() {
                if let Some(i) = self.bank.find(&name) {
                    if let Err(e) = self.retrain(i) {
                        tracing::warn!(gesture = %name, cause = %e, "background retraining failed");
                    }
                }
            }
        }
    }
}
