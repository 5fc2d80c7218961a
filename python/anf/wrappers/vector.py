"""anf's noise over any gymnasium vector environment with a flat ``Box`` observation space."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from anf import _seeding
from anf._types import PathLike
from anf.wrappers._common import flat_box_dim, noise_streams

#: What happened to one env before its observation (``NoiseStreams.observe_all``).
KEEP, STEP, RESET = 0, 1, 2

__all__ = ["NoisyObservation"]


class NoisyObservation(gym.vector.VectorWrapper):
    """:class:`anf.wrappers.NoisyObservation` for a vector env: env ``i`` gets the noise that
    the single wrapper over env ``i`` would, in any of gymnasium's autoreset modes (read from
    ``env.metadata["autoreset_mode"]``; SAME_STEP's ``info["final_obs"]`` get noise as well).

    ``reset(seed=s)`` seeds env ``i``'s noise stream with ``s + i``, as the vector env seeds its
    envs.
    """

    def __init__(
        self,
        env: gym.vector.VectorEnv[Any, Any, Any],
        noise_fraction: float,
        *,
        noise_mean: float | None = None,
        noise_std: float | None = None,
        permute_every: int | None = None,
        noise_histograms: PathLike | None = None,
        permutation_seed: int = 0,
        actor_id: int = 0,
    ) -> None:
        original_dim = flat_box_dim(env.single_observation_space, "anf.wrappers.vector.NoisyObservation")
        super().__init__(env)
        self._mode = AutoresetMode(env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP))
        self._streams = noise_streams(
            original_dim,
            env.num_envs,
            noise_fraction,
            noise_mean,
            noise_std,
            permute_every,
            noise_histograms,
            permutation_seed,
            actor_id,
        )
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(self._streams.noisy_dim,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, env.num_envs)
        self._autoreset = np.zeros(env.num_envs, dtype=np.bool_)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Resets the envs (those of ``options["reset_mask"]``); their observations with noise."""
        mask = _seeding.reset_mask(options, self.num_envs)
        seeds = _seeding.per_env_seeds(seed, self.num_envs)
        # gymnasium's vector envs take a list of seeds too, which VectorEnv's annotation omits.
        obs, info = self.env.reset(seed=seed, options=options)  # type: ignore[arg-type]
        for i in map(int, np.flatnonzero(mask)):
            env_seed = seeds[i]
            if env_seed is not None:
                self._streams.reseed(i, env_seed)
            elif not self._streams.seeded(i):
                self._streams.reseed(i, _seeding.fresh_seed())
        self._autoreset[mask] = False
        events = np.where(mask, RESET, KEEP).tolist()
        return self._streams.observe_all(obs, events), info

    def step(
        self, actions: Any
    ) -> tuple[NDArray[np.float32], NDArray[Any], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """Steps the envs; their observations (and SAME_STEP's final ones) with noise."""
        obs, rewards, terminated, truncated, info = self.env.step(actions)
        if self._mode == AutoresetMode.NEXT_STEP:
            events = np.where(self._autoreset, RESET, STEP)
            self._autoreset = np.logical_or(terminated, truncated)
        elif self._mode == AutoresetMode.SAME_STEP and "final_obs" in info:
            ended = info["_final_obs"]
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(ended):
                final_obs[i] = self._streams.observe(int(i), info["final_obs"][i], False)
            info = {**info, "final_obs": final_obs}
            events = np.where(ended, RESET, STEP)
        else:
            events = np.full(self.num_envs, STEP)
        return self._streams.observe_all(obs, events.tolist()), rewards, terminated, truncated, info
