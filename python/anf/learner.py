"""Your own learner as the learner process of an anf run.

A script that calls :func:`run` is a learner binary: ``anf train --learner-bin my_learner.py``
starts it with the arguments ``anf-learner`` gets (``--run-dir``, ``--run-id``, ``--resume``).
anf's learner process then runs as always, in Rust: it takes in the actors' transitions (shared
memory, or zenoh from other hosts), keeps them in anf's replay buffer with anf's noise, owes
floor(training transitions x R) updates, publishes params to the actors, writes evaluation
points, ``metrics.csv`` and checkpoints, and does flow control. Only the gradient math is
yours: it calls your :class:`Trainer`'s ``update`` each time an update is owed, and
``policy()`` whenever the actors or an evaluation point need the actor network; :func:`log`
adds your own scalars to ``metrics.csv`` and TensorBoard.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, TypedDict

import numpy as np
import numpy.typing as npt

from anf import _anf

Batch = _anf.SampleBatch
"""One sampled minibatch (``obs``, ``next_obs``, ``action``, ``reward``, ``terminated``).

Its arrays are float32 views of memory anf fills again before every ``update``: nothing is
allocated per update, ``torch.from_numpy`` takes them without a copy, and a value to keep past
the call must be copied. ``obs`` is a tuple of ``(batch, obs_dim)`` arrays, one per forward
pass of an update (anf's fresh-per-forward noise: 0 the critics' TD step, 1 the actor, 2 the
critics on the actor's actions); ``next_obs`` likewise (0 the target actor, 1 the target
critics). With noise stored in the replay buffer there is one of each.
"""


class DenseLayer(TypedDict):
    """A dense layer as ``torch.nn.Linear`` holds it."""

    weight: npt.ArrayLike
    """``(n_out, n_in)``."""
    bias: npt.ArrayLike
    """``(n_out,)``."""


class SparseLayer(TypedDict):
    """A sparse layer in torch's COO layout (ANF's input layer)."""

    indices: npt.ArrayLike
    """``(2, nnz)`` integer (output, input) pairs."""
    values: npt.ArrayLike
    """``(nnz,)`` weights."""
    shape: tuple[int, int]
    """``(n_out, n_in)``."""
    bias: npt.ArrayLike
    """``(n_out,)``."""


class PolicyParams(TypedDict):
    """The actor network anf's actors act with: ReLU between layers, the last one linear."""

    head: str
    """``"tanh_gaussian"`` (SAC: the last layer outputs ``[mean | log_std]``, log_std clamped
    to [-20, 2]) or ``"deterministic_tanh"`` (TD3); actions are ``tanh`` scaled to the action
    box."""
    layers: list[DenseLayer | SparseLayer]
    """Input layer first; its input is the noisy observation (``obs_dim`` wide)."""


class Setup(TypedDict):
    """What the run is, as the learner is made for it."""

    original_dim: int
    obs_dim: int
    """Features of the noisy observation (original and noise features)."""
    action_dim: int
    action_low: npt.NDArray[np.float64]
    action_high: npt.NDArray[np.float64]
    batch_size: int
    obs_passes: int
    next_obs_passes: int
    seed: int
    config: dict[str, Any]
    """The run's ``config.json``."""


class Trainer(Protocol):
    """What your learner provides."""

    def update(self, batch: Batch) -> Mapping[str, float] | None:
        """One update from ``batch``; may return metrics for ``metrics.csv`` (``qf1_loss``,
        ``qf2_loss``, ``qf1_mean``, ``qf2_mean``, ``actor_loss``, ``alpha``, ``log_prob``)."""
        ...

    def policy(self) -> PolicyParams:
        """The actor network now, as numpy arrays (or anything ``numpy.asarray`` takes)."""
        ...

    def state(self) -> bytes:
        """Everything your learner needs to go on after a kill (networks, optimisers, random
        state), for ``checkpoint.bin``; anf keeps its replay, counters and streams itself."""
        ...

    def load_state(self, data: bytes) -> None:
        """Restores what ``state()`` returned (called once, after the factory, on ``--resume``)."""
        ...


def log(**scalars: float) -> None:
    """Adds your scalars to the metrics row being built: ``metrics.csv`` gets a column
    ``user/<name>`` for each (TensorBoard: ``learner/user/<name>``), holding the mean of the
    values logged over the row's block of updates (the config's ``log_every``: 1,000), empty in
    a block that logged none.

    Call it from ``update`` (any number of times, with any of your names). The first row fixes
    the columns: a name first logged later stops the run naming the file's columns. Names are
    letters, digits and ``_``; values anything ``float()`` takes (a float, a numpy scalar, a
    0-d tensor: on a GPU that waits for the device, so log what you have on the host anyway)."""
    _anf.log_scalars(**scalars)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The arguments ``anf train`` gives a learner binary."""
    parser = argparse.ArgumentParser(description="A learner of an anf run (started by anf train --learner-bin).")
    parser.add_argument("--run-dir", required=True, help="the run folder (holds config.json)")
    parser.add_argument("--run-id", required=True, help="the run's id (its shared-memory namespace)")
    parser.add_argument("--resume", action="store_true", help="continue from the run folder's checkpoint.bin")
    args, _ = parser.parse_known_args(argv)
    return args


def run(make_trainer: Callable[[Setup], Trainer], argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Runs the learner process of the run ``anf train`` started this script for, with the
    trainer ``make_trainer(setup)`` returns; returns the learner's summary (transitions,
    rejected, updates, completed). An exception of your trainer ends the run and is raised
    here as it was (the launcher names this process's log)."""
    args = parse_args(argv)
    report: dict[str, Any] = _anf.run_learner(args.run_dir, args.run_id, args.resume, make_trainer)
    return report
