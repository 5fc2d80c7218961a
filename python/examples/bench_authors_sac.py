#!/usr/bin/env python3
"""Updates per second of the paper authors' own dense SAC, printed, not asserted.

Measures ``SAC.update_parameters(memory, batch_size, updates)`` from the authors' PyTorch code
(``algorithms/sac_based/sac.py`` of https://github.com/bramgrooten/automatic-noise-filtering) on
HalfCheetah-shaped data (17 state features, 6 actions in [-1, 1]) with noise features, on the
CPU, so that it can be set beside our learners' rates measured in the same sitting.

Their code is used, not re-implemented: ``--authors DIR`` is a checkout of their repository,
put on ``sys.path``; the script imports their ``SAC`` and ``ReplayMemory`` and builds the
``args`` from their own ``utils.add_arguments`` defaults, with the paper's dense SAC settings
set on top (printed). Their replay memory is filled with random transitions of the 17 real
features; their networks append the Gaussian noise features in every forward pass. A timed
update is their whole ``update_parameters`` call, as their training loop pays it: sampling the
batch from their memory, converting it to tensors, both losses and optimiser steps, the soft
target update and the ``.item()`` calls of the returned losses.

Their ``utils/utils.py`` imports ``gym`` and ``wandb`` at module level; the update never uses
them, so when one of them is not importable an empty placeholder module stands in for it (the
script prints which; touching a placeholder's attributes raises ``AttributeError``).

Get their code with ``git clone https://github.com/bramgrooten/automatic-noise-filtering DIR``,
or from a local mirror with ``git -C MIRROR worktree add DIR HEAD`` or
``git -C MIRROR archive HEAD algorithms 'utils/*.py' utils/noise_distributions | tar -x -C DIR``
(only the code; the pretrained model file may be absent from a mirror).

Usage, with an interpreter that has torch and numpy (gymnasium optional)::

    taskset -c 1 python python/examples/bench_authors_sac.py --authors DIR --threads 1
    ... --noise-fraction 0.9 0.98 --updates 500 --rounds 3
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
import types
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import torch

STATE_DIM = 17
ACTION_DIM = 6
# Imported at module level by their code, never used by SAC.update_parameters.
UNUSED_BY_UPDATE = ("gym", "wandb")
# The paper's dense SAC; everything else keeps the default of their utils.add_arguments.
PAPER_SAC = {
    "policy": "SAC",
    "sac_type": "Gaussian",
    "discount": 0.99,
    "tau": 0.005,
    "temperature": 0.2,
    "automatic_entropy_tuning": False,
    "target_update_interval": 1,
    "lr": 1e-3,
    "num_hid_neurons": 256,
    "num_hid_layers": 2,
    "activation": "relu",
    "optimizer": "adam",
    "fake_noise_std": 1.0,
    "load_noise_distribution": "",
    "batch_size": 100,
}


def placeholder(name: str) -> types.ModuleType:
    """An empty module for ``name`` whose every attribute lookup fails loudly."""
    module = types.ModuleType(name, f"empty placeholder for {name} (bench_authors_sac.py)")

    def missing(attribute: str) -> NoReturn:
        raise AttributeError(f"{name} is an empty placeholder here, it has no {attribute!r}")

    module.__dict__["__getattr__"] = missing
    return module


def stand_in_for_missing() -> list[str]:
    """Puts placeholders into ``sys.modules`` for the unused modules that fail to import."""
    replaced = []
    for name in UNUSED_BY_UPDATE:
        try:
            importlib.import_module(name)
        except Exception as error:
            sys.modules[name] = placeholder(name)
            replaced.append(f"{name} ({type(error).__name__}: {error})")
    return replaced


def load_authors(root: Path) -> tuple[Any, Any, Any]:
    """Their ``utils.utils``, ``SAC`` and ``ReplayMemory``, imported from the checkout ``root``."""
    root = root.resolve()
    if not (root / "algorithms" / "sac_based" / "sac.py").is_file():
        sys.exit(f"{root} is not a checkout of bramgrooten/automatic-noise-filtering")
    sys.path.insert(0, str(root))
    replaced = stand_in_for_missing()
    print("placeholder modules:", "; ".join(replaced) if replaced else "none (all imported for real)")
    # In the order of their main.py: utils.utils first (it imports the algorithms in turn).
    modules = [importlib.import_module(name) for name in ("utils.utils", "algorithms.sac_based.sac")]
    modules.append(importlib.import_module("utils.replay_memory_sac"))
    for module in modules:
        # Their packages have no __init__.py: a regular `utils` package elsewhere would win.
        if module.__file__ is None or not Path(module.__file__).resolve().is_relative_to(root):
            sys.exit(f"{module.__name__} was imported from {module.__file__}, not from {root}")
    utils, sac, memory = modules
    return utils, sac.SAC, memory.ReplayMemory


def authors_args(utils: Any, settings: dict[str, Any]) -> argparse.Namespace:
    """Their defaults from ``utils.add_arguments``, with ``settings`` set on top."""
    parser = argparse.ArgumentParser()
    utils.add_arguments(parser)
    args = parser.parse_args([])
    unknown = sorted(set(settings) - set(vars(args)))
    if unknown:
        sys.exit(f"their add_arguments has no {unknown}")
    vars(args).update(settings)
    return args


def action_space() -> Any:
    """The box [-1, 1]^6; their code reads ``.shape``, ``.high`` and ``.low``."""
    low, high = -np.ones(ACTION_DIM, np.float32), np.ones(ACTION_DIM, np.float32)
    try:
        from gymnasium.spaces import Box
    except ImportError:
        return types.SimpleNamespace(shape=low.shape, low=low, high=high)
    return Box(low, high, dtype=np.float32)


def filled_memory(replay_memory: Any, size: int, seed: int) -> Any:
    """Their ``ReplayMemory`` with ``size`` random transitions of the 17 real features."""
    memory = replay_memory(size, seed)
    rng = np.random.default_rng(seed)
    states = rng.normal(size=(size + 1, STATE_DIM))
    actions = rng.uniform(-1.0, 1.0, size=(size, ACTION_DIM)).astype(np.float32)
    rewards = rng.normal(size=size)
    for i in range(size):
        # Their memory's last slot holds the mask "not done" (1.0), which their update multiplies in.
        memory.push(states[i], actions[i], float(rewards[i]), states[i + 1], 1.0)
    return memory


def bench(sac: Any, memory: Any, args: argparse.Namespace, warmup: int, updates: int, rounds: int) -> list[float]:
    """Updates per second of ``rounds`` rounds of ``updates`` updates, after ``warmup`` updates."""
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    agent = sac(STATE_DIM, action_space(), args, torch.device("cpu"))
    print(
        f"network input: {agent.dim_state_with_fake} state features "
        f"({STATE_DIM} real + {agent.policy.num_fake_features} noise) + {ACTION_DIM} actions for the critics"
    )
    done = 0
    for _ in range(warmup):
        agent.update_parameters(memory, args.batch_size, done)
        done += 1
    rates = []
    for round_ in range(1, rounds + 1):
        start = time.perf_counter()
        for _ in range(updates):
            agent.update_parameters(memory, args.batch_size, done)
            done += 1
        rate = updates / (time.perf_counter() - start)
        rates.append(rate)
        print(
            f"authors SAC n_f {args.fake_features} threads {torch.get_num_threads()} "
            f"round {round_}: {rate:.1f} updates/s ({updates} updates)"
        )
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--authors", type=Path, required=True, help="checkout of the authors' repository")
    parser.add_argument("--noise-fraction", type=float, nargs="+", default=[0.9], help="fake_features, e.g. 0.9 0.98")
    parser.add_argument("--updates", type=int, default=500, help="timed updates per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--warmup", type=int, default=50, help="untimed updates before the rounds")
    parser.add_argument("--memory", type=int, default=10_000, help="transitions in their replay memory")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    options = parser.parse_args()

    torch.set_num_threads(options.threads)
    utils, sac, replay_memory = load_authors(options.authors)
    print(f"torch {torch.__version__}, numpy {np.__version__}, torch threads {torch.get_num_threads()}, device cpu")
    print(f"authors' code: {options.authors.resolve()}")

    for noise_fraction in options.noise_fraction:
        settings = {**PAPER_SAC, "fake_features": noise_fraction}
        args = authors_args(utils, settings)
        print(f"\nnoise fraction {noise_fraction}")
        print("args set here:", ", ".join(f"{k}={v!r}" for k, v in settings.items()))
        defaults = {k: v for k, v in sorted(vars(args).items()) if k not in settings}
        print("args at their defaults:", ", ".join(f"{k}={v!r}" for k, v in defaults.items()))
        memory = filled_memory(replay_memory, options.memory, args.seed)
        rates = bench(sac, memory, args, options.warmup, options.updates, options.rounds)
        print(
            f"authors SAC n_f {noise_fraction} threads {torch.get_num_threads()} "
            f"mean: {sum(rates) / len(rates):.1f} updates/s over {len(rates)} rounds"
        )


if __name__ == "__main__":
    main()
