"""anf.Policy acts as anf's actors act: a run's evaluations replayed from Python, bit for bit."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

import anf
from conftest import run_anf

SEED = 3


@pytest.fixture(scope="module", params=["ANF-SAC", "ANF-TD3"])
def run_dir(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short `anf train` run on Hopper with 90% noise features, its policy of every
    evaluation point in policies/."""
    run = tmp_path_factory.mktemp("runs") / request.param
    run_anf(
        "train",
        "--task",
        "Hopper-v3",
        "--noise-fraction",
        "0.9",
        "--algorithm",
        request.param,
        "--random-steps",
        "500",
        "--steps",
        "1000",
        "--eval-every",
        "500",
        "--eval-episodes",
        "3",
        "--seed",
        str(SEED),
        "--run-dir",
        str(run),
    )
    return run


def test_a_runs_evaluations_are_replayed_bit_for_bit(run_dir: Path) -> None:
    """The evaluation actor plays deterministic episodes on its own stream of the run seed, one
    env for every point in order; so does this replay, with each point's policy file."""
    config = json.loads((run_dir / "config.json").read_text())
    assert config["seed"] == SEED
    env = anf.make("Hopper-v3", noise_fraction=0.9, permutation_seed=SEED, actor_id=anf.EVAL_ACTOR_ID)
    rows = list(csv.DictReader((run_dir / "eval.csv").open()))
    assert [int(r["train_step"]) for r in rows] == [0, 500, 1000]
    first = True
    for row in rows:
        policy = anf.Policy.load(run_dir / "policies" / f"policy-{int(row['update']):012}.bin")
        assert policy.policy_version == int(row["update"])
        for episode in range(3):
            obs, _ = env.reset(seed=SEED) if first else env.reset()
            first, total, done = False, 0.0, False
            while not done:
                obs, reward, terminated, truncated, _ = env.step(policy(obs))
                total += reward
                done = terminated or truncated
            assert total == float(row[f"return_{episode}"]), (row["train_step"], episode)


def test_a_policy_knows_its_run_and_acts_on_batches_as_on_rows(run_dir: Path, seed: int) -> None:
    policy = anf.Policy.load(run_dir / "final_policy.bin", seed=seed)
    assert (policy.obs_dim, policy.action_dim) == (110, 3)
    assert np.array_equal(policy.action_low, [-1.0] * 3) and np.array_equal(policy.action_high, [1.0] * 3)
    sac = "SAC" in run_dir.name
    assert policy.head == ("gaussian" if sac else "deterministic")
    assert policy.exploration_noise == (None if sac else 0.1)
    obs = np.random.default_rng(seed).normal(size=(5, 110)).astype(np.float32)
    batch = policy(obs)
    assert batch.shape == (5, 3) and batch.dtype == np.float64
    for row, action in zip(obs, batch, strict=True):
        assert policy(row).tobytes() == action.tobytes()
    # float64 observations are rounded to float32, as anf's actors round the task's features.
    assert policy(obs.astype(np.float64)).tobytes() == batch.tobytes()
    assert np.all(np.abs(batch) <= 1.0)


def test_exploring_actions_follow_the_seed_and_the_head(run_dir: Path, seed: int) -> None:
    policy = anf.Policy.load(run_dir / "final_policy.bin", seed=seed)
    obs = np.random.default_rng(seed).normal(size=110).astype(np.float32)
    mode = policy(obs)
    draws = np.stack([policy(obs, deterministic=False) for _ in range(2000)])
    policy.seed(seed)
    again = np.stack([policy(obs, deterministic=False) for _ in range(2000)])
    assert draws.tobytes() == again.tobytes(), "the same seed gives the same draws"
    assert np.all(draws >= -1.0) and np.all(draws <= 1.0)
    if policy.head == "gaussian":
        # tanh(mean + std * eps): atanh of the draws is Gaussian around atanh of the mode.
        pre = np.arctanh(np.clip(draws, -1 + 1e-7, 1 - 1e-7))
        spread = pre.std(axis=0)
        assert np.all(spread > 0)
        assert np.all(np.abs(pre.mean(axis=0) - np.arctanh(mode)) < 5 * spread / np.sqrt(len(draws)) + 1e-4)
    else:
        # The action plus N(0, (0.1 * bound)^2) noise, clipped to the box: a component is at a
        # bound as often as the Gaussian puts it beyond, and (clipping being monotone) the
        # draws' median is the action itself.
        n = len(draws)
        for j, action in enumerate(mode):
            for bound, beyond in ((1.0, 1.0 - action), (-1.0, action + 1.0)):
                p = 0.5 * (1.0 - math.erf(beyond / (0.1 * math.sqrt(2.0))))
                at_bound = float(np.mean(draws[:, j] == bound))
                assert abs(at_bound - p) <= 5 * math.sqrt(p * (1 - p) / n) + 1e-3, (j, bound, at_bound, p)
            # The median of 2000 draws has a standard error of 1.25 * 0.1 / sqrt(2000), 0.0028.
            assert abs(float(np.median(draws[:, j])) - action) < 0.015, j
        inside = np.abs(draws) < 1.0
        assert np.all(np.abs(draws[~inside]) == 1.0)


def test_observations_of_the_wrong_width_or_type_are_refused(run_dir: Path) -> None:
    policy = anf.Policy.load(run_dir / "final_policy.bin")
    with pytest.raises(ValueError, match=r"obs has shape \(17,\), expected \(110,\) or \(batch, 110\)"):
        policy(np.zeros(17, dtype=np.float32))
    with pytest.raises(TypeError, match="obs must hold real numbers"):
        policy(np.zeros(110, dtype=bool))
