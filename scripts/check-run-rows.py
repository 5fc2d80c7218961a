#!/usr/bin/env python3
"""Check that every row of a run's logs is there exactly once, and say how the run went.

For each run folder given (or each run under an experiment folder), from its
``config.json``:

- ``metrics.csv``: one row every ``log_every`` updates, from ``log_every`` on;
- ``eval.csv``: one row per evaluation point (0, ``eval_every``, ...), in order;
- ``connectivity.csv`` (or ``connectivity.csv.gz``, as docs/results keeps it):
  one row per (network, layer) every ``topology_period`` updates, from update 0,
  for a topology that evolves (ANF, DS, Sparser-ANF), which must have some;
  only update 0's for a dense or static one.

A finished run (``run_state.json`` says ``finished``) must have them all; a
running one, all up to its newest row. It prints, per run, the rows, the
resumes (launches after the first), the wall time and the mean updates per
second from ``metrics.csv``, and exits 1 if any row is missing or doubled.

Usage: ``scripts/check-run-rows.py RUN_OR_EXPERIMENT_DIR...`` (standard library only).
"""

from __future__ import annotations

import csv
import gzip
import json
import sys
from collections import defaultdict
from fractions import Fraction
from pathlib import Path


def rows(path: Path) -> list[dict[str, str]]:
    """The rows of a CSV file, or of its gzipped copy beside it (none if neither exists)."""
    if path.exists():
        with path.open(newline="") as f:
            return list(csv.DictReader(f))
    packed = path.with_name(path.name + ".gz")
    if packed.exists():
        with gzip.open(packed, "rt", newline="") as f:
            return list(csv.DictReader(f))
    return []


def expect_sequence(name: str, seen: list[int], step: int, first: int, last: int | None) -> list[str]:
    """Problems of ``seen`` against ``first, first + step, ...`` (up to ``last``, or its newest)."""
    problems = []
    doubled = sorted({v for v in seen if seen.count(v) > 1})
    if doubled:
        problems.append(f"{name}: doubled rows at {doubled[:5]}{' ...' if len(doubled) > 5 else ''}")
    end = last if last is not None else (max(seen) if seen else first - step)
    wanted = list(range(first, end + 1, step)) if end >= first else []
    missing = sorted(set(wanted) - set(seen))
    if missing:
        problems.append(f"{name}: {len(missing)} rows missing, the first at {missing[0]}")
    extra = sorted(set(seen) - set(wanted))
    if extra:
        problems.append(f"{name}: rows off the schedule at {extra[:5]}")
    if seen != sorted(seen):
        problems.append(f"{name}: rows out of order")
    return problems


def check_run(run: Path) -> bool:
    """Checks one run folder; prints what it found. Returns whether every row is there once."""
    config = json.loads((run / "config.json").read_text())
    state_path = run / "run_state.json"
    state = json.loads(state_path.read_text()) if state_path.exists() else {}
    finished = state.get("phase") == "finished"
    ratio = Fraction(str(config.get("replay_ratio", "1")))
    total_updates = int(config["train_steps"] * ratio)
    log_every = int(config["log_every"])
    problems: list[str] = []

    metrics = rows(run / "metrics.csv")
    updates = [int(r["update"]) for r in metrics]
    last = total_updates // log_every * log_every if finished else None
    problems += expect_sequence("metrics.csv", updates, log_every, log_every, last)

    evals = [int(r["train_step"]) for r in rows(run / "eval.csv")]
    every = int(config["eval_every"])
    last_eval = config["train_steps"] // every * every if finished else None
    problems += expect_sequence("eval.csv", evals, every, 0, last_eval)

    evolves = config["agent"]["variant"]["topology"]["kind"] not in ("dense", "static_anf")
    period = int(config["agent"].get("topology_period", 0)) if evolves else 0
    by_layer: dict[tuple[str, str], list[int]] = defaultdict(list)
    for r in rows(run / "connectivity.csv"):
        by_layer[(r["network"], r["layer"])].append(int(r["update"]))
    if evolves and metrics and not by_layer:
        problems.append("connectivity.csv: no rows, though the topology evolves (the file is missing or empty)")
    for (network, layer), seen in sorted(by_layer.items()):
        name = f"connectivity.csv {network}/{layer}"
        if period:
            last_topology = total_updates // period * period if finished else None
            problems += expect_sequence(name, seen, period, 0, last_topology)
        else:
            problems += expect_sequence(name, seen, 1, 0, 0)

    resumes = max(len(state.get("launches", [])) - 1, 0)
    wall = float(metrics[-1]["wall_seconds"]) if metrics else 0.0
    rate = updates[-1] / wall if metrics and wall > 0 else 0.0
    print(
        f"{run}: {state.get('phase', 'no run state')}, {len(metrics)} metrics rows, {len(evals)} eval rows, "
        f"{sum(len(v) for v in by_layer.values())} connectivity rows; {resumes} resumes; "
        f"wall {wall / 3600:.2f} h, {rate:.1f} updates/s"
    )
    for problem in problems:
        print(f"  {problem}")
    if not problems:
        print("  every row is there exactly once")
    return not problems


def runs_in(path: Path) -> list[Path]:
    """The run folders at or under ``path`` (a folder with a config.json is a run)."""
    if (path / "config.json").exists():
        return [path]
    return sorted(p.parent for p in path.rglob("config.json") if (p.parent / "eval.csv").exists())


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__.strip().splitlines()[-1], file=sys.stderr)
        return 2
    found = [run for arg in argv for run in runs_in(Path(arg))]
    if not found:
        print(f"no run folder (with config.json and eval.csv) in {' '.join(argv)}", file=sys.stderr)
        return 2
    ok = [check_run(run) for run in found]
    return 0 if all(ok) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
