"""Feature histograms of an env of your own, the input of imitated noise (``--noise-histograms``).

``anf env histogram --env ENTRY ...`` runs ``python -m anf.histogram SPEC ...`` with the env's
spec as the launcher's probe read it (``anf.envspec``). The env is stepped by anf's recorder in
Rust, as anf's tasks are (``tasks::record_env_histograms``); the file names the env, so a run on
another env refuses it.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from anf import _anf


def main(argv: Sequence[str] | None = None) -> int:
    """Records the histograms ``argv`` asks for; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("spec", help="the env's spec as JSON (config.json's task.python)")
    parser.add_argument("--policy", choices=["random", "zero"], default="random")
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--bins", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    try:
        _anf.record_histograms(args.spec, args.policy, args.steps, args.bins, args.seed, args.out)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
