"""anf.make and gymnasium's registration: spaces, seeding, the step tuple, gymnasium's checker."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import anf

TASKS = ["HalfCheetah-v3", "Hopper-v3", "Walker2d-v3", "Humanoid-v3"]
# (d_og, action_dim, action bound) from Gym's v3 definitions; d_ene = ceil(d_og / (1 - n_f)),
# the paper's dimension table at n_f 0.9.
DIMS = {
    "HalfCheetah-v3": (17, 6, 1.0, 170),
    "Hopper-v3": (11, 3, 1.0, 110),
    "Walker2d-v3": (17, 6, 1.0, 170),
    "Humanoid-v3": (376, 17, 0.4, 3760),
}
INFINITE_BOUNDS = "A Box observation space m"


def checker_warnings(env: gym.Env) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    return [str(w.message) for w in caught]


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("noise_fraction", [0.0, 0.9])
def test_gymnasiums_checker_passes_with_only_its_note_on_infinite_bounds(task: str, noise_fraction: float) -> None:
    env = anf.make(task, noise_fraction=noise_fraction)
    notes = checker_warnings(env.unwrapped)
    assert all(INFINITE_BOUNDS in n for n in notes), notes
    assert len(notes) == 2, notes  # minimum and maximum


@pytest.mark.parametrize("task", TASKS)
def test_spaces_have_anfs_dtypes_and_bounds(task: str) -> None:
    d_og, actions, bound, d_ene = DIMS[task]
    plain, noisy = anf.make(task), anf.make(task, noise_fraction=0.9)
    assert plain.observation_space.shape == (d_og,) and plain.observation_space.dtype == np.float64
    assert noisy.observation_space.shape == (d_ene,) and noisy.observation_space.dtype == np.float32
    assert noisy.unwrapped.original_dim == d_og
    for env in (plain, noisy):
        space = env.action_space
        assert space.shape == (actions,) and space.dtype == np.float32
        assert np.all(space.low == np.float32(-bound)) and np.all(space.high == np.float32(bound))
        obs, info = env.reset(seed=3)
        assert obs in env.observation_space and info == {}


def test_the_step_tuple_has_python_types_and_a_fresh_observation(seed: int) -> None:
    env = anf.make("Hopper-v3", noise_fraction=0.5)
    first, _ = env.reset(seed=seed)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert info == {} and obs.dtype == np.float32 and obs.shape == (22,)
    assert not np.shares_memory(first, obs)


def test_a_seeded_reset_repeats_the_episode_exactly(seed: int) -> None:
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, size=(60, 3)).astype(np.float32)

    def episode(env: anf.AnfEnv) -> list[np.ndarray]:
        out = [env.reset(seed=seed)[0]]
        for action in actions:
            obs, reward, terminated, truncated, _ = env.step(action)
            out.append(np.append(obs.astype(np.float64), [reward, terminated, truncated]))
            if terminated or truncated:
                out.append(env.reset()[0])
        return out

    env = anf.make("Hopper-v3", noise_fraction=0.8, permute_every=20)
    once, again = episode(env), episode(env)
    other = episode(anf.make("Hopper-v3", noise_fraction=0.8, permute_every=20))
    for a, b, c in zip(once, again, other, strict=True):
        assert a.tobytes() == b.tobytes() == c.tobytes()
    # np_random follows the seed, as gymnasium's seeding asks.
    state = env.np_random.bit_generator.state
    env.reset(seed=seed)
    assert env.np_random.bit_generator.state == state
    env.reset(seed=seed + 1)
    assert env.np_random.bit_generator.state != state


def test_different_seeds_give_different_reset_noise_and_noise_features() -> None:
    env = anf.make("HalfCheetah-v3", noise_fraction=0.9)
    a, _ = env.reset(seed=1)
    b, _ = env.reset(seed=2)
    assert not np.array_equal(a[:17], b[:17]), "reset noise"
    assert not np.array_equal(a[17:], b[17:]), "noise features"


def test_an_unseeded_env_draws_its_seed_from_np_random() -> None:
    a, b = anf.make("Walker2d-v3"), anf.make("Walker2d-v3")
    a.np_random = np.random.default_rng(5)
    b.np_random = np.random.default_rng(5)
    assert a.reset()[0].tobytes() == b.reset()[0].tobytes()


def test_registered_ids_make_the_same_env_as_anf_make(seed: int) -> None:
    env = gym.make("anf/HalfCheetah-v3", noise_fraction=0.9)
    assert env.spec is not None and env.spec.max_episode_steps == 1000
    direct = anf.make("HalfCheetah-v3", noise_fraction=0.9)
    action = np.full(6, 0.3, dtype=np.float32)
    assert env.reset(seed=seed)[0].tobytes() == direct.reset(seed=seed)[0].tobytes()
    assert env.step(action)[0].tobytes() == direct.step(action)[0].tobytes()
    # The spec remakes the env with the options it was made with.
    remade = direct.spec.make()
    assert remade.observation_space == direct.observation_space
    vec = gym.make_vec("anf/Hopper-v3", num_envs=3, vectorization_mode="vector_entry_point", noise_fraction=0.5)
    assert isinstance(vec.unwrapped, anf.AnfVectorEnv)
    assert vec.observation_space.shape == (3, 22) and vec.single_observation_space.shape == (22,)
    assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP


def test_max_episode_steps_truncates_and_further_steps_are_refused() -> None:
    env = anf.make("HalfCheetah-v3", max_episode_steps=5)
    env.reset(seed=0)
    flags = [env.step(np.zeros(6))[3] for _ in range(5)]
    assert flags == [False] * 4 + [True]
    with pytest.raises(ValueError, match="call reset"):
        env.step(np.zeros(6))
    env.reset()
    env.step(np.zeros(6))


def test_gyms_time_limit_is_its_own(seed: int) -> None:
    env = anf.make("HalfCheetah-v3")
    env.reset(seed=seed)
    truncated = [env.step(np.zeros(6))[3] for _ in range(1000)]
    assert truncated.index(True) == 999


def test_an_exact_state_starts_an_episode_and_state_reads_it_back() -> None:
    env = anf.make("Hopper-v3")
    qpos = np.array([0.0, 1.25, 0.01, -0.02, 0.03, 0.0])
    qvel = np.zeros(6)
    obs, _ = env.reset(seed=0, options={"qpos": qpos, "qvel": qvel})
    # Hopper-v3's observation is qpos[1:] then the clipped qvel.
    assert np.array_equal(obs, np.concatenate([qpos[1:], qvel]))
    got_qpos, got_qvel = env.unwrapped.state()
    assert np.array_equal(got_qpos, qpos) and np.array_equal(got_qvel, qvel)


def test_rendering_is_refused_clearly() -> None:
    with pytest.raises(ValueError, match="do not render"):
        anf.AnfVectorEnv("Hopper-v3", 2, render_mode="rgb_array")
    with (
        pytest.warns(UserWarning, match="not in the possible render_modes"),
        pytest.raises(ValueError, match="do not render"),
    ):
        gym.make("anf/Hopper-v3", render_mode="human")
    with pytest.raises(RuntimeError, match="do not render"):
        anf.make("Hopper-v3").render()
    assert anf.make("Hopper-v3").metadata["render_modes"] == []
