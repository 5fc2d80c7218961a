"""scripts/check-run-rows.py on a real run of anf: complete, then with a row doubled and one missing,
and with its connectivity log gzipped or gone."""

from __future__ import annotations

import gzip
import json
import shutil
import subprocess
import sys
from pathlib import Path

from conftest import REPO, run_anf

SCRIPT = REPO / "scripts" / "check-run-rows.py"


def check(run: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(SCRIPT), str(run)], capture_output=True, text=True, timeout=60, check=False
    )


def test_every_row_once_passes_and_a_doubled_or_missing_row_fails(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run_anf(
        "train-local", "--task", "Hopper-v3", "--noise-fraction", "0.9", "--algorithm", "ANF-SAC",
        "--random-steps", "300", "--steps", "2000", "--eval-every", "1000", "--eval-episodes", "1",
        "--seed", "5", "--replay-capacity", "5000", "--run-dir", str(run),
    )  # fmt: skip
    state = run / "run_state.json"
    if not state.exists():
        # train-local keeps no run state: the script then checks up to the newest rows.
        state.write_text(json.dumps({"phase": "finished", "launches": [{"run_id": "r1"}]}))
    complete = check(run)
    assert complete.returncode == 0, complete.stdout + complete.stderr
    assert "every row is there exactly once" in complete.stdout
    assert "3 eval rows" in complete.stdout and "2 metrics rows" in complete.stdout, complete.stdout

    metrics = (run / "metrics.csv").read_text().splitlines(keepends=True)
    (run / "metrics.csv").write_text("".join([*metrics, metrics[-1]]))
    doubled = check(run)
    assert doubled.returncode == 1 and "metrics.csv: doubled rows at [2000]" in doubled.stdout, doubled.stdout

    (run / "metrics.csv").write_text("".join(metrics))
    evals = (run / "eval.csv").read_text().splitlines(keepends=True)
    (run / "eval.csv").write_text("".join(evals[:3]))
    missing = check(run)
    assert missing.returncode == 1, missing.stdout
    assert "eval.csv: 1 rows missing, the first at 2000" in missing.stdout, missing.stdout

    (run / "eval.csv").write_text("".join(evals))
    # 2000 updates of ANF-SAC, topology period 1000: updates 0, 1000 and 2000 for actor, critic1 and critic2.
    assert "9 connectivity rows" in check(run).stdout
    connectivity = run / "connectivity.csv"
    with connectivity.open("rb") as plain, gzip.open(run / "connectivity.csv.gz", "wb") as packed:
        shutil.copyfileobj(plain, packed)
    connectivity.unlink()
    gzipped = check(run)
    assert gzipped.returncode == 0 and "9 connectivity rows" in gzipped.stdout, gzipped.stdout
    (run / "connectivity.csv.gz").unlink()
    gone = check(run)
    assert gone.returncode == 1, gone.stdout
    assert "connectivity.csv: no rows, though the topology evolves" in gone.stdout, gone.stdout
