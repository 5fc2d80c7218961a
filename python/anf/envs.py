"""anf's tasks as gymnasium environments: one env (:class:`AnfEnv`) and N stepped in Rust threads
(:class:`AnfVectorEnv`)."""

from __future__ import annotations

import copy as _copy
import os
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from anf import _anf, _assets, _seeding
from anf._types import PathLike


def _no_render(render_mode: str | None) -> None:
    if render_mode is not None:
        raise ValueError(
            f"render_mode {render_mode!r}: anf's environments do not render (they step MuJoCo headless, "
            "without its visualiser); their metadata['render_modes'] is []"
        )


def _autoreset_mode(value: AutoresetMode | str) -> AutoresetMode:
    try:
        return AutoresetMode(value)
    except ValueError:
        raise ValueError(
            f"unknown autoreset mode {value!r}: use gymnasium.vector.AutoresetMode.NEXT_STEP, SAME_STEP or DISABLED"
        ) from None


def _spaces(obs_dim: int, plain: bool, low: list[float], high: list[float]) -> tuple[spaces.Box, spaces.Box]:
    """The observation space (float64 for the plain task, float32 once noisy, as anf's actors see
    them) and the action box (float32, as gymnasium's MuJoCo envs have it)."""
    dtype = np.float64 if plain else np.float32
    observation = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=dtype)
    action = spaces.Box(np.asarray(low, dtype=np.float32), np.asarray(high, dtype=np.float32), dtype=np.float32)
    return observation, action


def _spec(task: str, kwargs: dict[str, Any]) -> gym.envs.registration.EnvSpec | None:
    """The registered spec of ``task`` with these kwargs, so that ``env.spec.make()`` makes the same env."""
    try:
        spec = _copy.deepcopy(gym.spec(f"anf/{task}"))
    except gym.error.Error:
        return None
    spec.kwargs = {**spec.kwargs, **kwargs}
    return spec


class AnfEnv(gym.Env[NDArray[Any], NDArray[Any]]):
    """One of anf's tasks (Gym's v3 HalfCheetah, Hopper, Walker2d or Humanoid on MuJoCo 2.2.2,
    replaying Gym's episodes bit for bit), optionally as an extremely noisy environment (ENE):
    the observation padded with noise features until they are ``noise_fraction`` of it, and
    (PENE) every feature moved by a new permutation every ``permute_every`` steps of this env,
    taking effect at the next episode's start.

    Args:
        task: ``"HalfCheetah-v3"``, ``"Hopper-v3"``, ``"Walker2d-v3"`` or ``"Humanoid-v3"``.
        noise_fraction: n_f in [0, 1): the fraction of every observation that is noise.
        noise_mean: Mean of the Gaussian noise features (default 0).
        noise_std: Standard deviation of the Gaussian noise features (default 1).
        permute_every: T_p, this env's steps between two permutations (None: no permutation).
        noise_histograms: An ``anf env histogram`` file: noise features imitate the task's own
            features (instead of Gaussian noise).
        permutation_seed: Seeds the PENE's permutations, which belong to the environment: envs
            with the same permutation seed permute alike whatever their reset seeds.
        actor_id: Which of a seed's streams the env draws from: after ``reset(seed=s)`` it steps
            as anf's actor ``actor_id`` of a run with seed ``s`` (``anf.EVAL_ACTOR_ID``: the
            evaluation actor).
        contact_forces: Humanoid only: compute ``cfrc_ext`` (obs[292:376]) and charge the contact
            cost, as Gym's v4 does; Gym's v3 on MuJoCo 2.x leaves them zero (the paper's setting).
        max_episode_steps: Truncate episodes after this many steps (at most Gym's 1000).
        render_mode: Must be None: anf's environments do not render.

    Observations are float64 for the plain task (``noise_fraction=0``, no permutation), float32
    once noisy. ``reset(options={"qpos": ..., "qvel": ...})`` starts an episode from an exact
    simulator state, as Gym's ``reset`` then ``set_state`` do.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (gymnasium declares it so)

    def __init__(
        self,
        task: str,
        *,
        noise_fraction: float = 0.0,
        noise_mean: float | None = None,
        noise_std: float | None = None,
        permute_every: int | None = None,
        noise_histograms: PathLike | None = None,
        permutation_seed: int = 0,
        actor_id: int = 0,
        contact_forces: bool = False,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        _no_render(render_mode)
        self._core = _anf.Env(
            task,
            float(noise_fraction),
            None if noise_mean is None else float(noise_mean),
            None if noise_std is None else float(noise_std),
            permute_every,
            None if noise_histograms is None else os.fspath(noise_histograms),
            permutation_seed,
            actor_id,
            bool(contact_forces),
            max_episode_steps,
            _assets.directory(),
        )
        self.observation_space, self.action_space = _spaces(
            self._core.obs_dim, self._core.plain, self._core.action_low, self._core.action_high
        )
        self.render_mode = None
        self.spec = _spec(
            task,
            {
                "noise_fraction": noise_fraction,
                "noise_mean": noise_mean,
                "noise_std": noise_std,
                "permute_every": permute_every,
                "noise_histograms": noise_histograms,
                "permutation_seed": permutation_seed,
                "actor_id": actor_id,
                "contact_forces": contact_forces,
                "max_episode_steps": max_episode_steps,
            },
        )

    @property
    def original_dim(self) -> int:
        """Features of the task's own observation (``d_og``); the rest are noise."""
        return self._core.original_dim

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.floating], dict[str, Any]]:
        """Starts an episode; ``seed`` restarts every stream of the env (reset noise, noise
        features, the step count that times permutations)."""
        super().reset(seed=seed)
        if seed is not None:
            self._core.reseed(seed)
        elif not self._core.seeded:
            self._core.reseed(int(self.np_random.integers(2**63)))
        options = dict(options or {})
        qpos, qvel = options.pop("qpos", None), options.pop("qvel", None)
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}: anf's environments take 'qpos' and 'qvel'")
        if (qpos is None) != (qvel is None):
            raise ValueError("reset options 'qpos' and 'qvel' go together: give both or neither")
        obs = self._core.reset() if qpos is None else self._core.set_state(qpos, qvel)
        return obs, {}

    def step(
        self, action: NDArray[np.floating]
    ) -> tuple[NDArray[np.floating], SupportsFloat, bool, bool, dict[str, Any]]:
        """One env step: ``(obs, reward, terminated, truncated, info)``; terminated and truncated
        are never merged."""
        return self._core.step(action)

    def state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The simulator's generalised positions and velocities ``(qpos, qvel)``."""
        return self._core.state()

    def render(self) -> None:
        """Refused: anf's environments do not render."""
        raise RuntimeError("anf's environments do not render (they step MuJoCo headless, without its visualiser)")

    def close(self) -> None:
        """Frees the simulator; closing again is allowed, any other call raises ``ValueError``."""
        self._core.close()


class AnfVectorEnv(gym.vector.VectorEnv[NDArray[Any], NDArray[Any], NDArray[Any]]):
    """``num_envs`` of anf's envs (each an :class:`AnfEnv` of the same options) stepped together in
    ``num_threads`` Rust threads, with the GIL released.

    Env ``i`` reset with ``seed=s`` steps exactly as ``AnfEnv`` reset with ``seed=s + i``, as
    gymnasium's vector envs seed their envs. ``autoreset_mode`` is gymnasium's
    (``metadata["autoreset_mode"]``): ``NEXT_STEP`` (the default: the step after an episode's
    end resets that env, ignoring its action, with reward 0), ``SAME_STEP`` (the ending step
    resets it and returns the new episode's first observation, with the last one in
    ``info["final_obs"]``) or ``DISABLED`` (reset ended envs with
    ``reset(options={"reset_mask": mask})``). With ``copy=True`` every call returns a new
    observation array; ``copy=False`` returns one buffer, overwritten by the next reset or step.

    The other arguments are :class:`AnfEnv`'s.
    """

    def __init__(
        self,
        task: str,
        num_envs: int,
        *,
        num_threads: int = 1,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        copy: bool = True,
        noise_fraction: float = 0.0,
        noise_mean: float | None = None,
        noise_std: float | None = None,
        permute_every: int | None = None,
        noise_histograms: PathLike | None = None,
        permutation_seed: int = 0,
        actor_id: int = 0,
        contact_forces: bool = False,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        _no_render(render_mode)
        mode = _autoreset_mode(autoreset_mode)
        self._core = _anf.VectorEnv(
            task,
            num_envs,
            num_threads,
            mode.value,
            bool(copy),
            float(noise_fraction),
            None if noise_mean is None else float(noise_mean),
            None if noise_std is None else float(noise_std),
            permute_every,
            None if noise_histograms is None else os.fspath(noise_histograms),
            permutation_seed,
            actor_id,
            bool(contact_forces),
            max_episode_steps,
            _assets.directory(),
        )
        self.num_envs = self._core.num_envs
        self.num_threads = int(num_threads)
        self.copy = bool(copy)
        self.metadata = {"render_modes": [], "autoreset_mode": mode}
        self.render_mode = None
        self.single_observation_space, self.single_action_space = _spaces(
            self._core.obs_dim, self._core.plain, self._core.action_low, self._core.action_high
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.floating], dict[str, Any]]:
        """Resets every env (or those of ``options["reset_mask"]``); ``seed`` as gymnasium's
        vector envs take it (``s`` seeds env ``i`` with ``s + i``, or one seed per env)."""
        if isinstance(seed, (int, np.integer)):
            super().reset(seed=int(seed))
        seeds = _seeding.per_env_seeds(seed, self.num_envs)
        mask = _seeding.reset_mask(options, self.num_envs)
        unknown = sorted(set(options or {}) - {"reset_mask"})
        if unknown:
            raise ValueError(f"unknown reset options {unknown}: anf's vector environments take 'reset_mask'")
        seeded = self._core.seeded
        for i in range(self.num_envs):
            if mask[i] and seeds[i] is None and not seeded[i]:
                seeds[i] = int(self.np_random.integers(2**63))
        return self._core.reset(seeds, mask.tolist()), {}

    def step(
        self, actions: NDArray[np.floating]
    ) -> tuple[NDArray[np.floating], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """One step of every env: ``(obs, rewards, terminated, truncated, info)``."""
        obs, rewards, terminated, truncated, finals = self._core.step(actions)
        return obs, rewards, terminated, truncated, _final_info(finals, self.num_envs) if finals else {}

    @property
    def stepping_seconds(self) -> float:
        """Seconds spent stepping the envs in Rust so far (the rest of a step is Python's)."""
        return self._core.stepping_seconds

    def close_extras(self, **kwargs: Any) -> None:
        """Frees the envs and their threads."""
        self._core.close()


def _final_info(finals: list[tuple[int, NDArray[np.floating]]], num_envs: int) -> dict[str, Any]:
    """gymnasium's SAME_STEP info: ``final_obs`` (an object array, None where no episode ended),
    ``final_info`` and their masks."""
    final_obs = np.full(num_envs, None, dtype=object)
    mask = np.zeros(num_envs, dtype=np.bool_)
    for i, obs in finals:
        final_obs[i] = obs
        mask[i] = True
    return {"final_obs": final_obs, "_final_obs": mask, "final_info": {}, "_final_info": mask.copy()}


def make(
    task: str,
    *,
    noise_fraction: float = 0.0,
    noise_mean: float | None = None,
    noise_std: float | None = None,
    permute_every: int | None = None,
    noise_histograms: PathLike | None = None,
    permutation_seed: int = 0,
    actor_id: int = 0,
    contact_forces: bool = False,
    max_episode_steps: int | None = None,
) -> AnfEnv:
    """One of anf's tasks as a ``gymnasium.Env``, optionally noisy (see :class:`AnfEnv`).

    >>> env = anf.make("HalfCheetah-v3", noise_fraction=0.9)
    >>> obs, info = env.reset(seed=0)   # obs.shape == (170,), float32
    """
    return AnfEnv(
        task,
        noise_fraction=noise_fraction,
        noise_mean=noise_mean,
        noise_std=noise_std,
        permute_every=permute_every,
        noise_histograms=noise_histograms,
        permutation_seed=permutation_seed,
        actor_id=actor_id,
        contact_forces=contact_forces,
        max_episode_steps=max_episode_steps,
    )


def make_vec(
    task: str,
    num_envs: int,
    *,
    num_threads: int = 1,
    autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
    copy: bool = True,
    noise_fraction: float = 0.0,
    noise_mean: float | None = None,
    noise_std: float | None = None,
    permute_every: int | None = None,
    noise_histograms: PathLike | None = None,
    permutation_seed: int = 0,
    actor_id: int = 0,
    contact_forces: bool = False,
    max_episode_steps: int | None = None,
) -> AnfVectorEnv:
    """``num_envs`` of anf's tasks as a ``gymnasium.vector.VectorEnv`` stepped in Rust threads
    (see :class:`AnfVectorEnv`).

    >>> envs = anf.make_vec("HalfCheetah-v3", num_envs=16, num_threads=2, noise_fraction=0.9)
    >>> obs, info = envs.reset(seed=0)   # obs.shape == (16, 170)
    """
    return AnfVectorEnv(
        task,
        num_envs,
        num_threads=num_threads,
        autoreset_mode=autoreset_mode,
        copy=copy,
        noise_fraction=noise_fraction,
        noise_mean=noise_mean,
        noise_std=noise_std,
        permute_every=permute_every,
        noise_histograms=noise_histograms,
        permutation_seed=permutation_seed,
        actor_id=actor_id,
        contact_forces=contact_forces,
        max_episode_steps=max_episode_steps,
    )
