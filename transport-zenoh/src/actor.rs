//! A remote training actor's end (`transport`'s `ActorEnd` over zenoh).
//!
//! Delivery is made exact here, end to end, because zenoh is reliable only hop to hop (a link
//! that closes loses what was in flight, and the learner's queue may refuse a batch): every
//! transition keeps its place in the actor's stream (its env step), the actor keeps what the
//! learner has not acknowledged (bounded by the flow control's lead) and, when the
//! acknowledgements stop advancing, sends it again from the oldest (go-back-N). The learner
//! takes each env step once, in order, and counts what it drops.
//!
//! Callbacks only copy what arrived into the inbox under a short lock and wake the actor; they
//! never wait.

use crate::keys::Keys;
use crate::net::{self, NetError, TlsFiles};
use crate::records::{self, Ack, BatchHeader, Hello};
use crate::resend::{self, ResendTimer};
use protocol::wire::{Control, EnvSpecWire, Heartbeat, PROTOCOL_VERSION, Role, check_version};
use protocol::{Command, EnvSpec, ParamsHeader, ParamsSnapshot, Progress, RunId, Transition, TransitionDims};
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use transport::{ParamsSource, ProgressSource, RunDims, STARTUP_TIMEOUT, TransitionSink, TransportError, env_spec};
use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::qos::{CongestionControl, Priority};

/// Transitions per batch: one network message carries this many (a HalfCheetah transition is
/// about 260 bytes, a Humanoid one 3 KB).
pub const BATCH: usize = 32;
/// The most unacknowledged transitions an actor holds before it waits, whatever the lead.
const MAX_UNACKED: usize = 1 << 16;

/// The most unacknowledged transitions an actor of a run with `sync` holds before it waits:
/// the lead (the flow control lets no actor further ahead of what the learner took in) and
/// the batch being acknowledged.
pub fn unacked_bound(sync: runconfig::SyncMode) -> usize {
    let lead = match sync {
        runconfig::SyncMode::Lockstep => 1,
        runconfig::SyncMode::Bounded { max_lead } => usize::try_from(max_lead).unwrap_or(usize::MAX),
    };
    lead.saturating_add(BATCH).min(MAX_UNACKED)
}
/// Heartbeats to the launcher.
const BEAT_EVERY: Duration = Duration::from_secs(1);
/// How long a pull of params or the hello waits for the learner's answer.
const QUERY_TIMEOUT: Duration = Duration::from_secs(5);
/// The shortest time between two pulls of a joiner's first params, or of a lockstep step's.
const PULL_EVERY: Duration = Duration::from_millis(20);
/// Without lockstep, params are pulled only when no push came for this many push intervals
/// (pushes dropped on a congested link), and then at the push rate: pushes and pulls together
/// stay within the host's params rate.
const PUSHES_MISSED: u32 = 3;

/// A remote actor could not join.
#[derive(Debug, thiserror::Error)]
pub enum JoinError {
    /// The network could not be set up.
    #[error(transparent)]
    Net(#[from] NetError),
    /// No learner answered.
    #[error(
        "no learner of run {run_id} answered at {endpoint} within {waited:?}: is the run up, the address right and \
         this host's certificate one of the run's?"
    )]
    NoLearner {
        /// This actor's run.
        run_id: String,
        /// Where it looked.
        endpoint: SocketAddr,
        /// How long.
        waited: Duration,
    },
    /// The learner belongs to another run.
    #[error(
        "the learner at {endpoint} runs {theirs}, this actor belongs to run {ours}; start it with the run's own id"
    )]
    OtherRun {
        /// The learner's address.
        endpoint: SocketAddr,
        /// The learner's run id.
        theirs: String,
        /// This actor's run id.
        ours: String,
    },
    /// The learner speaks another protocol version.
    #[error(
        "the learner speaks protocol version {theirs}, this actor version {PROTOCOL_VERSION}; rebuild every \
         binary of the run from one commit"
    )]
    Protocol {
        /// The learner's version.
        theirs: u32,
    },
    /// The learner's environment differs.
    #[error("the learner's environment differs from this actor's: {0}")]
    Environment(String),
}

impl From<JoinError> for TransportError {
    fn from(error: JoinError) -> Self {
        TransportError::link(error)
    }
}

impl From<NetError> for TransportError {
    fn from(error: NetError) -> Self {
        TransportError::link(error)
    }
}

/// What arrived from the learner and the launcher.
#[derive(Default)]
struct Inbox {
    progress: Option<Progress>,
    progress_seq: u64,
    /// The newest params, as zenoh's buffer (decoded only when the actor asks).
    params: Option<(u64, ZBytes)>,
    params_seq: u64,
    /// Every env step of this generation below this is in.
    acked: u64,
    stop: bool,
}

#[derive(Default)]
struct Shared {
    inbox: Mutex<Inbox>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Inbox> {
        // A callback that panicked left whole values: the fields are assigned one at a time.
        self.inbox.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn update(&self, f: impl FnOnce(&mut Inbox)) {
        f(&mut self.lock());
        self.changed.notify_all();
    }
}

/// How actor `actor_id` (its `generation`-th start) of run `run_id` reaches the learner.
#[derive(Debug, Clone)]
pub struct RemoteActor {
    /// The run.
    pub run_id: RunId,
    /// The learner's address.
    pub endpoint: SocketAddr,
    /// This host's certificate.
    pub tls: TlsFiles,
    /// `0..actors`.
    pub actor_id: u32,
    /// Restarts so far.
    pub generation: u32,
}

/// Delivery counts of one actor generation, printed when it ends.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DeliveryCounts {
    /// Transitions sent (each once, whatever the resends).
    pub sent: u64,
    /// Of which the learner acknowledged.
    pub acked: u64,
    /// Batches sent again.
    pub resent_batches: u64,
}

/// A remote actor's end.
pub struct ZenohActor {
    session: zenoh::Session,
    who: RemoteActor,
    keys: Keys,
    dims: TransitionDims,
    max_actors: u32,
    shared: Arc<Shared>,
    transitions: zenoh::pubsub::Publisher<'static>,
    heartbeats: zenoh::pubsub::Publisher<'static>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    _token: zenoh::liveliness::LivelinessToken,
    /// Sent, not yet acknowledged: (env step, bytes), oldest first.
    unacked: VecDeque<(u64, Vec<u8>)>,
    /// The batch being filled: its first env step and its transitions' bytes.
    batch: Option<(u64, Vec<u8>, u32)>,
    generation_start: Option<u64>,
    acked: u64,
    /// When the unacknowledged transitions are sent again (from the measured round trip).
    resend: ResendTimer,
    /// The most unacknowledged transitions held ([`unacked_bound`]).
    max_unacked: usize,
    last_beat: Instant,
    beats: u64,
    counts: DeliveryCounts,
    params_seen: u64,
    progress_seen: u64,
    /// When the session opened; the first params' arrival is logged against it.
    opened: Instant,
    first_params_logged: bool,
    /// The version of the newest params handed to the actor, and when they were last pulled.
    held: Option<u64>,
    last_pull: Instant,
    /// When params last arrived (pushed or pulled).
    last_params: Instant,
    /// Lockstep: every version is needed, and pulled when the push is late.
    every_version: bool,
    /// The learner's push interval to each actor.
    push_interval: Duration,
}

fn wire_error(what: &str, e: impl std::fmt::Display) -> TransportError {
    TransportError::link(NetError::zenoh(what, e))
}

impl ZenohActor {
    /// Joins the run as `who`: opens the session, checks the learner's hello (run id,
    /// protocol version, environment: a difference is refused naming both sides) and waits until
    /// the learner takes transitions.
    pub fn open(
        who: &RemoteActor,
        config: &runconfig::TrainConfig,
        dims: RunDims,
    ) -> Result<ZenohActor, TransportError> {
        let opened = Instant::now();
        let session = net::connect(who.endpoint, &who.tls, "actor")?;
        let keys = Keys::new(&who.run_id);
        check_hello(&session, who, &env_spec(config, dims))?;
        let shared = Arc::new(Shared::default());
        let mut subscribers = Vec::new();
        let callback = |f: fn(&Shared, &[u8], &RemoteActor), shared: &Arc<Shared>| {
            let (shared, who) = (shared.clone(), who.clone());
            move |sample: zenoh::sample::Sample| f(&shared, &sample.payload().to_bytes(), &who)
        };
        for (key, f) in [
            (keys.progress(), on_progress as fn(&Shared, &[u8], &RemoteActor)),
            (keys.acks(who.actor_id), on_ack),
            (keys.control(), on_control),
        ] {
            let subscriber = session
                .declare_subscriber(key)
                .callback(callback(f, &shared))
                .wait()
                .map_err(|e| wire_error("cannot subscribe", e))?;
            subscribers.push(subscriber);
        }
        // Params keep zenoh's buffer until the actor decodes them: no copy of a megabyte in
        // the callback.
        let params_shared = shared.clone();
        let subscriber = session
            .declare_subscriber(keys.params())
            .callback(move |sample| on_params(&params_shared, sample.payload().clone()))
            .wait()
            .map_err(|e| wire_error("cannot subscribe", e))?;
        subscribers.push(subscriber);
        let transitions = session
            .declare_publisher(keys.transitions(who.actor_id))
            .congestion_control(CongestionControl::Block)
            .priority(Priority::Data)
            .wait()
            .map_err(|e| wire_error("cannot publish transitions", e))?;
        let heartbeats = session
            .declare_publisher(keys.heartbeat(&format!("actor/{}", who.actor_id)))
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::InteractiveHigh)
            .wait()
            .map_err(|e| wire_error("cannot publish heartbeats", e))?;
        let token = session
            .liveliness()
            .declare_token(keys.alive(&format!("actor/{}/{}", who.actor_id, who.generation)))
            .wait()
            .map_err(|e| wire_error("cannot declare liveliness", e))?;
        let actor = ZenohActor {
            session,
            who: who.clone(),
            keys,
            dims: dims.transitions(),
            max_actors: config.system.actors,
            shared,
            transitions,
            heartbeats,
            _subscribers: subscribers,
            _token: token,
            unacked: VecDeque::new(),
            batch: None,
            generation_start: None,
            acked: 0,
            resend: ResendTimer::default(),
            max_unacked: unacked_bound(config.system.sync),
            last_beat: Instant::now() - BEAT_EVERY,
            beats: 0,
            counts: DeliveryCounts::default(),
            params_seen: 0,
            progress_seen: 0,
            opened,
            first_params_logged: false,
            held: None,
            last_pull: Instant::now(),
            last_params: Instant::now(),
            every_version: config.system.sync == runconfig::SyncMode::Lockstep,
            push_interval: config.system.remote.as_ref().map_or(Duration::ZERO, |r| r.params_interval()),
        };
        actor.wait_for_learner_subscriber()?;
        Ok(actor)
    }

    /// What this generation delivered so far.
    pub fn counts(&self) -> DeliveryCounts {
        self.counts
    }

    /// Transitions published before the learner's subscriber is known to this session would be
    /// lost until the first resend: wait for it (as the shm actor waits for the learner).
    fn wait_for_learner_subscriber(&self) -> Result<(), TransportError> {
        let start = Instant::now();
        loop {
            let status = self.transitions.matching_status().wait().map_err(|e| wire_error("matching status", e))?;
            if status.matching() {
                return Ok(());
            }
            if start.elapsed() > STARTUP_TIMEOUT {
                return Err(TransportError::Timeout {
                    peer: "learner's transition subscriber",
                    waited: STARTUP_TIMEOUT,
                });
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn beat_if_due(&mut self) -> Result<(), TransportError> {
        if self.last_beat.elapsed() >= BEAT_EVERY {
            self.beats += 1;
            let beat = Heartbeat::new(Role::Actor, self.who.actor_id, self.who.generation, self.beats);
            self.heartbeats.put(records::bytes_of(&beat).to_vec()).wait().map_err(|e| wire_error("heartbeat", e))?;
            self.last_beat = Instant::now();
        }
        Ok(())
    }

    /// Drops what the learner acknowledged; resends the rest when the acknowledgements stall.
    fn settle(&mut self) -> Result<(), TransportError> {
        let acked = self.shared.lock().acked;
        let now = Instant::now();
        if acked > self.acked {
            self.acked = acked;
            while self.unacked.front().is_some_and(|(step, _)| *step < acked) {
                self.unacked.pop_front();
                self.counts.acked += 1;
            }
            self.resend.acked(acked, !self.unacked.is_empty(), now);
        }
        if self.unacked.is_empty() {
            self.resend.idle();
        } else if self.resend.due(now) {
            self.resend()?;
        }
        self.beat_if_due()
    }

    /// Sends every unacknowledged transition again, oldest first, in batches.
    fn resend(&mut self) -> Result<(), TransportError> {
        let pending: Vec<(u64, Vec<u8>)> = self.unacked.iter().cloned().collect();
        for chunk in pending.chunks(BATCH) {
            let mut bytes = Vec::with_capacity(chunk.iter().map(|(_, b)| b.len()).sum());
            for (_, transition) in chunk {
                bytes.extend_from_slice(transition);
            }
            self.publish(chunk[0].0, chunk.len() as u32, bytes)?;
            self.counts.resent_batches += 1;
        }
        Ok(())
    }

    fn publish(&self, first_env_step: u64, count: u32, transitions: Vec<u8>) -> Result<(), TransportError> {
        let header = BatchHeader {
            protocol_version: PROTOCOL_VERSION,
            actor_id: self.who.actor_id,
            generation: self.who.generation,
            count,
            first_env_step,
            generation_start: self.generation_start.unwrap_or(first_env_step),
        };
        let mut message = Vec::with_capacity(size_of::<BatchHeader>() + transitions.len());
        message.extend_from_slice(records::bytes_of(&header));
        message.extend_from_slice(&transitions);
        self.transitions.put(message).wait().map_err(|e| wire_error("cannot send transitions", e))
    }

    fn send_batch(&mut self) -> Result<(), TransportError> {
        if let Some((first, bytes, count)) = self.batch.take() {
            self.publish(first, count, bytes)?;
            self.resend.sent(first + u64::from(count), Instant::now());
        }
        Ok(())
    }

    /// Params of at least `version`, pulled from the learner's queryable (a late joiner, or a
    /// lockstep actor whose pushed params are older than the step needs).
    fn pull_params(&mut self) -> Result<Option<Arc<ParamsSnapshot>>, TransportError> {
        self.last_pull = Instant::now();
        let replies = self
            .session
            .get(self.keys.params())
            .timeout(QUERY_TIMEOUT)
            .wait()
            .map_err(|e| wire_error("cannot ask for params", e))?;
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                let snapshot = decode_params(&sample.payload().to_bytes())?;
                return Ok(Some(Arc::new(snapshot)));
            }
        }
        Ok(None)
    }
}

impl Drop for ZenohActor {
    fn drop(&mut self) {
        let c = self.counts;
        let line = serde_json::json!({
            "event": "delivery_summary", "actor": self.who.actor_id, "generation": self.who.generation,
            "sent": c.sent, "acked": c.acked, "unacked_at_exit": c.sent - c.acked, "resent_batches": c.resent_batches,
        });
        runconfig::log_event(&line);
    }
}

/// Asks the learner's hello and compares it with this actor's run and environment.
fn check_hello(session: &zenoh::Session, who: &RemoteActor, ours: &EnvSpec) -> Result<(), JoinError> {
    let start = Instant::now();
    while start.elapsed() < net::CONNECT_TIMEOUT {
        let replies =
            session.get(Keys::hello()).timeout(QUERY_TIMEOUT).wait().map_err(|e| NetError::zenoh("hello", e))?;
        while let Ok(reply) = replies.recv() {
            let Ok(sample) = reply.result() else { continue };
            let bytes = sample.payload().to_bytes();
            let Some(hello) = records::read::<Hello>(&bytes) else { continue };
            if hello.run_id() != who.run_id.as_str() {
                return Err(JoinError::OtherRun {
                    endpoint: who.endpoint,
                    theirs: hello.run_id(),
                    ours: who.run_id.to_string(),
                });
            }
            return compare(&hello.spec, ours);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Err(JoinError::NoLearner { run_id: who.run_id.to_string(), endpoint: who.endpoint, waited: net::CONNECT_TIMEOUT })
}

fn compare(theirs: &EnvSpecWire, ours: &EnvSpec) -> Result<(), JoinError> {
    if theirs.protocol_version != PROTOCOL_VERSION {
        return Err(JoinError::Protocol { theirs: theirs.protocol_version });
    }
    let theirs = EnvSpec::from_wire(theirs).map_err(|e| JoinError::Environment(e.to_string()))?;
    let differences: Vec<String> = ours.differences(&theirs).iter().map(|d| d.describe(Role::Actor)).collect();
    if differences.is_empty() { Ok(()) } else { Err(JoinError::Environment(differences.join("; "))) }
}

fn on_progress(shared: &Shared, bytes: &[u8], _: &RemoteActor) {
    if let Some(progress) = records::read::<Progress>(bytes)
        && check_version("progress", progress.protocol_version).is_ok()
        && progress.run_state().is_some()
    {
        shared.update(|inbox| {
            inbox.progress = Some(progress);
            inbox.progress_seq += 1;
        });
    }
}

fn on_params(shared: &Shared, payload: ZBytes) {
    let mut head = [0u8; size_of::<ParamsHeader>()];
    if std::io::Read::read_exact(&mut payload.reader(), &mut head).is_err() {
        return;
    }
    let Some(header) = records::read::<ParamsHeader>(&head) else { return };
    shared.update(|inbox| {
        if inbox.params.as_ref().is_none_or(|(version, _)| header.policy_version >= *version) {
            inbox.params = Some((header.policy_version, payload));
            inbox.params_seq += 1;
        }
    });
}

fn on_ack(shared: &Shared, bytes: &[u8], who: &RemoteActor) {
    if let Some(ack) = records::read::<Ack>(bytes)
        && ack.protocol_version == PROTOCOL_VERSION
        && ack.actor_id == who.actor_id
        && ack.generation == who.generation
    {
        shared.update(|inbox| inbox.acked = inbox.acked.max(ack.next_env_step));
    }
}

fn on_control(shared: &Shared, bytes: &[u8], _: &RemoteActor) {
    if let Some(control) = records::read::<Control>(bytes)
        && control.protocol_version == PROTOCOL_VERSION
        && control.command() == Some(Command::Stop)
    {
        shared.update(|inbox| inbox.stop = true);
    }
}

fn decode_params(bytes: &[u8]) -> Result<ParamsSnapshot, TransportError> {
    ParamsSnapshot::decode_message(bytes).map_err(TransportError::link)
}

impl TransitionSink for ZenohActor {
    fn send(&mut self, transition: &Transition<'_>) -> Result<(), TransportError> {
        let header = transition.header(self.who.actor_id, self.who.generation, self.dims, self.max_actors)?;
        self.generation_start.get_or_insert(transition.env_step);
        while self.unacked.len() >= self.max_unacked {
            if self.stop_requested()? {
                return Err(TransportError::Stopped);
            }
            self.send_batch()?;
            self.settle()?;
            let inbox = self.shared.lock();
            drop(self.shared.changed.wait_timeout(inbox, Duration::from_millis(100)));
        }
        let mut bytes = Vec::with_capacity(records::transition_len(self.dims));
        bytes.extend_from_slice(records::bytes_of(&header));
        for part in [transition.obs, transition.next_obs, transition.action] {
            bytes.extend_from_slice(bytemuck::cast_slice(part));
        }
        let batch = self.batch.get_or_insert_with(|| (transition.env_step, Vec::new(), 0));
        batch.1.extend_from_slice(&bytes);
        batch.2 += 1;
        self.unacked.push_back((transition.env_step, bytes));
        self.counts.sent += 1;
        if self.batch.as_ref().is_some_and(|b| b.2 as usize >= BATCH) {
            self.send_batch()?;
            self.settle()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), TransportError> {
        self.send_batch()?;
        self.settle()
    }
}

impl ParamsSource for ZenohActor {
    fn latest_params(&mut self) -> Result<Option<Arc<ParamsSnapshot>>, TransportError> {
        let (params, needed) = {
            let inbox = self.shared.lock();
            let fresh = (inbox.params_seq != self.params_seen).then(|| inbox.params.clone()).flatten();
            self.params_seen = inbox.params_seq;
            (fresh, inbox.progress.map(|p| p.policy_version))
        };
        let behind = needed.is_some_and(|n| self.held.is_none_or(|h| h < n));
        let snapshot = match params {
            // Older than the learner has announced: a lockstep step needs exactly the newest.
            Some((version, _)) if self.every_version && needed.is_some_and(|n| version < n) => self.pull_params()?,
            Some((_, payload)) => Some(Arc::new(decode_params(&payload.to_bytes())?)),
            // Params published before this actor subscribed (a joiner's first), or a lockstep
            // step's that the push has not brought yet.
            None if behind && (self.held.is_none() || self.every_version) && self.last_pull.elapsed() >= PULL_EVERY => {
                self.pull_params()?
            }
            // Pushes dropped on a congested link: pulled at the push rate.
            None if behind
                && self.last_params.elapsed() >= self.push_interval * PUSHES_MISSED
                && self.last_pull.elapsed() >= self.push_interval =>
            {
                self.pull_params()?
            }
            None => None,
        };
        if let Some(s) = &snapshot {
            self.held = Some(s.policy_version);
            self.last_params = Instant::now();
        }
        Ok(snapshot)
    }

    fn wait_for_params(&mut self, timeout: Duration) -> Result<Arc<ParamsSnapshot>, TransportError> {
        let start = Instant::now();
        loop {
            // A late joiner: the newest params are not pushed again until they change.
            let snapshot = match self.latest_params()? {
                Some(snapshot) => Some(snapshot),
                None => self.pull_params()?,
            };
            if let Some(snapshot) = snapshot {
                self.held = Some(snapshot.policy_version);
                if !self.first_params_logged {
                    self.first_params_logged = true;
                    // How long a joiner waits for its first params (a late joiner's promise).
                    let line = serde_json::json!({
                        "event": "params_installed", "actor": self.who.actor_id, "generation": self.who.generation,
                        "policy_version": snapshot.policy_version,
                        "since_open_ms": self.opened.elapsed().as_secs_f64() * 1e3,
                    });
                    runconfig::log_event(&line);
                }
                return Ok(snapshot);
            }
            if start.elapsed() >= timeout {
                return Err(TransportError::Timeout { peer: "learner's params", waited: timeout });
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl ProgressSource for ZenohActor {
    fn latest_progress(&mut self) -> Result<Option<Progress>, TransportError> {
        self.settle()?;
        let inbox = self.shared.lock();
        self.progress_seen = inbox.progress_seq;
        Ok(inbox.progress)
    }

    fn wait_for_progress(&mut self, timeout: Duration) -> Result<Progress, TransportError> {
        let start = Instant::now();
        loop {
            if let Some(progress) = self.latest_progress()? {
                return Ok(progress);
            }
            if start.elapsed() >= timeout {
                return Err(TransportError::Timeout { peer: "learner's progress", waited: timeout });
            }
            let inbox = self.shared.lock();
            drop(self.shared.changed.wait_timeout(inbox, Duration::from_millis(50)));
        }
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), TransportError> {
        self.settle()?;
        let seen = self.progress_seen;
        let inbox = self.shared.lock();
        if inbox.progress_seq == seen && !inbox.stop {
            // Woken by progress, an acknowledgement or a stop; a resend may be due sooner.
            let wait = timeout.min(resend::LEAST);
            drop(self.shared.changed.wait_timeout(inbox, wait));
        }
        Ok(())
    }

    fn stop_requested(&mut self) -> Result<bool, TransportError> {
        Ok(self.shared.lock().stop || crate::signals::termination_requested())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use runconfig::SyncMode;

    #[test]
    fn an_actor_holds_at_most_the_lead_and_a_batch_unacknowledged() {
        assert_eq!(unacked_bound(SyncMode::Bounded { max_lead: 64 }), 64 + 32);
        assert_eq!(unacked_bound(SyncMode::Lockstep), 1 + 32);
        assert_eq!(unacked_bound(SyncMode::Bounded { max_lead: u64::MAX }), 1 << 16, "bounded whatever the lead");
    }
}
