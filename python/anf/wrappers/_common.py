"""What the single and the vector noise wrapper share."""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
from gymnasium import spaces

from anf import _anf
from anf._types import PathLike


def flat_box_dim(space: gym.Space[Any], what: str) -> int:
    """The feature count of a flat ``Box`` space; anything else is refused naming the space."""
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise TypeError(
            f"{what} needs a flat Box observation space (shape (n,)), got {space}: "
            "flatten it first (gymnasium.wrappers.FlattenObservation)"
        )
    return int(space.shape[0])


def noise_streams(
    original_dim: int,
    num_envs: int,
    noise_fraction: float,
    noise_mean: float | None,
    noise_std: float | None,
    permute_every: int | None,
    noise_histograms: PathLike | None,
    permutation_seed: int,
    actor_id: int,
) -> _anf.NoiseStreams:
    """The native noise streams of one wrapper."""
    return _anf.NoiseStreams(
        original_dim,
        num_envs,
        float(noise_fraction),
        None if noise_mean is None else float(noise_mean),
        None if noise_std is None else float(noise_std),
        permute_every,
        None if noise_histograms is None else os.fspath(noise_histograms),
        permutation_seed,
        actor_id,
    )
