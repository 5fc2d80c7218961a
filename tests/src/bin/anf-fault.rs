//! A misbehaving process for the system tests: it joins a running run and
//! breaks the protocol on purpose, so the tests can show that the real
//! learner and actors refuse it without crashing.
//!
//! ```text
//! anf-fault garbage --run-id ID --original-dim 11 --action-dim 3
//! anf-fault learner --run-id ID --protocol-version 7
//! ```
//!
//! Both modes keep running until they are killed (the test decides when the
//! other side has seen enough), with a watchdog exit after two minutes.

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
