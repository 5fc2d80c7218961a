//! Actors on another host: `anf train --remote` with the learner and launcher on host A and
//! the agent with its actors on host B (network namespaces with their own `/dev/shm` and
//! `/tmp`, or loopback where namespaces are unavailable; see `tests::netns`). Real zenoh
//! sessions with mutual TLS, real processes, real faults: links cut, processes killed and
//! stopped. Every wait has a watchdog; no test asserts a duration beyond the bounds the
//! product promises (Ctrl-C ends every remote process within 15 s).
//!
//! Every fault runs in the suite, each as short as still proves its point (a minute or less
//! here).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tests::netns::TwoHosts;
use tests::process::{
    WATCHDOG, assert_success, eval_rows, events, finish, learner_counts, pids_with, read, read_or_empty, signal,
    summary, wait_for_metrics_rows,
};

fn bin(name: &str) -> PathBuf {
    tests::anf_bin().with_file_name(name)
}

/// A short Hopper run of `random` random and `train` training steps with `local` actors on
/// host A and `remote` on host B.
fn remote_args(hosts: &TwoHosts, run: &Path, local: u32, remote: u32, random: u64, train: u64) -> Vec<String> {
    let args = format!(
        "train --actors {local} --remote hostb:{remote} --host-timeout 5 --task Hopper-v3 --noise-fraction 0.9 \
         --algorithm ANF-SAC --random-steps {random} --steps {train} --eval-every {} --eval-episodes 2 --seed 3 \
         --replay-capacity 20000",
        train / 2
    );
    let mut args: Vec<String> = args.split_whitespace().map(str::to_owned).collect();
    args.extend(["--listen".to_owned(), hosts.listen(), "--launch".to_owned(), hosts.launch()]);
    args.extend(["--run-dir".to_owned(), run.to_string_lossy().into_owned()]);
    args
}

/// Sets option `name` of `args` to `value`.
fn set_option(args: &mut [String], name: &str, value: &str) {
    let i = args.iter().position(|a| a == name).unwrap_or_else(|| panic!("no {name} in {args:?}"));
    args[i + 1] = value.to_owned();
}

/// `anf` with `args` on host A.
fn spawn_on_a(hosts: &TwoHosts, args: &[String]) -> Child {
    hosts.on_a(&tests::anf_bin()).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
}

fn run_state(run: &Path) -> runconfig::RunState {
    runconfig::RunState::load(run).unwrap().unwrap_or_else(|| panic!("no run_state.json in {}", run.display()))
}

/// What the learner counted for one (actor, generation) and what that actor said it sent.
#[derive(Debug, Default, Clone, Copy)]
struct Stream {
    accepted: u64,
    rejected: u64,
    /// Copies the learner had taken already.
    duplicates: u64,
    /// Transitions past a gap, dropped.
    out_of_order: u64,
    /// `next - start`: the contiguous env steps the learner holds of it.
    contiguous: u64,
    /// The actor's own counts (`None` for an actor killed before it could say).
    sent: Option<u64>,
    acked: Option<u64>,
    unacked_at_exit: Option<u64>,
    resent_batches: Option<u64>,
}

/// Every remote (actor, generation) of the run's newest launch, from the learner's log and
/// host B's agent log.
fn streams(run: &Path) -> BTreeMap<(u64, u64), Stream> {
    let key = |v: &serde_json::Value| (v["actor"].as_u64().unwrap(), v["generation"].as_u64().unwrap());
    let count = |v: &serde_json::Value, field: &str| v[field].as_u64().unwrap_or_else(|| panic!("{field} in {v}"));
    let mut streams = BTreeMap::new();
    for v in events(&run.join("logs/learner.log"), "remote_delivery") {
        // Duplicates and out-of-order copies are the learner's to count, not to check here.
        eprintln!("learner: {v}");
        streams.insert(
            key(&v),
            Stream {
                accepted: count(&v, "accepted"),
                rejected: count(&v, "rejected"),
                duplicates: count(&v, "duplicates"),
                out_of_order: count(&v, "out_of_order"),
                contiguous: count(&v, "next") - count(&v, "start"),
                ..Stream::default()
            },
        );
    }
    for v in events(&run.join("logs/agent-hostb.log"), "delivery_summary") {
        let stream = streams.entry(key(&v)).or_default();
        stream.sent = Some(count(&v, "sent"));
        stream.acked = Some(count(&v, "acked"));
        stream.unacked_at_exit = Some(count(&v, "unacked_at_exit"));
        stream.resent_batches = Some(count(&v, "resent_batches"));
    }
    eprintln!("streams of {}: {streams:#?}", run.display());
    streams
}

/// The exact accounting of every remote stream, from counts each side keeps on its own: no
/// gap and no rejection, the learner holds at most what the actor sent and at least what it
/// acknowledged, what it never took is at most what the actor still held unacknowledged at
/// its exit (the surplus at the run's end), and every duplicate it counted is a copy the
/// actor sent again. Returns the transitions accepted over all remote streams.
fn assert_exact_delivery(streams: &BTreeMap<(u64, u64), Stream>) -> u64 {
    let mut total = 0;
    for (&(actor, generation), s) in streams {
        let what = format!("actor {actor} generation {generation}: {s:?}");
        assert_eq!(s.rejected, 0, "{what}");
        assert_eq!(s.contiguous, s.accepted, "a gap: {what}");
        if let (Some(sent), Some(acked), Some(unacked)) = (s.sent, s.acked, s.unacked_at_exit) {
            assert!(s.accepted <= sent, "accepted more than was sent: {what}");
            assert!(acked <= s.accepted, "acknowledged what it did not accept: {what}");
            assert!(sent - s.accepted <= unacked, "lost transitions the actor believed delivered: {what}");
        }
        if let Some(resent) = s.resent_batches {
            let copies = resent * transport_zenoh::BATCH as u64;
            assert!(s.duplicates <= copies, "more duplicates than copies sent again: {what}");
        }
        total += s.accepted;
    }
    total
}

/// `metrics.csv`'s rows as (env step, the remote delivery counts they carry).
fn metrics_delivery(run: &Path) -> Vec<(u64, runconfig::Delivery)> {
    let text = read(&run.join("metrics.csv"));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let rows: Vec<(u64, runconfig::Delivery)> = lines
        .map(|line| {
            let fields: Vec<&str> = line.split(',').collect();
            let get = |name: &str| -> u64 {
                let i = header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no {name} in {header:?}"));
                fields[i].parse().unwrap_or_else(|_| panic!("{name} of row {line:?}"))
            };
            let delivery = runconfig::Delivery {
                accepted: get("remote_accepted"),
                duplicates: get("remote_duplicates"),
                out_of_order: get("remote_out_of_order"),
                rejected: get("remote_rejected"),
                queue_full: get("remote_queue_full"),
            };
            (get("env_step"), delivery)
        })
        .collect();
    eprintln!("metrics.csv delivery of {}: {rows:?}", run.display());
    rows
}

/// `metrics.csv` carries the counts as the run goes: cumulative (no column ever falls, across
/// resumes too) and, with remote actors only, `remote_accepted` is every env step. Returns the
/// last row's.
fn assert_metrics_delivery(run: &Path, all_remote: bool) -> runconfig::Delivery {
    let rows = metrics_delivery(run);
    assert!(!rows.is_empty(), "no metrics rows");
    for pair in rows.windows(2) {
        let ((_, a), (_, b)) = (pair[0], pair[1]);
        let fields = |d: runconfig::Delivery| [d.accepted, d.duplicates, d.out_of_order, d.rejected, d.queue_full];
        assert!(fields(a).iter().zip(fields(b)).all(|(a, b)| *a <= b), "a count fell: {a:?} then {b:?}");
    }
    for (env_step, d) in &rows {
        assert_eq!(d.rejected, 0, "at env step {env_step}");
        if all_remote {
            assert_eq!(d.accepted, *env_step, "remote transitions taken in by env step {env_step}");
        }
    }
    rows.last().expect("checked").1
}

/// The last metrics row of a run of one launch, written at its last transition, holds what the
/// learner's end counted in all: the per-stream counts it logged at its exit, summed.
fn assert_last_row_counts_every_stream(run: &Path, streams: &BTreeMap<(u64, u64), Stream>) {
    let last = assert_metrics_delivery(run, true);
    let sum = |f: fn(&Stream) -> u64| streams.values().map(f).sum::<u64>();
    let queue = summary(&run.join("logs/learner.log"), "remote_queue");
    assert_eq!(
        (last.accepted, last.duplicates, last.out_of_order, last.queue_full),
        (sum(|s| s.accepted), sum(|s| s.duplicates), sum(|s| s.out_of_order), queue["queue_full"].as_u64().unwrap())
    );
}

/// Neither host holds a process of the run any more, and host B left no files.
fn assert_nothing_left(hosts: &TwoHosts, run_id: &str, within: Duration) {
    let [a, b] = hosts.wait_empty(within);
    let describe =
        |pids: &[u32]| pids.iter().map(|&p| format!("{p} {:?}", tests::process::cmdline(p))).collect::<Vec<_>>();
    assert!(a.is_empty() && b.is_empty(), "left running: host A {:?}, host B {:?}", describe(&a), describe(&b));
    if !hosts.isolated() {
        let deadline = Instant::now() + within;
        while !pids_with("anf-actor", run_id, &[]).is_empty() {
            assert!(Instant::now() < deadline, "remote actors of {run_id} still run");
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    assert_eq!(hosts.host_b_leftovers(), Vec::<String>::new(), "host B's /dev/shm and /tmp");
}

fn newest_run_id(run: &Path) -> String {
    run_state(run).launches.last().expect("a launch").run_id.clone()
}

/// Waits until `pred` holds (under the watchdog).
fn wait_until(what: &str, mut pred: impl FnMut() -> bool) {
    let deadline = Instant::now() + WATCHDOG;
    while !pred() {
        assert!(Instant::now() < deadline, "{what} never happened");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Pids of host B's actor `id` (found by its arguments: host B's processes are visible here).
fn remote_actor_pids(run_id: &str, id: u32) -> Vec<u32> {
    pids_with("anf-actor", run_id, &["--actor-id", &id.to_string()])
        .into_iter()
        .filter(|&pid| tests::process::cmdline(pid).iter().any(|a| a == "--connect"))
        .collect()
}

#[test]
fn remote_actors_deliver_every_transition_exactly_once_across_a_cut_link() {
    let dir = tempfile::tempdir().unwrap();
    let hosts = TwoHosts::new(dir.path());
    let run = dir.path().join("run");
    let mut args = remote_args(&hosts, &run, 0, 2, 1000, 3000);
    // Six seconds of trouble must not make the host count as lost (that is another test's).
    set_option(&mut args, "--host-timeout", "30");
    let mut child = spawn_on_a(&hosts, &args);
    wait_for_metrics_rows(&mut child, &run, 1);
    // The link goes for 3 s while the actors send, then crawls at 100 kbit/s for 3 s: a batch
    // of about 30 KB then takes seconds, so its acknowledgement comes after the resend timer
    // and some batches are certainly sent twice (the cut alone may catch nothing in flight).
    let cut = hosts.set_link_down(true);
    std::thread::sleep(Duration::from_secs(3));
    hosts.set_link_down(false);
    hosts.limit_rate(100);
    std::thread::sleep(Duration::from_secs(3));
    hosts.clear_rate();
    let output = finish(child, "anf train --remote");
    assert_success(&output, "anf train --remote with a cut link");
    assert_eq!(learner_counts(&run), (4000, 0, 3000));
    let streams = streams(&run);
    assert_eq!(streams.keys().copied().collect::<Vec<_>>(), [(0, 0), (1, 0)], "one generation per actor");
    assert_eq!(assert_exact_delivery(&streams), 4000, "the remote streams carried the whole run");
    assert_last_row_counts_every_stream(&run, &streams);
    if cut {
        let resent: u64 = streams.values().map(|s| s.resent_batches.unwrap()).sum();
        assert!(resent > 0, "a crawling link delays the acknowledgements, so batches are sent again: {streams:?}");
    }
    let state = run_state(&run);
    assert_eq!(state.actor_restarts, 0, "a cut link restarts nothing: {state:?}");
    assert_eq!(eval_rows(&run), [0, 1500, 3000]);
    assert_nothing_left(&hosts, &newest_run_id(&run), Duration::from_secs(15));
}

#[test]
fn remote_lockstep_equals_the_single_process_trainer_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let hosts = TwoHosts::new(dir.path());
    let (local, distributed) = (dir.path().join("local"), dir.path().join("distributed"));
    let local_args: Vec<String> = format!(
        "train-local --task Hopper-v3 --noise-fraction 0.9 --algorithm ANF-SAC --random-steps 500 --steps 1500 \
         --eval-every 750 --eval-episodes 2 --seed 3 --replay-capacity 20000 --permute-every 700 --run-dir {}",
        local.display()
    )
    .split_whitespace()
    .map(str::to_owned)
    .collect();
    let local_run = Command::new(tests::anf_bin()).args(&local_args).output().unwrap();
    assert_success(&local_run, "anf train-local");
    let mut args = remote_args(&hosts, &distributed, 0, 1, 500, 1500);
    args.extend(["--lockstep", "--permute-every", "700"].map(str::to_owned));
    assert_success(&finish(spawn_on_a(&hosts, &args), "anf train --remote --lockstep"), "remote lockstep");
    assert_eq!(read(&local.join("eval.csv")), read(&distributed.join("eval.csv")), "evaluation returns differ");
    assert!(
        std::fs::read(local.join("final_policy.bin")).unwrap()
            == std::fs::read(distributed.join("final_policy.bin")).unwrap(),
        "final params differ"
    );
    assert_eq!(assert_exact_delivery(&streams(&distributed)), 2000);
    assert_nothing_left(&hosts, &newest_run_id(&distributed), Duration::from_secs(15));
}

/// Starts `anf-actor` on host A as a remote actor of the run at `hosts.listen()`, with the
/// given run id, config folder and certificates, and returns its stderr.
fn foreign_actor(hosts: &TwoHosts, run_dir: &Path, run_id: &str, tls_dir: &Path) -> String {
    let output = hosts
        .on_a(&bin("anf-actor"))
        .args(["--run-dir".as_ref(), run_dir.as_os_str(), "--run-id".as_ref(), run_id.as_ref()])
        .args(["--connect", &hosts.listen(), "--tls-dir"])
        .arg(tls_dir)
        .args(["--tls-name", "anf-agent-hostb", "--actor-id", "1", "--generation", "7"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(!output.status.success(), "a foreign actor was let in:\n{}", String::from_utf8_lossy(&output.stderr));
    String::from_utf8_lossy(&output.stderr).into_owned()
}

#[test]
fn peers_of_another_run_environment_or_certificate_authority_are_refused_naming_both_sides() {
    let dir = tempfile::tempdir().unwrap();
    let hosts = TwoHosts::new(dir.path());
    let run = dir.path().join("run");
    // One local actor keeps the run going while the foreign ones knock; the remote host
    // holds actor 1.
    let mut child = spawn_on_a(&hosts, &remote_args(&hosts, &run, 1, 1, 1000, 6000));
    wait_for_metrics_rows(&mut child, &run, 1);
    let run_id = newest_run_id(&run);
    let tls = run.join("tls");

    let other_run = foreign_actor(&hosts, &run, "r-some-other-run", &tls);
    assert!(other_run.contains(&format!("runs {run_id}")) && other_run.contains("r-some-other-run"), "{other_run}");

    let walker = dir.path().join("walker");
    std::fs::create_dir_all(&walker).unwrap();
    let mut config: serde_json::Value = serde_json::from_str(&read(&run.join("config.json"))).unwrap();
    config["task"]["name"] = "Walker2d-v3".into();
    std::fs::write(walker.join("config.json"), config.to_string()).unwrap();
    let other_env = foreign_actor(&hosts, &walker, &run_id, &tls);
    assert!(
        other_env.contains("environment differs") && other_env.contains("Walker2d") && other_env.contains("Hopper"),
        "{other_env}"
    );

    let strangers = dir.path().join("strangers");
    transport_zenoh::make_run_certificates(
        &strangers,
        &run_id,
        &[hosts.listen().split(':').next().unwrap().to_owned()],
        &["hostb".to_owned()],
    )
    .unwrap();
    let other_ca = foreign_actor(&hosts, &run, &run_id, &strangers);
    assert!(other_ca.contains("cannot reach the learner") && other_ca.contains("certificate"), "{other_ca}");

    assert_success(&finish(child, "anf train --remote"), "the run the strangers knocked on");
    assert_eq!(learner_counts(&run).1, 0, "nothing of theirs reached the learner");
    assert_nothing_left(&hosts, &run_id, Duration::from_secs(15));
}

/// Removes option `name` and its value from `args`.
fn remove_option(args: &mut Vec<String>, name: &str) {
    let i = args.iter().position(|a| a == name).unwrap_or_else(|| panic!("no {name} in {args:?}"));
    args.drain(i..i + 2);
}

/// The stall of issue 33: the link down for 12 s and a remote actor killed during the outage.
/// Its agent's report of the exit is sent again until the launcher has it, so the actor is
/// restarted once, on its host, and the run finishes (before, the launcher never heard of the
/// exit, called the actor hung every minute and the run stood still).
#[test]
fn a_remote_actor_killed_during_a_link_outage_is_restarted_once_and_the_run_finishes() {
    let dir = tempfile::tempdir().unwrap();
    let hosts = TwoHosts::new(dir.path());
    let run = dir.path().join("run");
    let mut args = remote_args(&hosts, &run, 0, 2, 1000, 4000);
    set_option(&mut args, "--host-timeout", "120");
    args.extend(["--hang-timeout".to_owned(), "60".to_owned()]);
    let mut child = spawn_on_a(&hosts, &args);
    wait_for_metrics_rows(&mut child, &run, 2);
    let run_id = newest_run_id(&run);
    let victim = *remote_actor_pids(&run_id, 1).first().expect("the remote actor runs");
    let cut = hosts.set_link_down(true);
    std::thread::sleep(Duration::from_secs(2));
    signal(victim, "9");
    std::thread::sleep(Duration::from_secs(10));
    hosts.set_link_down(false);
    assert_success(&finish(child, "anf train --remote"), "anf train after an outage and a killed remote actor");
    let launcher = read(&run.join("logs/launcher.log"));
    assert!(
        launcher.contains("actor 1 (generation 0) on hostb stopped with signal 9; restarting it there as generation 1"),
        "{launcher}"
    );
    assert!(launcher.contains("actor 1 is assigned to hostb as generation 1"), "{launcher}");
    if cut {
        assert!(launcher.contains("no word from hostb for 5 s"), "{launcher}");
        assert!(launcher.contains("hostb is back after"), "{launcher}");
    }
    let state = run_state(&run);
    assert_eq!((state.actor_generations.clone(), state.actor_restarts), (vec![0, 1], 1), "{state:?}");
    let streams = streams(&run);
    assert_eq!(streams.keys().copied().collect::<Vec<_>>(), [(0, 0), (1, 0), (1, 1)]);
    assert!(streams[&(1, 0)].sent.is_none(), "the killed generation said nothing");
    assert!(streams[&(1, 1)].accepted > 0, "the restarted generation delivered");
    assert_exact_delivery(&streams);
    assert_eq!(learner_counts(&run).0, 5000);
    assert_eq!(eval_rows(&run), [0, 2000, 4000]);
    assert_nothing_left(&hosts, &run_id, Duration::from_secs(15));
}

/// The agent killed with SIGKILL (as when ssh ends with a network blip): its actors end with
/// it, its launch command ends, and the launcher launches the agent again, which runs the
/// host's actors as their next generations (before, the host was only declared lost and sat
/// idle for the rest of the run).
#[test]
fn a_killed_agent_is_launched_again_and_its_host_runs_its_actors_again() {
    let dir = tempfile::tempdir().unwrap();
    let hosts = TwoHosts::new(dir.path());
    let run = dir.path().join("run");
    let mut args = remote_args(&hosts, &run, 0, 2, 1000, 4000);
    set_option(&mut args, "--host-timeout", "30");
    let mut child = spawn_on_a(&hosts, &args);
    wait_for_metrics_rows(&mut child, &run, 2);
    let run_id = newest_run_id(&run);
    let agents: Vec<u32> =
        pids_with("anf", "agent", &["--host", "hostb"]).into_iter().filter(|&pid| hosts.on_host_b(pid)).collect();
    assert_eq!(agents.len(), 1, "one agent: {agents:?}");
    signal(agents[0], "9");
    assert_success(&finish(child, "anf train --remote"), "anf train after its agent was killed");
    let launcher = read(&run.join("logs/launcher.log"));
    assert!(launcher.contains("the launch command of hostb's agent ended with"), "{launcher}");
    assert!(launcher.contains("the agent of hostb joined (launch 2)"), "{launcher}");
    let state = run_state(&run);
    assert_eq!((state.actor_generations.clone(), state.actor_restarts), (vec![1, 1], 2), "{state:?}");
    let streams = streams(&run);
    assert!(streams[&(0, 1)].accepted > 0 && streams[&(1, 1)].accepted > 0, "host B runs its actors again");
    assert_exact_delivery(&streams);
    assert_eq!(learner_counts(&run).0, 5000);
    assert_eq!(eval_rows(&run), [0, 2000, 4000]);
    // The second agent removed the first one's folder (its owner was dead).
    assert_nothing_left(&hosts, &run_id, Duration::from_secs(15));
}

/// Interrupts a run with remote actors by `sig`; with `stop_an_actor`, one remote actor is
/// stopped (SIGSTOP: as if hung) first. Every process ends within 15 s and the run is
/// recorded as interrupted.
/// Who gets the termination signal.
#[derive(Clone, Copy, PartialEq)]
enum Signalled {
    /// The launcher alone (Ctrl-C in a terminal reaches its group; `timeout` signals its child).
    Launcher,
    /// Every process of the run at once, as Slurm's time limit and `scancel` do.
    Everyone,
}

fn interrupted(sig: &str, stop_an_actor: bool, who: Signalled) {
    let dir = tempfile::tempdir().unwrap();
    let hosts = TwoHosts::new(dir.path());
    let run = dir.path().join("run");
    let mut child = spawn_on_a(&hosts, &remote_args(&hosts, &run, 1, 2, 1000, 100_000));
    wait_for_metrics_rows(&mut child, &run, 2);
    let run_id = newest_run_id(&run);
    assert_eq!(remote_actor_pids(&run_id, 1).len() + remote_actor_pids(&run_id, 2).len(), 2);
    if stop_an_actor {
        signal(remote_actor_pids(&run_id, 1)[0], "STOP");
        std::thread::sleep(Duration::from_secs(2));
    }
    match who {
        Signalled::Launcher => signal(child.id(), sig),
        Signalled::Everyone => {
            let tree = process_tree(child.id());
            eprintln!("SIG{sig} to {} processes: {tree:?}", tree.len());
            assert!(tree.len() >= 6, "launcher, learner, actor, evaluation actor, agent, remote actors: {tree:?}");
            for pid in tree {
                // A process may have ended meanwhile.
                let _ = Command::new("kill").args([format!("-{sig}"), pid.to_string()]).status();
            }
        }
    }
    let output = finish(child, "anf train after a termination request");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "{stderr}");
    if who == Signalled::Launcher {
        assert!(read_or_empty(&run.join("logs/launcher.log")).contains("remote hosts stopped"), "{stderr}");
    }
    assert_nothing_left(&hosts, &run_id, Duration::from_secs(15));
    assert_eq!(run_state(&run).phase, runconfig::RunPhase::Interrupted, "{stderr}");
}

#[test]
fn ctrl_c_ends_every_remote_process_within_15_seconds() {
    interrupted("INT", false, Signalled::Launcher);
}

/// What `timeout`, Slurm's time limit and `scancel` send, with an actor that cannot answer.
#[test]
fn sigterm_ends_a_run_with_a_stopped_remote_actor_as_ctrl_c_does() {
    interrupted("TERM", true, Signalled::Launcher);
}

/// `pid` and every process below it (by parent pid, as Slurm's cgroup would hold them).
fn process_tree(pid: u32) -> Vec<u32> {
    let parent = |p: u32| -> Option<u32> {
        let stat = std::fs::read_to_string(format!("/proc/{p}/stat")).ok()?;
        // The name, in parentheses, may hold spaces: the fields after it are split.
        stat.rsplit_once(')')?.1.split_whitespace().nth(1)?.parse().ok()
    };
    let all: Vec<u32> =
        std::fs::read_dir("/proc").unwrap().filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok()).collect();
    let mut tree = vec![pid];
    let mut grew = true;
    while grew {
        grew = false;
        for &p in &all {
            if !tree.contains(&p) && parent(p).is_some_and(|pp| tree.contains(&pp)) {
                tree.push(p);
                grew = true;
            }
        }
    }
    tree
}

/// What Slurm's time limit and `scancel` do: SIGTERM to every process of the step at once
/// (launcher, learner, actors, evaluation actor, the agent and its actors), with a remote actor
/// stopped. The run ends as on Ctrl-C.
#[test]
fn sigterm_to_every_process_of_the_run_at_once_ends_it_as_ctrl_c_does() {
    interrupted("TERM", true, Signalled::Everyone);
}

/// `--launch '/bin/false {command}'`: the launcher says at once how the launch ended.
#[test]
fn a_launch_that_fails_at_once_is_reported_and_without_host_timeout_stops_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let hosts = TwoHosts::new(dir.path());
    let run = dir.path().join("run");
    let mut args = remote_args(&hosts, &run, 1, 1, 1000, 3000);
    remove_option(&mut args, "--host-timeout");
    set_option(&mut args, "--launch", "/bin/false {command}");
    let output = finish(spawn_on_a(&hosts, &args), "anf train with a failing launch");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "{stderr}");
    for text in [&stderr.into_owned(), &read(&run.join("logs/launcher.log"))] {
        assert!(text.contains("the agent of hostb did not join: its launch command ended with exit code 1"), "{text}");
        assert!(text.contains("/bin/false"), "the command is named: {text}");
    }
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("no remote host's agent could be started (hostb)"), "{stderr}");
    assert!(stderr.contains("give --host-timeout"), "{stderr}");
    assert_eq!(run_state(&run).phase, runconfig::RunPhase::Failed);
    assert_nothing_left(&hosts, &newest_run_id(&run), Duration::from_secs(15));
}

/// With `--host-timeout`, a host whose launches fail has its actors run here, and the terminal
/// says so; the launch is tried again with backoff.
#[test]
fn with_host_timeout_a_failing_launch_falls_back_to_this_host_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let hosts = TwoHosts::new(dir.path());
    let run = dir.path().join("run");
    let mut args = remote_args(&hosts, &run, 1, 1, 1000, 3000);
    set_option(&mut args, "--launch", "/bin/false {command}");
    let output = finish(spawn_on_a(&hosts, &args), "anf train with a failing launch and a host timeout");
    assert_success(&output, "a failing launch with --host-timeout");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("its launch command ended with exit code 1"), "{stderr}");
    assert!(
        stderr.contains("hostb is lost (no word for 5 s): its actors run on this host until it is back"),
        "{stderr}"
    );
    let launcher = read(&run.join("logs/launcher.log"));
    let launches = launcher.matches("the agent of hostb is started by").count();
    assert!(launches >= 2, "launched again: {launcher}");
    assert_eq!(learner_counts(&run).0, 4000);
    assert_eq!(eval_rows(&run), [0, 1500, 3000]);
    assert_nothing_left(&hosts, &newest_run_id(&run), Duration::from_secs(15));
}

/// The learner stopped (SIGSTOP) for `secs` s: resends, duplicates counted, no restart.
fn learner_stopped(secs: u64) {
    let dir = tempfile::tempdir().unwrap();
    let hosts = TwoHosts::new(dir.path());
    let run = dir.path().join("run");
    let mut args = remote_args(&hosts, &run, 0, 2, 1000, 4000);
    // Longer than the outage: the host is not lost.
    set_option(&mut args, "--host-timeout", &(secs + 30).to_string());
    args.extend(["--hang-timeout".to_owned(), (secs + 60).to_string()]);
    let mut child = spawn_on_a(&hosts, &args);
    wait_for_metrics_rows(&mut child, &run, 2);
    let learner = pids_with("anf-learner", &run.to_string_lossy(), &[]);
    signal(learner[0], "STOP");
    std::thread::sleep(Duration::from_secs(secs));
    signal(learner[0], "CONT");
    assert_success(&finish(child, "anf train --remote"), "anf train through an outage");
    assert_eq!(learner_counts(&run), (5000, 0, 4000));
    let streams = streams(&run);
    assert_eq!(streams.keys().copied().collect::<Vec<_>>(), [(0, 0), (1, 0)], "no restart");
    assert_eq!(assert_exact_delivery(&streams), 5000);
    assert_last_row_counts_every_stream(&run, &streams);
    // Whether a copy reaches the learner twice depends on where the first one was when it
    // stopped; that the actors sent again what it did not acknowledge does not.
    let resent: u64 = streams.values().map(|s| s.resent_batches.unwrap_or(0)).sum();
    assert!(resent > 0, "the actors send again what a stopped learner does not acknowledge: {streams:?}");
    assert_eq!(run_state(&run).actor_restarts, 0);
    assert_eq!(eval_rows(&run), [0, 2000, 4000]);
    assert_nothing_left(&hosts, &newest_run_id(&run), Duration::from_secs(15));
}

#[test]
fn a_learner_stopped_for_10_seconds_is_survived_with_every_count_exact() {
    learner_stopped(10);
}

#[test]
fn a_killed_learner_resumes_and_the_remote_actors_rejoin_the_new_run_id() {
    let dir = tempfile::tempdir().unwrap();
    let hosts = TwoHosts::new(dir.path());
    let run = dir.path().join("run");
    let mut args = remote_args(&hosts, &run, 0, 2, 1000, 3000);
    args.extend(["--checkpoint-every".to_owned(), "500".to_owned()]);
    let child = spawn_on_a(&hosts, &args);
    wait_until("a checkpoint", || {
        run.join("checkpoint.bin").exists() && read_or_empty(&run.join("metrics.csv")).lines().count() > 2
    });
    let first_id = newest_run_id(&run);
    // The whole launch dies at once, as when its host reboots.
    let launcher = child.id();
    for pid in pids_with("anf-learner", &run.to_string_lossy(), &[]) {
        signal(pid, "9");
    }
    signal(launcher, "9");
    let _ = finish(child, "the killed launcher");
    let [a, b] = hosts.wait_empty(Duration::from_secs(30));
    assert!(a.is_empty() && b.is_empty(), "a killed launch leaves nothing running: {a:?} {b:?}");
    let resume: Vec<String> =
        ["train", "--resume"].map(str::to_owned).into_iter().chain([run.to_string_lossy().into_owned()]).collect();
    assert_success(&finish(spawn_on_a(&hosts, &resume), "anf train --resume"), "anf train --resume");
    let second_id = newest_run_id(&run);
    assert_ne!(first_id, second_id);
    let agent_log = read(&run.join("logs/agent-hostb.log"));
    assert!(agent_log.contains(&format!("joined run {second_id}")), "{agent_log}");
    let state = run_state(&run);
    assert_eq!(state.launches.len(), 2);
    assert_eq!(state.phase, runconfig::RunPhase::Finished);
    assert_eq!(learner_counts(&run).0, 4000);
    assert_eq!(eval_rows(&run), [0, 1500, 3000]);
    // The counts of the killed launch up to its checkpoint are carried on by the resumed one.
    assert_eq!(assert_metrics_delivery(&run, true).accepted, 4000);
    assert_nothing_left(&hosts, &second_id, Duration::from_secs(15));
}

#[test]
fn a_host_that_joins_after_1000_updates_gets_params_and_delivers_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let hosts = TwoHosts::new(dir.path());
    let run = dir.path().join("run");
    // The launch template waits until the learner has made 1000 updates.
    let gate = dir.path().join("late.sh");
    let metrics = run.join("metrics.csv");
    std::fs::write(
        &gate,
        format!(
            "#!/bin/sh\nwhile [ \"$(awk -F, 'NR>1 {{u=$2}} END {{print u+0}}' {} 2>/dev/null)\" -lt 1000 ]; do sleep 0.2; done\nexec {} \"$@\"\n",
            metrics.display(),
            dir.path().join("hostb/launch.sh").display()
        ),
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&gate, std::fs::Permissions::from_mode(0o755)).unwrap();
    let mut args = remote_args(&hosts, &run, 1, 1, 1000, 4000);
    set_option(&mut args, "--launch", &format!("{} {{command}}", gate.display()));
    assert_success(&finish(spawn_on_a(&hosts, &args), "anf train with a late host"), "a late host");
    // Not joined within the host timeout (5 s), the host's actor runs here (generation 0),
    // and moves to the host as generation 1 when it joins.
    let launcher = read(&run.join("logs/launcher.log"));
    assert!(
        launcher.contains("hostb is lost (no word for 5 s): its actors run on this host until it is back"),
        "{launcher}"
    );
    assert!(launcher.contains("hostb is back: its actors move back to it"), "{launcher}");
    let streams = streams(&run);
    assert_eq!(streams.keys().copied().collect::<Vec<_>>(), [(1, 1)]);
    assert!(streams[&(1, 1)].accepted > 0, "the late host contributed");
    let remote = assert_exact_delivery(&streams);
    assert_eq!(assert_metrics_delivery(&run, false).accepted, remote, "metrics.csv counts what the streams took");
    let agent_log = read(&run.join("logs/agent-hostb.log"));
    let installed = events(&run.join("logs/agent-hostb.log"), "params_installed");
    let first = installed.first().unwrap_or_else(|| panic!("no params_installed in {agent_log}"));
    assert!(first["policy_version"].as_u64().unwrap() >= 1000, "the late joiner got the current params: {first}");
    assert_eq!(learner_counts(&run).0, 5000);
    assert_nothing_left(&hosts, &newest_run_id(&run), Duration::from_secs(15));
}

#[test]
fn a_100_mbit_link_carries_the_run_with_every_count_exact() {
    let dir = tempfile::tempdir().unwrap();
    let hosts = TwoHosts::new(dir.path());
    let run = dir.path().join("run");
    if !hosts.limit_rate(100_000) {
        eprintln!("on loopback: no rate limit");
    }
    assert_success(
        &finish(spawn_on_a(&hosts, &remote_args(&hosts, &run, 0, 2, 1000, 3000)), "anf train"),
        "100 Mbit/s",
    );
    assert_eq!(assert_exact_delivery(&streams(&run)), 4000);
    assert_eq!(learner_counts(&run), (4000, 0, 3000));
    assert_nothing_left(&hosts, &newest_run_id(&run), Duration::from_secs(15));
}

/// `--remote-params-hz 1` bounds what crosses the link: over 10 s of training, host A sends at
/// most 14 snapshots and a little more (acknowledgements, progress, heartbeats, QUIC's own).
/// Before, the actor pulled each version the learner announced, about 12 snapshots a second.
#[test]
fn remote_params_hz_bounds_the_params_bytes_on_the_link() {
    let dir = tempfile::tempdir().unwrap();
    let hosts = TwoHosts::new(dir.path());
    if !hosts.isolated() {
        eprintln!("on loopback: no link whose bytes could be counted");
        return;
    }
    let run = dir.path().join("run");
    let mut args = remote_args(&hosts, &run, 0, 1, 1000, 5000);
    args.extend(["--remote-params-hz", "1"].map(str::to_owned));
    let mut child = spawn_on_a(&hosts, &args);
    wait_for_metrics_rows(&mut child, &run, 2);
    let before = hosts.sent_by_a().unwrap();
    let start = Instant::now();
    std::thread::sleep(Duration::from_secs(10));
    let (sent, secs) = (hosts.sent_by_a().unwrap() - before, start.elapsed().as_secs_f64());
    let rows_then = read(&run.join("metrics.csv")).lines().count();
    assert_success(&finish(child, "anf train --remote-params-hz 1"), "anf train --remote-params-hz 1");
    assert!(read(&run.join("metrics.csv")).lines().count() > rows_then, "the window was within training");
    let snapshot = params::load_policy(&run.join("final_policy.bin")).unwrap().encode_message().unwrap().len() as f64;
    // A snapshot a second over the window, one at each edge, and on a loaded machine a couple
    // more snapshots' worth of resends and other traffic (CI saw 14.0 in 10.0 s with two other
    // trainings on the 2 cores); without the limit it is about 120.
    let bound = (secs.ceil() + 4.0) * snapshot + 300_000.0;
    eprintln!(
        "host A sent {sent} bytes in {secs:.1} s ({:.1} snapshots of {snapshot} bytes); bound {bound}",
        sent as f64 / snapshot
    );
    assert!((sent as f64) <= bound, "{sent} bytes in {secs:.1} s, more than {bound}");
    assert_exact_delivery(&streams(&run));
}

/// Roles in the ACL: with host B's certificate, a peer tries the launcher's Stop, params,
/// host C's transitions, acks and commands, and answering the hello, 50 times each while the
/// run trains. The router denies all of it: the run finishes with exact counts and no restart,
/// and a joining process of host B hears only the learner's hello. (Before, every certificate
/// of the run could publish anything under the run's keys.)
#[test]
fn a_hosts_certificate_cannot_stop_the_run_publish_params_or_use_another_hosts_keys() {
    let dir = tempfile::tempdir().unwrap();
    let hosts = TwoHosts::new(dir.path());
    let run = dir.path().join("run");
    // Actor 0 here, actor 1 on host B, actor 2 on host C (both hosts in namespace B).
    let mut args = remote_args(&hosts, &run, 1, 1, 1000, 4000);
    args.extend(["--remote".to_owned(), "hostc:1".to_owned()]);
    // Two agents start at once: on a loaded machine the second can take longer than the suite's
    // 5 s, and its actor would then start here and move (a generation 1, no restart). This test
    // is about the ACL: give them time.
    set_option(&mut args, "--host-timeout", "60");
    let mut child = spawn_on_a(&hosts, &args);
    wait_for_metrics_rows(&mut child, &run, 2);
    let run_id = newest_run_id(&run);
    let intruder = hosts
        .on_a(&bin("anf-fault"))
        .args(["--run-id", &run_id, "intruder", "--connect", &hosts.listen(), "--tls-dir"])
        .arg(run.join("tls"))
        .args(["--tls-name", "anf-agent-hostb", "--other-actor", "2", "--other-host", "hostc"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert_success(&intruder, "anf-fault intruder");
    let report: serde_json::Value = String::from_utf8_lossy(&intruder.stdout)
        .lines()
        .find_map(|l| serde_json::from_str(l).ok())
        .expect("the intruder's report");
    eprintln!("intruder: {report}");
    let replies: Vec<u64> = report["hello_replies"].as_array().unwrap().iter().map(|r| r.as_u64().unwrap()).collect();
    let hello = std::mem::size_of::<transport_zenoh::Hello>() as u64;
    assert_eq!(replies, [hello], "only the learner answers the hello");
    assert_success(&finish(child, "anf train with an intruder"), "the run the intruder tried");
    let state = run_state(&run);
    assert_eq!(state.actor_restarts, 0, "nothing of the intruder's stopped an actor: {state:?}");
    assert_eq!(learner_counts(&run), (5000, 0, 4000), "no transition of the intruder's reached the learner");
    let streams = streams(&run);
    assert_eq!(streams.keys().copied().collect::<Vec<_>>(), [(1, 0), (2, 0)]);
    assert_exact_delivery(&streams);
    assert_eq!(eval_rows(&run), [0, 2000, 4000]);
    assert_nothing_left(&hosts, &run_id, Duration::from_secs(15));
}

/// The learner's peak resident memory (VmHWM), in bytes.
fn peak_memory(pid: u32) -> u64 {
    let status = read(Path::new(&format!("/proc/{pid}/status")));
    let line = status.lines().find(|l| l.starts_with("VmHWM:")).expect("VmHWM");
    line.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() * 1024
}

/// Bounded peers: with host B's certificate, under its own actor's key, a peer sends 2000
/// batches of made-up generations, 2000 malformed ones and 8 messages of 16 MiB. The learner's
/// peak memory grows by less than 64 MiB, every bad batch is counted (as rejected, or dropped
/// from a full queue), and the run finishes with its exact total.
#[test]
fn a_flooding_peer_leaves_the_learners_memory_bounded_and_every_bad_batch_counted() {
    let dir = tempfile::tempdir().unwrap();
    let hosts = TwoHosts::new(dir.path());
    let run = dir.path().join("run");
    let mut child = spawn_on_a(&hosts, &remote_args(&hosts, &run, 1, 1, 1000, 4000));
    wait_for_metrics_rows(&mut child, &run, 2);
    let run_id = newest_run_id(&run);
    let learner = pids_with("anf-learner", &run.to_string_lossy(), &[])[0];
    let before = peak_memory(learner);
    let flood = hosts
        .on_a(&bin("anf-fault"))
        .args(["--run-id", &run_id, "flood", "--connect", &hosts.listen(), "--tls-dir"])
        .arg(run.join("tls"))
        .args(["--tls-name", "anf-agent-hostb", "--actor", "1", "--original-dim", "11", "--action-dim", "3"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert_success(&flood, "anf-fault flood");
    let grown = peak_memory(learner).saturating_sub(before);
    eprintln!("the learner's peak memory grew by {} KiB during the flood", grown / 1024);
    assert_success(&finish(child, "anf train with a flooding peer"), "the run the peer flooded");
    assert!(grown < 64 << 20, "the learner's peak memory grew by {grown} bytes");
    let (transitions, rejected, updates) = learner_counts(&run);
    assert_eq!((transitions, updates), (5000, 4000));
    let queue = summary(&run.join("logs/learner.log"), "remote_queue");
    let queue_full = queue["queue_full"].as_u64().unwrap();
    eprintln!("rejected {rejected}, dropped from a full queue {queue_full}: {queue}");
    assert!(rejected <= 4000 && rejected + queue_full >= 4000, "{rejected} rejected, {queue_full} dropped");
    let log = read(&run.join("logs/learner.log"));
    let lines = log.lines().filter(|l| l.starts_with("learner: dropped a remote batch")).count();
    assert!(lines <= 120, "bad input is logged at most once a second: {lines} lines");
    let streams = streams(&run);
    assert!(streams.keys().filter(|k| k.0 == 1).count() <= transport_zenoh::GENERATIONS_KEPT, "{streams:?}");
    assert_eq!(streams[&(1, 0)].rejected, 0, "the real actor's stream is untouched");
    assert_nothing_left(&hosts, &run_id, Duration::from_secs(15));
}
