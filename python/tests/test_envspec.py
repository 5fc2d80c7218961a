"""``anf.envspec``: an env of your own is made once and its spec read from its spaces; what anf
cannot take is refused naming the space and what anf needs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from anf import envspec

TESTS = Path(__file__).resolve().parent
POINT_MASS = "python:envs.point_mass"


@pytest.fixture(autouse=True)
def _test_envs_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(TESTS))


def test_the_spec_of_a_python_env_and_of_a_gymnasium_id_comes_from_their_spaces() -> None:
    spec = envspec.probe(f"{POINT_MASS}:make", {"force": 2.0})
    assert spec == envspec.EnvSpec(
        entry=f"{POINT_MASS}:make",
        name="PointMass",
        obs_dim=2,
        action_low=[-2.0],
        action_high=[2.0],
        max_episode_steps=100,
    )
    # Pendulum-v1: 3 features, torque in [-2, 2], 200 steps (gymnasium's registration).
    spec = envspec.probe("gym:Pendulum-v1")
    assert (spec.name, spec.obs_dim, spec.action_low, spec.action_high, spec.max_episode_steps) == (
        "Pendulum-v1", 3, [-2.0], [2.0], 200
    )  # fmt: skip
    # Without a time limit the spec says so (the launcher then needs --max-episode-steps).
    assert envspec.probe(f"{POINT_MASS}:PointMass").max_episode_steps is None


@pytest.mark.parametrize(
    ("entry", "kwargs", "message"),
    [
        ("gym:CartPole-v1", {}, "the action space is Discrete(2): anf needs a 1-D float Box with finite bounds"),
        (f"{POINT_MASS}:make_unbounded", {}, "is unbounded: anf's policies act in a box"),
        (
            f"{POINT_MASS}:make_dict_observation",
            {},
            "the observation space is Dict('x': Box(-1.0, 1.0, (1,), float32))",
        ),
        (
            f"{POINT_MASS}:make_raising",
            {},
            "make_raising(**kwargs) raised RuntimeError: the test factory fails on purpose",
        ),
        (f"{POINT_MASS}:make", {"mass": 1}, "make(**kwargs) raised TypeError"),
        (f"{POINT_MASS}:nothing", {}, "module 'envs.point_mass' has no 'nothing'"),
        ("python:no_such_module_here:make", {}, "module 'no_such_module_here' does not import: ModuleNotFoundError"),
        ("gym:NoSuchEnv-v0", {}, "gymnasium.make('NoSuchEnv-v0') failed"),
        ("point_mass", {}, "an env of your own is python:MODULE:CALLABLE or gym:ID"),
        (f"{POINT_MASS}:np", {}, "'np' is not callable"),
    ],
)
def test_what_anf_cannot_take_is_refused_naming_it(entry: str, kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(envspec.EnvSpecError) as error:
        envspec.probe(entry, kwargs)
    assert message in str(error.value), str(error.value)


def test_kwargs_are_a_json_object() -> None:
    assert envspec.parse_kwargs('{"force": 0.5}') == {"force": 0.5}
    with pytest.raises(envspec.EnvSpecError, match="--env-kwargs is not JSON"):
        envspec.parse_kwargs("{force: 0.5}")
    with pytest.raises(envspec.EnvSpecError, match="must be a JSON object of keyword arguments"):
        envspec.parse_kwargs("[1, 2]")


def test_the_command_prints_one_json_line_the_spec_or_the_error() -> None:
    def run(*args: str) -> tuple[int, dict[str, object]]:
        result = subprocess.run(
            [sys.executable, "-m", "anf.envspec", *args],
            capture_output=True,
            text=True,
            check=False,
            cwd=TESTS,
        )
        [line] = result.stdout.splitlines()
        return result.returncode, json.loads(line)

    code, spec = run(f"{POINT_MASS}:make", "--kwargs", '{"force": 0.5}')
    assert (code, spec["obs_dim"], spec["action_high"], spec["max_episode_steps"]) == (0, 2, [0.5], 100)
    code, error = run("gym:CartPole-v1")
    assert code == 2 and "Discrete(2)" in str(error["error"]), error
    code, error = run(f"{POINT_MASS}:make", "--kwargs", "not json")
    assert code == 2 and "--env-kwargs is not JSON" in str(error["error"]), error
