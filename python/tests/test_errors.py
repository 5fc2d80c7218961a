"""Bad input gets a ValueError or TypeError carrying anf's message, never a crash."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import anf
from anf.wrappers import NoisyObservation


@pytest.fixture
def env() -> anf.AnfEnv:
    env = anf.make("HalfCheetah-v3", noise_fraction=0.9)
    env.reset(seed=0)
    return env


@pytest.mark.parametrize(
    ("action", "error", "message"),
    [
        (np.zeros(5), ValueError, r"action has shape \(5,\), expected \(6,\)"),
        (np.zeros((1, 6)), ValueError, r"action has shape \(1, 6\), expected \(6,\)"),
        (np.zeros(6, dtype=bool), TypeError, "action must hold real numbers.*got dtype bool"),
        (np.zeros(6, dtype=np.complex64), TypeError, "action must hold real numbers"),
        (["a"] * 6, TypeError, "action must hold real numbers"),
        (np.array([0, 0, np.nan, 0, 0, 0]), ValueError, "action value 2 is NaN: actions must be finite"),
        (np.array([0, 0, 0, np.inf, 0, 0], dtype=np.float32), ValueError, "action value 3 is inf"),
    ],
)
def test_bad_actions_are_refused_naming_what_is_wrong(
    env: anf.AnfEnv, action: object, error: type[Exception], message: str
) -> None:
    with pytest.raises(error, match=message):
        env.step(action)
    # The env is unharmed: a good action still steps.
    env.step(np.zeros(6, dtype=np.float32))


def test_integer_and_list_actions_are_taken_as_numbers(env: anf.AnfEnv) -> None:
    env.step([0, 0, 0, 0, 0, 0])
    env.step(np.zeros(6, dtype=np.int32))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"task": "Ant-v3"}, 'unknown task "Ant-v3": choose one of HalfCheetah-v3, Hopper-v3'),
        ({"noise_fraction": 1.0}, r"noise fraction must be in \[0, 1\)"),
        ({"noise_fraction": -0.1}, r"noise fraction must be in \[0, 1\)"),
        ({"noise_fraction": float("nan")}, r"noise fraction must be in \[0, 1\)"),
        ({"noise_fraction": 0.9999999}, "anf supports at most 1000000"),
        ({"noise_fraction": 0.5, "noise_std": 0.0}, "noise standard deviation must be positive"),
        ({"noise_fraction": 0.5, "noise_mean": float("inf")}, "noise mean must be finite"),
        ({"noise_fraction": 0.5, "permute_every": 0}, "permutation period T_p must be at least 1"),
        ({"noise_fraction": 0.5, "permute_every": -3}, r"permute_every must be an integer in \[0, 2\*\*64\)"),
        ({"permutation_seed": -1}, "permutation_seed must be an integer"),
        ({"actor_id": 2**32}, r"actor_id must be below 2\*\*32"),
        ({"max_episode_steps": 0}, r"max_episode_steps must be in \[1, 1000\]"),
        ({"max_episode_steps": 1001}, r"max_episode_steps must be in \[1, 1000\]"),
        ({"contact_forces": True}, "contact_forces is Humanoid-v3's option"),
        ({"noise_fraction": 0.5, "noise_mean": 1.0, "noise_histograms": "h.json"}, "give one or the other"),
    ],
)
def test_bad_options_are_refused_naming_the_value(kwargs: dict[str, object], message: str) -> None:
    options = {"task": "Hopper-v3", **kwargs}
    with pytest.raises(ValueError, match=message):
        anf.make(**options)
    with pytest.raises(ValueError, match=message):
        anf.make_vec(num_envs=2, **options)


def test_a_missing_or_damaged_histogram_file_is_named(tmp_path: Path) -> None:
    missing = tmp_path / "missing.json"
    with pytest.raises(ValueError, match=r"missing\.json"):
        anf.make("Hopper-v3", noise_fraction=0.5, noise_histograms=missing)
    damaged = tmp_path / "damaged.json"
    damaged.write_text('{"task": "Hopper-v3", "features": [')
    with pytest.raises(ValueError, match=r"damaged\.json"):
        anf.make("Hopper-v3", noise_fraction=0.5, noise_histograms=damaged)
    with pytest.raises(ValueError, match=r"damaged\.json"):
        NoisyObservation(gym.make("CartPole-v1"), 0.5, noise_histograms=damaged)


def test_a_missing_or_damaged_policy_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"missing\.bin"):
        anf.Policy.load(tmp_path / "missing.bin")
    damaged = tmp_path / "damaged.bin"
    damaged.write_bytes(b"\x0aanf-policy\x01" + bytes(40))
    with pytest.raises(ValueError, match=r"damaged\.bin.*not an anf policy file"):
        anf.Policy.load(damaged)
    with pytest.raises(ValueError, match="exploration_noise must be finite"):
        anf.Policy.load(damaged, exploration_noise=-1.0)


def test_order_of_calls_and_use_after_close() -> None:
    env = anf.make("Hopper-v3")
    with pytest.raises(ValueError, match=r"call reset\(\) before step\(\)"):
        env.step(np.zeros(3))
    env.reset(seed=1)
    env.close()
    env.close()  # gymnasium's checker asks that a second close is allowed
    for call in (lambda: env.step(np.zeros(3)), env.reset, env.state):
        with pytest.raises(ValueError, match="the environment is closed"):
            call()
    vec = anf.make_vec("Hopper-v3", 2)
    with pytest.raises(ValueError, match=r"env 0: call reset\(\) before step\(\)"):
        vec.step(np.zeros((2, 3)))
    vec.close()
    with pytest.raises(ValueError, match="the vector environment is closed"):
        vec.reset(seed=0)


def test_bad_vector_input_is_refused_before_any_env_steps(seed: int) -> None:
    vec = anf.make_vec("Hopper-v3", 3, num_threads=2)
    vec.reset(seed=seed)
    with pytest.raises(ValueError, match=r"actions has shape \(2, 3\), expected \(3, 3\)"):
        vec.step(np.zeros((2, 3)))
    bad = np.zeros((3, 3))
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"actions\[2, 1\] is NaN"):
        vec.step(bad)
    with pytest.raises(ValueError, match="2 seeds for 3 envs"):
        vec.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="seed must be an integer"):
        vec.reset(seed=[1, 2, -5])
    with pytest.raises(TypeError, match="reset_mask"):
        vec.reset(options={"reset_mask": [True, False, True]})
    with pytest.raises(ValueError, match="unknown reset options"):
        vec.reset(options={"qpos": 1})
    with pytest.raises(ValueError, match=r"num_envs must be an integer in \[1, 65536\]"):
        anf.make_vec("Hopper-v3", 0)
    with pytest.raises(ValueError, match=r"num_threads must be an integer in \[1, 65536\]"):
        anf.make_vec("Hopper-v3", 2, num_threads=0)
    with pytest.raises(ValueError, match=r"unknown autoreset mode 'Sometimes': use gymnasium\.vector\.AutoresetMode"):
        anf.make_vec("Hopper-v3", 2, autoreset_mode="Sometimes")
    # Nothing stepped: the next step is the episode's first.
    single = anf.make("Hopper-v3")
    single.reset(seed=seed)
    assert vec.step(np.zeros((3, 3)))[0][0].tobytes() == single.step(np.zeros(3))[0].tobytes()


def test_bad_seeds_and_reset_options_are_refused() -> None:
    env = anf.make("Hopper-v3")
    with pytest.raises(ValueError, match="seed must be an integer"):
        env.reset(seed=2**64)
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(seed=0, options={"qpos0": [0.0]})
    with pytest.raises(ValueError, match="go together"):
        env.reset(seed=0, options={"qpos": np.zeros(6)})
    with pytest.raises(ValueError, match=r"qpos has shape \(5,\), expected \(6,\)"):
        env.reset(seed=0, options={"qpos": np.zeros(5), "qvel": np.zeros(6)})
    with pytest.raises(ValueError, match=r"qvel\[1\] is NaN: states must be finite"):
        env.reset(seed=0, options={"qpos": np.zeros(6), "qvel": np.array([0, np.nan, 0, 0, 0, 0])})
