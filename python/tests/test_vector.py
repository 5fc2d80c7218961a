"""anf.make_vec against single envs stepped by hand, and against gymnasium's own SyncVectorEnv."""

from __future__ import annotations

import os
import signal
import time
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import anf

N = 4
# Hopper falls within tens of steps under random actions, and gentle ones (env 0's) keep it up
# until a time limit of 40 truncates the episode: both episode ends occur many times in 300 steps.
OPTIONS: dict[str, Any] = {"noise_fraction": 0.8, "permute_every": 25, "max_episode_steps": 40}


def random_actions(seed: int, steps: int) -> np.ndarray:
    actions = np.random.default_rng(seed).uniform(-1, 1, size=(steps, N, 3)).astype(np.float32)
    actions[:, 0] *= 0.05
    return actions


def by_hand(mode: AutoresetMode, seed: int, actions: np.ndarray) -> list[tuple[Any, ...]]:
    """N single envs stepped by hand with gymnasium's autoreset rules for ``mode``."""
    envs = [anf.make("Hopper-v3", **OPTIONS) for _ in range(N)]
    obs = [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]
    pending = [False] * N
    out: list[tuple[Any, ...]] = [("reset", np.stack(obs))]
    for step in actions:
        rows, rewards, terms, truncs, finals = [], [], [], [], {}
        for i, env in enumerate(envs):
            if mode == AutoresetMode.NEXT_STEP and pending[i]:
                o, r, te, tr = env.reset()[0], 0.0, False, False
            else:
                o, r, te, tr, _ = env.step(step[i])
                if mode == AutoresetMode.SAME_STEP and (te or tr):
                    finals[i] = o
                    o = env.reset()[0]
            pending[i] = te or tr
            rows.append(o)
            rewards.append(r)
            terms.append(te)
            truncs.append(tr)
        out.append(("step", np.stack(rows), np.array(rewards), np.array(terms), np.array(truncs), finals))
    return out


def vectorised(env: gym.vector.VectorEnv, seed: int, actions: np.ndarray) -> list[tuple[Any, ...]]:
    out: list[tuple[Any, ...]] = [("reset", env.reset(seed=seed)[0])]
    for step in actions:
        obs, rewards, terms, truncs, info = env.step(step)
        finals = {}
        if "final_obs" in info:
            finals = {int(i): info["final_obs"][i] for i in np.flatnonzero(info["_final_obs"])}
            assert all(info["final_obs"][i] is None for i in range(N) if i not in finals)
            assert np.array_equal(info["_final_info"], info["_final_obs"])
        out.append(("step", obs, rewards, terms, truncs, finals))
    return out


def assert_same(a: list[tuple[Any, ...]], b: list[tuple[Any, ...]]) -> None:
    assert len(a) == len(b)
    for t, (x, y) in enumerate(zip(a, b, strict=True)):
        for part, (u, v) in enumerate(zip(x[1:], y[1:], strict=True)):
            if isinstance(u, dict):
                assert u.keys() == v.keys(), f"step {t}: final observations of {sorted(u)} against {sorted(v)}"
                for i in u:
                    assert u[i].tobytes() == v[i].tobytes(), f"step {t}: env {i}'s final observation"
            else:
                assert np.asarray(u).dtype == np.asarray(v).dtype, f"step {t} part {part}"
                assert np.asarray(u).tobytes() == np.asarray(v).tobytes(), f"step {t} part {part}"


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("threads", [1, 3])
def test_the_vector_env_steps_as_single_envs_by_hand(mode: AutoresetMode, threads: int, seed: int) -> None:
    actions = random_actions(seed, 300)
    vec = anf.make_vec("Hopper-v3", N, num_threads=threads, autoreset_mode=mode, **OPTIONS)
    assert vec.metadata["autoreset_mode"] == mode
    got, expected = vectorised(vec, seed, actions), by_hand(mode, seed, actions)
    ends = sum(int(np.sum(s[3] | s[4])) for s in expected[1:])
    assert ends > 20, f"only {ends} episode ends: the test would not cover autoresets"
    assert any(s[3].any() for s in expected[1:]) and any(s[4].any() for s in expected[1:])
    assert_same(got, expected)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_the_vector_env_matches_gymnasiums_sync_vector_env(mode: AutoresetMode, seed: int) -> None:
    actions = random_actions(seed, 200)
    ours = anf.make_vec("Hopper-v3", N, num_threads=2, autoreset_mode=mode, **OPTIONS)
    theirs = gym.vector.SyncVectorEnv([lambda: anf.make("Hopper-v3", **OPTIONS) for _ in range(N)], autoreset_mode=mode)
    assert ours.observation_space == theirs.observation_space
    assert ours.action_space == theirs.action_space
    assert_same(vectorised(ours, seed, actions), vectorised(theirs, seed, actions))


def test_disabled_autoreset_refuses_ended_envs_until_reset_by_mask(seed: int) -> None:
    vec = anf.make_vec("Hopper-v3", 2, autoreset_mode=AutoresetMode.DISABLED, max_episode_steps=3)
    single = anf.make("Hopper-v3", max_episode_steps=3)
    vec.reset(seed=seed)
    for _ in range(3):
        obs, _, _, truncated, _ = vec.step(np.zeros((2, 3)))
    assert truncated.tolist() == [True, True]
    with pytest.raises(ValueError, match="env 0: the episode has ended"):
        vec.step(np.zeros((2, 3)))
    kept = obs[1].copy()
    again, _ = vec.reset(options={"reset_mask": np.array([True, False])})
    assert again[1].tobytes() == kept.tobytes(), "an env outside the mask keeps its observation"
    single.reset(seed=seed)
    assert again[0].tobytes() == single.reset()[0].tobytes(), "env 0 reset without a new seed"


def test_returned_arrays_are_fresh_unless_copy_is_false(seed: int) -> None:
    fresh = anf.make_vec("HalfCheetah-v3", 2, noise_fraction=0.5)
    first, _ = fresh.reset(seed=seed)
    kept = first.copy()
    second = fresh.step(np.zeros((2, 6)))[0]
    assert first.tobytes() == kept.tobytes() and not np.shares_memory(first, second)
    reused = anf.make_vec("HalfCheetah-v3", 2, noise_fraction=0.5, copy=False)
    a, _ = reused.reset(seed=seed)
    assert a.tobytes() == kept.tobytes()
    b = reused.step(np.zeros((2, 6)))[0]
    assert b is a and b.tobytes() == second.tobytes()


def test_seeds_per_env_and_one_seed_agree() -> None:
    vec = anf.make_vec("Walker2d-v3", 3, noise_fraction=0.9)
    a, _ = vec.reset(seed=10)
    b, _ = vec.reset(seed=[10, 11, 12])
    assert a.tobytes() == b.tobytes()
    c, _ = vec.reset(seed=[10, None, 12])
    assert c[0].tobytes() == a[0].tobytes() and c[2].tobytes() == a[2].tobytes()
    assert c[1].tobytes() != a[1].tobytes(), "env 1 went on with its stream"


def test_a_forked_child_steps_its_copy_of_the_vector_env(seed: int) -> None:
    """A forked child has none of its parent's threads: the env starts its own, rather than
    waiting forever for threads that are not there."""
    vec = anf.make_vec("Hopper-v3", 4, num_threads=2, noise_fraction=0.5)
    vec.reset(seed=seed)
    vec.step(np.zeros((4, 3)))
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: one step, its observations to the parent
        try:
            os.write(write, vec.step(np.zeros((4, 3)))[0].tobytes())
        finally:
            os._exit(0)
    os.close(write)
    deadline = time.monotonic() + 60
    while os.waitpid(pid, os.WNOHANG) == (0, 0):
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            pytest.fail("the forked child's step did not return within 60 s")
        time.sleep(0.05)
    with os.fdopen(read, "rb") as pipe:
        child = pipe.read()
    assert child == vec.step(np.zeros((4, 3)))[0].tobytes(), "the child steps exactly as the parent"
