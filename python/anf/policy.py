"""Policies of anf runs, acting from Python as anf's actors act."""

from __future__ import annotations

import os
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from anf import _anf, _seeding
from anf._types import PathLike


class Policy:
    """A policy file of an anf run (``runs/X/final_policy.bin``, or an evaluation point's
    ``runs/X/policies/policy-N.bin``): the actor network with its head and action box.

    ``policy(obs)`` gives the action anf's actors would take on ``obs``, bit for bit: each row
    goes through the same network code, as float32 (float64 observations are rounded, as anf's
    actors round the task's features).

    Load it with :meth:`Policy.load`.
    """

    def __init__(self, core: _anf.Policy) -> None:
        self._core = core

    @classmethod
    def load(cls, path: PathLike, *, exploration_noise: float | None = None, seed: int | None = None) -> Policy:
        """Reads and checks a policy file.

        Args:
            path: The policy file.
            exploration_noise: TD3's exploration noise (a fraction of the action bound); by
                default the run's, from the ``config.json`` beside the file, else 0.1.
            seed: Seeds the stream sampled actions draw from (default: a fresh one).

        The action box is the run's task's (from ``config.json``), else the file's float32 one.
        """
        seed = _seeding.fresh_seed() if seed is None else seed
        return cls(_anf.Policy.load(os.fspath(path), exploration_noise, seed))

    def __call__(self, obs: ArrayLike, *, deterministic: bool = True) -> NDArray[np.float64]:
        """The action for ``obs`` (shape ``(obs_dim,)``), or one per row of a batch
        ``(batch, obs_dim)``.

        ``deterministic=True`` is the evaluation action (SAC: ``tanh`` of the mean; TD3: the
        network's action); ``False`` explores as anf's actors do (SAC samples its Gaussian, TD3
        adds clipped Gaussian noise), drawing from the policy's own stream.
        """
        return self._core.act(obs, deterministic)

    def seed(self, seed: int) -> None:
        """Restarts the stream exploring actions draw from."""
        self._core.seed(seed)

    @property
    def obs_dim(self) -> int:
        """Features of the observations it takes."""
        return self._core.obs_dim

    @property
    def action_dim(self) -> int:
        """Values of each action."""
        return self._core.action_dim

    @property
    def head(self) -> Literal["gaussian", "deterministic"]:
        """``"gaussian"`` (SAC) or ``"deterministic"`` (TD3)."""
        return self._core.head

    @property
    def policy_version(self) -> int:
        """The learner's update count when these params were taken."""
        return self._core.policy_version

    @property
    def exploration_noise(self) -> float | None:
        """TD3's exploration noise; None for SAC, which explores by sampling."""
        return self._core.exploration_noise

    @property
    def action_low(self) -> NDArray[np.float64]:
        """The action box's lower bounds."""
        return np.asarray(self._core.action_low)

    @property
    def action_high(self) -> NDArray[np.float64]:
        """The action box's upper bounds."""
        return np.asarray(self._core.action_high)

    def __repr__(self) -> str:
        return (
            f"anf.Policy(head={self.head!r}, obs_dim={self.obs_dim}, action_dim={self.action_dim}, "
            f"policy_version={self.policy_version})"
        )
