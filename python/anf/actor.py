"""The actor process of a run on an env of your own: ``python -m anf.actor ARGS``.

``anf train --env python:MODULE:CALLABLE`` (or ``gym:ID``) starts these instead of ``anf-actor``,
with the same arguments (``--run-dir``, ``--run-id``, ``--actor-id``, ``--generation``,
``--eval``, ``--resume``, ``--replaces``, ``--connect``...). The process is anf's actor: the
transport, the flow control, the policy, the noise features and the logs are Rust; only the
env's ``reset`` and ``step`` run in Python, made in this process by
:func:`anf.envspec.make_env` from the run's ``config.json``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from anf import _anf


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the actor process ``argv`` names; returns its exit status."""
    return _anf.run_actor(list(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
