"""anf's noise over any gymnasium environment with a flat ``Box`` observation space.

:class:`NoisyObservation` wraps one env; :class:`anf.wrappers.vector.NoisyObservation` a vector
env. The noise features and permutations come from anf's ``noise`` crate: over one of anf's own
tasks (``anf.make(task)``) the wrapper gives the bits ``anf.make(task, noise_fraction=...)`` gives.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from anf import _seeding
from anf._types import PathLike
from anf.wrappers import vector
from anf.wrappers._common import flat_box_dim, noise_streams

__all__ = ["NoisyObservation", "vector"]


class NoisyObservation(gym.Wrapper[NDArray[np.float32], Any, Any, Any], gym.utils.RecordConstructorArgs):
    """An extremely noisy environment (ENE / PENE) over ``env``: every observation padded with
    noise features until they are ``noise_fraction`` of it, as float32, and (PENE) all features
    moved by a new permutation every ``permute_every`` steps of the env, from the next episode on.

    ``reset(seed=s)`` seeds the noise stream with ``s`` as well (the stream of anf's actor
    ``actor_id`` of a run with seed ``s``); without a seed ever given it takes a fresh one. The
    other arguments are :class:`anf.AnfEnv`'s.
    """

    def __init__(
        self,
        env: gym.Env[Any, Any],
        noise_fraction: float,
        *,
        noise_mean: float | None = None,
        noise_std: float | None = None,
        permute_every: int | None = None,
        noise_histograms: PathLike | None = None,
        permutation_seed: int = 0,
        actor_id: int = 0,
    ) -> None:
        original_dim = flat_box_dim(env.observation_space, "NoisyObservation")
        gym.utils.RecordConstructorArgs.__init__(
            self,
            noise_fraction=noise_fraction,
            noise_mean=noise_mean,
            noise_std=noise_std,
            permute_every=permute_every,
            noise_histograms=noise_histograms,
            permutation_seed=permutation_seed,
            actor_id=actor_id,
        )
        gym.Wrapper.__init__(self, env)
        self._streams = noise_streams(
            original_dim,
            1,
            noise_fraction,
            noise_mean,
            noise_std,
            permute_every,
            noise_histograms,
            permutation_seed,
            actor_id,
        )
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(self._streams.noisy_dim,), dtype=np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Resets ``env``; the first observation with its noise features."""
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._streams.reseed(0, seed)
        elif not self._streams.seeded(0):
            self._streams.reseed(0, _seeding.fresh_seed())
        return self._streams.observe(0, obs, True), info

    def step(self, action: Any) -> tuple[NDArray[np.float32], SupportsFloat, bool, bool, dict[str, Any]]:
        """Steps ``env``; the observation with its noise features."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._streams.observe(0, obs, False), reward, terminated, truncated, info
