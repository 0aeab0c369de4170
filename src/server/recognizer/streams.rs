//! Streams of readings: segmenting each, classifying the gestures found, and acting on the
//! certain ones.

use std::time::Instant;

use tokio::sync::mpsc;

use crate::core::bank::{Classification, Decision, Op, Segmentation};
use crate::core::hmm::Observations;
use crate::core::recording::Recording;
use crate::core::segment::Segmenter;
use crate::core::spot::{SpotConfig, Spotter};
use crate::protocol::reply;
use crate::protocol::{
    CandidateMsg, ErrorCode, Message, ProtoError, QueryReason, ReadingItem, SegmentationChoice, Span,
};

use super::{proto_err, ActionLine, ClientId, Outcome, Recognizer};

pub(super) struct StreamState {
    pub(super) segmenter: Segmenter,
    /// Present when the stream is spotted.
    spotter: Option<Spotter>,
    /// The end of the last gesture the spotter found: a stillness segment reaching back
    /// past it was recognised already.
    spotted_ms: f64,
    pub(super) last_seq: Option<u64>,
    /// The seq the latest `end` that named one ended the stream's gesture at.
    ended_seq: Option<u64>,
    /// The seq the latest `start` that named one began a gesture after.
    started_seq: Option<u64>,
    /// When its latest reading arrived.
    last_seen: Instant,
    /// The run of the collector whose readings started it, from its connection's hello
    /// (see [`Recognizer::collector_hello`]).
    session: Option<String>,
    /// The connection whose readings it takes; another may take it over only once that one
    /// has gone, or as a reconnection of the same collector run.
    owner: ClientId,
    /// Readings waiting for the next `signal` push.
    pub(super) tap: super::signal::Tap,
}

impl StreamState {
    /// Readings it holds: of the gesture under way, and the spotter's.
    fn held(&self) -> usize {
        self.segmenter.held() + self.spotter.as_ref().map_or(0, Spotter::held)
    }

    /// Whether a segment that stillness (or `end`) cut reaches back past a gesture the
    /// spotter found: that gesture was recognised already.
    fn spotted_already(&self, segment: &Recording) -> bool {
        segment.times().first().is_some_and(|&start| start < self.spotted_ms)
    }
}

/// The most `seq` may advance from one reading of a stream to the next: some 500 days of
/// readings at 100 Hz, past anything a collector's buffer drops, short of the jump that
/// would make every later reading a duplicate.
pub const MAX_SEQ_GAP: u64 = 1 << 32;

const MAX_CANDIDATES: usize = 5;

/// A log-likelihood as JSON can carry it: -inf (a take a model cannot produce) as -1e300.
fn finite(ll: f64) -> f64 {
    if ll.is_finite() {
        ll
    } else {
        -1e300
    }
}

impl Recognizer {
    pub(super) fn readings(&mut self, client: ClientId, stream: &str, items: &[ReadingItem]) -> Result<(), ProtoError> {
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
        let now = Instant::now();
        // One lookup for a stream already followed by this connection, as nearly every
        // reading's is.
        let owned = self.streams.get(stream).is_some_and(|s| s.owner == client);
        if !owned {
            if let Err(e) = self.claim_stream(client, stream) {
                self.stats.readings_refused += items.len() as u64;
                return Err(e);
            }
        }
        let state = self.streams.get_mut(stream).expect("owned or claimed");
        let held_before = state.held();
        state.last_seen = now;
        self.last_reading = now;
        let mut finished = Vec::new();
        let mut spotted = Vec::new();
        let mut refused = None;
        let watched = self.signal_watched;
        for (i, item) in items.iter().enumerate() {
            if let Some(last) = state.last_seq {
                if item.seq <= last {
                    self.stats.readings_duplicate += 1;
                    continue;
                }
                if item.seq - last > MAX_SEQ_GAP {
                    self.stats.readings_refused += (items.len() - i) as u64;
                    refused = Some(proto_err(
                        ErrorCode::BadSeq,
                        format!(
                            "seq {} jumps {} past the stream's last ({last}); at most {MAX_SEQ_GAP} (a collector that restarts says so with a new session in its hello)",
                            item.seq,
                            item.seq - last
                        ),
                    ));
                    break;
                }
                // Saturating: gaps summed over many streams and a long run could pass u64.
                self.stats.readings_missing = self.stats.readings_missing.saturating_add(item.seq - last - 1);
            }
            state.last_seq = Some(item.seq);
            self.stats.readings += 1;
            if watched {
                state.tap.offer(item.t_ms, &item.values);
            }
            if let Some(spotter) = &mut state.spotter {
                for found in spotter.push(&self.bank, item.t_ms, &item.values) {
                    state.spotted_ms = found.end_ms;
                    spotted.push(found);
                }
            }
            if let Some(seg) = state.segmenter.push(item.t_ms, &item.values) {
                if !state.spotted_already(&seg.recording) {
                    finished.push(seg.recording);
                }
            }
        }
        self.held = self.held - held_before + state.held();
        if self.held > self.config.max_held_readings {
            if let Some(e) = self.drop_largest_gesture(stream) {
                refused = Some(e);
            }
        }
        for found in spotted {
            self.decide(stream, found.recording, found.symbols, found.classification);
        }
        for rec in finished {
            self.gesture(stream, rec);
        }
        refused.map_or(Ok(()), Err)
    }

    /// Over the limit of readings held: drops the largest gesture under way, the likeliest
    /// to be a flood, and tells its stream's owner. The error is returned when that is
    /// `stream`, the one whose readings are being handled.
    fn drop_largest_gesture(&mut self, stream: &str) -> Option<ProtoError> {
        let (name, state) = self.streams.iter_mut().max_by_key(|(_, s)| s.held())?;
        self.held -= state.held();
        state.segmenter.drop_gesture();
        if let Some(spotter) = &mut state.spotter {
            spotter.drop_readings();
        }
        self.stats.gestures_dropped += 1;
        let e = proto_err(
            ErrorCode::TooManyReadings,
            format!(
                "the server holds its limit of {} readings of gestures under way; the gesture under way on {name:?}, the largest, was dropped",
                self.config.max_held_readings
            ),
        );
        if name == stream {
            return Some(e);
        }
        let owner = state.owner;
        self.send(owner, &Message::error(None, &e));
        None
    }

    /// Ends the gesture under way on `stream`, if `client` may, and classifies it.
    pub(super) fn end(&mut self, client: ClientId, stream: &str, seq: Option<u64>) -> Result<bool, ProtoError> {
        self.check_owner(client, stream)?;
        let Some(state) = self.streams.get_mut(stream) else {
            return Ok(false);
        };
        if let Some(seq) = seq {
            // A start at the same seq came after this end: only a later end is a new one.
            if state.ended_seq.is_some_and(|ended| seq <= ended) || state.started_seq.is_some_and(|s| seq < s) {
                return Ok(false);
            }
            state.ended_seq = Some(seq);
        }
        self.held -= state.segmenter.held();
        let Some(segment) = state.segmenter.flush() else {
            return Ok(false);
        };
        if state.spotted_already(&segment.recording) {
            return Ok(false);
        }
        self.gesture(stream, segment.recording);
        Ok(true)
    }

    /// Begins a gesture on `stream` at its next reading (ending one under way), if
    /// `client` may; the stream is followed from now if it was not.
    pub(super) fn start(&mut self, client: ClientId, stream: &str, seq: Option<u64>) -> Result<bool, ProtoError> {
        if self.streams.get(stream).is_none_or(|s| s.owner != client) {
            self.claim_stream(client, stream)?;
        }
        let state = self.streams.get_mut(stream).expect("owned or claimed");
        if let Some(seq) = seq {
            // An end at the same seq came before this start: only a later start is a new one.
            if state.started_seq.is_some_and(|s| seq <= s) || state.ended_seq.is_some_and(|ended| seq < ended) {
                return Ok(false);
            }
            state.started_seq = Some(seq);
        }
        state.last_seen = Instant::now();
        self.held -= state.segmenter.held();
        let finished = state
            .segmenter
            .begin()
            .filter(|seg| !state.spotted_already(&seg.recording));
        if let Some(seg) = finished {
            self.gesture(stream, seg.recording);
        }
        Ok(true)
    }

    /// Stops following `stream`, dropping any gesture under way.
    fn forget_stream(&mut self, stream: &str) {
        if let Some(state) = self.streams.remove(stream) {
            self.held -= state.held();
        }
    }

    /// Refuses `client` a stream that another connected client owns.
    pub(super) fn check_owner(&self, client: ClientId, stream: &str) -> Result<(), ProtoError> {
        match self.streams.get(stream) {
            Some(s) if s.owner != client && self.clients.contains_key(&s.owner) => Err(proto_err(
                ErrorCode::StreamOwned,
                format!("stream {stream:?} belongs to another connection"),
            )),
            _ => Ok(()),
        }
    }

    /// Makes `client` the owner of `stream`: a new stream, one whose owner has gone, or one
    /// its collector run owns (a reconnection, the old connection perhaps not yet seen to
    /// close). Another run or client starts it afresh; while its owner is connected, nobody
    /// else may send its readings.
    fn claim_stream(&mut self, client: ClientId, stream: &str) -> Result<(), ProtoError> {
        // Its collector's run, if the connection named one: the stream may have been
        // forgotten while the collector was quiet, and its next reconnection must not look
        // like a restart.
        let session = self.clients.get(&client).and_then(|c| c.session.clone());
        if let Some(state) = self.streams.get_mut(stream) {
            let same_run = session.is_some() && state.session == session;
            if same_run {
                state.owner = client;
                return Ok(());
            }
            self.check_owner(client, stream)?;
            self.forget_stream(stream);
        }
        let owned = self.streams.values().filter(|s| s.owner == client).count();
        if owned >= self.config.max_streams_per_connection {
            return Err(proto_err(
                ErrorCode::TooManyStreams,
                format!("this connection owns {owned} streams, the most one may; send on those"),
            ));
        }
        self.open_stream(stream, session, client)
    }

    /// Starts following `stream`, a new one, within `max_streams`.
    fn open_stream(&mut self, stream: &str, session: Option<String>, owner: ClientId) -> Result<(), ProtoError> {
        if self.streams.len() >= self.config.max_streams {
            return Err(proto_err(
                ErrorCode::TooManyStreams,
                format!(
                    "the server follows {} streams already, its limit; one is forgotten after {} s without readings",
                    self.streams.len(),
                    self.config.stream_idle.as_secs()
                ),
            ));
        }
        let state = StreamState {
            segmenter: Segmenter::with_scales(self.config.segmenter.clone(), self.scales.clone()),
            spotter: self.spotter_for(stream),
            spotted_ms: f64::NEG_INFINITY,
            last_seq: None,
            ended_seq: None,
            started_seq: None,
            last_seen: Instant::now(),
            session,
            owner,
            tap: Default::default(),
        };
        self.streams.insert(stream.to_string(), state);
        Ok(())
    }

    /// Whether `stream` is to be spotted.
    fn spots(&self, stream: &str) -> bool {
        self.bank.segmentation().mode(stream, self.config.segmentation) == Segmentation::Spotting
    }

    /// A spotter for `stream`, if it is to be spotted.
    fn spotter_for(&self, stream: &str) -> Option<Spotter> {
        self.spots(stream)
            .then(|| Spotter::new(&self.encoder, SpotConfig::default()))
    }

    /// A `segmentation` request: sets (durably) how `stream`, or every stream without a
    /// choice of its own, is cut into gestures, and says how they are now.
    pub(super) fn segmentation(
        &mut self,
        stream: Option<String>,
        choice: Option<SegmentationChoice>,
    ) -> Result<reply::Segmentations, ProtoError> {
        if let Some(choice) = choice {
            self.change(Op::SetSegmentation {
                stream: stream.clone(),
                mode: choice.mode(),
            })?;
            self.resegment_streams();
        }
        let chosen = self.bank.segmentation();
        Ok(reply::Segmentations {
            server: chosen.server_mode(self.config.segmentation),
            command_line: self.config.segmentation,
            streams: chosen.streams.clone(),
            mode: stream.as_ref().map(|s| chosen.mode(s, self.config.segmentation)),
            stream,
        })
    }

    /// How many streams followed are spotted.
    pub(super) fn streams_spotted(&self) -> usize {
        self.streams.values().filter(|s| s.spotter.is_some()).count()
    }

    /// Gives each stream followed a spotter, or takes it away, as its mode now says. A
    /// stream that stops spotting keeps its gesture under way, which stillness will end.
    fn resegment_streams(&mut self) {
        self.remake_spotters(|me, name| me.spots(name) != me.streams[name].spotter.is_some());
    }

    /// Every spotted stream's spotter made again, for a new codebook.
    pub(super) fn respot_streams(&mut self) {
        self.remake_spotters(|me, name| me.streams[name].spotter.is_some());
    }

    /// Gives the streams `remake` picks the spotter their mode says (or none).
    fn remake_spotters(&mut self, remake: impl Fn(&Self, &str) -> bool) {
        let names: Vec<String> = self.streams.keys().filter(|n| remake(self, n)).cloned().collect();
        for name in names {
            let spotter = self.spotter_for(&name);
            let state = self.streams.get_mut(&name).expect("listed");
            self.held -= state.held();
            state.spotter = spotter;
            self.held += state.held();
        }
    }

    /// A collector's hello naming its stream and run (kept with the connection: streams
    /// its readings start belong to that run). The same run again is a reconnection, whose
    /// resent readings are dropped by `seq`. Another run is a restarted collector, whose
    /// `seq` and clock begin again: the stream is forgotten, to start afresh with the new
    /// run's first reading (a gesture it had begun is dropped), or every new reading would
    /// count as a duplicate of the old run's.
    ///
    /// A hello naming a stream that another run's connection owns, still connected, changes
    /// nothing of the stream (the readings that follow are refused as its own would be).
    pub(super) fn collector_hello(
        &mut self,
        client: ClientId,
        stream: &str,
        session: String,
    ) -> Result<(), ProtoError> {
        if let Some(c) = self.clients.get_mut(&client) {
            c.session = Some(session.clone());
        }
        let Some(state) = self.streams.get(stream) else {
            return Ok(());
        };
        if state.session.as_ref() == Some(&session) {
            return Ok(());
        }
        if state.owner != client && self.clients.contains_key(&state.owner) {
            return Err(proto_err(
                ErrorCode::StreamOwned,
                format!("stream {stream:?} belongs to another connection, of another collector run"),
            ));
        }
        self.forget_stream(stream);
        Ok(())
    }

    /// Forgets the streams that have had no reading for `stream_idle`: a glove that went
    /// away must not hold its segmenter, and a slot of `max_streams`, for good.
    /// A stream whose owner has gone is forgotten sooner, after `orphan_idle`.
    pub(super) fn forget_idle_streams(&mut self) {
        let now = Instant::now();
        let (clients, held) = (&self.clients, &mut self.held);
        let (idle, orphan) = (self.config.stream_idle, self.config.orphan_idle);
        self.streams.retain(|_, s| {
            let limit = if clients.contains_key(&s.owner) { idle } else { orphan };
            let keep = now.duration_since(s.last_seen) < limit;
            if !keep {
                *held -= s.held();
            }
            keep
        });
    }

    /// A `gesture` request: a whole gesture, already cut, classified as if it had been
    /// streamed; the query it opened, if any.
    pub(super) fn whole_gesture(
        &mut self,
        stream: &str,
        t_ms: Vec<f64>,
        values: Vec<Vec<f64>>,
    ) -> Result<reply::Queued, ProtoError> {
        let channels = self.encoder.channels();
        if let Some(v) = values.iter().find(|v| v.len() != channels) {
            return Err(proto_err(
                ErrorCode::WrongChannels,
                format!("a reading has {} values; the codebook has {channels} channels", v.len()),
            ));
        }
        let rec = Recording::new(channels, t_ms, values.concat())
            .map_err(|e| proto_err(ErrorCode::BadValue, e.to_string()))?;
        // A streamed gesture is cut at the segmenter's max_ms; a whole one is held to the
        // same bound, since resampling it costs frames in proportion to its time span,
        // whatever its readings.
        if rec.span_ms() > self.config.segmenter.max_ms {
            return Err(proto_err(
                ErrorCode::BadValue,
                format!(
                    "the gesture spans {} ms of t_ms; a gesture may span at most {} ms (where the segmenter cuts streamed ones)",
                    rec.span_ms(),
                    self.config.segmenter.max_ms
                ),
            ));
        }
        Ok(reply::Queued {
            qid: self.gesture(stream, rec),
        })
    }

    /// Classifies a segmented gesture, pushes the result and acts or asks. Returns the qid
    /// when it asks.
    pub(super) fn gesture(&mut self, stream: &str, recording: Recording) -> Option<String> {
        let t0 = Instant::now();
        let symbols = self.preprocessor.encode(&recording);
        let c = self.bank.classify(&symbols);
        self.stats.classify_ms_total += t0.elapsed().as_secs_f64() * 1e3;
        self.decide(stream, recording, symbols, c)
    }

    /// Pushes a gesture's classification and acts or asks. Returns the qid when it asks.
    fn decide(
        &mut self,
        stream: &str,
        recording: Recording,
        symbols: Observations,
        c: Classification,
    ) -> Option<String> {
        self.stats.gestures += 1;
        let span = match (recording.times().first(), recording.times().last()) {
            (Some(&start_ms), Some(&end_ms)) => Some(Span { start_ms, end_ms }),
            _ => None,
        };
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
            span,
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
                    span,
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
        let seq = self.next_seq();
        self.push(Message::Action {
            seq,
            gesture: gesture.clone(),
            action: action.clone(),
            stream: stream.to_string(),
        });
        if self.config.targets.resolve(action.target.as_deref()).is_none() {
            // Nowhere to send it: the push is the action, for the clients to act on.
            return;
        }
        let line = ActionLine {
            target: action.target,
            line: action.command,
            gesture,
            stream: stream.to_string(),
            at: tokio::time::Instant::now(),
        };
        let refused = match &self.actions {
            Some(tx) => tx.try_send(line).err().map(|e| {
                let line = match e {
                    mpsc::error::TrySendError::Full(l) | mpsc::error::TrySendError::Closed(l) => l,
                };
                (line, "the server's queue of actions is full")
            }),
            None => Some((line, "this server forwards no actions")),
        };
        if let Some((action, why)) = refused {
            let target = self.config.targets.resolve(action.target.as_deref());
            self.action_done(Outcome {
                action,
                target,
                result: Err(why.into()),
            });
        }
    }

    /// Counts an action's outcome, and tells the clients of one not delivered.
    pub(super) fn action_done(&mut self, outcome: Outcome) {
        let Err(reason) = outcome.result else {
            self.stats.actions_delivered += 1;
            return;
        };
        self.stats.actions_failed += 1;
        let seq = self.next_seq();
        self.push(Message::ActionFailed {
            seq,
            gesture: outcome.action.gesture,
            command: outcome.action.line,
            target: outcome.target,
            stream: outcome.action.stream,
            reason,
        });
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
}
