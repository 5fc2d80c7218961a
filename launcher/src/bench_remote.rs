//! `anf bench system --remote`: actors over zenoh (loopback, QUIC with mutual TLS 1.3) against actors over
//! shared memory, interleaved round by round on this machine, and the params path of remote
//! actors (publish to installed, a late joiner's first params). Printed, never asserted.

use crate::bench_runs::{RunOutput, median, system_run, training_rates};
use anyhow::Context;
use noise::{NoiseFraction, NoiseSpec};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};
use transport::{ParamsSink, ParamsSource, ProgressSource, RunDims};
use transport_zenoh::{
    HostMember, Members, RemoteActor, RemoteLearner, TlsFiles, ZenohActor, ZenohLearner, certificate_name,
};

fn words(s: &str) -> Vec<String> {
    s.split_whitespace().map(str::to_owned).collect()
}

fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// `anf train` arguments that put `actors` actors on a remote host reached on loopback (the
/// agent is started by the plain `{command}` template, as a site's launcher would).
fn remote_actors(actors: u32) -> anyhow::Result<String> {
    Ok(format!("--actors 0 --remote bench:{actors} --listen 127.0.0.1:{} --launch {{command}}", free_port()?))
}

fn run(command: &str) -> anyhow::Result<RunOutput> {
    system_run(&words(command))
}

/// A part of the benchmark, to run alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Part {
    /// Actor-only env steps/s, 1 and 2 actors.
    Actors,
    /// Updates/s of training with 2 actors.
    Training,
    /// 1 MB params publish to installed, and a late joiner.
    Params,
}

pub fn bench_remote(steps: u64, updates: u64, only: Option<Part>) -> anyhow::Result<()> {
    println!(
        "remote actors (zenoh on QUIC, mutual TLS 1.3, loopback) against shm actors, interleaved rounds on this machine"
    );
    let runs = |part: Part| only.is_none_or(|o| o == part);
    if runs(Part::Actors) {
        actor_only(steps)?;
    }
    if runs(Part::Training) {
        training(updates)?;
    }
    if runs(Part::Params) {
        params_path()?;
    }
    Ok(())
}

fn actor_only(steps: u64) -> anyhow::Result<()> {
    println!(
        "actor-only: HalfCheetah-v3 n_f 0.9, {steps} uniform random steps, the learner taking in without training \
         (env steps/s from the learner's first to last transition)"
    );
    println!("{:>7} {:>6} {:>14} {:>14} {:>8}", "actors", "round", "shm", "remote", "ratio");
    for actors in [1u32, 2] {
        let base = format!(
            "train --task HalfCheetah-v3 --noise-fraction 0.9 --random-steps {steps} --steps 0 --max-lead 4096"
        );
        let mut ratios = Vec::new();
        for round in 1..=3 {
            let shm = run(&format!("{base} --actors {actors}"))?.env_steps;
            let remote = run(&format!("{base} {}", remote_actors(actors)?))?.env_steps;
            ratios.push(remote / shm);
            println!("{actors:>7} {round:>6} {shm:>14.0} {remote:>14.0} {:>7.1}%", remote / shm * 100.0);
        }
        println!("{actors:>7} {:>6} {:>14} {:>14} {:>7.1}%", "median", "", "", median(&ratios) * 100.0);
    }
    println!();
    Ok(())
}

fn training(updates: u64) -> anyhow::Result<()> {
    let train_steps = updates;
    println!(
        "training: HalfCheetah-v3 n_f 0.9 ANF-SAC, R 1, 1000 random + {train_steps} training steps, 2 actors \
         (updates/s from the end of the first metrics block to the last, on the learner's clock)"
    );
    let base = format!(
        "train --task HalfCheetah-v3 --noise-fraction 0.9 --algorithm ANF-SAC --random-steps 1000 --steps {train_steps} \
         --eval-every {} --eval-episodes 1",
        train_steps.div_ceil(2)
    );
    println!("{:>6} {:>14} {:>14} {:>8}", "round", "shm upd/s", "remote upd/s", "ratio");
    let mut ratios = Vec::new();
    for round in 1..=3 {
        let shm = training_rates(&run(&format!("{base} --actors 2"))?.metrics)?.updates;
        let remote = training_rates(&run(&format!("{base} {}", remote_actors(2)?))?.metrics)?.updates;
        ratios.push(remote / shm);
        println!("{round:>6} {shm:>14.1} {remote:>14.1} {:>7.1}%", remote / shm * 100.0);
    }
    println!("{:>6} {:>14} {:>14} {:>7.1}%", "median", "", "", median(&ratios) * 100.0);
    println!();
    Ok(())
}

/// A dense SAC policy on Humanoid at n_f 0.5: about 1 MB of params.
fn megabyte_policy() -> anyhow::Result<(Arc<protocol::ParamsSnapshot>, RunDims, runconfig::TrainConfig)> {
    let (d_og, actions) = (376usize, 17usize);
    let noise = NoiseSpec { noise_fraction: NoiseFraction::new(0.5)?, ..NoiseSpec::default() };
    let d_ene = noise::NoiseSource::new(&noise, d_og, 0)?.noisy_dim();
    let (low, high) = (vec![-0.4; actions], vec![0.4; actions]);
    let variant: agents::Variant = "SAC".parse().map_err(|e| anyhow::anyhow!("{e}"))?;
    let agent = agents::Agent::<f32>::new(agents::AgentConfig::paper(variant), d_ene, &low, &high, 0)?;
    let snapshot = params::snapshot_of(agent.actor(), agent.head(), 0, &low, &high);
    let dims = RunDims { original: d_og, noisy: d_ene, action: actions };
    let mut config = runconfig::TrainConfig::paper(
        tasks::TaskConfig::new(tasks::TaskName::Humanoid),
        noise,
        agents::AgentConfig::paper(variant),
        0,
    );
    config.system.actors = 1;
    Ok((Arc::new(snapshot), dims, config))
}

/// Publish to installed (the actor holds the decoded policy), and a late joiner's first params.
fn params_path() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let run_id = protocol::RunId::new(&format!("bench{}", std::process::id()))?;
    let listen: std::net::SocketAddr = format!("127.0.0.1:{}", free_port()?).parse()?;
    transport_zenoh::make_run_certificates(
        dir.path(),
        run_id.as_str(),
        &["127.0.0.1".to_owned()],
        &["bench".to_owned()],
    )?;
    let (mut snapshot, dims, config) = megabyte_policy()?;
    let bytes = snapshot.encode_message()?.len();
    let settings = RemoteLearner {
        run_id: run_id.clone(),
        listen,
        tls: TlsFiles::in_dir(dir.path(), &certificate_name("learner", None)),
        members: Members {
            launcher: None,
            hosts: vec![HostMember {
                host: "bench".into(),
                certificate: certificate_name("agent", Some("bench")),
                actors: vec![0],
            }],
        },
        every_version: true,
        params_interval: Duration::ZERO,
    };
    let mut learner = ZenohLearner::open(&settings, &config, dims).context("the benchmark's learner end")?;
    let who = RemoteActor {
        run_id,
        endpoint: listen,
        tls: TlsFiles::in_dir(dir.path(), &certificate_name("agent", Some("bench"))),
        actor_id: 0,
        generation: 0,
    };
    let rounds = 200u64;
    let (ack, acks) = mpsc::channel::<u64>();
    let (low, high) = (vec![-0.4; dims.action], vec![0.4; dims.action]);
    let mut latencies = Vec::new();
    std::thread::scope(|scope| -> anyhow::Result<()> {
        let (who, config, low, high) = (&who, &config, &low, &high);
        let actor = scope.spawn(move || -> anyhow::Result<()> {
            let mut actor = ZenohActor::open(who, config, dims)?;
            ack.send(0)?;
            let mut newest = 0;
            while newest < rounds {
                actor.wait(Duration::from_millis(10))?;
                if let Some(s) = actor.latest_params()?
                    && s.policy_version > newest
                {
                    std::hint::black_box(params::policy_of(&s, 0.1, low, high)?);
                    newest = s.policy_version;
                    ack.send(newest)?;
                }
            }
            Ok(())
        });
        acks.recv_timeout(Duration::from_secs(30)).context("the benchmark's actor did not join")?;
        for version in 1..=rounds {
            Arc::make_mut(&mut snapshot).policy_version = version;
            let sent = Instant::now();
            learner.publish_params(&snapshot)?;
            let got = acks.recv_timeout(Duration::from_secs(10)).context("the actor did not get the params")?;
            anyhow::ensure!(got == version, "the actor got version {got}, expected {version}");
            latencies.push(sent.elapsed().as_secs_f64() * 1e3);
        }
        actor.join().map_err(|_| anyhow::anyhow!("the actor thread panicked"))?
    })?;
    latencies.sort_by(f64::total_cmp);
    println!(
        "params of {:.2} MB (SAC, Humanoid n_f 0.5) to one remote actor, publish -> decoded policy held: median {:.2} ms, \
         max {:.2} ms over {rounds} publishes",
        bytes as f64 / 1e6,
        latencies[latencies.len() / 2],
        latencies.last().expect("rounds > 0")
    );
    let mut joins = Vec::new();
    for generation in 1..=5 {
        let start = Instant::now();
        let mut actor = ZenohActor::open(&RemoteActor { generation, ..who.clone() }, &config, dims)?;
        let s = actor.wait_for_params(Duration::from_secs(10))?;
        anyhow::ensure!(s.policy_version == rounds, "a late joiner got version {}, not the newest", s.policy_version);
        joins.push(start.elapsed().as_secs_f64() * 1e3);
    }
    println!(
        "a late joiner (session opened, hello checked, newest params pulled): {} ms; median {:.1} ms",
        joins.iter().map(|j| format!("{j:.1}")).collect::<Vec<_>>().join(", "),
        median(&joins)
    );
    Ok(())
}
