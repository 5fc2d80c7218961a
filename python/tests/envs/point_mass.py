"""A pure-Python test environment with known dynamics: a point mass on a line, pushed to 1.

State ``(x, v)``, both observed; action ``a`` in [-1, 1]; each step ``v <- v + 0.1 a``,
``x <- x + 0.1 v``; reward ``-|x - 1|`` after the step; episodes start at rest at 0 and end by
the time limit only (100 steps, a ``TimeLimit``). Other factories make the spaces anf refuses.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray


class PointMass(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """The point mass (no time limit of its own)."""

    def __init__(self, force: float = 1.0) -> None:
        self.force = force
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(-force, force, shape=(1,), dtype=np.float32)
        self.state = np.zeros(2)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        self.state = np.zeros(2)
        return self.state.astype(np.float32), {}

    def step(self, action: NDArray[np.float32]) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        a = float(np.clip(action[0], -self.force, self.force))
        x, v = self.state
        v = v + 0.1 * a
        x = x + 0.1 * v
        self.state = np.array([x, v])
        return self.state.astype(np.float32), -abs(x - 1.0), False, False, {}


def make(**kwargs: Any) -> gym.Env[NDArray[np.float32], NDArray[np.float32]]:
    """The point mass with its 100-step time limit."""
    return gym.wrappers.TimeLimit(PointMass(**kwargs), max_episode_steps=100)


def make_unbounded() -> PointMass:
    """A point mass whose action box has no bounds (anf refuses it)."""
    env = PointMass()
    env.action_space = spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float32)
    return env


def make_dict_observation() -> PointMass:
    """A point mass observed as a Dict (anf refuses it)."""
    env = PointMass()
    env.observation_space = spaces.Dict({"x": spaces.Box(-1.0, 1.0, shape=(1,))})  # type: ignore[assignment]
    return env


def make_raising(**kwargs: Any) -> PointMass:
    """A factory that fails."""
    raise RuntimeError("the test factory fails on purpose")


class Faulty(gym.Wrapper[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]):
    """The point mass whose every ``every``-th ``step`` call (counted over the env's life) goes
    wrong: ``nan_observation``, ``wrong_shape``, ``nan_reward`` or ``raise``. With a ``marker``
    path, ``raise`` happens only while that file does not exist (it is made when it does)."""

    def __init__(self, kind: str, every: int, marker: str | None = None) -> None:
        super().__init__(make())
        self.kind, self.every, self.marker, self.calls = kind, every, marker, 0

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.calls += 1
        if self.calls % self.every:
            return obs, reward, terminated, truncated, info
        if self.kind == "nan_observation":
            obs = np.array([np.nan, 0.0], dtype=np.float32)
        elif self.kind == "wrong_shape":
            obs = np.zeros(3, dtype=np.float32)
        elif self.kind == "nan_reward":
            reward = float("nan")
        elif self.kind == "raise" and (self.marker is None or not Path(self.marker).exists()):
            if self.marker is not None:
                Path(self.marker).touch()
            raise RuntimeError(f"the test env fails on purpose at step call {self.calls}")
        return obs, reward, terminated, truncated, info


def make_faulty(kind: str, every: int, marker: str | None = None) -> Faulty:
    """The point mass with a fault at every ``every``-th step call (see :class:`Faulty`)."""
    return Faulty(kind, every, marker)
