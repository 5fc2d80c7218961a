"""Env steps/s of a Python actor (``python -m anf.actor``) feeding ``anf train``, against the same
env stepped in a plain Python loop, on the same core.

Each round runs, interleaved: the plain loop (``env.step`` with uniform random actions drawn
beforehand, ``reset`` at every episode end), pinned to ``--core``; then ``anf train --env ENV``
with one Python actor pinned to ``--core`` and everything else (launcher, learner, evaluation
actor) on the other cores. The actor's rate is read from its log: ``random_phase_done`` (its
random-action steps over their wall time: transitions sent, noise keys made, no policy and no
updates to wait for) and, for the training phase at the replay ratio, ``actor_summary``. The
target is the random phase: in training at R = 1/4 the learner's updates bound the rate on two
cores, which the script prints beside it.

    python python/examples/bench_python_actor.py --env gym:Pendulum-v1 --rounds 3
    python python/examples/bench_python_actor.py --env gym:HalfCheetah-v5 --rounds 3   # pip mujoco

Run it with an interpreter that has the anf wheel and gymnasium (and ``mujoco`` for MuJoCo envs).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

PLAIN_LOOP = """
import sys, time
import numpy as np
import anf.envspec as envspec
env = envspec.make_env(sys.argv[1], {})
steps = int(sys.argv[2])
rng = np.random.default_rng(0)
space = env.action_space
actions = rng.uniform(space.low, space.high, size=(steps, space.shape[0])).astype(space.dtype)
env.reset(seed=0)
start = time.perf_counter()
for i in range(steps):
    _, _, terminated, truncated, _ = env.step(actions[i])
    if terminated or truncated:
        env.reset()
print(steps / (time.perf_counter() - start))
"""


def plain_rate(env: str, steps: int, core: int) -> float:
    out = subprocess.run(
        ["taskset", "-c", str(core), sys.executable, "-c", PLAIN_LOOP, env, str(steps)],
        capture_output=True,
        text=True,
        check=True,
    )
    return float(out.stdout.strip().splitlines()[-1])


def actor_pid(run: Path) -> int | None:
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"anf.actor" in argv and b"--eval" not in argv and str(run).encode() in argv:
            return int(proc.name)
    return None


def events(log: Path, name: str) -> list[dict[str, object]]:
    lines = [line for line in log.read_text().splitlines() if line.startswith("{")]
    return [e for e in map(json.loads, lines) if e.get("event") == name]


def actor_rates(
    anf: Path, env: str, random_steps: int, train_steps: int, core: int, others: str
) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as scratch:
        run = Path(scratch) / "run"
        args = [
            "taskset", "-c", others, str(anf), "train", "--env", env, "--python", sys.executable,
            "--algorithm", "SAC", "--noise-fraction", "0.9", "--replay-ratio", "1/4",
            "--random-steps", str(random_steps), "--steps", str(train_steps),
            "--eval-every", str(train_steps), "--eval-episodes", "1", "--run-dir", str(run),
        ]  # fmt: skip
        launcher = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        pinned = False
        while launcher.poll() is None:
            if not pinned and (pid := actor_pid(run)) is not None:
                os.sched_setaffinity(pid, {core})
                pinned = True
            time.sleep(0.01)
        _, stderr = launcher.communicate()
        if launcher.returncode != 0:
            raise RuntimeError(f"anf train failed:\n{stderr}")
        log = run / "logs" / "actor-0.log"
        [random_phase] = events(log, "random_phase_done")
        [summary] = events(log, "actor_summary")
        random_rate = float(random_phase["steps"]) / float(random_phase["seconds"])  # type: ignore[arg-type]
        trained = float(summary["steps"]) - float(random_phase["steps"])  # type: ignore[arg-type]
        train_seconds = float(summary["seconds"]) - float(random_phase["seconds"])  # type: ignore[arg-type]
        return random_rate, trained / train_seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="gym:Pendulum-v1")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=20_000, help="random-phase (and plain-loop) steps")
    parser.add_argument("--train-steps", type=int, default=2_000)
    parser.add_argument("--core", type=int, default=1)
    parser.add_argument("--anf", type=Path, default=REPO / "target" / "release" / "anf")
    args = parser.parse_args()
    cores = sorted(os.sched_getaffinity(0))
    others = ",".join(str(c) for c in cores if c != args.core) or str(args.core)
    print(f"{args.env}: plain loop and one Python actor on core {args.core}; the rest of the run on {others}")
    ratios = []
    for round_ in range(1, args.rounds + 1):
        plain = plain_rate(args.env, args.steps, args.core)
        random_rate, train_rate = actor_rates(args.anf, args.env, args.steps, args.train_steps, args.core, others)
        ratios.append(random_rate / plain)
        print(
            f"round {round_}: plain loop {plain:,.0f} steps/s; Python actor, random phase {random_rate:,.0f} "
            f"steps/s ({random_rate / plain:.1%} of the plain loop); training phase at R 1/4 {train_rate:,.0f} "
            "steps/s (learner-bound)"
        )
    print(f"median share of the plain loop's rate: {statistics.median(ratios):.1%} (target: at least 85%)")


if __name__ == "__main__":
    main()
