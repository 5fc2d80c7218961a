"""Stable-Baselines3's SAC on one of anf's noisy tasks: an existing Python SAC, anf's env.

Needs ``pip install stable-baselines3`` (and so PyTorch), which anf does not.

    python python/examples/sb3_sac.py --task HalfCheetah-v3 --noise-fraction 0.9 --steps 30000
"""

from __future__ import annotations

import argparse
import time

import torch
from stable_baselines3 import SAC
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

import anf


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="HalfCheetah-v3", choices=anf.TASKS)
    parser.add_argument("--noise-fraction", type=float, default=0.9, help="n_f in [0, 1)")
    parser.add_argument("--steps", type=int, default=30_000, help="env steps, the first 5000 random")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="PyTorch's CPU threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    env = anf.make(args.task, noise_fraction=args.noise_fraction)
    model = SAC("MlpPolicy", env, learning_starts=5_000, seed=args.seed, device="cpu", verbose=1)
    start = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    elapsed = time.perf_counter() - start
    eval_env = Monitor(anf.make(args.task, noise_fraction=args.noise_fraction))
    eval_env.reset(seed=args.seed + 1000)
    mean, std = evaluate_policy(model, eval_env, n_eval_episodes=5, deterministic=True)
    print(
        f"SB3 SAC on anf {args.task} n_f {args.noise_fraction}: {args.steps} steps in {elapsed:.0f} s "
        f"({args.steps / elapsed:.0f} steps/s), evaluation return {mean:.1f} +- {std:.1f} over 5 episodes"
    )


if __name__ == "__main__":
    main()
