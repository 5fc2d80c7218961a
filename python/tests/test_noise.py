"""anf's noise from Python: the wrappers, anf.make and anf's Rust ENE give the same bits."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import anf
from anf.wrappers import NoisyObservation
from anf.wrappers.vector import NoisyObservation as VectorNoisyObservation
from conftest import recorded_episodes, run_anf


@pytest.fixture(scope="module")
def hopper_histograms(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Feature histograms of Hopper recorded by anf's CLI."""
    path = tmp_path_factory.mktemp("histograms") / "hopper.json"
    run_anf("env", "histogram", "--task", "Hopper-v3", "--steps", "2000", "--out", str(path))
    return path


def noise_cases(histograms: Path) -> list[dict[str, Any]]:
    return [
        {"noise_fraction": 0.9},
        {"noise_fraction": 0.8, "noise_mean": 4.0, "noise_std": 2.0},
        {"noise_fraction": 0.75, "permute_every": 30, "permutation_seed": 9},
        {"noise_fraction": 0.9, "noise_histograms": histograms, "permute_every": 50},
    ]


def rollout(env: gym.Env, seed: int, actions: np.ndarray) -> list[bytes]:
    """Every observation of a run of episodes with these actions, as bytes."""
    out = [env.reset(seed=seed)[0].tobytes()]
    for action in actions:
        obs, reward, terminated, truncated, _ = env.step(action)
        out.append(obs.tobytes() + np.float64(reward).tobytes())
        if terminated or truncated:
            out.append(env.reset()[0].tobytes())
    return out


def test_the_wrapper_over_anfs_task_gives_anf_makes_noisy_env(hopper_histograms: Path, seed: int) -> None:
    actions = np.random.default_rng(seed).uniform(-1, 1, size=(400, 3))
    for options in noise_cases(hopper_histograms):
        noisy = anf.make("Hopper-v3", **options)
        wrapped = NoisyObservation(anf.make("Hopper-v3"), **options)
        assert wrapped.observation_space == noisy.observation_space
        got, expected = rollout(wrapped, seed, actions), rollout(noisy, seed, actions)
        assert len(got) > len(actions) + 5, "the actions should end several episodes"
        assert got == expected, options


def test_anf_make_gives_the_bits_of_anfs_rust_env(hopper_histograms: Path, tmp_path: Path) -> None:
    """The Rust reference is `anf env rollout`: the run's ENE (run seed, actor 0) from an exact
    state, printing every step's f32 observation."""
    episode = next(e for e in recorded_episodes() if e.name == "Hopper-v3-uniform")
    for case, options in enumerate(noise_cases(hopper_histograms)):
        seed = 1000 + case
        args = ["--noise-fraction", str(options["noise_fraction"]), "--seed", str(seed)]
        for key, flag in [
            ("noise_mean", "--noise-mean"),
            ("noise_std", "--noise-std"),
            ("permute_every", "--permute-every"),
            ("noise_histograms", "--noise-histograms"),
        ]:
            if key in options:
                args += [flag, str(options[key])]
        lines = run_anf(
            "env",
            "rollout",
            "--task",
            "Hopper-v3",
            "--init-state",
            str(episode.init_path),
            "--actions",
            str(episode.actions_path),
            *args,
        ).stdout.splitlines()
        # The CLI's permutations are of the run seed.
        python_options = {**options, "permutation_seed": seed}
        env = anf.make("Hopper-v3", **python_options)
        env.reset(seed=seed, options={"qpos": episode.init["qpos"], "qvel": episode.init["qvel"]})
        assert len(lines) == len(episode.steps)
        for action, line in zip(episode.actions, lines, strict=True):
            rust = json.loads(line)
            obs, reward, terminated, truncated, _ = env.step(action)
            assert obs.tobytes() == np.array(rust["obs"], dtype=np.float32).tobytes(), (options, rust["step"])
            assert (reward, terminated, truncated) == (rust["reward"], rust["terminated"], rust["truncated"])


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_the_vector_wrapper_gives_anf_make_vecs_noise(mode: AutoresetMode, seed: int) -> None:
    n, options = 3, {"noise_fraction": 0.8, "permute_every": 20}
    actions = np.random.default_rng(seed).uniform(-1, 1, size=(150, n, 3)).astype(np.float32)
    plain = gym.vector.SyncVectorEnv(
        [lambda: anf.make("Hopper-v3", max_episode_steps=30) for _ in range(n)], autoreset_mode=mode
    )
    wrapped = VectorNoisyObservation(plain, **options)
    native = anf.make_vec("Hopper-v3", n, autoreset_mode=mode, max_episode_steps=30, **options)
    assert wrapped.observation_space == native.observation_space
    a, b = wrapped.reset(seed=seed)[0], native.reset(seed=seed)[0]
    assert a.tobytes() == b.tobytes()
    finals = 0
    for step in actions:
        x, y = wrapped.step(step), native.step(step)
        for part in range(4):
            assert np.asarray(x[part]).tobytes() == np.asarray(y[part]).tobytes(), part
        if mode == AutoresetMode.SAME_STEP and "final_obs" in y[4]:
            mask = y[4]["_final_obs"]
            assert np.array_equal(x[4]["_final_obs"], mask)
            for i in np.flatnonzero(mask):
                assert x[4]["final_obs"][i].tobytes() == y[4]["final_obs"][i].tobytes()
                finals += 1
    assert mode == AutoresetMode.NEXT_STEP or finals > 5


def test_the_wrapper_passes_gymnasiums_checker_over_a_classic_control_env() -> None:
    env = NoisyObservation(gym.make("CartPole-v1").unwrapped, noise_fraction=0.9)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # CartPole renders only with pygame, which is not installed: rendering is not the
        # wrapper's to check.
        check_env(env, skip_render_check=True)
    notes = [str(w.message) for w in caught]
    assert all("A Box observation space m" in n or "different from the unwrapped" in n for n in notes), notes
    assert env.observation_space.shape == (40,) and env.observation_space.dtype == np.float32


def test_the_wrapper_keeps_the_original_features_first_and_adds_the_configured_noise() -> None:
    inner = gym.make("CartPole-v1")
    env = NoisyObservation(inner, noise_fraction=0.99, noise_mean=4.0, noise_std=2.0)
    obs, _ = env.reset(seed=4)
    plain, _ = gym.make("CartPole-v1").reset(seed=4)
    assert obs[:4].tobytes() == plain.astype(np.float32).tobytes()
    noise = np.concatenate([env.step(0)[0][4:] for _ in range(5)])
    # 5 x 396 draws of N(4, 2^2): the mean's standard error is 0.045, the std's about 0.03.
    assert abs(noise.mean() - 4.0) < 0.25 and abs(noise.std() - 2.0) < 0.2
    # The wrapper's spec remakes it, wrapper included.
    assert isinstance(env.spec.make(), NoisyObservation)


def test_the_wrappers_refuse_what_is_not_a_flat_box() -> None:
    with pytest.raises(TypeError, match=r"flat Box observation space.*Discrete"):
        NoisyObservation(gym.make("FrozenLake-v1"), noise_fraction=0.5)
    vec = gym.vector.SyncVectorEnv([lambda: gym.make("FrozenLake-v1")])
    with pytest.raises(TypeError, match="flat Box observation space"):
        VectorNoisyObservation(vec, noise_fraction=0.5)
