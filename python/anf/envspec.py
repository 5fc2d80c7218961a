"""What anf needs to know of a gymnasium environment of your own, read once before a run starts.

An env of your own is named ``python:MODULE:CALLABLE`` (``CALLABLE(**kwargs)`` returns a
``gymnasium.Env``) or ``gym:ID`` (``gymnasium.make(ID, **kwargs)``). :func:`probe` makes it once
and reads its spec from its spaces: the observation width, the action box and the time limit
(from its ``TimeLimit`` wrapper or its registered spec). anf takes flat spaces only: the
observation a 1-D float ``Box``, the action a 1-D ``Box`` with finite bounds (anf's policies act
with ``tanh`` scaled to the box); anything else is refused naming the space and what anf needs.

``python -m anf.envspec ENTRY [--kwargs JSON]`` prints the spec as one JSON line (exit status 0),
or one line ``{"error": ...}`` (exit status 2): the form a launcher reads.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class EnvSpecError(ValueError):
    """The env cannot be made, or anf cannot take its spaces."""


@dataclass(frozen=True)
class EnvSpec:
    """An env's spec as anf's config keeps it."""

    entry: str
    """``python:MODULE:CALLABLE`` or ``gym:ID``."""
    name: str
    """Its name in reports: the registered id, or the env's class name."""
    obs_dim: int
    """Features of one observation."""
    action_low: list[float]
    action_high: list[float]
    max_episode_steps: int | None
    """The time limit (``None``: the env has none; give one with ``--max-episode-steps``)."""


def parse_kwargs(text: str) -> dict[str, Any]:
    """The env's keyword arguments from their JSON text (an object)."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise EnvSpecError(f"--env-kwargs is not JSON ({e.msg} at character {e.pos}): {text!r}") from None
    if not isinstance(value, dict):
        raise EnvSpecError(f"--env-kwargs must be a JSON object of keyword arguments, got {text!r}")
    return value


def make_env(entry: str, kwargs: Mapping[str, Any]) -> gym.Env[Any, Any]:
    """The env ``entry`` names, made with ``kwargs``."""
    kind, _, rest = entry.partition(":")
    if kind == "gym" and rest:
        try:
            return gym.make(rest, **kwargs)
        except Exception as e:  # gymnasium raises many kinds for an unknown id or bad kwargs
            raise EnvSpecError(f"gymnasium.make({rest!r}) failed: {type(e).__name__}: {e}") from e
    module_name, _, attribute = rest.partition(":")
    if kind != "python" or not module_name or not attribute:
        raise EnvSpecError(f"--env {entry!r}: an env of your own is python:MODULE:CALLABLE or gym:ID")
    try:
        module = importlib.import_module(module_name)
    except Exception as e:
        raise EnvSpecError(f"--env {entry!r}: module {module_name!r} does not import: {type(e).__name__}: {e}") from e
    target: Any = module
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise EnvSpecError(f"--env {entry!r}: module {module_name!r} has no {attribute!r}")
        target = getattr(target, part)
    if not callable(target):
        raise EnvSpecError(f"--env {entry!r}: {attribute!r} is not callable")
    try:
        env = target(**kwargs)
    except Exception as e:
        raise EnvSpecError(f"--env {entry!r}: {attribute}(**kwargs) raised {type(e).__name__}: {e}") from e
    if not isinstance(env, gym.Env):
        raise EnvSpecError(f"--env {entry!r}: {attribute}(**kwargs) returned {type(env).__name__}, not a gymnasium.Env")
    return env


def _flat_box(space: spaces.Space[Any], what: str, needs: str) -> spaces.Box:
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise EnvSpecError(f"the {what} space is {space}: anf needs {needs}")
    if not np.issubdtype(space.dtype, np.floating):
        raise EnvSpecError(f"the {what} space {space} holds {space.dtype}: anf needs {needs}")
    return space


def _time_limit(env: gym.Env[Any, Any]) -> int | None:
    wrapped: Any = env
    while isinstance(wrapped, gym.Wrapper):
        if isinstance(wrapped, gym.wrappers.TimeLimit):
            return int(wrapped._max_episode_steps)
        wrapped = wrapped.env
    spec = env.spec
    return None if spec is None or spec.max_episode_steps is None else int(spec.max_episode_steps)


def spec_of(env: gym.Env[Any, Any], entry: str) -> EnvSpec:
    """The spec of ``env``, checked: anf takes flat float observations and bounded actions."""
    try:
        return _checked_spec(env, entry)
    except EnvSpecError as e:
        raise EnvSpecError(f"--env {entry!r}: {e}") from None


def _checked_spec(env: gym.Env[Any, Any], entry: str) -> EnvSpec:
    observation = _flat_box(env.observation_space, "observation", "a 1-D float Box (one feature vector)")
    action = _flat_box(env.action_space, "action", "a 1-D float Box with finite bounds")
    if not (np.isfinite(action.low).all() and np.isfinite(action.high).all()):
        raise EnvSpecError(
            f"the action space {action} is unbounded: anf's policies act in a box (tanh scaled to "
            "[low, high]); give it finite bounds (e.g. gymnasium.wrappers.ClipAction over a bounded Box)"
        )
    if not (action.low < action.high).all():
        raise EnvSpecError(f"the action space {action} has a component whose low is not below its high")
    name = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
    return EnvSpec(
        entry=entry,
        name=name,
        obs_dim=int(observation.shape[0]),
        action_low=[float(x) for x in action.low],
        action_high=[float(x) for x in action.high],
        max_episode_steps=_time_limit(env),
    )


def probe(entry: str, kwargs: Mapping[str, Any] | None = None) -> EnvSpec:
    """Makes the env ``entry`` names once and returns its checked spec."""
    env = make_env(entry, kwargs or {})
    try:
        return spec_of(env, entry)
    finally:
        env.close()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("entry", help="python:MODULE:CALLABLE or gym:ID")
    parser.add_argument("--kwargs", default="{}", help="the env's keyword arguments, a JSON object")
    args = parser.parse_args(argv)
    try:
        spec = probe(args.entry, parse_kwargs(args.kwargs))
    except EnvSpecError as e:
        print(json.dumps({"error": str(e)}))
        return 2
    print(json.dumps(asdict(spec)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
