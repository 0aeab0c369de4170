//! The recognizer: sole owner of the bank, the encoder and every stream's segmenter. It runs
//! on a thread of its own, takes [`Event`]s from the connections, and answers through each
//! client's bounded outbound queue. Training and fsync happen here, off the async runtime.

use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};
use tokio::sync::{mpsc, Notify};

use crate::core::bank::{Bank, BankError, Classification, Decision, Example, LearningConfig, Origin, Revision, Update};
use crate::core::encoder::{Encoder, Preprocessor};
use crate::core::hmm::{DiscreteHmm, Observations};
use crate::core::recording::Recording;
use crate::core::segment::{Segmenter, SegmenterConfig};
use crate::protocol::{
    CandidateMsg, ErrorCode, GestureSummary, Message, ProtoError, QueryReason, ReadingItem, Request, Role, Topic,
};

use super::store::{encode_record, Durability, Op, Store, StoreError};
use super::trainer::{Done, Job, Trainer};

/// A connection's number.
pub type ClientId = u64;

/// What the recognizer needs to reach a client.
#[derive(Debug)]
pub struct ClientHandle {
    /// Outbound lines, bounded in bytes: when it is full the client is too slow and is
    /// dropped.
    pub tx: super::outbox::Outbox,
    /// Wakes the connection to close it.
    pub kill: Arc<Notify>,
    /// Pushes it wants.
    pub topics: HashSet<Topic>,
    /// Collector or client.
    pub role: Role,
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
    /// Retrain in batch after this long without readings.
    pub idle_retrain_after: Duration,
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
    /// (cache, memory and the scheduler are shared); measured in BENCHMARKS.md.
    pub learn_cpu: f64,
    /// The example bound and the drift safeguard.
    pub learning: LearningConfig,
    /// Recognitions and answers remembered for undo.
    pub undo_depth: usize,
}

impl Default for RecognizerConfig {
    fn default() -> Self {
        Self {
            segmenter: SegmenterConfig::default(),
            query_ttl: Duration::from_secs(120),
            max_queries: 100,
            idle_retrain_after: Duration::from_secs(2),
            seed: 1,
            keep_recordings: true,
            max_line: crate::protocol::DEFAULT_MAX_LINE,
            auth_required: false,
            auto_learn: true,
            learn_cpu: 0.25,
            learning: LearningConfig::default(),
            undo_depth: 64,
        }
    }
}

/// A recognition or answer that undo can take back.
struct UndoEntry {
    /// Ties it to its example while that waits in the queue of examples to learn.
    ticket: u64,
    stream: String,
    /// The gesture it was taken for.
    gesture: String,
    symbols: Observations,
    recording: Recording,
    /// What it changed, if it taught the gesture anything.
    learned: Option<LearnedChange>,
}

/// An example from a certain recognition, waiting to be learned by the trainer thread (or,
/// without one, when the recognizer has nothing else to do): classification never waits
/// for training.
struct PendingAuto {
    ticket: u64,
    gesture: String,
    stream: String,
    example: Example,
}

/// At most this many recognitions wait to be learned; past it the oldest is skipped (and
/// counted): under sustained overload the bank keeps classifying and learns what it can.
const MAX_PENDING_AUTO: usize = 256;

/// What a training job carries back: the example's undo ticket and stream, and the bank's
/// version it was trained against.
struct JobTag {
    ticket: u64,
    stream: String,
    version: u64,
}

/// What one learn changed, to put it back exactly.
struct LearnedChange {
    example: u64,
    /// The gesture's model and drift reference before, and the examples the learn removed;
    /// `None` if the learn created the gesture.
    before: Option<(DiscreteHmm, Option<f64>, Vec<Example>)>,
    /// The model it produced: if the gesture still has it, nothing changed it since.
    after: DiscreteHmm,
}

struct StreamState {
    segmenter: Segmenter,
    last_seq: Option<u64>,
}

struct PendingQuery {
    stream: String,
    best: Option<String>,
    recording: Recording,
    symbols: Observations,
    opened: Instant,
}

/// How a query ended, remembered for a while to tell late answers why they failed.
#[derive(Clone, Copy)]
enum Closed {
    Answered,
    Expired,
}

/// Counters reported by `stats`.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Stats {
    /// Readings accepted.
    pub readings: u64,
    /// Readings refused (bad channel count, say).
    pub readings_refused: u64,
    /// Readings whose seq was not after the stream's last (resent after a reconnect).
    pub readings_duplicate: u64,
    /// Readings missing from seq gaps.
    pub readings_missing: u64,
    /// Gestures classified.
    pub gestures: u64,
    /// By decision.
    pub certain: u64,
    /// By decision.
    pub ambiguous: u64,
    /// By decision.
    pub unknown: u64,
    /// Queries answered.
    pub answered: u64,
    /// Queries expired.
    pub expired: u64,
    /// Examples learned.
    pub learned: u64,
    /// Of those, added automatically after a certain recognition.
    pub auto_learned: u64,
    /// Certain recognitions not learned because too many waited (the recognizer was busy).
    pub auto_skipped: u64,
    /// Examples removed by the bound on examples per gesture.
    pub evicted: u64,
    /// Undos done.
    pub undone: u64,
    /// Times the drift safeguard dropped auto-added examples.
    pub drift_resets: u64,
    /// The last time it did: gesture, before, after, dropped.
    pub last_drift: Option<Value>,
    /// Batch retrains that kept a better model.
    pub retrained: u64,
    /// Batch retrains tried (by request or while idle).
    pub retrain_attempts: u64,
    /// Changes refused because storage failed.
    pub storage_errors: u64,
    /// Clients dropped for not reading.
    pub slow_consumers: u64,
    /// Actions sent.
    pub actions: u64,
    /// Total time spent training, ms.
    pub train_ms_total: f64,
    /// Total time spent encoding and scoring gestures, ms.
    pub classify_ms_total: f64,
}

/// The recognizer's state.
pub struct Recognizer {
    config: RecognizerConfig,
    encoder: Arc<Encoder>,
    preprocessor: Preprocessor,
    bank: Bank,
    store: Store,
    streams: HashMap<String, StreamState>,
    queries: HashMap<String, PendingQuery>,
    closed: HashMap<String, Closed>,
    closed_order: VecDeque<String>,
    clients: HashMap<ClientId, ClientHandle>,
    next_qid: u64,
    push_seq: u64,
    stats: Stats,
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
}

/// An action to forward to a robot endpoint.
#[derive(Clone, Debug)]
pub struct ActionLine {
    /// Where to ("host:port"); `None` for the configured default.
    pub target: Option<String>,
    /// The line to send, without newline.
    pub line: String,
}

/// What learning one example gives: the reply's detail, and what undo needs to put it back.
type LearnResult = Result<(Value, Option<LearnedChange>), ProtoError>;

const CLOSED_MEMORY: usize = 1024;
const MAX_CANDIDATES: usize = 5;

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
        bank: Bank,
        store: Store,
        actions: Option<mpsc::Sender<ActionLine>>,
    ) -> Self {
        let mut bank = bank;
        bank.set_learning(config.learning);
        let dirty = bank.gestures().iter().map(|g| g.name.clone()).collect();
        Self {
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            preprocessor: encoder.preprocessor(),
            config,
            encoder,
            bank,
            store,
            streams: HashMap::new(),
            queries: HashMap::new(),
            closed: HashMap::new(),
            closed_order: VecDeque::new(),
            clients: HashMap::new(),
            next_qid: 1,
            push_seq: 0,
            stats: Stats::default(),
            started: Instant::now(),
            last_reading: Instant::now(),
            dirty,
            actions,
            undo: VecDeque::new(),
            pending: VecDeque::new(),
            next_ticket: 1,
            trainer: None,
            version: 0,
        }
    }

    /// Runs until `Shutdown` arrives or every sender is gone, then writes a snapshot.
    /// `waker` lets the trainer thread wake it when a job is done.
    pub fn run(mut self, mut events: mpsc::Receiver<Event>, waker: mpsc::WeakSender<Event>) -> Bank {
        let wake = move || {
            if let Some(tx) = waker.upgrade() {
                // A full queue needs no wake-up: the loop looks for results between events.
                let _ = tx.try_send(Event::Trained);
            }
        };
        match Trainer::spawn(self.config.learn_cpu, wake) {
            Ok(t) => self.trainer = Some(t),
            Err(e) => tracing::warn!(cause = %e, "no training thread; learning from recognitions when idle"),
        }
        loop {
            if let Some(done) = self.trainer.as_mut().and_then(Trainer::try_done) {
                self.finish_job(done);
            }
            self.start_job();
            let event = match events.try_recv() {
                Ok(event) => event,
                Err(mpsc::error::TryRecvError::Empty) => {
                    // Nothing waiting and no trainer: learn from a recognition, then look again.
                    if self.trainer.is_none() && self.learn_one_pending() {
                        continue;
                    }
                    match events.blocking_recv() {
                        Some(event) => event,
                        None => break,
                    }
                }
                Err(mpsc::error::TryRecvError::Disconnected) => break,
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
                if let Some(c) = self.clients.get_mut(&client) {
                    c.role = role;
                }
            }
            Event::Disconnect { client } => {
                self.clients.remove(&client);
            }
            Event::Request { client, id, request } => {
                // A request whose answer involves the bank's models or examples sees (and
                // classifies with) every recognition before it learned. Readings, and the
                // requests that read no model, do not wait: under load the queue of
                // recognitions to learn can hold seconds of training.
                if !matches!(
                    request,
                    Request::Reading { .. }
                        | Request::Readings { .. }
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

    /// Answers a request: `None` for readings (no reply unless they are refused).
    fn request(&mut self, client: ClientId, _id: Option<Value>, request: Request) -> Option<Result<Value, ProtoError>> {
        let result = match request {
            Request::Reading {
                stream,
                seq,
                t_ms,
                values,
            } => {
                return self
                    .readings(&stream, &[ReadingItem { seq, t_ms, values }])
                    .err()
                    .map(Err)
            }
            Request::Readings { stream, items } => return self.readings(&stream, &items).err().map(Err),
            Request::End { stream } => {
                let segment = self.streams.get_mut(&stream).and_then(|s| s.segmenter.flush());
                let found = segment.is_some();
                if let Some(seg) = segment {
                    self.gesture(&stream, seg.recording);
                }
                Ok(json!({ "ended": found }))
            }
            Request::Gesture { stream, t_ms, values } => {
                let channels = self.encoder.channels();
                if let Some(v) = values.iter().find(|v| v.len() != channels) {
                    Err(proto_err(
                        ErrorCode::WrongChannels,
                        format!("a reading has {} values; the codebook has {channels} channels", v.len()),
                    ))
                } else {
                    match Recording::new(channels, t_ms, values.concat()) {
                        Ok(rec) => {
                            let qid = self.gesture(&stream, rec);
                            Ok(json!({ "qid": qid }))
                        }
                        Err(e) => Err(proto_err(ErrorCode::BadValue, e.to_string())),
                    }
                }
            }
            Request::Confirm { qid } => self.answer(&qid, None, false, None),
            Request::Correct { qid, label } => self.answer(&qid, Some(label), false, None),
            Request::New { qid, label, action } => self.answer(&qid, Some(label), true, action),
            Request::List {} => Ok(json!({ "gestures": self.summaries() })),
            Request::Show { gesture } => self.show(&gesture),
            Request::Rename { from, to } => self
                .change(Op::Rename {
                    from: from.clone(),
                    to: to.clone(),
                })
                .map(|_| {
                    self.rename_dirty(&from, &to);
                    for e in self.undo.iter_mut().filter(|e| e.gesture == from) {
                        e.gesture = to.clone();
                    }
                    for p in self.pending.iter_mut().filter(|p| p.gesture == from) {
                        p.gesture = to.clone();
                    }
                    self.bank_push("renamed", &from, Some(to.clone()));
                    json!({ "gesture": to })
                }),
            Request::Delete { gesture } => self
                .change(Op::Delete {
                    gesture: gesture.clone(),
                })
                .map(|_| {
                    self.dirty.retain(|g| g != &gesture);
                    self.undo.retain(|e| e.gesture != gesture);
                    self.pending.retain(|p| p.gesture != gesture);
                    self.bank_push("deleted", &gesture, None);
                    json!({ "gesture": gesture })
                }),
            Request::Bind { gesture, action } => self
                .change(Op::SetAction {
                    gesture: gesture.clone(),
                    action: Some(action),
                })
                .map(|_| {
                    self.bank_push("bound", &gesture, None);
                    json!({ "gesture": gesture })
                }),
            Request::Unbind { gesture } => self
                .change(Op::SetAction {
                    gesture: gesture.clone(),
                    action: None,
                })
                .map(|_| {
                    self.bank_push("unbound", &gesture, None);
                    json!({ "gesture": gesture })
                }),
            Request::Retrain { gesture } => match self.bank.find(&gesture) {
                None => Err(proto_err(ErrorCode::NotFound, format!("no gesture named {gesture:?}"))),
                Some(i) => self
                    .retrain(i)
                    .map(|improved| json!({ "gesture": gesture, "improved": improved })),
            },
            Request::Undo {
                stream,
                label,
                new,
                action,
            } => self.undo(stream.as_deref(), label, new, action),
            Request::RemoveExample { gesture, example } => self.remove_example(&gesture, example),
            Request::AutoLearn { gesture, on } => self
                .change(Op::SetAutoLearn {
                    gesture: gesture.clone(),
                    on,
                })
                .map(|_| {
                    let effective = match &gesture {
                        Some(g) => self.bank.find(g).is_some_and(|i| self.bank.learns_from_recognition(i)),
                        None => self.bank.auto_learn(),
                    } && self.config.auto_learn;
                    json!({ "gesture": gesture, "on": on, "effective": effective })
                }),
            Request::Codebook {} => Ok(self.codebook_info()),
            Request::Stats {} => Ok(self.stats_json()),
            Request::Ping {} => Ok(json!({ "pong": true })),
            Request::Subscribe { topics } => {
                if let Some(c) = self.clients.get_mut(&client) {
                    c.topics = topics.iter().copied().collect();
                }
                Ok(json!({ "topics": topics }))
            }
            Request::Hello { .. } => Ok(json!({})),
        };
        Some(result)
    }

    fn readings(&mut self, stream: &str, items: &[ReadingItem]) -> Result<(), ProtoError> {
        let channels = self.encoder.channels();
        if let Some(item) = items.iter().find(|i| i.values.len() != channels) {
            self.stats.readings_refused += items.len() as u64;
            return Err(proto_err(
                ErrorCode::WrongChannels,
                format!(
                    "a reading has {} values; the codebook has {channels} channels",
                    item.values.len()
                ),
            ));
        }
        self.last_reading = Instant::now();
        if !self.streams.contains_key(stream) {
            let scale = self.encoder.channel_scale().to_vec();
            self.streams.insert(
                stream.to_string(),
                StreamState {
                    segmenter: Segmenter::new(self.config.segmenter.clone(), &scale),
                    last_seq: None,
                },
            );
        }
        let mut finished = Vec::new();
        let state = self.streams.get_mut(stream).expect("inserted");
        for item in items {
            if let Some(last) = state.last_seq {
                if item.seq <= last {
                    self.stats.readings_duplicate += 1;
                    continue;
                }
                self.stats.readings_missing += item.seq - last - 1;
            }
            state.last_seq = Some(item.seq);
            self.stats.readings += 1;
            if let Some(seg) = state.segmenter.push(item.t_ms, &item.values) {
                finished.push(seg.recording);
            }
        }
        for rec in finished {
            self.gesture(stream, rec);
        }
        Ok(())
    }

    /// Classifies a segmented gesture, pushes the result and acts or asks. Returns the qid
    /// when it asks.
    fn gesture(&mut self, stream: &str, recording: Recording) -> Option<String> {
        let t0 = Instant::now();
        let symbols = self.preprocessor.encode(&recording);
        let c = self.bank.classify(&symbols);
        self.stats.classify_ms_total += t0.elapsed().as_secs_f64() * 1e3;
        self.stats.gestures += 1;
        let names: Vec<CandidateMsg> = self.candidates(&c);
        let best = c.best().map(|i| self.bank.gestures()[i].name.clone());
        let v = c.v.is_finite().then_some(c.v);
        let n_symbols = symbols.len();
        let (qid, certain) = match c.decision {
            Decision::Certain => {
                self.stats.certain += 1;
                (None, Some((recording, symbols)))
            }
            Decision::Ambiguous | Decision::Unknown => {
                if c.decision == Decision::Ambiguous {
                    self.stats.ambiguous += 1;
                } else {
                    self.stats.unknown += 1;
                }
                (Some(self.open_query(stream, best.clone(), recording, symbols)), None)
            }
        };
        let seq = self.next_seq();
        self.push(Message::Classified {
            seq,
            stream: stream.to_string(),
            gesture: best.clone(),
            v,
            decision: c.decision,
            symbols: n_symbols,
            candidates: names.clone(),
            qid: qid.clone(),
        });
        match (&qid, certain) {
            (None, Some((recording, symbols))) => {
                let index = c.best().expect("certain needs a gesture");
                self.act(index, stream);
                self.learn_recognised(index, stream, recording, symbols);
            }
            (Some(qid), _) => {
                let seq = self.next_seq();
                let reason = if c.decision == Decision::Unknown {
                    QueryReason::Unknown
                } else {
                    QueryReason::Ambiguous
                };
                self.push(Message::Query {
                    seq,
                    qid: qid.clone(),
                    stream: stream.to_string(),
                    reason,
                    best,
                    candidates: names,
                    expires_s: self.config.query_ttl.as_secs_f64(),
                });
            }
            (None, None) => unreachable!("a gesture is either certain or asked about"),
        }
        qid
    }

    /// Performs gesture `index`'s action, if it has one.
    fn act(&mut self, index: usize, stream: &str) {
        let g = &self.bank.gestures()[index];
        let Some(action) = g.action.clone() else { return };
        let gesture = g.name.clone();
        self.stats.actions += 1;
        if let Some(tx) = &self.actions {
            let line = ActionLine {
                target: action.target.clone(),
                line: action.command.clone(),
            };
            if tx.try_send(line).is_err() {
                tracing::warn!(%gesture, "action queue full; action not forwarded");
            }
        }
        let seq = self.next_seq();
        self.push(Message::Action {
            seq,
            gesture,
            action,
            stream: stream.to_string(),
        });
    }

    /// Paper section 3, step 3: a certain recognition becomes an example of the gesture,
    /// unless the server, the bank or the gesture is set not to learn from recognitions.
    /// Either way it is remembered for undo.
    fn learn_recognised(&mut self, index: usize, stream: &str, recording: Recording, symbols: Observations) {
        let name = self.bank.gestures()[index].name.clone();
        let ticket = self.next_ticket;
        self.next_ticket += 1;
        if self.config.auto_learn && self.bank.learns_from_recognition(index) {
            let example = Example::new(
                symbols.clone(),
                self.config.keep_recordings.then(|| recording.clone()),
                Origin::Auto,
                now_ms(),
            );
            if self.pending.len() >= MAX_PENDING_AUTO {
                self.pending.pop_front();
                self.stats.auto_skipped += 1;
            }
            self.pending.push_back(PendingAuto {
                ticket,
                gesture: name.clone(),
                stream: stream.to_string(),
                example,
            });
        }
        self.remember(UndoEntry {
            ticket,
            stream: stream.to_string(),
            gesture: name,
            symbols,
            recording,
            learned: None,
        });
    }

    /// Learns every recognition waiting to be learned, the one the trainer is working on
    /// first (the run loop hands them to the trainer; callers driving [`Self::handle`]
    /// themselves call this).
    pub fn learn_pending(&mut self) {
        if let Some(done) = self.trainer.as_mut().and_then(Trainer::wait) {
            self.finish_job(done);
        }
        while self.learn_one_pending() {}
    }

    /// Whether gesture `name` takes examples from its recognitions.
    fn learns_from_recognition(&self, name: &str) -> bool {
        self.config.auto_learn
            && self
                .bank
                .find(name)
                .is_some_and(|i| self.bank.learns_from_recognition(i))
    }

    /// The oldest waiting recognition whose gesture still learns from recognitions.
    fn next_pending(&mut self) -> Option<PendingAuto> {
        while let Some(p) = self.pending.pop_front() {
            if self.learns_from_recognition(&p.gesture) {
                return Some(p);
            }
        }
        None
    }

    /// Learns the oldest waiting recognition here; whether there was one.
    fn learn_one_pending(&mut self) -> bool {
        let Some(p) = self.next_pending() else {
            return false;
        };
        let result = self.learn(&p.gesture, p.example, &p.stream);
        self.learned_recognition(&p.gesture, p.ticket, result);
        true
    }

    /// Hands the oldest waiting recognition to the trainer, if it is idle.
    fn start_job(&mut self) {
        if !self.trainer.as_ref().is_some_and(Trainer::idle) {
            return;
        }
        let Some(p) = self.next_pending() else { return };
        let job = Job {
            bank: self.bank.detached(&p.gesture),
            gesture: p.gesture,
            example: p.example,
            tag: JobTag {
                ticket: p.ticket,
                stream: p.stream,
                version: self.version,
            },
        };
        if let Err(job) = self.trainer.as_mut().expect("checked").submit(job) {
            tracing::error!("the training thread is gone; learning from recognitions here");
            self.trainer = None;
            self.requeue(job.tag, job.gesture, job.example);
        }
    }

    /// Puts a recognition handed to the trainer back at the head of the queue.
    fn requeue(&mut self, tag: JobTag, gesture: String, example: Example) {
        self.pending.push_front(PendingAuto {
            ticket: tag.ticket,
            gesture,
            stream: tag.stream,
            example,
        });
    }

    /// Journals and applies what the trainer made, if the bank is still the one it trained
    /// from; otherwise the example waits to be trained again.
    fn finish_job(&mut self, done: Done<JobTag>) {
        if done.tag.version != self.version {
            self.requeue(done.tag, done.gesture, done.example);
            return;
        }
        let JobTag { ticket, stream, .. } = done.tag;
        let result = done.update.map_err(bank_err).and_then(|update| {
            self.commit_learn(&done.gesture, update, done.record, Origin::Auto, &stream, done.train_ms)
        });
        self.learned_recognition(&done.gesture, ticket, result);
    }

    /// Records what learning recognition `ticket` changed, for undo.
    fn learned_recognition(&mut self, gesture: &str, ticket: u64, result: LearnResult) {
        match result {
            Ok((_, change)) => {
                if let Some(e) = self.undo.iter_mut().find(|e| e.ticket == ticket) {
                    e.learned = change;
                }
            }
            Err(e) => tracing::warn!(%gesture, cause = %e.message, "could not learn from a recognition"),
        }
    }

    fn remember(&mut self, entry: UndoEntry) {
        self.undo.push_back(entry);
        while self.undo.len() > self.config.undo_depth {
            self.undo.pop_front();
        }
    }

    fn candidates(&self, c: &Classification) -> Vec<CandidateMsg> {
        c.candidates
            .iter()
            .take(MAX_CANDIDATES)
            .map(|k| CandidateMsg {
                gesture: self.bank.gestures()[k.index].name.clone(),
                log_likelihood: finite(k.log_likelihood),
                score: finite(k.score),
            })
            .collect()
    }

    fn open_query(
        &mut self,
        stream: &str,
        best: Option<String>,
        recording: Recording,
        symbols: Observations,
    ) -> String {
        while self.queries.len() >= self.config.max_queries {
            let oldest = self
                .queries
                .iter()
                .min_by_key(|(_, q)| q.opened)
                .map(|(k, _)| k.clone())
                .expect("non-empty");
            self.close_query(&oldest, Closed::Expired);
        }
        let qid = format!("q{}", self.next_qid);
        self.next_qid += 1;
        self.queries.insert(
            qid.clone(),
            PendingQuery {
                stream: stream.to_string(),
                best,
                recording,
                symbols,
                opened: Instant::now(),
            },
        );
        qid
    }

    fn close_query(&mut self, qid: &str, how: Closed) -> Option<PendingQuery> {
        let q = self.queries.remove(qid)?;
        if matches!(how, Closed::Expired) {
            self.stats.expired += 1;
        }
        self.closed.insert(qid.to_string(), how);
        self.closed_order.push_back(qid.to_string());
        while self.closed_order.len() > CLOSED_MEMORY {
            if let Some(old) = self.closed_order.pop_front() {
                self.closed.remove(&old);
            }
        }
        Some(q)
    }

    /// Confirm (`label` None), correct, or name a new gesture.
    fn answer(
        &mut self,
        qid: &str,
        label: Option<String>,
        new: bool,
        action: Option<crate::core::bank::Action>,
    ) -> Result<Value, ProtoError> {
        let Some(q) = self.queries.get(qid) else {
            return Err(match self.closed.get(qid) {
                Some(Closed::Answered) => proto_err(ErrorCode::AlreadyAnswered, format!("{qid} was answered already")),
                Some(Closed::Expired) => proto_err(ErrorCode::QueryExpired, format!("{qid} expired unanswered")),
                None => proto_err(ErrorCode::NotFound, format!("no query {qid}")),
            });
        };
        let (label, origin) = match (label, new) {
            (None, _) => match &q.best {
                Some(b) => (b.clone(), Origin::Confirmed),
                None => {
                    return Err(proto_err(
                        ErrorCode::NotFound,
                        "there is no guess to confirm; answer with new and a label",
                    ))
                }
            },
            (Some(l), new) => {
                let origin = self.check_label(
                    Some(&l),
                    new,
                    ["answer with new to create it", "answer with correct to add to it"],
                )?;
                (l, origin)
            }
        };
        let example = Example::new(
            q.symbols.clone(),
            self.config.keep_recordings.then(|| q.recording.clone()),
            origin,
            now_ms(),
        );
        let stream = q.stream.clone();
        let (mut detail, learned) = self.learn(&label, example, &stream)?;
        if let Some(action) = action {
            self.change(Op::SetAction {
                gesture: label.clone(),
                action: Some(action),
            })?;
        }
        let q = self.close_query(qid, Closed::Answered).expect("open query");
        self.stats.answered += 1;
        let ticket = self.next_ticket;
        self.next_ticket += 1;
        self.remember(UndoEntry {
            ticket,
            stream: q.stream.clone(),
            gesture: label,
            symbols: q.symbols,
            recording: q.recording,
            learned,
        });
        detail["stream"] = Value::from(q.stream);
        Ok(detail)
    }

    /// Checks the label a user gives an example: a known gesture's (`new` false: a
    /// correction) or a valid name not yet taken (`new`: the example names a gesture).
    /// Returns the origin the example gets; `hints` (how to create the gesture, how to add
    /// to it) go into the error messages.
    fn check_label(&self, label: Option<&str>, new: bool, hints: [&str; 2]) -> Result<Origin, ProtoError> {
        let [create, add] = hints;
        let Some(l) = label else {
            return match new {
                true => Err(proto_err(ErrorCode::BadValue, "new needs a label")),
                false => Ok(Origin::Corrected),
            };
        };
        if !new {
            if self.bank.find(l).is_none() {
                return Err(proto_err(
                    ErrorCode::NotFound,
                    format!("no gesture named {l:?}; {create}"),
                ));
            }
            return Ok(Origin::Corrected);
        }
        if self.bank.find(l).is_some() {
            return Err(proto_err(ErrorCode::Exists, format!("{l:?} exists already; {add}")));
        }
        crate::core::bank::check_name(l).map_err(bank_err)?;
        Ok(Origin::Named)
    }

    /// Takes back the last recognition or answer (on `stream`, or on any): removes the
    /// example it added and puts the gesture back as it was (exactly, if nothing changed it
    /// since; otherwise retrained from the examples left). With `label`, the gesture is
    /// taught to that gesture instead, as a correction.
    fn undo(
        &mut self,
        stream: Option<&str>,
        label: Option<String>,
        new: bool,
        action: Option<crate::core::bank::Action>,
    ) -> Result<Value, ProtoError> {
        let origin = self.check_label(
            label.as_deref(),
            new,
            ["undo with new to create it", "undo without new to add to it"],
        )?;
        if action.is_some() && !new {
            return Err(proto_err(
                ErrorCode::BadValue,
                "action is for a new gesture; bind one to a known gesture",
            ));
        }
        let Some(at) = self.undo.iter().rposition(|e| stream.is_none_or(|s| e.stream == s)) else {
            return Err(proto_err(ErrorCode::NothingToUndo, "no recognition left to undo"));
        };
        let entry = self.undo.remove(at).expect("found");
        let mut restored = "nothing";
        let mut removed = None;
        if let Some(i) = self.pending.iter().position(|p| p.ticket == entry.ticket) {
            // Not learned yet: it never will be.
            self.pending.remove(i);
            restored = "cancelled";
        }
        if let Some(change) = &entry.learned {
            let op = self.undo_op(&entry.gesture, change);
            if let Some((op, how)) = op.map_err(bank_err)? {
                if let Err(e) = self.change(op) {
                    self.undo.insert(at, entry);
                    return Err(e);
                }
                restored = how;
                removed = Some(change.example);
                if how == "deleted" {
                    self.dirty.retain(|g| g != &entry.gesture);
                    self.undo.retain(|e| e.gesture != entry.gesture);
                }
            }
        }
        self.stats.undone += 1;
        self.bank_push("undone", &entry.gesture, label.clone());
        let mut detail = json!({
            "gesture": entry.gesture,
            "stream": entry.stream,
            "removed": removed,
            "restored": restored,
        });
        if let Some(label) = label {
            let example = Example::new(
                entry.symbols,
                self.config.keep_recordings.then_some(entry.recording),
                origin,
                now_ms(),
            );
            let (learned, _) = self.learn(&label, example, &entry.stream)?;
            detail["moved_to"] = learned;
            if let Some(action) = action {
                self.change(Op::SetAction {
                    gesture: label,
                    action: Some(action),
                })?;
            }
        }
        Ok(detail)
    }

    /// The change that takes back `change` on `gesture`, and how: "exact", "retrained" or
    /// "deleted". `None` if the example is gone already.
    fn undo_op(&self, gesture: &str, change: &LearnedChange) -> Result<Option<(Op, &'static str)>, BankError> {
        let Some(g) = self.bank.get(gesture) else {
            return Ok(None);
        };
        if !g.examples.iter().any(|e| e.id == change.example) {
            return Ok(None);
        }
        let gesture = gesture.to_string();
        if g.examples.len() == 1 {
            return Ok(Some((Op::Delete { gesture }, "deleted")));
        }
        match &change.before {
            Some((hmm, reference, removed)) if g.hmm == change.after => {
                let revision = Revision {
                    remove: vec![change.example],
                    add: removed.clone(),
                    hmm: hmm.clone(),
                    reference: *reference,
                };
                Ok(Some((
                    Op::Revise {
                        gesture,
                        revision: Box::new(revision),
                    },
                    "exact",
                )))
            }
            _ => {
                let revision = self.bank.prepare_removal(&gesture, change.example)?;
                Ok(Some((
                    Op::Revise {
                        gesture,
                        revision: Box::new(revision),
                    },
                    "retrained",
                )))
            }
        }
    }

    fn remove_example(&mut self, gesture: &str, id: u64) -> Result<Value, ProtoError> {
        let revision = self.bank.prepare_removal(gesture, id).map_err(bank_err)?;
        self.change(Op::Revise {
            gesture: gesture.to_string(),
            revision: Box::new(revision),
        })?;
        let examples = self.bank.get(gesture).map_or(0, |g| g.examples.len());
        self.bank_push("example_removed", gesture, None);
        Ok(json!({ "gesture": gesture, "removed": id, "examples": examples }))
    }

    /// Trains, makes the change durable, applies it, and pushes `learned` (or `drift`, when
    /// the safeguard refused the example). Returns the reply's detail and what undo needs.
    fn learn(&mut self, label: &str, example: Example, stream: &str) -> LearnResult {
        let t0 = Instant::now();
        let origin = example.origin;
        let update = self.bank.prepare_learn(label, example).map_err(bank_err)?;
        self.commit_learn(label, update, None, origin, stream, t0.elapsed().as_secs_f64() * 1e3)
    }

    /// Journals and applies a prepared learn, and tells the clients.
    fn commit_learn(
        &mut self,
        label: &str,
        update: Update,
        record: Option<Vec<u8>>,
        origin: Origin,
        stream: &str,
        train_ms: f64,
    ) -> LearnResult {
        self.stats.train_ms_total += train_ms;
        let before = self.bank.get(label).map(|g| {
            let removed = g
                .examples
                .iter()
                .filter(|e| update.trained.removed.contains(&e.id))
                .cloned()
                .collect();
            (g.hmm.clone(), g.reference, removed)
        });
        let example_id = update.trained.example.as_ref().map(|e| e.id);
        let drift = update.trained.drift.clone();
        let evicted = if drift.is_some() {
            0
        } else {
            update.trained.removed.len()
        };
        let after = update.trained.hmm.clone();
        let op = Op::Learn {
            gesture: label.to_string(),
            trained: Box::new(update.trained),
        };
        let record = record.unwrap_or_else(|| encode_record(&op));
        // An example learned from a recognition is acknowledged to nobody: it need not
        // wait for the disk.
        let durability = if origin == Origin::Auto {
            Durability::Soon
        } else {
            Durability::Now
        };
        self.change_recorded(op, &record, durability)?;
        self.stats.evicted += evicted as u64;
        if !self.dirty.iter().any(|g| g == label) {
            self.dirty.push(label.to_string());
        }
        let examples = self.bank.get(label).map_or(0, |g| g.examples.len());
        let seq = self.next_seq();
        if let Some(d) = drift {
            self.stats.drift_resets += 1;
            let report = json!({ "gesture": label, "reference": d.reference, "fit": d.fit, "dropped": d.dropped, "at_ms": now_ms() });
            tracing::warn!(gesture = %label, reference = d.reference, fit = d.fit, dropped = d.dropped, "drift: retrained from user-given examples only");
            self.stats.last_drift = Some(report.clone());
            self.push(Message::Drift {
                seq,
                gesture: label.to_string(),
                reference: d.reference,
                fit: d.fit,
                dropped: d.dropped,
            });
            return Ok((json!({ "gesture": label, "examples": examples, "drift": report }), None));
        }
        let example = example_id.expect("kept unless drift");
        self.stats.learned += 1;
        if origin == Origin::Auto {
            self.stats.auto_learned += 1;
        }
        self.push(Message::Learned {
            seq,
            gesture: label.to_string(),
            examples,
            created: update.created,
            train_ms,
            origin,
            example,
            stream: Some(stream.to_string()),
        });
        let detail = json!({ "gesture": label, "examples": examples, "created": update.created, "train_ms": train_ms, "example": example });
        Ok((detail, Some(LearnedChange { example, before, after })))
    }

    /// Checks a change, journals it, then applies it: nothing is acknowledged that is not
    /// on disk, and nothing is journaled that would not apply.
    fn change(&mut self, op: Op) -> Result<(), ProtoError> {
        let record = encode_record(&op);
        self.change_recorded(op, &record, Durability::Now)
    }

    /// [`Self::change`] with the op's journal record already made (by the trainer).
    fn change_recorded(&mut self, op: Op, record: &[u8], durability: Durability) -> Result<(), ProtoError> {
        op.check(&self.bank).map_err(bank_err)?;
        if let Err(e) = self.store.append_record(record, durability) {
            self.stats.storage_errors += 1;
            tracing::error!(cause = %e, "could not make a change durable");
            return Err(store_err(e));
        }
        self.version += 1;
        if let Err(e) = op.apply(&mut self.bank) {
            // check() accepted it, so this is a bug; the journal and the bank now disagree
            // until restart, when the journal wins.
            tracing::error!(cause = %e, "a checked change did not apply");
            return Err(proto_err(ErrorCode::Internal, e.to_string()));
        }
        if self.store.wants_snapshot() {
            if let Err(e) = self.store.snapshot_in_background(self.bank.clone()) {
                tracing::error!(cause = %e, "could not start a snapshot; the journal still holds every change");
            }
        }
        Ok(())
    }

    fn retrain(&mut self, index: usize) -> Result<bool, ProtoError> {
        self.stats.retrain_attempts += 1;
        let name = self.bank.gestures()[index].name.clone();
        let t0 = Instant::now();
        let candidate = self.bank.batch_candidate(index, &mut self.rng).map_err(bank_err)?;
        self.stats.train_ms_total += t0.elapsed().as_secs_f64() * 1e3;
        let Some(hmm) = candidate else { return Ok(false) };
        self.change(Op::ReplaceModel {
            gesture: name.clone(),
            hmm: Box::new(hmm),
        })?;
        self.stats.retrained += 1;
        self.bank_push("retrained", &name, None);
        Ok(true)
    }

    fn rename_dirty(&mut self, from: &str, to: &str) {
        for g in &mut self.dirty {
            if g == from {
                *g = to.to_string();
            }
        }
    }

    fn bank_push(&mut self, event: &str, gesture: &str, to: Option<String>) {
        let seq = self.next_seq();
        self.push(Message::Bank {
            seq,
            event: event.into(),
            gesture: gesture.into(),
            to,
        });
    }

    fn tick(&mut self) {
        let ttl = self.config.query_ttl;
        let expired: Vec<String> = self
            .queries
            .iter()
            .filter(|(_, q)| q.opened.elapsed() >= ttl)
            .map(|(k, _)| k.clone())
            .collect();
        for qid in expired {
            self.close_query(&qid, Closed::Expired);
        }
        // While nobody is gesturing, try batch training from random starts on one changed
        // gesture per tick (paper section 7); keep it only if it explains the examples better.
        if self.last_reading.elapsed() >= self.config.idle_retrain_after && self.store.failed().is_none() {
            if let Some(name) = self.dirty.pop() {
                if let Some(i) = self.bank.find(&name) {
                    if let Err(e) = self.retrain(i) {
                        tracing::warn!(gesture = %name, cause = %e, "background retraining failed");
                    }
                }
            }
        }
    }

    fn summaries(&self) -> Vec<GestureSummary> {
        self.bank
            .gestures()
            .iter()
            .map(|g| GestureSummary {
                name: g.name.clone(),
                examples: g.examples.len(),
                states: g.hmm.n(),
                action: g.action.clone(),
            })
            .collect()
    }

    fn show(&self, name: &str) -> Result<Value, ProtoError> {
        let g = self
            .bank
            .get(name)
            .ok_or_else(|| proto_err(ErrorCode::NotFound, format!("no gesture named {name:?}")))?;
        let examples: Vec<Value> = g
            .examples
            .iter()
            .enumerate()
            .map(|(i, e)| {
                json!({
                    "index": i,
                    "id": e.id,
                    "origin": e.origin,
                    "added_ms": e.added_ms,
                    "symbols": e.symbols.len(),
                    "readings": e.recording.as_deref().map(Recording::len),
                })
            })
            .collect();
        Ok(json!({
            "gesture": g.name,
            "states": g.hmm.n(),
            "action": g.action,
            "self_score": g.self_score,
            // Changes whenever the model does: lets a client see that undo restored it.
            "model": format!("{:08x}", crc32fast::hash(&serde_json::to_vec(&g.hmm).expect("models serialise"))),
            "auto_learn": g.auto_learn,
            "user_fit": g.user_fit(self.bank.fit_streams()),
            "reference": g.reference,
            "examples": examples,
        }))
    }

    fn codebook_info(&self) -> Value {
        let c = self.encoder.config();
        let streams: Vec<Value> = self
            .encoder
            .streams()
            .iter()
            .zip(c.codebook_specs(self.encoder.channels()))
            .map(|(s, spec)| json!({ "features": spec.features, "size": s.codebook.len(), "dim": s.codebook.dim(), "distortion": s.distortion(), "judges_fit": spec.judges_fit }))
            .collect();
        json!({
            "channels": self.encoder.channels(),
            "resample_hz": c.resample_hz,
            "window": c.window,
            "hop": c.hop,
            "normalization": c.normalization,
            "streams": streams,
        })
    }

    fn stats_json(&self) -> Value {
        let mut v = serde_json::to_value(&self.stats).expect("stats serialise");
        v["uptime_s"] = json!(self.started.elapsed().as_secs_f64());
        v["clients"] = json!(self.clients.len());
        v["collectors"] = json!(self.clients.values().filter(|c| c.role == Role::Collector).count());
        v["gestures_known"] = json!(self.bank.len());
        v["queries_open"] = json!(self.queries.len());
        v["streams"] = json!(self.streams.len());
        v["bank_generation"] = json!(self.store.generation());
        v["storage_failed"] = json!(self.store.failed());
        v["auto_learn"] = json!(self.config.auto_learn && self.bank.auto_learn());
        v["max_examples"] = json!(self.bank.learning().max_examples);
        v["drift_margin"] = json!(self.bank.learning().drift_margin);
        v
    }
}

/// A log-likelihood as JSON can carry it: -inf (a take a model cannot produce) as -1e300.
fn finite(ll: f64) -> f64 {
    if ll.is_finite() {
        ll
    } else {
        -1e300
    }
}
