"""anf's tasks in gymnasium's registry: ``gymnasium.make("anf/HalfCheetah-v3", ...)`` and
``gymnasium.make_vec("anf/HalfCheetah-v3", num_envs=8, vectorization_mode="vector_entry_point")``."""

from __future__ import annotations

import gymnasium as gym

from anf import _anf


def register_tasks() -> None:
    """Registers ``anf/<task>`` for each of anf's tasks (once per process)."""
    for task in _anf.TASKS:
        env_id = f"anf/{task}"
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="anf.envs:AnfEnv",
            vector_entry_point="anf.envs:AnfVectorEnv",
            max_episode_steps=_anf.EPISODE_STEPS,
            kwargs={"task": task},
        )
