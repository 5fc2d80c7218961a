//! The command line of an actor process, shared by every kind of actor: `anf-actor` (anf's
//! MuJoCo tasks) and `python -m anf.actor` (an env of one's own) take the same arguments, so
//! the launcher and `anf agent` start either the same way.

use crate::ActorError;
use anyhow::Context;
use clap::Parser;
use nn::compute::{FloatMode, PoolThreads};
use protocol::RunId;
use runconfig::TrainConfig;
use std::path::PathBuf;
use tasks::Environment;

/// One actor of an anf run: steps a noisy env with the newest params and
/// sends every transition to the learner. Started by `anf train`.
#[derive(Debug, Parser)]
#[command(name = "anf-actor", version)]
pub struct ActorArgs {
    /// The run folder (holds config.json).
    #[arg(long)]
    pub run_dir: PathBuf,
    /// The run's id (its shared-memory namespace, and the name remote peers check).
    #[arg(long, value_parser = |s: &str| RunId::new(s).map_err(|e| e.to_string()))]
    pub run_id: RunId,
    /// Reach the learner over the network at this address (an actor on another host) instead
    /// of shared memory.
    #[arg(long, value_name = "IP:PORT", conflicts_with = "eval", requires_all = ["tls_dir", "tls_name"])]
    pub connect: Option<std::net::SocketAddr>,
    /// With --connect: the folder of the run's certificates (ca.pem, NAME.pem, NAME.key).
    #[arg(long, value_name = "DIR", requires = "connect")]
    pub tls_dir: Option<PathBuf>,
    /// With --connect: the certificate this host shows (anf-agent-HOST).
    #[arg(long, value_name = "NAME", requires = "connect")]
    pub tls_name: Option<String>,
    /// This actor's id, 0..actors.
    #[arg(long, conflicts_with = "eval")]
    pub actor_id: Option<u32>,
    /// Restarts of this actor so far.
    #[arg(long, default_value_t = 0)]
    pub generation: u32,
    /// Be the evaluation actor instead.
    #[arg(long)]
    pub eval: bool,
    /// The run is resumed from a checkpoint (see `anf train --resume`).
    #[arg(long)]
    pub resume: bool,
    /// This actor replaces one of the same id that stopped while the run went on (the
    /// launcher's restart): it continues from that actor's count of the run's steps.
    #[arg(long, conflicts_with = "eval")]
    pub replaces: bool,
}

/// Runs the actor process `args` names on the env `make` builds for the run: a training
/// actor, or the evaluation actor with `--eval`. Returns the process's exit status (0 or 1); errors
/// go to stderr (the process's log) as one `error:` line.
pub fn run<E: Environment>(args: &ActorArgs, make: impl FnOnce(&TrainConfig) -> Result<E, ActorError>) -> u8 {
    // An actor's float work (physics, the policy's forward pass) runs on its main thread; the
    // pool only catches anything that would otherwise start rayon's default pool unflagged.
    let threads = match nn::compute::init(FloatMode::Flush, PoolThreads::Exactly(1)) {
        Ok(threads) => threads,
        Err(err) => {
            eprintln!("error: cannot set up the compute threads: {err}");
            return 1;
        }
    };
    let process =
        if args.eval { "evaluation actor".to_owned() } else { format!("actor {}", args.actor_id.unwrap_or(0)) };
    runconfig::log_event(&serde_json::json!({"event": "compute_threads", "process": process, "threads": threads}));
    let result = if args.eval {
        crate::run_eval_actor_with(&args.run_dir, &args.run_id, args.resume, make)
            .map(|n| {
                eprintln!("evaluation actor: {n} evaluations");
                runconfig::log_event(&serde_json::json!({"event": "evaluation_summary", "evaluations": n}));
            })
            .context("evaluation actor failed")
    } else {
        let link = match (args.connect, &args.tls_dir) {
            (Some(endpoint), Some(dir)) => links::Link::Zenoh(remote_link(args, endpoint, dir)),
            _ => links::Link::Shm { run_id: args.run_id.clone() },
        };
        let who = crate::ActorIdentity {
            run_dir: args.run_dir.clone(),
            link,
            actor_id: args.actor_id.unwrap_or(0),
            generation: args.generation,
            start: if args.replaces {
                crate::Start::Replacing
            } else if args.resume {
                crate::Start::Joining
            } else {
                crate::Start::Fresh
            },
        };
        crate::run_actor_with(&who, make)
            .map(|r| {
                eprintln!("actor {}: {} steps, {} episodes", who.actor_id, r.steps, r.episodes);
                let summary = serde_json::json!({
                    "event": "actor_summary", "actor": who.actor_id, "generation": who.generation,
                    "steps": r.steps, "episodes": r.episodes, "refused": r.refused,
                    "seconds": r.elapsed.as_secs_f64(),
                });
                runconfig::log_event(&summary);
            })
            .with_context(|| format!("actor {} (generation {}) failed", who.actor_id, who.generation))
    };
    match result {
        Ok(()) => 0,
        Err(err) => {
            eprintln!("error: {err:#}");
            1
        }
    }
}

/// How this actor reaches the learner over the network.
fn remote_link(args: &ActorArgs, endpoint: std::net::SocketAddr, dir: &std::path::Path) -> links::RemoteActor {
    links::RemoteActor {
        run_id: args.run_id.clone(),
        endpoint,
        tls: links::TlsFiles::in_dir(dir, args.tls_name.as_deref().unwrap_or_default()),
        actor_id: args.actor_id.unwrap_or(0),
        generation: args.generation,
    }
}
