"""``python -m anf.bench``: env steps per second on HalfCheetah from Python, anf against gymnasium
and EnvPool, side by side on the same cores.

Every case runs in a process of its own, pinned to its cores (one core for one thread, two for
two), with uniform random actions, for ``--seconds`` after a warm-up; the cases are interleaved
round by round and every round is printed, then the medians, each with the command that measures
it alone. gymnasium's MuJoCo envs and EnvPool are optional: install them with
``pip install -r python/requirements-bench.txt`` (cases whose library is missing are skipped,
saying so).

Nothing is asserted: the figures are for reading (the README keeps a measured table).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

TASK = "HalfCheetah-v3"
ACTION_DIM = 6
ORIGINAL_DIM = 17


@dataclass(frozen=True)
class Case:
    """One measured configuration."""

    name: str
    label: str
    cores: int
    num_envs: int
    needs: str | None = None  # the optional module it needs


def cases() -> list[Case]:
    """Every case, in the order each round runs them."""
    out = [
        Case("anf-make-0", "anf.make, n_f 0", 1, 1),
        Case("anf-make-0.9", "anf.make, n_f 0.9", 1, 1),
        Case("anf-gym-make-0.9", 'gymnasium.make("anf/HalfCheetah-v3", n_f 0.9)', 1, 1),
        Case("gym-v5", 'gymnasium.make("HalfCheetah-v5")', 1, 1, "mujoco"),
        Case("gym-v5-numpy-0.9", "HalfCheetah-v5 + numpy noise wrapper, n_f 0.9", 1, 1, "mujoco"),
    ]
    for threads in (1, 2):
        for n in (8, 16):
            for n_f in (0.0, 0.9):
                out.append(
                    Case(
                        f"anf-vec-{n}-{threads}-{n_f}",
                        f"anf.make_vec {n} envs, {threads} threads, n_f {n_f}",
                        threads,
                        n,
                    )
                )
            out.append(
                Case(
                    f"envpool-{n}-{threads}",
                    f"EnvPool HalfCheetah-v5 {n} envs, {threads} threads",
                    threads,
                    n,
                    "envpool",
                )
            )
    for n in (8, 16):
        out.append(Case(f"gym-sync-{n}", f"SyncVectorEnv(HalfCheetah-v5) x {n}", 1, n, "mujoco"))
        out.append(Case(f"gym-async-{n}", f"AsyncVectorEnv(HalfCheetah-v5) x {n}, 2 cores", 2, n, "mujoco"))
    return out


def available(module: str | None) -> bool:
    """Whether an optional library is installed (checked without importing it here)."""
    if module is None:
        return True
    import importlib.util

    return importlib.util.find_spec(module) is not None


def numpy_noise(env: Any, noise_fraction: float) -> Any:
    """What a user would otherwise write: numpy Gaussian noise features after the observation."""
    import gymnasium as gym

    noisy_dim = math.ceil(env.observation_space.shape[0] / (1 - noise_fraction))
    extra = noisy_dim - env.observation_space.shape[0]
    rng = np.random.default_rng(0)
    space = gym.spaces.Box(-np.inf, np.inf, shape=(noisy_dim,), dtype=np.float32)

    class NumpyNoise(gym.ObservationWrapper):
        def __init__(self, inner: Any) -> None:
            super().__init__(inner)
            self.observation_space = space

        def observation(self, observation: Any) -> Any:
            return np.concatenate([observation, rng.standard_normal(extra)]).astype(np.float32)

    return NumpyNoise(env)


def single_loop(env: Any, seconds: float) -> tuple[int, float]:
    """Steps one env with random actions for ``seconds``; (steps, elapsed)."""
    actions = np.random.default_rng(0).uniform(-1, 1, size=(256, ACTION_DIM)).astype(np.float32)
    env.reset(seed=0)
    steps, start = 0, time.perf_counter()
    deadline = start + seconds
    while True:
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        steps += len(actions)
        now = time.perf_counter()
        if now >= deadline:
            return steps, now - start


def vector_loop(step: Callable[[np.ndarray], Any], num_envs: int, seconds: float) -> tuple[int, float]:
    """Steps a vector env (which resets its envs itself) for ``seconds``; (env steps, elapsed)."""
    actions = np.random.default_rng(0).uniform(-1, 1, size=(64, num_envs, ACTION_DIM)).astype(np.float32)
    steps, start = 0, time.perf_counter()
    deadline = start + seconds
    while True:
        for batch in actions:
            step(batch)
        steps += len(actions) * num_envs
        now = time.perf_counter()
        if now >= deadline:
            return steps, now - start


def measure(case: Case, seconds: float) -> dict[str, float]:
    """Runs one case in this process: steps/s (and, for anf's vector env, the share of each step
    spent outside Rust's stepping)."""
    import gymnasium as gym

    import anf

    name = case.name
    env: Any
    if name.startswith("anf-make-"):
        env = anf.make(TASK, noise_fraction=float(name.rsplit("-", 1)[1]))
    elif name == "anf-gym-make-0.9":
        env = gym.make("anf/HalfCheetah-v3", noise_fraction=0.9)
    elif name == "gym-v5":
        env = gym.make("HalfCheetah-v5")
    elif name == "gym-v5-numpy-0.9":
        env = numpy_noise(gym.make("HalfCheetah-v5"), 0.9)
    else:
        env = None
    if env is not None:
        single_loop(env, min(0.3, seconds))
        steps, elapsed = single_loop(env, seconds)
        return {"steps_per_second": steps / elapsed}
    if name.startswith("anf-vec-"):
        _, _, n, threads, n_f = name.split("-")
        vec = anf.make_vec(TASK, int(n), num_threads=int(threads), noise_fraction=float(n_f))
        vec.reset(seed=0)
        vector_loop(vec.step, case.num_envs, min(0.3, seconds))
        before = vec.stepping_seconds
        steps, elapsed = vector_loop(vec.step, case.num_envs, seconds)
        rust = vec.stepping_seconds - before
        return {"steps_per_second": steps / elapsed, "python_overhead": (elapsed - rust) / rust}
    if name.startswith("envpool-"):
        import envpool

        _, n, threads = name.split("-")
        pool = envpool.make(
            "HalfCheetah-v5", env_type="gymnasium", num_envs=int(n), batch_size=int(n), num_threads=int(threads), seed=0
        )
        pool.reset()
        vector_loop(pool.step, case.num_envs, min(0.3, seconds))
        steps, elapsed = vector_loop(pool.step, case.num_envs, seconds)
        return {"steps_per_second": steps / elapsed}
    kind, n = name.rsplit("-", 1)
    make = [lambda: gym.make("HalfCheetah-v5") for _ in range(int(n))]
    gym_vec: Any = gym.vector.SyncVectorEnv(make) if kind == "gym-sync" else gym.vector.AsyncVectorEnv(make)
    gym_vec.reset(seed=0)
    vector_loop(gym_vec.step, case.num_envs, min(0.3, seconds))
    steps, elapsed = vector_loop(gym_vec.step, case.num_envs, seconds)
    gym_vec.close()
    return {"steps_per_second": steps / elapsed}


def command(case: Case, seconds: float) -> list[str]:
    """The command that measures ``case`` alone."""
    cores = ",".join(str(c) for c in sorted(os.sched_getaffinity(0))[: case.cores])
    return ["taskset", "-c", cores, sys.executable, "-m", "anf.bench", "--case", case.name, "--seconds", str(seconds)]


def run_case(case: Case, seconds: float) -> dict[str, float]:
    result = subprocess.run(command(case, seconds), capture_output=True, text=True, timeout=600, check=False)
    if result.returncode != 0:
        raise RuntimeError(f"case {case.name} failed:\n{result.stderr}")
    figures: dict[str, float] = json.loads(result.stdout.strip().splitlines()[-1])
    return figures


def report(rounds: int, seconds: float, only: list[str]) -> None:
    chosen = [c for c in cases() if not only or any(o in c.name for o in only)]
    missing = sorted({c.needs for c in chosen if c.needs is not None and not available(c.needs)})
    for module in missing:
        print(f"skipping the cases that need {module} (not installed): pip install -r python/requirements-bench.txt")
    chosen = [c for c in chosen if available(c.needs)]
    if len(os.sched_getaffinity(0)) < 2:
        chosen = [c for c in chosen if c.cores < 2]
        print("one core available: the two-core cases are skipped")
    with open("/proc/cpuinfo") as info:
        cpu = next((line.split(":", 1)[1].strip() for line in info if line.startswith("model name")), "?")
    print(
        f"anf.bench: {TASK} (EnvPool and gymnasium: HalfCheetah-v5), random actions, {rounds} rounds of "
        f"{seconds:g} s per case, CPU {cpu}, {time.strftime('%Y-%m-%d %H:%M:%S %Z')}"
    )
    results: dict[str, list[dict[str, float]]] = {c.name: [] for c in chosen}
    for r in range(1, rounds + 1):
        for case in chosen:
            figures = run_case(case, seconds)
            results[case.name].append(figures)
            extra = (
                f"  (Python {100 * figures['python_overhead']:.1f}% of Rust's stepping)"
                if "python_overhead" in figures
                else ""
            )
            print(f"round {r}  {case.label:<55} {figures['steps_per_second']:>10,.0f} steps/s{extra}", flush=True)
    median = {name: statistics.median(f["steps_per_second"] for f in figs) for name, figs in results.items()}
    print("\nmedians (each measured alone by the command after it):")
    for case in chosen:
        print(f"  {case.label:<55} {median[case.name]:>10,.0f} steps/s   {' '.join(command(case, seconds))}")
    targets = [
        (
            "anf.make n_f 0.9 / gymnasium HalfCheetah-v5 (no noise), both through gymnasium.make",
            "anf-gym-make-0.9",
            "gym-v5",
            1.3,
        ),
        ("anf.make n_f 0.9 / HalfCheetah-v5 + numpy noise n_f 0.9", "anf-make-0.9", "gym-v5-numpy-0.9", 1.5),
        ("anf.make_vec 16 envs 1 thread n_f 0.9 / EnvPool 16 envs 1 thread", "anf-vec-16-1-0.9", "envpool-16-1", 1.3),
        ("anf.make_vec 16 envs 2 threads n_f 0.9 / EnvPool 16 envs 2 threads", "anf-vec-16-2-0.9", "envpool-16-2", 1.3),
    ]
    print("\ntargets:")
    for label, ours, theirs, target in targets:
        if ours in median and theirs in median:
            ratio = median[ours] / median[theirs]
            verdict = "met" if ratio >= target else f"missed by {100 * (target - ratio) / target:.1f}%"
            print(f"  {label}: {ratio:.2f}x (target {target}x: {verdict})")
    for threads in (1, 2):
        name = f"anf-vec-16-{threads}-0.9"
        if name in results:
            share = statistics.median(f["python_overhead"] for f in results[name])
            verdict = "met" if share <= 0.15 else "missed"
            print(
                f"  Python's share of a 16-env step, {threads} thread(s): {100 * share:.1f}% of the Rust stepping "
                f"time (target at most 15%: {verdict})"
            )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m anf.bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    parser.add_argument("--seconds", type=float, default=2.0, help="measured seconds per case and round (default 2)")
    parser.add_argument("--only", action="append", default=[], help="only cases whose name contains this (repeatable)")
    parser.add_argument("--list", action="store_true", help="list the cases and exit")
    parser.add_argument("--case", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.rounds < 1 or not args.seconds > 0:
        parser.error("--rounds must be at least 1 and --seconds positive")
    if args.list:
        for case in cases():
            print(f"{case.name:<22} {case.label}")
        return
    if args.case:
        named = [c for c in cases() if c.name == args.case]
        if not named:
            parser.error(f"unknown case {args.case!r} (see --list)")
        print(json.dumps(measure(named[0], args.seconds)))
        return
    report(args.rounds, args.seconds, args.only)


if __name__ == "__main__":
    main()
