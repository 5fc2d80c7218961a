"""Shared fixtures: the checkout's paths, anf's CLI, and a printed seed for randomised tests."""

from __future__ import annotations

import json
import os
import random
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
FIXTURES = REPO / "tests" / "fixtures" / "gym"


def anf_binary() -> Path:
    """The release build of ``anf`` (scripts/setup.sh builds it), or ``$ANF_BIN``."""
    return Path(os.environ.get("ANF_BIN", REPO / "target" / "release" / "anf"))


def run_anf(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Runs anf's CLI; fails the test with its stderr if it fails."""
    result = subprocess.run(
        [str(anf_binary()), *args], capture_output=True, text=True, cwd=cwd, timeout=600, check=False
    )
    assert result.returncode == 0, f"anf {' '.join(args)} failed:\n{result.stderr}"
    return result


def events(log: Path, name: str) -> list[dict[str, object]]:
    """The JSON event lines named ``name`` in a process's log (``runconfig::log_event``)."""
    lines = [line for line in log.read_text().splitlines() if line.startswith("{")]
    return [e for e in map(json.loads, lines) if e.get("event") == name]


def run_pids(run: Path) -> list[int]:
    """Pids of every process that names ``run`` among its arguments."""
    pids = []
    for proc in Path("/proc").iterdir():
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0") if proc.name.isdigit() else []
        except OSError:
            continue
        if str(run).encode() in argv:
            pids.append(int(proc.name))
    return pids


def wait_until(what: str, done: Callable[[], bool], launcher: subprocess.Popen[str]) -> None:
    """Waits up to 300 s for ``done()``, failing at once if ``launcher`` exits first."""
    deadline = time.monotonic() + 300
    while not done():
        assert time.monotonic() < deadline, f"{what}: not within 300 s"
        assert launcher.poll() is None, launcher.communicate()
        time.sleep(0.05)


@pytest.fixture
def seed() -> int:
    """A random seed (or ``$ANF_TEST_SEED``), printed so that a failure can be replayed."""
    value = int(os.environ.get("ANF_TEST_SEED", random.randrange(2**32)))
    print(f"seed {value} (replay with ANF_TEST_SEED={value})")
    return value


class Episode:
    """One episode recorded from gymnasium 1.4.0 on MuJoCo 2.2.2 (scripts/record_gym_fixtures.py)."""

    def __init__(self, stem: Path) -> None:
        self.name = stem.name
        self.meta = json.loads(stem.with_suffix(".meta.json").read_text())
        self.init = json.loads(stem.with_suffix(".init.json").read_text())
        self.actions = [
            np.array([float(v) for v in line.split()])
            for line in stem.with_suffix(".actions.txt").read_text().splitlines()
            if line.strip()
        ]
        self.steps = [json.loads(line) for line in stem.with_suffix(".expected.jsonl").read_text().splitlines()]
        self.init_path = stem.with_suffix(".init.json")
        self.actions_path = stem.with_suffix(".actions.txt")


def recorded_episodes() -> list[Episode]:
    """The eight recorded episodes, two per task."""
    stems = sorted({p.name.split(".")[0] for p in FIXTURES.glob("*.meta.json")})
    return [Episode(FIXTURES / stem) for stem in stems]
