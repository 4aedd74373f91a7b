#!/usr/bin/env python3
"""Checks the models of batchrl's Gymnasium v5 tasks against Gymnasium 1.4.0's
assets and records the trajectory fixtures that crates/mjenv/tests/gym_v5_reference.rs
replays.

Needs `pip install mujoco==3.17.0 gymnasium==1.4.0` (a developer tool: neither
the build nor the tests need Python; `.venv/bin/python` of `make python` has
both). For each task it
  1. compiles our MJCF and the Gymnasium asset that `gymnasium.make(ID)` loads and
     compares every numeric array of the two mjModels that the physics reads, bit
     for bit (as scripts/gym_reference.py does for the v1 models);
  2. runs `gymnasium.make(ID)` itself, with every default, from `env.reset(seed=SEED)`
     under fixed pseudo-random float64 actions (some beyond the control range:
     MuJoCo clamps ctrl, the control cost sees the raw action), resetting with
     `env.reset()` whenever an episode ends, and writes per step the action, the
     observation, reward, terminated, truncated and qpos/qvel to
     crates/mjenv/tests/data/<task>_v5.traj.

The actions are float64 on purpose: with float32 actions (what
`action_space.sample()` gives) Gymnasium computes the control cost in float32.
"""
import os
import sys

import numpy as np
import gymnasium

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from gym_reference import GYM_ASSETS, ROOT, compare  # noqa: E402

import mujoco  # noqa: E402

# id -> (our model file, Gymnasium's asset, fixture, env steps recorded, seed).
# The Reacher fixture spans three 50-step episodes (time-limit truncations);
# the Hopper, Walker2d, Ant and InvertedPendulum ones fall (terminations).
TASKS = {
    "Hopper-v5": ("hopper.xml", "hopper.xml", "hopper_v5.traj", 150, 1),
    "Walker2d-v5": ("walker2d_v5.xml", "walker2d_v5.xml", "walker2d_v5.traj", 150, 2),
    "HalfCheetah-v5": ("half_cheetah.xml", "half_cheetah.xml", "half_cheetah_v5.traj", 120, 3),
    "Ant-v5": ("ant.xml", "ant.xml", "ant_v5.traj", 100, 4),
    "Reacher-v5": ("reacher.xml", "reacher.xml", "reacher_v5.traj", 150, 5),
    "InvertedPendulum-v5": ("inverted_pendulum.xml", "inverted_pendulum.xml",
                            "inverted_pendulum_v5.traj", 150, 6),
}


def numbers(xs):
    return " ".join(repr(float(x)) for x in xs)


def record(env_id, steps, seed, path):
    env = gymnasium.make(env_id)
    base = env.unwrapped
    assert os.path.basename(base.fullpath) == TASKS[env_id][1], base.fullpath
    m, d = base.model, base.data
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    rng = np.random.default_rng(1000 + seed)
    rows = []
    obs, _ = env.reset(seed=seed)
    rows.append("reset " + numbers(np.concatenate([d.qpos, d.qvel, obs])))
    counts = {"terminated": 0, "truncated": 0}
    for _ in range(steps):
        action = rng.uniform(1.2 * lo, 1.2 * hi)
        obs, reward, terminated, truncated, _ = env.step(action)
        rows.append("step " + numbers(np.concatenate(
            [action, obs, [reward, terminated, truncated], d.qpos, d.qvel])))
        counts["terminated"] += bool(terminated)
        counts["truncated"] += bool(truncated)
        if terminated or truncated:
            obs, _ = env.reset()
            rows.append("reset " + numbers(np.concatenate([d.qpos, d.qvel, obs])))
    dims = f"nu {m.nu} nq {m.nq} nv {m.nv} obs {obs.size}"
    with open(path, "w") as f:
        f.write(f"# {os.path.basename(path)}: gymnasium.make({env_id!r}) of Gymnasium "
                f"{gymnasium.__version__} on MuJoCo {mujoco.__version__}, reset(seed={seed}), "
                f"{steps} steps; {dims}\n")
        f.write("# 'reset' rows: qpos, qvel, observation that env.reset returned; 'step' rows: "
                "action, observation, reward, terminated, truncated (0/1), qpos, qvel after the step\n")
        f.write("\n".join(rows) + "\n")
    env.close()
    return counts


def main():
    failed = False
    for env_id, (ours_file, gym_file, name, steps, seed) in TASKS.items():
        ours = mujoco.MjModel.from_xml_path(os.path.join(ROOT, "models", ours_file))
        theirs = mujoco.MjModel.from_xml_path(os.path.join(GYM_ASSETS, gym_file))
        bad = compare(ours, theirs)
        print(f"{env_id}: models/{ours_file} vs {gym_file}: "
              f"{'identical physics' if not bad else 'DIFFERS'}")
        for line in bad:
            print("   ", line)
        failed |= bool(bad)
        counts = record(env_id, steps, seed,
                        os.path.join(ROOT, "crates", "mjenv", "tests", "data", name))
        print(f"    {name}: {steps} steps, {counts['terminated']} terminated, "
              f"{counts['truncated']} truncated")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
