#!/usr/bin/env python3
"""The Python learner end's cost per update against a PyTorch SAC update, printed, not asserted.

Each round runs, on one core (``taskset -c CORE`` when ``taskset`` exists):

- ``anf train`` with a learner whose ``update`` does nothing and whose ``policy()`` is a 256-256
  SAC actor, at replay ratio 8: what is left of an update is the end's own work (sampling the
  noisy draws, the accounting, converting and publishing the actor at every update), plus the
  actor's env steps (one per 8 updates, an upper bound);
- the example's ``TorchSac.update`` alone on batches of the run's shapes (1 thread), when torch
  is importable.

Usage: ``python bench_learner_end.py [--rounds 3] [--core 1] [--noise-fractions 0.9 0.98]``
with the interpreter that has the ``anf`` wheel (and torch), from a checkout whose
``target/release/anf`` is built.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
HIDDEN = 256

NULL_LEARNER = """
import numpy as np
from anf import learner

class Null:
    def __init__(self, setup):
        o, a, h = setup["obs_dim"], setup["action_dim"], {hidden}
        rng = np.random.default_rng(0)
        def dense(n_out, n_in):
            return {{"weight": (rng.normal(size=(n_out, n_in)) * 0.01).astype(np.float32),
                     "bias": np.zeros(n_out, np.float32)}}
        self.layers = [dense(h, o), dense(h, h), dense(2 * a, h)]
    def update(self, batch):
        return None
    def policy(self):
        return {{"head": "tanh_gaussian", "layers": self.layers}}
    def state(self):
        return b""
    def load_state(self, data):
        pass

learner.run(Null)
"""


def pinned(core: int | str, command: list[str]) -> list[str]:
    return ["taskset", "-c", str(core), *command] if shutil.which("taskset") else command


def end_us_per_update(anf: Path, noise_fraction: float, core: int, work: Path) -> float:
    """The null learner's microseconds per update in one run."""
    script = work / "null_learner.py"
    script.write_text(f"#!{sys.executable}\n" + NULL_LEARNER.format(hidden=HIDDEN))
    script.chmod(0o755)
    run = work / f"run-{noise_fraction}-{time.monotonic_ns()}"
    command = [
        str(anf), "train", "--task", "HalfCheetah-v3", "--noise-fraction", str(noise_fraction),
        "--algorithm", "SAC", "--actors", "1", "--random-steps", "1000", "--steps", "2500",
        "--replay-ratio", "8", "--eval-every", "2500", "--eval-episodes", "1",
        "--learner-bin", str(script), "--run-dir", str(run),
    ]  # fmt: skip
    result = subprocess.run(pinned(core, command), capture_output=True, text=True, check=False)
    if result.returncode != 0:
        sys.exit(f"anf train failed:\n{result.stderr}")
    lines = (run / "logs" / "learner.log").read_text().splitlines()
    summary: dict[str, Any] = [json.loads(x) for x in lines if '"learner_summary"' in x][-1]
    updates, seconds = summary["this_process"]["updates"], summary["seconds"]
    shutil.rmtree(run)
    return float(seconds) / float(updates) * 1e6


class _Batch:
    def __init__(self, batch: int, obs_dim: int, action_dim: int) -> None:
        rng = np.random.default_rng(0)
        self.obs = tuple(rng.normal(size=(batch, obs_dim)).astype(np.float32) for _ in range(3))
        self.next_obs = tuple(rng.normal(size=(batch, obs_dim)).astype(np.float32) for _ in range(2))
        self.action = rng.uniform(-1, 1, size=(batch, action_dim)).astype(np.float32)
        self.reward = rng.normal(size=batch).astype(np.float32)
        self.terminated = np.zeros(batch, np.float32)


def torch_us_per_update(obs_dim: int, cores: int | str, updates: int = 300, threads: int = 1) -> float | None:
    """The example's SAC update alone on a fixed batch, in a child process pinned to ``cores``
    (a ``taskset`` list) with ``threads`` torch threads: microseconds (None without torch)."""
    code = f"""
import sys, time, runpy
sys.path.insert(0, {str(Path(__file__).parent)!r})
import numpy as np
from bench_learner_end import _Batch
sac_class = runpy.run_path({str(Path(__file__).parent / "torch_sac_learner.py")!r})["TorchSac"]
agent = {{"variant": {{"algorithm": "Sac", "topology": {{"kind": "dense"}}}},
          "topology_period": 1000, "drop_fraction": 0.05,
          "temperature": {{"kind": "fixed", "alpha": 0.2}}, "discount": 0.99,
          "tau": 0.005, "hidden": [{HIDDEN}, {HIDDEN}], "lr": 1e-3, "weight_decay": 2e-4}}
setup = {{"obs_dim": {obs_dim}, "action_dim": 6, "action_low": np.full(6, -1.0), "action_high": np.full(6, 1.0),
          "seed": 0, "config": {{"agent": agent}}}}
sac = sac_class(setup, "cpu", {threads})
batch = _Batch(100, {obs_dim}, 6)
for _ in range(50):
    sac.update(batch)
t = time.perf_counter()
for _ in range({updates}):
    sac.update(batch)
print((time.perf_counter() - t) / {updates} * 1e6)
"""
    try:
        import torch  # noqa: F401
    except ImportError:
        return None
    result = subprocess.run(pinned(cores, [sys.executable, "-c", code]), capture_output=True, text=True, check=True)
    return float(result.stdout.strip())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--core", type=int, default=1)
    parser.add_argument("--noise-fractions", type=float, nargs="+", default=[0.9, 0.98])
    parser.add_argument("--anf", type=Path, default=REPO / "target" / "release" / "anf")
    args = parser.parse_args()
    original = 17  # HalfCheetah's features
    with tempfile.TemporaryDirectory() as work:
        for round_ in range(1, args.rounds + 1):
            for nf in args.noise_fractions:
                obs_dim = round(original / (1 - nf))
                end = end_us_per_update(args.anf, nf, args.core, Path(work))
                torch_us = torch_us_per_update(obs_dim, args.core)
                share = f"{end / torch_us:.1%} of a PyTorch SAC update ({torch_us:,.0f} us)" if torch_us else "no torch"
                print(f"round {round_}, n_f {nf} ({obs_dim} features): the end {end:,.0f} us per update, {share}")


if __name__ == "__main__":
    main()
