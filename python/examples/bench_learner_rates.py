#!/usr/bin/env python3
"""Updates per second of the PyTorch example learner against anf's Rust SAC and the authors'
PyTorch SAC, on 1 and 2 threads, interleaved in rounds; printed, not asserted.

Dense SAC, HalfCheetah at n_f 0.9 (170 features), batch 100, two 256-unit hidden layers. Each
round measures, for 1 thread (``taskset -c 1``) and then 2 (``taskset -c 0,1``):

- ``update``: one update alone, in a loop. anf's Rust SAC: ``anf bench learner --algorithms SAC``
  (its ``update/s`` column; ``with replay/s`` also samples a noisy batch first). The example:
  ``TorchSac.update`` on a fixed batch of the run's shapes. The authors': their
  ``SAC.update_parameters`` (``bench_authors_sac.py``), which also samples their replay memory
  and draws the noise features inside the networks' forward passes: it is closest to ``with
  replay``.
- ``run``: what a user sees, ``anf train`` at replay ratio 8 (one env step per 8 updates, 1
  actor, 2,400 updates after 1,000 random steps) with anf's Rust learner and with the example
  as ``--learner-bin``: this process's updates over the seconds from its first transition to
  its last (``learner_summary``), the random phase included, so slightly below the training
  rate.

Usage: ``python bench_learner_rates.py [--rounds 3] [--authors DIR]`` with an interpreter that
has torch and the ``anf`` wheel, from a checkout whose ``target/release/anf`` is built
(``--authors``: a checkout of bramgrooten/automatic-noise-filtering; without it their rate is
not measured).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from bench_learner_end import torch_us_per_update

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
NOISE_FRACTION = 0.9
OBS_DIM = 170
CORES = {1: "1", 2: "0,1"}


def pinned(threads: int, command: list[str]) -> list[str]:
    return ["taskset", "-c", CORES[threads], *command] if shutil.which("taskset") else command


def run(threads: int, command: list[str], env: dict[str, str] | None = None) -> str:
    result = subprocess.run(
        pinned(threads, command), capture_output=True, text=True, check=False, env={**os.environ, **(env or {})}
    )
    if result.returncode != 0:
        sys.exit(f"{' '.join(command)} failed:\n{result.stderr}")
    return result.stdout + result.stderr


def rust_update(anf: Path, threads: int, seconds: float) -> tuple[float, float]:
    """anf's SAC at n_f 0.9: (update/s, with replay/s)."""
    out = run(threads, [str(anf), "bench", "learner", "--algorithms", "SAC", "--seconds", str(seconds)],
              {"RAYON_NUM_THREADS": str(threads)})  # fmt: skip
    row = re.search(r"^SAC\s+HalfCheetah\s+0\.9\s+170\s+\S+\s+(\S+)\s+\S+\s+\S+\s+(\S+)", out, re.M)
    if row is None:
        sys.exit(f"no SAC HalfCheetah 0.9 row in:\n{out}")
    return float(row[1]), float(row[2])


def torch_update(threads: int, updates: int) -> float:
    """The example's ``TorchSac.update`` alone on a fixed batch: updates/s."""
    micros = torch_us_per_update(OBS_DIM, CORES[threads], updates, threads)
    if micros is None:
        sys.exit("torch is not importable here")
    return 1e6 / micros


def authors_update(authors: Path, threads: int, updates: int) -> float:
    """The authors' ``SAC.update_parameters``: updates/s (the mean of one round)."""
    out = run(threads, [sys.executable, str(HERE / "bench_authors_sac.py"), "--authors", str(authors),
                        "--threads", str(threads), "--updates", str(updates), "--rounds", "1",
                        "--noise-fraction", str(NOISE_FRACTION)])  # fmt: skip
    rates = re.findall(r"round \d+: ([0-9.]+) updates/s", out)
    if not rates:
        sys.exit(f"no rate in the authors' benchmark output:\n{out}")
    return float(rates[-1])


def train_run(anf: Path, threads: int, work: Path, torch_learner: bool) -> float:
    """``anf train`` at replay ratio 8, anf's learner or the example's: updates/s."""
    tag = f"{'torch' if torch_learner else 'rust'}-{threads}"
    run_dir = work / f"run-{tag}"
    shutil.rmtree(run_dir, ignore_errors=True)
    command = [
        str(anf), "train", "--task", "HalfCheetah-v3", "--noise-fraction", str(NOISE_FRACTION),
        "--algorithm", "SAC", "--actors", "1", "--random-steps", "1000", "--steps", "300",
        "--replay-ratio", "8", "--eval-every", "300", "--eval-episodes", "1", "--run-dir", str(run_dir),
    ]  # fmt: skip
    if torch_learner:
        script = work / f"torch-learner-{threads}"
        example = HERE / "torch_sac_learner.py"
        script.write_text(
            f"#!{sys.executable}\nimport runpy, sys\n"
            f"sys.argv += ['--device', 'cpu', '--threads', '{threads}']\n"
            f"runpy.run_path({str(example)!r}, run_name='__main__')\n"
        )
        script.chmod(0o755)
        command += ["--learner-bin", str(script)]
    run(threads, command, {"RAYON_NUM_THREADS": str(threads)})
    lines = (run_dir / "logs" / "learner.log").read_text().splitlines()
    summary: dict[str, Any] = [json.loads(x) for x in lines if '"learner_summary"' in x][-1]
    return float(summary["this_process"]["updates"]) / float(summary["seconds"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=3.0, help="anf bench learner's seconds per case")
    parser.add_argument("--updates", type=int, default=300, help="timed updates of each PyTorch loop")
    parser.add_argument("--authors", type=Path, help="a checkout of the authors' repository")
    parser.add_argument("--no-runs", action="store_true", help="only the update loops, no anf train runs")
    parser.add_argument("--anf", type=Path, default=REPO / "target" / "release" / "anf")
    args = parser.parse_args()
    import torch

    print(f"torch {torch.__version__}; SAC, HalfCheetah n_f {NOISE_FRACTION} ({OBS_DIM} features), batch 100, 256-256")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for r in range(1, args.rounds + 1):
            for threads in (1, 2):
                rust, rust_replay = rust_update(args.anf, threads, args.seconds)
                figures = [f"anf Rust update {rust:.1f} (with replay {rust_replay:.1f})"]
                figures.append(f"example update {torch_update(threads, args.updates):.1f}")
                if args.authors is not None:
                    figures.append(f"authors' update {authors_update(args.authors, threads, args.updates):.1f}")
                if not args.no_runs:
                    figures.append(f"anf train: Rust {train_run(args.anf, threads, work, False):.1f}")
                    figures.append(f"example {train_run(args.anf, threads, work, True):.1f}")
                print(f"round {r}, {threads} thread(s), updates/s: " + "; ".join(figures), flush=True)


if __name__ == "__main__":
    main()
