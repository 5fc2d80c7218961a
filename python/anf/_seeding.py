"""Seeds the package draws when the user gives none."""

from __future__ import annotations

import numpy as np


def fresh_seed() -> int:
    """A 64-bit seed from the operating system's entropy (for a stream nobody seeded)."""
    return int(np.random.SeedSequence().generate_state(1, np.uint64)[0])


def per_env_seeds(seed: int | list[int | None] | None, num_envs: int) -> list[int | None]:
    """gymnasium's seeds of a vector env: ``s`` gives env ``i`` the seed ``s + i``."""
    if seed is None:
        return [None] * num_envs
    if isinstance(seed, (int, np.integer)):
        return [int(seed) + i for i in range(num_envs)]
    seeds = list(seed)
    if len(seeds) != num_envs:
        raise ValueError(f"{len(seeds)} seeds for {num_envs} envs: give one seed (or None) per env, or one int")
    return seeds


def reset_mask(options: dict[str, object] | None, num_envs: int) -> np.ndarray:
    """``options["reset_mask"]`` checked as gymnasium's vector envs check it; all envs without one."""
    if options is None or "reset_mask" not in options:
        return np.ones(num_envs, dtype=np.bool_)
    mask = options["reset_mask"]
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (num_envs,):
        raise TypeError(f"options['reset_mask'] must be a numpy bool array of shape ({num_envs},), got {mask!r}")
    if not mask.any():
        raise ValueError("options['reset_mask'] resets no env: set at least one True")
    return mask
