//! The learner's end for remote actors (`transport`'s `LearnerEnd` over zenoh): the run's
//! router, listening on the address given.
//!
//! Transition batches go from zenoh's callback into a bounded queue (the callback never waits:
//! a full queue drops the batch, counted, and the actor sends it again). The learner takes each
//! actor generation's env steps once and in order: an earlier one again is a duplicate, a later
//! one than the next is out of order (a gap the actor fills by resending), both counted and
//! dropped; acknowledgements tell each actor what is in. Params go out newest-only at a bounded
//! rate (every version in lockstep) and stay queryable for late joiners.
//!
//! Bounded against an authenticated peer that misbehaves: zenoh takes no message longer than
//! the longest batch ([`max_message`]), the queue holds at most [`QUEUE_BYTES`], a batch is
//! checked (its key's actor, a remote actor of the run, its length and count) before any
//! state is made for it, an actor keeps at most [`GENERATIONS_KEPT`] streams (older ones are
//! summed), and bad input is logged at most once a second, every case counted.

use crate::acl::Members;
use crate::keys::Keys;
use crate::net::{self, NetError, TlsFiles};
use crate::records::{self, BatchHeader, Hello};
use protocol::wire::TransitionHeader;
use protocol::{ParamsSnapshot, Progress, Rejection, RunId, TransitionDims, TransitionView};
use std::collections::{BTreeMap, BTreeSet};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use transport::{ParamsSink, ProgressSink, Received, RunDims, TransitionSource, TransportError, env_spec};
use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::qos::{CongestionControl, Priority};

/// Batches the queue holds: far more than the flow control lets actors have in flight.
const QUEUE: usize = 1024;
/// Bytes the queue holds at most (a batch beyond is dropped, counted, and sent again).
pub const QUEUE_BYTES: usize = 64 << 20;
/// Streams kept per actor: older generations' counts are summed into one (a peer that makes
/// up generations grows nothing).
pub const GENERATIONS_KEPT: usize = 8;
/// Bad input is logged at most this often (each case is counted).
const LOG_EVERY: Duration = Duration::from_secs(1);

/// The longest message the router takes: a full batch, with room to spare.
pub fn max_message(dims: TransitionDims) -> usize {
    2 * (size_of::<BatchHeader>() + crate::actor::BATCH * records::transition_len(dims)) + (64 << 10)
}
/// Acknowledgements are sent at least this often while transitions arrive, and again for
/// every actor at every keep-alive (an actor that lost one sends its transitions again).
const ACK_EVERY: Duration = Duration::from_millis(5);
/// Refreshes of progress, acknowledgements and pending params while the learner trains.
const REFRESH_EVERY: Duration = Duration::from_millis(200);

/// How the learner serves remote actors.
#[derive(Debug, Clone)]
pub struct RemoteLearner {
    /// The run.
    pub run_id: RunId,
    /// The one address the router listens on.
    pub listen: SocketAddr,
    /// The learner's certificate.
    pub tls: TlsFiles,
    /// Who may join, and in which role (deny by default).
    pub members: Members,
    /// Every params version goes out (lockstep: a step needs exactly the newest).
    pub every_version: bool,
    /// Otherwise, the shortest time between two params messages.
    pub params_interval: Duration,
}

/// One actor generation's stream as the learner takes it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StreamCounts {
    /// Its first env step.
    pub start: u64,
    /// The next env step the learner takes.
    pub next: u64,
    /// Transitions taken in (contiguous from `start`).
    pub accepted: u64,
    /// Taken before: dropped.
    pub duplicates: u64,
    /// Past the next one: dropped, to be sent again.
    pub out_of_order: u64,
    /// Malformed: refused, counted, and skipped in the stream.
    pub rejected: u64,
}

/// The batch being read.
struct Current {
    header: BatchHeader,
    /// The batch, copied to 8-byte-aligned memory so its `f32` payloads can be borrowed.
    words: Vec<u64>,
    len: usize,
    index: u32,
    transition: TransitionHeader,
}

/// The learner's remote end.
pub struct ZenohLearner {
    session: zenoh::Session,
    keys: Keys,
    dims: TransitionDims,
    max_actors: u32,
    settings: RemoteLearner,
    queue: Receiver<(u32, Vec<u8>)>,
    peeked: Option<(u32, Vec<u8>)>,
    queue_full: Arc<AtomicU64>,
    queued_bytes: Arc<AtomicUsize>,
    /// The remote actors' ids (a batch of another is refused before it makes any state).
    remote_actors: BTreeSet<u32>,
    /// Each actor's streams retired beyond [`GENERATIONS_KEPT`], summed.
    retired: BTreeMap<u32, StreamCounts>,
    /// When each stream last had a batch (a count of batches started): the least recently
    /// active is retired first, so a live stream stays.
    active: BTreeMap<(u32, u32), u64>,
    batches_started: u64,
    bad_log: BadInputLog,
    current: Option<Current>,
    streams: BTreeMap<(u32, u32), StreamCounts>,
    acks: BTreeMap<u32, zenoh::pubsub::Publisher<'static>>,
    acks_due: BTreeSet<(u32, u32)>,
    last_acks: Instant,
    params: zenoh::pubsub::Publisher<'static>,
    newest_params: Arc<Mutex<Option<ZBytes>>>,
    pending_params: Option<Arc<ParamsSnapshot>>,
    last_params: Option<Instant>,
    progress: zenoh::pubsub::Publisher<'static>,
    last_progress: Option<(Progress, Instant)>,
    last_refresh: Instant,
    malformed_batches: u64,
    _subscriber: zenoh::pubsub::Subscriber<()>,
    _queryables: Vec<zenoh::query::Queryable<()>>,
    _token: zenoh::liveliness::LivelinessToken,
}

fn wire_error(what: &str, e: impl std::fmt::Display) -> TransportError {
    TransportError::link(NetError::zenoh(what, e))
}

impl ZenohLearner {
    /// Opens the router and the learner's endpoints for remote actors of run
    /// `settings.run_id`.
    pub fn open(
        settings: &RemoteLearner,
        config: &runconfig::TrainConfig,
        dims: RunDims,
    ) -> Result<ZenohLearner, TransportError> {
        let keys = Keys::new(&settings.run_id);
        let max_message = max_message(dims.transitions());
        let zenoh_config = net::router_config(settings.listen, &settings.tls, &keys, &settings.members, max_message)?;
        let session = net::open(zenoh_config, "learner")?;
        let (sender, queue) = std::sync::mpsc::sync_channel::<(u32, Vec<u8>)>(QUEUE);
        let queue_full = Arc::new(AtomicU64::new(0));
        let queued_bytes = Arc::new(AtomicUsize::new(0));
        let subscriber = {
            let (sender, full, queued) = (sender, queue_full.clone(), queued_bytes.clone());
            let prefix = keys.transitions(0).trim_end_matches('0').to_owned();
            session
                .declare_subscriber(keys.all_transitions())
                .callback(move |sample| {
                    // The ACL lets a host publish under its own actors' keys only: the key's
                    // actor is the one the batch must be of.
                    let key_actor = sample.key_expr().as_str().strip_prefix(&prefix).and_then(|id| id.parse().ok());
                    let len = sample.payload().len();
                    let Some(key_actor) = key_actor else { return };
                    if queued.fetch_add(len, Ordering::Relaxed) + len > QUEUE_BYTES {
                        queued.fetch_sub(len, Ordering::Relaxed);
                        full.fetch_add(1, Ordering::Relaxed);
                        return;
                    }
                    match sender.try_send((key_actor, sample.payload().to_bytes().into_owned())) {
                        Ok(()) => {}
                        Err(TrySendError::Disconnected(_)) => {
                            queued.fetch_sub(len, Ordering::Relaxed);
                        }
                        Err(TrySendError::Full(_)) => {
                            queued.fetch_sub(len, Ordering::Relaxed);
                            full.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                })
                .wait()
                .map_err(|e| wire_error("cannot subscribe to transitions", e))?
        };
        let hello = Hello::new(env_spec(config, dims).to_wire().map_err(TransportError::link)?, &settings.run_id);
        let hello_bytes = records::bytes_of(&hello).to_vec();
        let hello_key = Keys::hello();
        let hello_queryable = session
            .declare_queryable(Keys::hello())
            .callback(move |query| {
                // A reply that cannot be sent (the asker left) concerns only the asker.
                let _ = query.reply(hello_key, hello_bytes.clone()).wait();
            })
            .wait()
            .map_err(|e| wire_error("cannot serve the hello", e))?;
        let newest_params: Arc<Mutex<Option<ZBytes>>> = Arc::default();
        let params_queryable = {
            let (newest, key) = (newest_params.clone(), keys.params());
            session
                .declare_queryable(keys.params())
                .callback(move |query| {
                    let bytes = newest.lock().unwrap_or_else(|p| p.into_inner()).clone();
                    if let Some(bytes) = bytes {
                        let _ = query.reply(key.clone(), bytes).wait();
                    }
                })
                .wait()
                .map_err(|e| wire_error("cannot serve params", e))?
        };
        let params = session
            .declare_publisher(keys.params())
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::DataLow)
            .wait()
            .map_err(|e| wire_error("cannot publish params", e))?;
        let progress = session
            .declare_publisher(keys.progress())
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::InteractiveHigh)
            .express(true)
            .wait()
            .map_err(|e| wire_error("cannot publish progress", e))?;
        let token = session
            .liveliness()
            .declare_token(keys.alive("learner"))
            .wait()
            .map_err(|e| wire_error("cannot declare liveliness", e))?;
        Ok(ZenohLearner {
            session,
            keys,
            dims: dims.transitions(),
            max_actors: config.system.actors,
            settings: settings.clone(),
            queue,
            peeked: None,
            queue_full,
            queued_bytes,
            remote_actors: settings.members.hosts.iter().flat_map(|h| h.actors.iter().copied()).collect(),
            retired: BTreeMap::new(),
            active: BTreeMap::new(),
            batches_started: 0,
            bad_log: BadInputLog::default(),
            current: None,
            streams: BTreeMap::new(),
            acks: BTreeMap::new(),
            acks_due: BTreeSet::new(),
            last_acks: Instant::now(),
            params,
            newest_params,
            pending_params: None,
            last_params: None,
            progress,
            last_progress: None,
            last_refresh: Instant::now(),
            malformed_batches: 0,
            _subscriber: subscriber,
            _queryables: vec![hello_queryable, params_queryable],
            _token: token,
        })
    }

    /// Every actor generation's counts so far.
    pub fn streams(&self) -> &BTreeMap<(u32, u32), StreamCounts> {
        &self.streams
    }

    /// Batches dropped because the queue was full (their actors sent them again).
    pub fn queue_full(&self) -> u64 {
        self.queue_full.load(Ordering::Relaxed)
    }

    fn next_batch(&mut self) -> Option<(u32, Vec<u8>)> {
        let next = self.peeked.take().or_else(|| self.queue.try_recv().ok());
        if let Some((_, bytes)) = &next {
            self.queued_bytes.fetch_sub(bytes.len(), Ordering::Relaxed);
        }
        next
    }

    /// Checks a batch that arrived under actor `key_actor`'s key before any state is made
    /// for it.
    fn check_batch(&self, key_actor: u32, bytes: &[u8]) -> Result<BatchHeader, String> {
        let header = records::batch_header(bytes, self.dims).map_err(|e| e.to_string())?;
        if header.actor_id != key_actor || !self.remote_actors.contains(&header.actor_id) {
            return Err(format!(
                "a batch of actor {} under actor {key_actor}'s key (the remote actors are {:?})",
                header.actor_id, self.remote_actors
            ));
        }
        if header.count as usize > crate::actor::BATCH {
            return Err(format!("a batch of {} transitions (at most {})", header.count, crate::actor::BATCH));
        }
        match self.streams.get(&(header.actor_id, header.generation)) {
            Some(stream) if stream.start != header.generation_start => Err(format!(
                "a batch of actor {} generation {} that starts at env step {}, not {}",
                header.actor_id, header.generation, header.generation_start, stream.start
            )),
            Some(_) => Ok(header),
            None => {
                // A new stream is made only for a batch whose first transition says it is of
                // that stream (made-up batches make none).
                let first = records::read::<TransitionHeader>(&bytes[size_of::<BatchHeader>()..]);
                let claimed = first.map(|t| (t.actor_id, t.actor_generation, t.env_step));
                if claimed != Some((header.actor_id, header.generation, header.first_env_step)) {
                    return Err(format!(
                        "a batch of a new stream (actor {} generation {}) whose first transition claims {claimed:?}",
                        header.actor_id, header.generation
                    ));
                }
                Ok(header)
            }
        }
    }

    /// Makes room for a new stream of `actor_id`: beyond [`GENERATIONS_KEPT`], the counts of
    /// its least recently active generations are summed into its retired ones.
    fn keep_streams_bounded(&mut self, actor_id: u32) {
        let mut generations: Vec<(u64, u32)> = self
            .streams
            .range((actor_id, 0)..=(actor_id, u32::MAX))
            .map(|(k, _)| (self.active.get(k).copied().unwrap_or(0), k.1))
            .collect();
        generations.sort_unstable();
        for &(_, generation) in generations.iter().take((generations.len() + 1).saturating_sub(GENERATIONS_KEPT)) {
            self.active.remove(&(actor_id, generation));
            let old = self.streams.remove(&(actor_id, generation)).expect("listed");
            let sum = self.retired.entry(actor_id).or_default();
            sum.accepted += old.accepted;
            sum.duplicates += old.duplicates;
            sum.out_of_order += old.out_of_order;
            sum.rejected += old.rejected;
            self.acks_due.remove(&(actor_id, generation));
        }
    }

    /// Starts reading `bytes`; a batch that cannot be read is counted and dropped.
    fn start_batch(&mut self, key_actor: u32, bytes: Vec<u8>) {
        match self.check_batch(key_actor, &bytes) {
            Ok(header) => {
                let key = (header.actor_id, header.generation);
                if !self.streams.contains_key(&key) {
                    self.keep_streams_bounded(header.actor_id);
                    let start = header.generation_start;
                    self.streams.insert(key, StreamCounts { start, next: start, ..Default::default() });
                }
                self.batches_started += 1;
                self.active.insert(key, self.batches_started);
                let mut words = vec![0u64; bytes.len().div_ceil(8)];
                bytemuck::cast_slice_mut::<u64, u8>(&mut words)[..bytes.len()].copy_from_slice(&bytes);
                self.current = Some(Current {
                    header,
                    words,
                    len: bytes.len(),
                    index: 0,
                    transition: TransitionHeader::default(),
                });
            }
            Err(error) => {
                self.malformed_batches += 1;
                self.bad_log.note(&error, self.malformed_batches);
            }
        }
    }

    /// The acknowledgements that are due (or all, `every`).
    fn send_acks(&mut self, every: bool) -> Result<(), TransportError> {
        let due: Vec<(u32, u32)> = if every {
            self.streams.keys().copied().collect()
        } else {
            std::mem::take(&mut self.acks_due).into_iter().collect()
        };
        self.acks_due.clear();
        for (actor_id, generation) in due {
            let next = self.streams[&(actor_id, generation)].next;
            let publisher = match self.acks.entry(actor_id) {
                std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
                std::collections::btree_map::Entry::Vacant(e) => e.insert(
                    self.session
                        .declare_publisher(self.keys.acks(actor_id))
                        .congestion_control(CongestionControl::Drop)
                        .priority(Priority::InteractiveHigh)
                        .express(true)
                        .wait()
                        .map_err(|e| wire_error("cannot publish acknowledgements", e))?,
                ),
            };
            let ack = records::ack(actor_id, generation, next);
            publisher.put(records::bytes_of(&ack).to_vec()).wait().map_err(|e| wire_error("acknowledgement", e))?;
        }
        self.last_acks = Instant::now();
        Ok(())
    }

    fn put_params(&mut self, snapshot: &ParamsSnapshot) -> Result<(), TransportError> {
        // One buffer for the push and the queryable (a ZBytes clone shares it).
        let bytes = ZBytes::from(snapshot.encode_message().map_err(TransportError::link)?);
        *self.newest_params.lock().unwrap_or_else(|p| p.into_inner()) = Some(bytes.clone());
        self.params.put(bytes).wait().map_err(|e| wire_error("cannot send params", e))?;
        self.last_params = Some(Instant::now());
        Ok(())
    }

    fn params_due(&self) -> bool {
        self.settings.every_version || self.last_params.is_none_or(|t| t.elapsed() >= self.settings.params_interval)
    }

    fn put_progress(&mut self, progress: &Progress) -> Result<(), TransportError> {
        self.progress.put(records::bytes_of(progress).to_vec()).wait().map_err(|e| wire_error("progress", e))?;
        self.last_progress = Some((*progress, Instant::now()));
        Ok(())
    }
}

impl Drop for ZenohLearner {
    fn drop(&mut self) {
        for ((actor, generation), c) in &self.streams {
            let line = serde_json::json!({
                "event": "remote_delivery", "actor": actor, "generation": generation, "start": c.start, "next": c.next,
                "accepted": c.accepted, "duplicates": c.duplicates, "out_of_order": c.out_of_order,
                "rejected": c.rejected,
            });
            runconfig::log_event(&line);
        }
        for (actor, c) in &self.retired {
            let line = serde_json::json!({
                "event": "remote_delivery_retired", "actor": actor, "accepted": c.accepted, "duplicates": c.duplicates,
                "out_of_order": c.out_of_order, "rejected": c.rejected,
            });
            runconfig::log_event(&line);
        }
        let line = serde_json::json!({
            "event": "remote_queue", "queue_full": self.queue_full(), "malformed_batches": self.malformed_batches,
        });
        runconfig::log_event(&line);
    }
}

/// Lines about bad input, at most one per [`LOG_EVERY`] (with how many there were in all).
#[derive(Default)]
struct BadInputLog {
    last: Option<Instant>,
}

impl BadInputLog {
    fn note(&mut self, error: &str, total: u64) {
        if self.last.is_none_or(|t| t.elapsed() >= LOG_EVERY) {
            self.last = Some(Instant::now());
            eprintln!("learner: dropped a remote batch ({total} so far): {error}");
        }
    }
}

/// What to do with transition `index` of the batch being read.
enum Verdict {
    Take,
    Skip,
    EndBatch,
}

impl TransitionSource for ZenohLearner {
    fn receive(&mut self) -> Result<Option<Received<'_>>, TransportError> {
        let slice_len = self.dims.slice_len();
        let step_len = records::transition_len(self.dims);
        loop {
            if self.current.is_none() {
                match self.next_batch() {
                    Some((key_actor, bytes)) => self.start_batch(key_actor, bytes),
                    None => {
                        if !self.acks_due.is_empty() {
                            self.send_acks(false)?;
                        }
                        return Ok(None);
                    }
                }
                continue;
            }
            let current = self.current.as_mut().expect("checked above");
            if current.index >= current.header.count {
                self.current = None;
                continue;
            }
            let offset = size_of::<BatchHeader>() + current.index as usize * step_len;
            let bytes = &bytemuck::cast_slice::<u64, u8>(&current.words)[..current.len];
            current.transition = records::read::<TransitionHeader>(&bytes[offset..]).expect("the length was checked");
            let env_step = current.header.first_env_step + u64::from(current.index);
            let key = (current.header.actor_id, current.header.generation);
            // The stream was made when the batch was checked (and a check refused another
            // start for it).
            let stream = self.streams.get_mut(&key).expect("made by start_batch");
            let verdict = if env_step < stream.next {
                stream.duplicates += 1;
                Verdict::Skip
            } else if env_step > stream.next {
                stream.out_of_order += u64::from(current.header.count - current.index);
                Verdict::EndBatch
            } else {
                Verdict::Take
            };
            match verdict {
                Verdict::Skip => {
                    current.index += 1;
                    continue;
                }
                Verdict::EndBatch => {
                    self.current = None;
                    continue;
                }
                Verdict::Take => {}
            }
            current.index += 1;
            stream.next += 1;
            self.acks_due.insert(key);
            let payload_start = offset + size_of::<TransitionHeader>();
            let header = current.transition;
            let claimed = (header.actor_id, header.actor_generation, header.env_step);
            let payload: &[f32] =
                bytemuck::try_cast_slice(&bytes[payload_start..payload_start + 4 * slice_len]).expect("4-byte aligned");
            let checked = if claimed != (key.0, key.1, env_step) {
                Err(protocol::TransitionError::ActorId { actor_id: header.actor_id, max_actors: self.max_actors })
            } else {
                TransitionView::new(&current.transition, payload).and_then(|v| v.validate(self.dims, self.max_actors))
            };
            if let Err(error) = checked {
                stream.rejected += 1;
                return Ok(Some(Received::Rejected(Rejection { actor_id: header.actor_id, error })));
            }
            stream.accepted += 1;
            if self.last_acks.elapsed() >= ACK_EVERY {
                self.send_acks(false)?;
            }
            let current = self.current.as_ref().expect("still reading it");
            let bytes = &bytemuck::cast_slice::<u64, u8>(&current.words)[..current.len];
            let payload: &[f32] =
                bytemuck::try_cast_slice(&bytes[payload_start..payload_start + 4 * slice_len]).expect("4-byte aligned");
            let view = TransitionView::new(&current.transition, payload).expect("validated above");
            return Ok(Some(Received::Transition(view)));
        }
    }

    fn has_queued(&mut self) -> Result<bool, TransportError> {
        if self.current.is_none() && self.peeked.is_none() {
            // Its bytes stay counted as queued until it is taken.
            self.peeked = self.queue.try_recv().ok();
        }
        Ok(self.current.is_some() || self.peeked.is_some())
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), TransportError> {
        if self.current.is_some() || self.peeked.is_some() {
            return Ok(());
        }
        match self.queue.recv_timeout(timeout) {
            Ok(batch) => self.peeked = Some(batch),
            Err(RecvTimeoutError::Timeout) | Err(RecvTimeoutError::Disconnected) => {}
        }
        Ok(())
    }

    fn rejected(&self) -> u64 {
        let retired: u64 = self.retired.values().map(|s| s.rejected).sum();
        self.streams.values().map(|s| s.rejected).sum::<u64>() + retired + self.malformed_batches
    }

    fn delivery(&self) -> Option<runconfig::Delivery> {
        let mut sum = runconfig::Delivery {
            rejected: self.malformed_batches,
            queue_full: self.queue_full(),
            ..Default::default()
        };
        for s in self.streams.values().chain(self.retired.values()) {
            sum.accepted += s.accepted;
            sum.duplicates += s.duplicates;
            sum.out_of_order += s.out_of_order;
            sum.rejected += s.rejected;
        }
        Some(sum)
    }
}

impl ParamsSink for ZenohLearner {
    fn publish_params(&mut self, params: &Arc<ParamsSnapshot>) -> Result<(), TransportError> {
        if self.params_due() {
            self.pending_params = None;
            self.put_params(params)
        } else {
            self.pending_params = Some(params.clone());
            Ok(())
        }
    }
}

impl ProgressSink for ZenohLearner {
    fn publish_progress(&mut self, progress: &Progress) -> Result<(), TransportError> {
        self.put_progress(progress)
    }

    fn stop_requested(&mut self) -> Result<bool, TransportError> {
        // The launcher's stop reaches the learner over its host's transport.
        Ok(false)
    }

    fn keep_alive(&mut self) -> Result<(), TransportError> {
        if self.pending_params.is_some() && self.params_due() {
            let pending = self.pending_params.take().expect("checked");
            self.put_params(&pending)?;
        }
        if self.last_refresh.elapsed() >= REFRESH_EVERY {
            self.last_refresh = Instant::now();
            if let Some((progress, _)) = self.last_progress {
                self.put_progress(&progress)?;
            }
            self.send_acks(true)?;
        }
        Ok(())
    }
}
