"""Gym's recorded episodes (tests/fixtures/gym, from gymnasium 1.4.0 on MuJoCo 2.2.2) replayed
through anf.make, bit for bit, as the Rust alignment test replays them through anf's tasks."""

from __future__ import annotations

import numpy as np
import pytest

import anf
from conftest import Episode, recorded_episodes

EPISODES = recorded_episodes()
# Humanoid's cfrc_ext features, which Gym's v4 computes and v3 leaves zero.
CONTACT = slice(292, 376)


def test_every_task_has_its_two_recorded_episodes() -> None:
    assert sorted(e.meta["task"] for e in EPISODES) == sorted(t for t in anf.TASKS for _ in range(2))
    assert sum(e.steps[-1]["terminated"] for e in EPISODES) >= 4
    assert sum(e.steps[-1]["truncated"] for e in EPISODES) >= 2


@pytest.mark.parametrize("episode", EPISODES, ids=[e.name for e in EPISODES])
def test_a_recorded_episode_is_reproduced_bit_for_bit(episode: Episode) -> None:
    task = episode.meta["task"]
    env = anf.make(task)
    obs, _ = env.reset(seed=0, options={"qpos": episode.init["qpos"], "qvel": episode.init["qvel"]})
    humanoid = task == "Humanoid-v3"

    def same(ours: np.ndarray, gym: list[float], what: str) -> None:
        gym_values = np.array(gym, dtype=np.float64)
        if humanoid:
            assert np.all(ours[CONTACT] == 0.0), f"{what}: Humanoid-v3's contact forces are zero"
            ours, gym_values = np.delete(ours, np.r_[CONTACT]), np.delete(gym_values, np.r_[CONTACT])
        assert ours.tobytes() == gym_values.tobytes(), f"{episode.name}: {what}"

    same(obs, episode.meta["reset_obs"], "reset observation")
    assert len(episode.actions) == len(episode.steps)
    for action, gym_step in zip(episode.actions, episode.steps, strict=True):
        obs, reward, terminated, truncated, _ = env.step(action)
        at = f"step {gym_step['step']}"
        assert reward == gym_step["reward"], f"{episode.name}: {at} reward {reward!r} vs {gym_step['reward']!r}"
        assert (terminated, truncated) == (gym_step["terminated"], gym_step["truncated"]), at
        same(obs, gym_step["obs"], f"{at} observation")
