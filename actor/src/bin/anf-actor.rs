//! `anf-actor`: one actor process of a run (started by `anf train`).

use anyhow::Context;
use clap::Parser;
use nn::compute::{FloatMode, PoolThreads};
use protocol::RunId;
use std::path::PathBuf;

/// One actor of an anf run: steps a noisy task with the newest params and
/// sends every transition to the learner. Started by `anf train`.
#[derive(Debug, Parser)]
#[command(name = "anf-actor", version)]
struct Args {
    /// The run folder (holds config.json).
    #[arg(long)]
    run_dir: PathBuf,
    /// The run's id (its shared-memory namespace, and the name remote peers check).
    #[arg(long, value_parser = |s: &str| RunId::new(s).map_err(|e| e.to_string()))]
    run_id: RunId,
    /// Reach the learner over the network at this address (an actor on another host) instead
    /// of shared memory.
    #[arg(long, value_name = "IP:PORT", conflicts_with = "eval", requires_all = ["tls_dir", "tls_name"])]
    connect: Option<std::net::SocketAddr>,
    /// With --connect: the folder of the run's certificates (ca.pem, NAME.pem, NAME.key).
    #[arg(long, value_name = "DIR", requires = "connect")]
    tls_dir: Option<PathBuf>,
    /// With --connect: the certificate this host shows (anf-agent-HOST).
    #[arg(long, value_name = "NAME", requires = "connect")]
    tls_name: Option<String>,
    /// This actor's id, 0..actors.
    #[arg(long, conflicts_with = "eval")]
    actor_id: Option<u32>,
    /// Restarts of this actor so far.
    #[arg(long, default_value_t = 0)]
    generation: u32,
    /// Be the evaluation actor instead.
    #[arg(long)]
    eval: bool,
    /// The run is resumed from a checkpoint (see `anf train --resume`).
    #[arg(long)]
    resume: bool,
    /// This actor replaces one of the same id that stopped while the run went on (the
    /// launcher's restart): it continues from that actor's count of the run's steps.
    #[arg(long, conflicts_with = "eval")]
    replaces: bool,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    // An actor's float work (physics, the policy's forward pass) runs on its main thread; the
    // pool only catches anything that would otherwise start rayon's default pool unflagged.
    let threads = match nn::compute::init(FloatMode::Flush, PoolThreads::Exactly(1)) {
        Ok(threads) => threads,
        Err(err) => {
            eprintln!("error: cannot set up the compute threads: {err}");
            return std::process::ExitCode::FAILURE;
        }
    };
    let process =
        if args.eval { "evaluation actor".to_owned() } else { format!("actor {}", args.actor_id.unwrap_or(0)) };
    runconfig::log_event(&serde_json::json!({"event": "compute_threads", "process": process, "threads": threads}));
    let result = if args.eval {
        actor::run_eval_actor(&args.run_dir, &args.run_id, args.resume)
            .map(|n| {
                eprintln!("evaluation actor: {n} evaluations");
                runconfig::log_event(&serde_json::json!({"event": "evaluation_summary", "evaluations": n}));
            })
            .context("evaluation actor failed")
    } else {
        let link = match (args.connect, &args.tls_dir) {
            (Some(endpoint), Some(dir)) => links::Link::Zenoh(remote_link(&args, endpoint, dir)),
            _ => links::Link::Shm { run_id: args.run_id.clone() },
        };
        let who = actor::ActorIdentity {
            run_dir: args.run_dir.clone(),
            link,
            actor_id: args.actor_id.unwrap_or(0),
            generation: args.generation,
            start: if args.replaces {
                actor::Start::Replacing
            } else if args.resume {
                actor::Start::Joining
            } else {
                actor::Start::Fresh
            },
        };
        actor::run_actor(&who)
            .map(|r| {
                eprintln!("actor {}: {} steps, {} episodes", who.actor_id, r.steps, r.episodes);
                let summary = serde_json::json!({
                    "event": "actor_summary", "actor": who.actor_id, "generation": who.generation,
                    "steps": r.steps, "episodes": r.episodes,
                });
                runconfig::log_event(&summary);
            })
            .with_context(|| format!("actor {} (generation {}) failed", who.actor_id, who.generation))
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// How this actor reaches the learner over the network.
fn remote_link(args: &Args, endpoint: std::net::SocketAddr, dir: &std::path::Path) -> links::RemoteActor {
    links::RemoteActor {
        run_id: args.run_id.clone(),
        endpoint,
        tls: links::TlsFiles::in_dir(dir, args.tls_name.as_deref().unwrap_or_default()),
        actor_id: args.actor_id.unwrap_or(0),
        generation: args.generation,
    }
}
