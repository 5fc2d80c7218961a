"""A learner written in Python (numpy) as ``anf train --learner-bin``, with anf's Rust actors:
anf's learner process in the wheel holds the protocol; the test learner only updates."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import anf
from anf import learner
from conftest import REPO, anf_binary, events, run_pids, wait_until

TESTS = Path(__file__).resolve().parent

RUN = [
    "--task", "Hopper-v3", "--noise-fraction", "0.9", "--algorithm", "SAC", "--actors", "2",
    "--random-steps", "500", "--steps", "1000", "--eval-every", "500", "--eval-episodes", "1", "--seed", "3",
]  # fmt: skip


def learner_script(tmp_path: Path) -> Path:
    """An executable learner binary: this interpreter running the linear test learner."""
    script = tmp_path / "linear_learner.py"
    script.write_text(
        f"#!{sys.executable}\n"
        "import sys\n"
        f"sys.path.insert(0, {str(TESTS)!r})\n"
        "from anf import learner\n"
        "from learners.linear import Linear\n"
        "learner.run(Linear)\n"
    )
    script.chmod(0o755)
    return script


def with_options(args: list[str], options: dict[str, str]) -> list[str]:
    """``args`` with each option in ``options`` set to its value (added when missing)."""
    out = list(args)
    for name, value in options.items():
        if name in out:
            out[out.index(name) + 1] = value
        else:
            out += [name, value]
    return out


def train_args(tmp_path: Path, run: Path, options: dict[str, str] | None = None) -> list[str]:
    base = [*RUN, "--learner-bin", str(learner_script(tmp_path)), "--run-dir", str(run)]
    return [str(anf_binary()), "train", *with_options(base, options or {})]


def train(
    tmp_path: Path,
    run: Path,
    *flags: str,
    options: dict[str, str] | None = None,
    env: dict[str, str] | None = None,
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*train_args(tmp_path, run, options), *flags],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        env={**os.environ, **(env or {})},
    )


def test_a_numpy_learner_trains_a_run_of_two_rust_actors(tmp_path: Path) -> None:
    run, dump = tmp_path / "run", tmp_path / "dump"
    dump.mkdir()
    result = train(tmp_path, run, env={"ANF_TEST_LEARNER_DUMP": str(dump)})
    assert result.returncode == 0, result.stderr
    [summary] = events(run / "logs" / "learner.log", "learner_summary")
    assert (summary["transitions"], summary["rejected"], summary["updates"], summary["completed"]) == (
        1500, 0, 1000, True
    )  # fmt: skip
    # What each actor generation sent is what the learner took in, from its first env step on,
    # and each acted with the learner's params (versions past the random phase's).
    actors = [events(run / "logs" / f"actor-{i}.log", "actor_summary")[-1] for i in (0, 1)]
    streams = summary["streams"]
    assert isinstance(streams, list)
    assert [(s["actor_id"], s["generation"], s["transitions"], s["first_env_step"]) for s in streams] == [
        (a["actor"], a["generation"], a["steps"], 0) for a in actors
    ], (streams, actors)
    assert sum(int(a["steps"]) for a in actors) == 1500  # type: ignore[call-overload]
    assert all(int(s["newest_policy_version"]) > 500 for s in streams), streams
    eval_rows = (run / "eval.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in eval_rows] == [0, 500, 1000]
    metrics = (run / "metrics.csv").read_text().splitlines()
    assert [int(r.split(",")[1]) for r in metrics[1:]] == [1000]
    # The learner's own scalar: the mean of update indices 1..1000 over the row's block.
    assert metrics[0].endswith(",user/update_index"), metrics[0]
    assert float(metrics[1].split(",")[-1]) == 500.5

    # The final policy is the learner's at update 1000, and anf acts with it as the learner says.
    policy = anf.Policy.load(run / "final_policy.bin")
    assert policy.policy_version == 1000
    weight = np.load(dump / "weight-1000.npy")
    assert np.abs(weight).max() > 0, "the learner moved its weights"
    rng = np.random.default_rng(0)
    low, high = np.array(policy.action_low), np.array(policy.action_high)
    for _ in range(5):
        obs = rng.normal(size=policy.obs_dim)
        expected = (high + low) / 2 + (high - low) / 2 * np.tanh(weight.astype(np.float64) @ obs)
        np.testing.assert_allclose(policy(obs, deterministic=True), expected, rtol=1e-5, atol=1e-5)

    # The actors acted with the learner's params: the evaluation points' policies are its own.
    for point in (500, 1000):
        snapshot = anf.Policy.load(run / "policies" / f"policy-{point:012}.bin")
        assert snapshot.policy_version == point


@pytest.mark.parametrize(
    ("fault", "message"),
    [
        (
            "shape",
            "policy layer 0 weight has shape (6, 109), expected (n_out, 110): its input is the noisy observation",
        ),
        ("nan", "holds a value that is not finite"),
        ("raise", "the test learner's update failed on purpose"),
    ],
)
def test_a_learner_that_misbehaves_stops_the_run_with_its_error_in_its_log(
    tmp_path: Path, fault: str, message: str
) -> None:
    run = tmp_path / "run"
    result = train(tmp_path, run, env={"ANF_TEST_LEARNER_FAULT": fault})
    assert result.returncode != 0
    log = (run / "logs" / "learner.log").read_text()
    assert message in log, log
    assert "learner.log" in result.stderr, result.stderr


def test_a_lockstep_run_of_a_deterministic_learner_repeats_bit_for_bit(tmp_path: Path) -> None:
    finals = []
    for name in ("a", "b"):
        run = tmp_path / name
        result = train(tmp_path, run, "--lockstep", options={"--actors": "1"})
        assert result.returncode == 0, result.stderr
        finals.append((run / "final_policy.bin").read_bytes())
    assert finals[0] == finals[1]
    assert anf.Policy.load(tmp_path / "a" / "final_policy.bin").policy_version == 1000


def learner_pid(run: Path) -> int | None:
    """The pid of the Python learner process of ``run`` (found by its arguments)."""
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        # The interpreter runs the script (the launcher only names it, after "train").
        if len(argv) > 1 and argv[1].endswith(b"linear_learner.py") and str(run).encode() in argv:
            return int(proc.name)
    return None


def resume_to_the_end(run: Path, transitions: int, updates: int) -> str:
    """``anf train --resume`` of ``run``: it completes with these counts and every row of its
    logs once (``scripts/check-run-rows.py``, whose report is returned)."""
    resumed = subprocess.run(
        [str(anf_binary()), "train", "--resume", str(run)], capture_output=True, text=True, timeout=600, check=False
    )
    assert resumed.returncode == 0, resumed.stderr
    summary = events(run / "logs" / "learner.log", "learner_summary")[-1]
    assert (summary["transitions"], summary["updates"], summary["completed"]) == (transitions, updates, True)
    check = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "check-run-rows.py"), str(run)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert check.returncode == 0, check.stdout + check.stderr
    assert "every row is there exactly once" in check.stdout, check.stdout
    return check.stdout


def test_a_killed_python_learner_is_named_and_resume_goes_on_with_every_row_once(tmp_path: Path) -> None:
    run = tmp_path / "run"
    args = train_args(tmp_path, run, {"--steps": "20000", "--checkpoint-every": "1000", "--eval-every": "5000"})
    launcher = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        metrics = run / "metrics.csv"
        while not (metrics.exists() and len(metrics.read_text().splitlines()) >= 4):
            assert time.monotonic() < deadline, "no metrics rows within 300 s"
            assert launcher.poll() is None, launcher.communicate()
            time.sleep(0.05)
        pid = learner_pid(run)
        assert pid is not None, "no learner process"
        os.kill(pid, signal.SIGKILL)
        stdout, stderr = launcher.communicate(timeout=120)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert launcher.returncode != 0
    said = stdout + stderr
    assert "the learner stopped with" in said and str(run / "logs" / "learner.log") in said, (
        f"{said}\nlauncher.log:\n{(run / 'logs' / 'launcher.log').read_text()}"
    )

    check = resume_to_the_end(run, transitions=20500, updates=20000)
    log = (run / "logs" / "learner.log").read_text()
    assert "learner: resumed from checkpoint.bin" in log, log
    launcher_log = (run / "logs" / "launcher.log").read_text()
    assert "linear_learner.py (the run's, from run_state.json)" in launcher_log, launcher_log
    assert "1 resumes" in check, check
    # The user's column, across the resume: each row holds the mean of its block's update
    # indices, so the resumed learner's state and the row's block both went on where they were.
    header, *rows = (run / "metrics.csv").read_text().splitlines()
    column = header.split(",").index("user/update_index")
    assert [float(r.split(",")[column]) for r in rows] == [int(r.split(",")[1]) - 499.5 for r in rows]


def test_transitions_of_another_protocol_version_are_refused_and_ctrl_c_ends_the_run_to_resume(
    tmp_path: Path,
) -> None:
    """Malformed transitions (one of them of another protocol version) reach the Python learner's
    end, which refuses each naming what is wrong; then Ctrl-C (SIGINT to the whole process group,
    the Python learner included) ends the run as interrupted with no process and no shared
    memory left, and ``--resume`` finishes it with every row once."""
    run = tmp_path / "run"
    args = train_args(tmp_path, run, {"--steps": "8000", "--checkpoint-every": "1000", "--eval-every": "4000"})
    launcher = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    fault: subprocess.Popen[bytes] | None = None
    log = run / "logs" / "learner.log"
    try:
        wait_until("a learner", lambda: learner_pid(run) is not None and log.exists(), launcher)
        run_id = json.loads((run / "run_state.json").read_text())["launches"][-1]["run_id"]
        fault_bin = anf_binary().with_name("anf-fault")
        garbage = ["garbage", "--original-dim", "11", "--action-dim", "3"]
        fault = subprocess.Popen([str(fault_bin), "--run-id", run_id, "--actors", "2", *garbage])
        wait_until("5 rejections", lambda: log.read_text().count("rejected a transition") >= 5, launcher)
        fault.kill()
        fault.wait()
        wait_until("2 metrics rows", lambda: len((run / "metrics.csv").read_text().splitlines()) >= 3, launcher)
        os.killpg(launcher.pid, signal.SIGINT)
        stdout, stderr = launcher.communicate(timeout=120)
    finally:
        for proc in (launcher, fault):
            if proc is not None and proc.poll() is None:
                proc.kill()
    assert launcher.returncode != 0
    version = anf.PROTOCOL_VERSION
    text = log.read_text()
    assert f"transition from protocol version {version + 1}, this process speaks version {version}" in text, text
    assert "transition reward[0] is not finite" in text, text
    assert json.loads((run / "run_state.json").read_text())["phase"] == "interrupted", stdout + stderr
    [summary] = events(log, "learner_summary")
    assert (summary["rejected"], summary["completed"]) == (5, False), summary
    assert "Traceback" not in text, "the Python learner ended as asked, not by KeyboardInterrupt"
    assert run_pids(run) == [], "every process of the run ended"
    assert [name for name in os.listdir("/dev/shm") if run_id in name] == []

    resume_to_the_end(run, transitions=8500, updates=8000)


def test_log_refuses_bad_names_values_and_calls_outside_a_learner_run() -> None:
    with pytest.raises(ValueError, match=re.escape('log() got a scalar named "a-b": names are letters')):
        learner.log(**{"a-b": 1.0})
    with pytest.raises(TypeError, match=r"log\(\)'s loss must be a number .* got 'high'"):
        learner.log(loss="high")  # type: ignore[arg-type]
    with pytest.raises(RuntimeError, match="call it from your trainer's update"):
        learner.log(loss=np.float32(0.5))  # type: ignore[arg-type]


def test_a_learner_that_exits_at_once_is_reported_with_its_status_and_log(tmp_path: Path) -> None:
    run = tmp_path / "run"
    result = train(tmp_path, run, env={"ANF_TEST_LEARNER_FAULT": "exit"})
    assert result.returncode != 0
    assert str(run / "logs" / "learner.log") in result.stderr, result.stderr
    assert "exit status 3" in result.stderr or "exit code 3" in result.stderr, result.stderr


EXAMPLE = REPO / "python" / "examples" / "torch_sac_learner.py"


def test_the_torch_examples_sparse_input_layer_keeps_its_count_and_masks_adam() -> None:
    """Opt-in (torch): ANF's input layer in the example, checked against its definition."""
    torch = pytest.importorskip("torch")
    import runpy

    sparse_input = runpy.run_path(str(EXAMPLE))["SparseInput"]
    seed = 5
    print(f"seed {seed}")
    generator = torch.Generator().manual_seed(seed)
    layer = torch.nn.Linear(40, 16)
    sparse = sparse_input(layer, 0.8, generator)
    assert sparse.count == 128 == int(sparse.mask.sum()), "20% of 16 x 40"
    assert bool((layer.weight[~sparse.mask] == 0).all())
    optimizer = torch.optim.Adam(layer.parameters(), lr=1e-2, weight_decay=2e-4)
    for _ in range(3):
        optimizer.zero_grad()
        layer(torch.randn(8, 40, generator=generator)).square().sum().backward()
        optimizer.step()
    assert bool((layer.weight[~sparse.mask] == 0).all()), "absent connections stay exactly 0"
    state = optimizer.state[layer.weight]
    assert bool((state["exp_avg"][~sparse.mask] == 0).all()) and bool((state["exp_avg_sq"][~sparse.mask] == 0).all())
    before = sparse.mask.clone()
    smallest = layer.weight.detach().abs().masked_fill(~before, float("inf")).view(-1).topk(6, largest=False).indices
    sparse.update_topology(0.05, optimizer, generator)  # round(0.05 x 128) = 6 dropped and grown
    after = sparse.mask
    assert int(after.sum()) == 128, "the count is kept"
    assert int((before & ~after).sum()) <= 6 and int((after & ~before).sum()) == int((before & ~after).sum())
    kept = after.view(-1)[smallest]
    grown_back = int(kept.sum())
    assert int((before & ~after).sum()) == 6 - grown_back, "exactly the 6 smallest went (a few may be grown again)"
    assert bool((layer.weight[~after] == 0).all()) and bool((state["exp_avg"][~after] == 0).all())
    assert bool((layer.weight[after & ~before] == 0).all()), "grown connections start at 0"
    coo = sparse.coo()
    assert coo["indices"].shape == (2, 128) and coo["shape"] == (16, 40)


@pytest.mark.parametrize("algorithm", ["SAC", "ANF-SAC"])
def test_the_torch_example_learns_a_short_run_where_torch_is_installed(tmp_path: Path, algorithm: str) -> None:
    """Opt-in: runs where torch is importable (the suite's venv has none)."""
    pytest.importorskip("torch")
    example = EXAMPLE
    script = tmp_path / "torch_learner"
    script.write_text(f"#!{sys.executable}\nimport runpy\nrunpy.run_path({str(example)!r}, run_name='__main__')\n")
    script.chmod(0o755)
    run = tmp_path / "run"
    options = {"--task": "HalfCheetah-v3", "--actors": "1", "--steps": "500", "--learner-bin": str(script)}
    options["--algorithm"] = algorithm
    result = subprocess.run(
        with_options(train_args(tmp_path, run), options), capture_output=True, text=True, timeout=900, check=False
    )
    assert result.returncode == 0, result.stderr
    [summary] = events(run / "logs" / "learner.log", "learner_summary")
    assert (summary["transitions"], summary["updates"]) == (1000, 500)
    assert anf.Policy.load(run / "final_policy.bin").policy_version == 500
