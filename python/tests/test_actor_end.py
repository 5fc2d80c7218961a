"""An env of one's own (``anf train --env python:...`` / ``gym:...``): Python actor processes
(``python -m anf.actor``) step it for anf's Rust learner, started and supervised by anf's
launcher like its Rust actors."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

import anf
from conftest import REPO, anf_binary, events, run_pids, wait_until

TESTS = Path(__file__).resolve().parent
POINT_MASS = "python:envs.point_mass:make"
# Shared memory, processes and the env's module: the actors import it from the tests folder.
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}

RUN = [
    "--algorithm", "SAC", "--noise-fraction", "0.5", "--random-steps", "500", "--steps", "1000",
    "--eval-every", "500", "--eval-episodes", "1", "--seed", "5",
]  # fmt: skip


def train_args(run: Path, *extra: str, env: str = POINT_MASS) -> list[str]:
    """``anf train`` of ``env`` into ``run`` with :data:`RUN`'s options, each ``--option value``
    pair of ``extra`` replacing RUN's (a flag without a value is added)."""
    args = [*RUN]
    rest = list(extra)
    while rest:
        name = rest.pop(0)
        if rest and not rest[0].startswith("--"):
            value = rest.pop(0)
            if name in args:
                args[args.index(name) + 1] = value
            else:
                args += [name, value]
        else:
            args.append(name)
    return [str(anf_binary()), "train", "--env", env, "--python", sys.executable, *args, "--run-dir", str(run)]


def train(run: Path, *extra: str, env: str = POINT_MASS) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        train_args(run, *extra, env=env), capture_output=True, text=True, timeout=600, check=False, env=ENV
    )


def streams_of(run: Path) -> list[tuple[int, int, int]]:
    """The learner's count per (actor, generation): ``(actor, generation, transitions)``."""
    [summary] = events(run / "logs" / "learner.log", "learner_summary")
    streams = summary["streams"]
    assert isinstance(streams, list)
    return [(int(s["actor_id"]), int(s["generation"]), int(s["transitions"])) for s in streams]


def sent_by_actors(run: Path, actors: int) -> list[tuple[int, int, int]]:
    """What each generation of each actor says it sent, from its log's ``actor_summary``."""
    out = []
    for i in range(actors):
        for summary in events(run / "logs" / f"actor-{i}.log", "actor_summary"):
            out.append((int(summary["actor"]), int(summary["generation"]), int(summary["steps"])))  # type: ignore[call-overload]
    return out


def test_two_python_actors_give_the_learner_exactly_what_they_sent(tmp_path: Path) -> None:
    run = tmp_path / "run"
    result = train(run, "--actors", "2")
    assert result.returncode == 0, result.stderr
    config = json.loads((run / "config.json").read_text())
    assert config["task"]["python"] == {
        "entry": POINT_MASS, "kwargs": {}, "name": "PointMass", "obs_dim": 2,
        "action_low": [-1.0], "action_high": [1.0], "max_episode_steps": 100,
    }  # fmt: skip
    [summary] = events(run / "logs" / "learner.log", "learner_summary")
    assert (summary["transitions"], summary["rejected"], summary["completed"]) == (1500, 0, True), summary
    assert streams_of(run) == sent_by_actors(run, 2)
    assert sum(s[2] for s in streams_of(run)) == 1500
    for i in (0, 1):
        assert events(run / "logs" / f"actor-{i}.log", "actor_summary")[-1]["refused"] == 0
    rows = (run / "eval.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == [0, 500, 1000]
    # Every evaluation episode is the time limit long: returns are sums of 100 rewards in [-inf, 0].
    assert all(float(r.split(",")[4]) <= 0 for r in rows)
    # 2 original features at n_f 0.5: the policy reads 4.
    assert anf.Policy.load(run / "final_policy.bin").obs_dim == 4


def test_a_lockstep_run_on_an_env_of_ones_own_repeats_bit_for_bit(tmp_path: Path) -> None:
    """With a PENE too: the permutation changes every 400 training steps."""
    finals = []
    for name in ("a", "b"):
        result = train(tmp_path / name, "--lockstep", "--permute-every", "400")
        assert result.returncode == 0, result.stderr
        finals.append((tmp_path / name / "final_policy.bin").read_bytes())
    assert finals[0] == finals[1]
    evals = [(tmp_path / n / "eval.csv").read_text() for n in ("a", "b")]
    assert evals[0] == evals[1]
    # Evaluation permutations: the one of the training step before each point (0, 500, 1000).
    assert [int(r.split(",")[3]) for r in evals[0].splitlines()[1:]] == [0, 1, 2]
    permutations = events(tmp_path / "a" / "logs" / "actor-0.log", "permutation")
    assert [int(p["permutation"]) for p in permutations] == [0, 1, 2], permutations  # type: ignore[call-overload]


def point_mass_return(policy: Callable[[int, float, float], float]) -> float:
    """The return of ``policy(t, x, v)`` on the point mass, from its dynamics (envs/point_mass.py):
    ``v += 0.1 a``, ``x += 0.1 v``, reward ``-|x - 1|``, 100 steps from rest at 0."""
    x = v = total = 0.0
    for t in range(100):
        v += 0.1 * max(-1.0, min(1.0, policy(t, x, v)))
        x += 0.1 * v
        total -= abs(x - 1.0)
    return total


def test_a_short_run_on_the_point_mass_learns_to_steer(tmp_path: Path) -> None:
    """ANF-SAC with 90% noise features learns what no policy blind to the state can: the best
    constant push returns about -58.4 (pushing nothing -100, the optimum, full thrust for 10 steps
    then full brake for 10, about -9). A learned return above -30 steers by the state."""
    blind = max(point_mass_return(lambda t, x, v, a=a / 100: a) for a in range(-100, 101))  # type: ignore[misc]
    optimum = point_mass_return(lambda t, x, v: 1.0 if t < 10 else (-1.0 if t < 20 else 0.0))
    assert -58.4 < blind < -58.3 and -9.01 < optimum < -8.99
    threshold = -30.0
    run = tmp_path / "run"
    result = train(
        run, "--algorithm", "ANF-SAC", "--noise-fraction", "0.9", "--steps", "4000", "--eval-every", "1000",
        "--eval-episodes", "3",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    rows = [r.split(",") for r in (run / "eval.csv").read_text().splitlines()[1:]]
    returns = {int(r[0]): float(r[4]) for r in rows}
    print("evaluation returns", returns)
    assert returns[0] < threshold, "the untrained policy does not steer"
    assert returns[4000] > threshold, returns


def test_a_gymnasium_registered_env_trains_by_its_id(tmp_path: Path) -> None:
    run = tmp_path / "run"
    result = train(run, "--steps", "200", "--random-steps", "200", "--eval-every", "200", env="gym:Pendulum-v1")
    assert result.returncode == 0, result.stderr
    python = json.loads((run / "config.json").read_text())["task"]["python"]
    assert (python["name"], python["obs_dim"], python["action_low"], python["max_episode_steps"]) == (
        "Pendulum-v1", 3, [-2.0], 200
    )  # fmt: skip
    # One evaluation episode of 200 steps, each reward in [-16.27, 0] (Pendulum's cost bound).
    rows = [r.split(",") for r in (run / "eval.csv").read_text().splitlines()[1:]]
    assert [int(r[0]) for r in rows] == [0, 200]
    assert all(-16.28 * 200 <= float(r[4]) <= 0 for r in rows)


@pytest.mark.parametrize(
    ("entry", "kwargs", "message"),
    [
        ("python:envs.no_such_module:make", "{}", "module 'envs.no_such_module' does not import"),
        ("python:envs.point_mass:make_raising", "{}", "the test factory fails on purpose"),
        (POINT_MASS, "{force: 2}", "--env-kwargs is not JSON"),
        (POINT_MASS, "[2]", "--env-kwargs must be a JSON object"),
        ("python:envs.point_mass:make_unbounded", "{}", "is unbounded"),
        ("python:envs.point_mass:make_dict_observation", "{}", "the observation space is Dict"),
        ("gym:CartPole-v1", "{}", "the action space is Discrete(2)"),
        ("envs.point_mass:make", "{}", "python:MODULE:CALLABLE or gym:ID"),
    ],
)
def test_an_env_anf_cannot_take_is_refused_in_one_line_before_any_process_starts(
    tmp_path: Path, entry: str, kwargs: str, message: str
) -> None:
    run = tmp_path / "run"
    result = train(run, "--env-kwargs", kwargs, env=entry)
    assert result.returncode != 0
    errors = [line for line in result.stderr.splitlines() if line.startswith("error")]
    assert len(errors) == 1 and message in result.stderr, result.stderr
    assert not run.exists(), "nothing of the run was written"


def test_refused_steps_are_counted_and_the_run_still_gets_every_transition(tmp_path: Path) -> None:
    for kind, field in [("nan_observation", "observation"), ("wrong_shape", "observation"), ("nan_reward", "reward")]:
        run = tmp_path / kind
        kwargs = json.dumps({"kind": kind, "every": 251})
        result = train(run, "--env-kwargs", kwargs, env="python:envs.point_mass:make_faulty")
        assert result.returncode == 0, result.stderr
        [actor] = events(run / "logs" / "actor-0.log", "actor_summary")
        sent, refused = int(actor["steps"]), int(actor["refused"])  # type: ignore[call-overload]
        # Every 251st step call goes wrong: refused ones are not sent and not counted as steps.
        assert refused == (sent + refused) // 251 and refused > 0, actor
        assert streams_of(run) == [(0, 0, 1500)] and sent == 1500
        [first, *_] = events(run / "logs" / "actor-0.log", "refused_step")
        assert f"PointMass returned {field}" in str(first["error"]), first


def test_an_env_whose_step_raises_is_restarted_and_a_crash_loop_stops_the_run_naming_the_log(
    tmp_path: Path,
) -> None:
    once = tmp_path / "once"
    kwargs = json.dumps({"kind": "raise", "every": 300, "marker": str(tmp_path / "raised")})
    result = train(once, "--env-kwargs", kwargs, env="python:envs.point_mass:make_faulty")
    assert result.returncode == 0, result.stderr
    log = (once / "logs" / "actor-0.log").read_text()
    assert "Traceback" in log and "the test env fails on purpose at step call 300" in log, log
    # Generation 0 sent the 299 steps before the raising call, generation 1 the rest (its summary
    # says so; the failed one wrote none); the learner has each once.
    assert streams_of(once) == [(0, 0, 299), (0, 1, 1201)]
    assert sent_by_actors(once, 1) == [(0, 1, 1201)]

    always = tmp_path / "always"
    kwargs = json.dumps({"kind": "raise", "every": 50})
    result = train(always, "--env-kwargs", kwargs, env="python:envs.point_mass:make_faulty")
    assert result.returncode != 0
    assert "actor-0.log" in result.stderr, result.stderr
    assert json.loads((always / "run_state.json").read_text())["phase"] == "failed"


def actor_pid(run: Path, eval_actor: bool) -> int | None:
    """The pid of the Python actor (or evaluation actor) of ``run``."""
    for pid in run_pids(run):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"anf.actor" in argv and (b"--eval" in argv) == eval_actor:
            return pid
    return None


def rows(path: Path) -> int:
    """Rows below the header of a CSV file (0 before it exists)."""
    return max(len(path.read_text().splitlines()) - 1, 0) if path.exists() else 0


def test_kill_9_of_a_python_actor_and_of_the_evaluation_actor_loses_and_doubles_nothing(tmp_path: Path) -> None:
    run = tmp_path / "run"
    args = train_args(run, "--steps", "6000", "--eval-every", "1000")
    launcher = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    try:
        wait_until("an evaluation", lambda: rows(run / "eval.csv") >= 1, launcher)
        pid = actor_pid(run, eval_actor=True)
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        wait_until("3000 transitions", lambda: rows(run / "metrics.csv") >= 2, launcher)
        pid = actor_pid(run, eval_actor=False)
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        stdout, stderr = launcher.communicate(timeout=600)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert launcher.returncode == 0, stderr
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert (summary["actor_restarts"], summary["eval_restarts"]) == (1, 1), summary
    # The killed generation's transitions are those the learner has of it (its summary never ran:
    # the learner's count is the record), the next generation's its own.
    streams = streams_of(run)
    assert [(a, g) for a, g, _ in streams] == [(0, 0), (0, 1)], streams
    assert sum(s[2] for s in streams) == 6500
    [gen1] = events(run / "logs" / "actor-0.log", "actor_summary")
    assert (gen1["generation"], gen1["steps"]) == (1, streams[1][2])
    points = [int(r.split(",")[0]) for r in (run / "eval.csv").read_text().splitlines()[1:]]
    assert points == list(range(0, 6001, 1000)), "every evaluation point once"


def test_ctrl_c_ends_a_run_of_python_actors_leaving_no_process_and_no_shared_memory(tmp_path: Path) -> None:
    run = tmp_path / "run"
    args = train_args(run, "--actors", "2", "--steps", "5000", "--checkpoint-every", "500")
    launcher = subprocess.Popen(
        args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, start_new_session=True
    )
    try:
        wait_until("2 metrics rows", lambda: rows(run / "metrics.csv") >= 2, launcher)
        run_id = json.loads((run / "run_state.json").read_text())["launches"][-1]["run_id"]
        os.killpg(launcher.pid, signal.SIGINT)
        stdout, stderr = launcher.communicate(timeout=120)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert json.loads((run / "run_state.json").read_text())["phase"] == "interrupted", stdout + stderr
    assert run_pids(run) == [], "every process of the run ended"
    assert [name for name in os.listdir("/dev/shm") if run_id in name] == []
    for i in (0, 1):
        assert "KeyboardInterrupt" not in (run / "logs" / f"actor-{i}.log").read_text()
    # The resume uses the interpreter the run's launch recorded (python3 on the PATH has no anf).
    assert json.loads((run / "run_state.json").read_text())["launches"][-1]["python"] == sys.executable
    resumed = subprocess.run(
        [str(anf_binary()), "train", "--resume", str(run)],
        capture_output=True, text=True, timeout=900, check=False, env=ENV,
    )  # fmt: skip
    assert resumed.returncode == 0, resumed.stderr
    rows_script = [sys.executable, str(REPO / "scripts" / "check-run-rows.py"), str(run)]
    check = subprocess.run(rows_script, capture_output=True, text=True, check=False)
    assert "every row is there exactly once" in check.stdout, check.stdout + check.stderr


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_remote_host_runs_python_actors_through_its_agent(tmp_path: Path) -> None:
    """``anf agent`` on another host (here started through a launch template on loopback, so it
    talks zenoh with the run's certificates) starts ``python -m anf.actor`` for such a run."""
    run = tmp_path / "run"
    extra = [
        "--actors", "1", "--remote", "hostb:1", "--listen", f"127.0.0.1:{free_port()}", "--launch", "env {command}",
        "--host-timeout", "60",
    ]  # fmt: skip
    result = subprocess.run(
        train_args(run, *extra),
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        env={**ENV, "ANF_PYTHON": sys.executable},
    )
    assert result.returncode == 0, result.stderr
    [summary] = events(run / "logs" / "learner.log", "learner_summary")
    assert (summary["transitions"], summary["completed"]) == (1500, True), summary
    streams = streams_of(run)
    assert [(a, g) for a, g, _ in streams] == [(0, 0), (1, 0)], streams
    assert sum(s[2] for s in streams) == 1500
    assert all(s[2] > 0 for s in streams), "both hosts' actors sent transitions"


def test_histograms_of_an_env_of_ones_own_are_recorded_and_drive_imitated_noise(tmp_path: Path) -> None:
    """With zero actions the point mass never leaves rest at 0: both features are 0 at every
    step, so all their mass is in the bin holding 0."""
    out = tmp_path / "point-mass.json"
    args = [str(anf_binary()), "env", "histogram", "--env", POINT_MASS, "--python", sys.executable]
    result = subprocess.run(
        [*args, "--policy", "zero", "--steps", "300", "--bins", "4", "--out", str(out)],
        capture_output=True, text=True, timeout=120, check=False, env=ENV,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    histograms = json.loads(out.read_text())
    assert (histograms["task"], histograms["steps"], histograms["policy"]) == ("PointMass", 300, "zero")
    assert [f["mass"] for f in histograms["features"]] == [[0.0, 0.0, 1.0, 0.0]] * 2
    run = tmp_path / "run"
    result = train(run, "--noise-histograms", str(out))
    assert result.returncode == 0, result.stderr
    noise = json.loads((run / "config.json").read_text())["noise"]
    assert "imitated" in json.dumps(noise), noise
    policy_file = ["--policy", str(run / "final_policy.bin"), "--steps", "10", "--out", str(tmp_path / "x.json")]
    refused = subprocess.run([*args, *policy_file], capture_output=True, text=True, check=False, env=ENV)
    assert refused.returncode != 0 and "--policy random or zero" in refused.stderr, refused.stderr


def test_an_experiment_file_runs_an_env_of_ones_own_and_its_report_names_the_env(tmp_path: Path) -> None:
    experiment = tmp_path / "own.toml"
    experiment.write_text(
        'name = "own"\nseeds = 1\nsteps = 500\nrandom_steps = 200\n\n[[stage]]\nname = "main"\n'
        'grid = { algorithm = ["SAC", "ANF-SAC"] }\n'
        f'fixed = {{ env = "{POINT_MASS}", noise_fraction = 0.5, eval_every = 250 }}\n'
    )
    out = tmp_path / "runs"
    run_env = {**ENV, "ANF_PYTHON": sys.executable}
    result = subprocess.run(
        [str(anf_binary()), "experiment", "run", str(experiment), "--out", str(out), "--jobs", "1"],
        capture_output=True, text=True, timeout=600, check=False, env=run_env,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    report = subprocess.run(
        [str(anf_binary()), "report", str(out), "--out", str(tmp_path / "report")],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert report.returncode == 0, report.stderr
    text = (tmp_path / "report" / "report.md").read_text()
    assert f"task PointMass, env {POINT_MASS}, time limit 100" in text, text
    assert "| SAC | PointMass |" in text and "| ANF-SAC | PointMass |" in text, text
