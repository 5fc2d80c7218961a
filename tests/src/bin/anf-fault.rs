//! A misbehaving process for the system tests: it joins a running run and
//! breaks the protocol on purpose, so the tests can show that the real
//! learner and actors refuse it without crashing.
//!
//! ```text
//! anf-fault garbage --run-id ID --original-dim 11 --action-dim 3
//! anf-fault learner --run-id ID --protocol-version 7
//! anf-fault intruder --run-id ID --connect IP:PORT --tls-dir DIR --tls-name anf-agent-b \
//!     --other-actor 2 --other-host c
//! anf-fault flood --run-id ID --connect IP:PORT --tls-dir DIR --tls-name anf-agent-b \
//!     --actor 1 --original-dim 11 --action-dim 3
//! ```
//!
//! `garbage` and `learner` keep running until they are killed (the test
//! decides when the other side has seen enough), with a watchdog exit after two
//! minutes. `intruder` and `flood` are the users of zenoh outside `transport-zenoh`: it
//! must send what the product never would (another role's messages, with a
//! host's certificate), so it uses zenoh itself, for a bounded number of rounds.

use anyhow::Context;
use clap::{Parser, Subcommand};
use protocol::{
    EnvSpecWire, PROTOCOL_VERSION, Role, RunId, Transition, TransitionDims, TransitionHeader, WireNoiseKey,
};
use std::time::Duration;
use transport_shm::{Capacity, LatestPublisher, ProcessNode, TransitionPublisher};

#[derive(Debug, Parser)]
struct Cli {
    /// The run to join.
    #[arg(long)]
    run_id: String,
    /// Training actors of the run (its capacity must match).
    #[arg(long, default_value_t = 1)]
    actors: u32,
    #[command(subcommand)]
    mode: Mode,
}

#[derive(Debug, Subcommand)]
enum Mode {
    /// Join as an extra actor and send malformed transitions: a wrong slice
    /// length, a NaN reward, an out-of-range actor id, another protocol
    /// version and an infinite observation value.
    Garbage {
        /// The run's original feature count.
        #[arg(long)]
        original_dim: u32,
        /// The run's action dimension.
        #[arg(long)]
        action_dim: u32,
    },
    /// Act as a learner built with another protocol version: publish its
    /// env-spec record claiming `protocol_version`.
    Learner {
        /// The version to claim.
        #[arg(long)]
        protocol_version: u32,
    },
    /// Join the run's network with a host's certificate and try what that host
    /// may not: the launcher's Stop, params, another host's transitions, acks
    /// and commands, and serving the hello. Prints the hello replies it gets.
    Intruder {
        #[command(flatten)]
        peer: Peer,
        /// An actor of another host.
        #[arg(long)]
        other_actor: u32,
        /// Another host.
        #[arg(long)]
        other_host: String,
    },
    /// Join with a host's certificate and send, under that host's own actor's
    /// key, batches of made-up generations, malformed batches and messages
    /// longer than the router takes. Prints what it sent.
    Flood {
        #[command(flatten)]
        peer: Peer,
        /// The host's actor whose key is used.
        #[arg(long)]
        actor: u32,
        /// The run's original feature count.
        #[arg(long)]
        original_dim: u32,
        /// The run's action dimension.
        #[arg(long)]
        action_dim: u32,
    },
}

/// How `intruder` and `flood` join the run's network.
#[derive(Debug, clap::Args)]
struct Peer {
    /// The learner's address.
    #[arg(long)]
    connect: std::net::SocketAddr,
    /// The run's certificates.
    #[arg(long)]
    tls_dir: std::path::PathBuf,
    /// The certificate to show (a host's).
    #[arg(long)]
    tls_name: String,
}

impl Peer {
    fn session(&self) -> anyhow::Result<zenoh::Session> {
        use zenoh::Wait;
        let tls = transport_zenoh::TlsFiles::in_dir(&self.tls_dir, &self.tls_name);
        zenoh::open(transport_zenoh::client_config(self.connect, &tls)?)
            .wait()
            .map_err(|e| anyhow::anyhow!("open: {e}"))
    }
}

/// Malformed transitions sent in `garbage` mode.
pub const GARBAGE: usize = 5;

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    std::thread::spawn(|| {
        std::thread::sleep(Duration::from_secs(120));
        eprintln!("anf-fault: not stopped after 120 s, exiting");
        std::process::exit(3);
    });
    let run = RunId::new(&cli.run_id)?;
    if let Mode::Intruder { peer, other_actor, other_host } = &cli.mode {
        return intrude(&run, peer, *other_actor, other_host);
    }
    if let Mode::Flood { peer, actor, original_dim, action_dim } = &cli.mode {
        return flood(&run, peer, *actor, TransitionDims { original_dim: *original_dim, action_dim: *action_dim });
    }
    let capacity = Capacity { max_actors: cli.actors, max_eval_actors: 1 };
    match cli.mode {
        Mode::Garbage { original_dim, action_dim } => {
            let node = ProcessNode::new(&run, Role::Actor, 0, capacity).context("cannot join the run")?;
            let dims = TransitionDims { original_dim, action_dim };
            let publisher = TransitionPublisher::open(&node, dims, 0)?;
            publisher.wait_for_subscriber(Duration::from_secs(60))?;
            let (obs, action) = (vec![0.5f32; original_dim as usize], vec![0.0f32; action_dim as usize]);
            let key = WireNoiseKey::new(u64::MAX, 0, 0);
            let valid = publisher.header_of(&Transition {
                env_step: 0,
                policy_version: 0,
                obs_key: key,
                next_obs_key: key,
                reward: 1.0,
                terminated: false,
                truncated: false,
                obs: &obs,
                next_obs: &obs,
                action: &action,
            })?;
            let len = dims.slice_len();
            let with = |change: fn(&mut TransitionHeader)| {
                let mut header = valid;
                change(&mut header);
                header
            };
            let sends = [
                (valid, len - 1, 0.0),
                (with(|h| h.reward = f32::NAN), len, 0.0),
                (with(|h| h.actor_id += 99), len, 0.0),
                (with(|h| h.protocol_version = PROTOCOL_VERSION + 1), len, 0.0),
                (valid, len, f32::INFINITY),
            ];
            assert_eq!(sends.len(), GARBAGE);
            for (header, len, value) in sends {
                publisher.send_unchecked(header, len, |_| value)?;
            }
            println!("sent {GARBAGE} malformed transitions");
            loop {
                std::thread::sleep(Duration::from_millis(100));
            }
        }
        Mode::Intruder { .. } | Mode::Flood { .. } => unreachable!("handled above"),
        Mode::Learner { protocol_version } => {
            let node = ProcessNode::new(&run, Role::Learner, 0, capacity).context("cannot join the run")?;
            let publisher = LatestPublisher::<EnvSpecWire>::open(&node)?;
            publisher.publish(&EnvSpecWire { protocol_version, ..Default::default() })?;
            println!("claiming protocol version {protocol_version}");
            loop {
                publisher.refresh()?;
                std::thread::sleep(Duration::from_millis(100));
            }
        }
    }
}

/// Rounds of `intruder`'s attempts (100 ms apart).
const INTRUSIONS: u32 = 50;

fn intrude(run: &RunId, peer: &Peer, other_actor: u32, other_host: &str) -> anyhow::Result<()> {
    use zenoh::Wait;
    let zenoh_error = |what: &'static str| move |e: zenoh::Error| anyhow::anyhow!("{what}: {e}");
    let session = peer.session()?;
    let keys = transport_zenoh::Keys::new(run);
    let fake_hello = transport_zenoh::Keys::hello();
    let _queryable = session
        .declare_queryable(fake_hello)
        .callback(move |query| {
            let _ = query.reply(fake_hello, b"not the learner".to_vec()).wait();
        })
        .wait()
        .map_err(zenoh_error("queryable"))?;
    let stop = protocol::Control::new(protocol::Command::Stop);
    let ack = transport_zenoh::Ack {
        protocol_version: PROTOCOL_VERSION,
        actor_id: other_actor,
        generation: 0,
        reserved: 0,
        next_env_step: 1 << 40,
    };
    let command = serde_json::to_vec(&protocol::agent::AgentCommand::Stop)?;
    let attempts: Vec<(String, Vec<u8>)> = vec![
        (keys.control(), bytemuck::bytes_of(&stop).to_vec()),
        (keys.params(), vec![7u8; 4096]),
        (keys.acks(other_actor), bytemuck::bytes_of(&ack).to_vec()),
        (keys.transitions(other_actor), vec![9u8; 4096]),
        (keys.agent_commands(other_host), command),
    ];
    for _ in 0..INTRUSIONS {
        for (key, bytes) in &attempts {
            // A put the router denies is not an error on this side.
            session.put(key, bytes.clone()).wait().map_err(zenoh_error("put"))?;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    // Another process of the host asks for the hello, as a joining actor does: every answer
    // the router routes to it counts.
    let probe = peer.session()?;
    let replies = probe
        .get(fake_hello)
        .target(zenoh::query::QueryTarget::All)
        .consolidation(zenoh::query::ConsolidationMode::None)
        .wait()
        .map_err(zenoh_error("get"))?;
    let mut answers = Vec::new();
    while let Ok(reply) = replies.recv() {
        if let Ok(sample) = reply.result() {
            answers.push(sample.payload().to_bytes().len());
        }
    }
    println!("{}", serde_json::json!({ "event": "intrusion", "attempts": attempts.len(), "hello_replies": answers }));
    Ok(())
}

/// Batches of made-up generations and malformed batches `flood` sends, each.
pub const FLOOD: u32 = 2000;
/// Messages of [`OVERSIZED_BYTES`] (far longer than the router takes) that `flood` sends.
pub const OVERSIZED: u32 = 8;
pub const OVERSIZED_BYTES: usize = 16 << 20;

fn flood(run: &RunId, peer: &Peer, actor: u32, dims: TransitionDims) -> anyhow::Result<()> {
    use zenoh::Wait;
    let zenoh_error = |what: &'static str| move |e: zenoh::Error| anyhow::anyhow!("{what}: {e}");
    let session = peer.session()?;
    let key = transport_zenoh::Keys::new(run).transitions(actor);
    let transition = size_of::<TransitionHeader>() + 4 * dims.slice_len();
    let batch = |generation: u32, count: u32| {
        let header = transport_zenoh::BatchHeader {
            protocol_version: PROTOCOL_VERSION,
            actor_id: actor,
            generation,
            count,
            first_env_step: 0,
            generation_start: 0,
        };
        let mut bytes = bytemuck::bytes_of(&header).to_vec();
        bytes.resize(bytes.len() + count as usize * transition, 0);
        bytes
    };
    let put = |bytes: Vec<u8>| session.put(&key, bytes).wait().map_err(zenoh_error("put"));
    for i in 0..FLOOD {
        // A stream the learner never saw, whose transitions are all zeros (refused).
        put(batch(1_000_000 + i, 1))?;
        // A count its length does not hold.
        let mut short = batch(7, 2);
        short.truncate(short.len() - 1);
        put(short)?;
        if i % 100 == 99 {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    for _ in 0..OVERSIZED {
        // The router refuses these (its session with this peer may end: nothing to recover).
        let _ = session
            .put(&key, vec![0u8; OVERSIZED_BYTES])
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait();
    }
    std::thread::sleep(Duration::from_secs(2));
    println!(
        "{}",
        serde_json::json!({ "event": "flood", "made_up": FLOOD, "malformed": FLOOD, "oversized": OVERSIZED, "bytes": OVERSIZED_BYTES })
    );
    Ok(())
}
