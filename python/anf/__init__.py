"""anf from Python: anf's noisy MuJoCo tasks as gymnasium environments, vectorised in Rust, its
noise over any gymnasium environment, and its trained policies.

- :func:`make`: one of anf's tasks (Gym's v3 HalfCheetah, Hopper, Walker2d, Humanoid on
  MuJoCo 2.2.2) as a ``gymnasium.Env``, optionally an extremely noisy environment (ENE / PENE).
- :func:`make_vec`: ``num_envs`` of them as a ``gymnasium.vector.VectorEnv``, stepped in Rust
  threads with the GIL released.
- :class:`wrappers.NoisyObservation` (and :class:`wrappers.vector.NoisyObservation`): the same
  noise over any env with a flat ``Box`` observation space.
- :class:`Policy`: a run's policy file, acting as anf's actors act.
- :mod:`learner`: your own learner (PyTorch, JAX, numpy) as the learner process of an anf run
  (``anf train --learner-bin``), with anf's actors, replay, noise, accounting and logs.

Importing the package registers ``anf/<task>`` with gymnasium.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from anf import learner, wrappers
from anf._anf import EPISODE_STEPS, EVAL_ACTOR_ID, PROTOCOL_VERSION, TASKS
from anf._registration import register_tasks
from anf.envs import AnfEnv, AnfVectorEnv, make, make_vec
from anf.policy import Policy

try:
    __version__ = version("anf")
except PackageNotFoundError:  # imported from a source tree, not installed
    __version__ = "0.0.0"

register_tasks()

__all__ = [
    "EPISODE_STEPS",
    "EVAL_ACTOR_ID",
    "PROTOCOL_VERSION",
    "TASKS",
    "AnfEnv",
    "AnfVectorEnv",
    "Policy",
    "learner",
    "make",
    "make_vec",
    "wrappers",
]
