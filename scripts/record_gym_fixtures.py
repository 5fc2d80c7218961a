"""Record reference episodes from Gymnasium for anf's alignment tests.

Needs CPython <= 3.10 with `gymnasium==1.4.0`, `mujoco==2.2.2` and `numpy<2`:

    python3.10 -m venv /tmp/gymref && /tmp/gymref/bin/pip install gymnasium==1.4.0 mujoco==2.2.2 "numpy<2" imageio packaging
    /tmp/gymref/bin/python scripts/record_gym_fixtures.py tests/fixtures/gym

Gymnasium only ships v4 of these tasks. Its formulas equal v3's, except that
Humanoid-v4 calls mj_rnePostConstraint (non-zero cfrc_ext, obs[292:376]) and
has no contact cost; the Rust tests account for that.

For every task and action style this writes, into the output folder:
  <name>.init.json      {"qpos": [...], "qvel": [...]} right after reset
  <name>.actions.txt    one action per line, numbers separated by spaces
  <name>.expected.jsonl one line per step: step, reward, terminated, truncated, obs
  <name>.meta.json      gym id, seed, action style, versions, reset observation
Floats are written with repr(), which round-trips exactly.
"""
import json
import sys
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

TASKS = {
    "HalfCheetah-v3": "HalfCheetah-v4",
    "Hopper-v3": "Hopper-v4",
    "Walker2d-v3": "Walker2d-v4",
    "Humanoid-v3": "Humanoid-v4",
}
# "uniform": actions uniform over the action box; "gentle": a tenth of that,
# so the contact-rich tasks survive long enough to test many steps.
STYLES = {"uniform": 1.0, "gentle": 0.1}
MAX_STEPS = 1000


def floats(xs):
    return [float(x) for x in xs]


def record(task, gym_id, style, scale, seed, out):
    env = gym.make(gym_id)
    env.reset(seed=seed)
    sim = env.unwrapped
    qpos, qvel = sim.data.qpos.copy(), sim.data.qvel.copy()
    # Start again from the recorded state exactly as anf's set_state does
    # (mj_resetData, write qpos/qvel, mj_forward): mj_forward normalises
    # Humanoid's quaternion, so the state right after Gym's own reset is one
    # rounding step away from a state set from these numbers.
    mujoco.mj_resetData(sim.model, sim.data)
    sim.set_state(qpos, qvel)
    reset_obs = sim._get_obs()
    init = {"qpos": floats(qpos), "qvel": floats(qvel)}
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    actions, lines = [], []
    for step in range(1, MAX_STEPS + 1):
        action = rng.uniform(low, high) * scale
        obs, reward, terminated, truncated, _ = env.step(action)
        actions.append(" ".join(repr(float(a)) for a in action))
        lines.append(json.dumps({
            "step": step,
            "reward": float(reward),
            "terminated": bool(terminated),
            "truncated": bool(truncated),
            "obs": floats(obs),
        }))
        if terminated or truncated:
            break
    name = f"{task}-{style}"
    (out / f"{name}.init.json").write_text(json.dumps(init) + "\n")
    (out / f"{name}.actions.txt").write_text("\n".join(actions) + "\n")
    (out / f"{name}.expected.jsonl").write_text("\n".join(lines) + "\n")
    meta = {
        "task": task,
        "gym_id": gym_id,
        "seed": seed,
        "action_style": style,
        "action_scale": scale,
        "steps": len(lines),
        "gymnasium_version": gym.__version__,
        "mujoco_version": mujoco.__version__,
        "reset_obs": floats(reset_obs),
    }
    (out / f"{name}.meta.json").write_text(json.dumps(meta) + "\n")
    print(f"{name}: {len(lines)} steps")


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "tests/fixtures/gym")
    out.mkdir(parents=True, exist_ok=True)
    assert mujoco.__version__ == "2.2.2", f"need mujoco 2.2.2, found {mujoco.__version__}"
    assert gym.__version__ == "1.4.0", f"need gymnasium 1.4.0, found {gym.__version__}"
    for i, (task, gym_id) in enumerate(TASKS.items()):
        for j, (style, scale) in enumerate(STYLES.items()):
            record(task, gym_id, style, scale, 1000 + 10 * i + j, out)


if __name__ == "__main__":
    main()
