"""D4RL-layout HDF5 files for the import tests, written with h5py as D4RL's
files are laid out (`d4rl/offline_env.py`), and read back as D4RL reads them.

    d4rl_files.py make OUT NEXT PHYSICS   Hopper-v5 rollouts as one flat file
                                          (NEXT: next | none, PHYSICS: qpos | none)
    d4rl_files.py check H5 NPZ            the file's transitions against
                                          `batchrl batch export --npz`
    d4rl_files.py corrupt SRC DST DEFECT  a copy of SRC with one defect

`check` computes the transitions independently: without `next_observations`
by `d4rl.qlearning_dataset`'s loop (copied below), with them every row with
its own next observation. It prints a JSON summary and exits non-zero,
naming the array, on the first difference.
"""

import json
import shutil
import sys

import gymnasium as gym
import h5py
import numpy as np


def make(out, next_obs, physics):
    # 30 steps: a random Hopper falls (terminal) before it in some episodes
    # and times out in others; the file ends inside an episode, as D4RL's
    # files cut at a step budget do.
    env = gym.make("Hopper-v5", max_episode_steps=30)
    env.action_space.seed(0)
    rows = {k: [] for k in ("observations", "actions", "rewards", "terminals",
                            "timeouts", "next_observations", "qpos", "qvel")}
    ends = {"terminal": 0, "timeout": 0}
    episode = 0
    while min(ends.values()) < 2 or episode < 5:
        if episode >= 200:
            sys.exit(f"no mix of terminal and timed-out episodes after {episode}: {ends}")
        obs, _ = env.reset(seed=episode)
        while True:
            data = env.unwrapped.data
            rows["qpos"].append(data.qpos.copy())
            rows["qvel"].append(data.qvel.copy())
            action = 0.3 * env.action_space.sample()
            next_o, reward, terminated, truncated, _ = env.step(action)
            rows["observations"].append(obs)
            rows["actions"].append(action)
            rows["rewards"].append(reward)
            rows["terminals"].append(terminated)
            rows["timeouts"].append(truncated and not terminated)
            rows["next_observations"].append(next_o)
            obs = next_o
            if terminated or truncated:
                ends["terminal" if terminated else "timeout"] += 1
                break
        episode += 1
    # A tail of an episode the file's budget cut: neither flag on its last row.
    obs, _ = env.reset(seed=episode)
    for _ in range(5):
        data = env.unwrapped.data
        rows["qpos"].append(data.qpos.copy())
        rows["qvel"].append(data.qvel.copy())
        action = 0.3 * env.action_space.sample()
        next_o, reward, terminated, truncated, _ = env.step(action)
        assert not (terminated or truncated)
        for k, v in (("observations", obs), ("actions", action), ("rewards", reward),
                     ("terminals", False), ("timeouts", False), ("next_observations", next_o)):
            rows[k].append(v)
        obs = next_o
    with h5py.File(out, "w") as f:
        # D4RL's dtypes: float32 arrays, bool flags, float64 physics state.
        for k in ("observations", "actions", "rewards"):
            f.create_dataset(k, data=np.array(rows[k], dtype=np.float32))
        for k in ("terminals", "timeouts"):
            f.create_dataset(k, data=np.array(rows[k], dtype=bool))
        if next_obs == "next":
            f.create_dataset("next_observations",
                             data=np.array(rows["next_observations"], dtype=np.float32))
        if physics == "qpos":
            f.create_dataset("infos/qpos", data=np.array(rows["qpos"]))
            f.create_dataset("infos/qvel", data=np.array(rows["qvel"]))
        f.create_dataset("metadata/algorithm", data="random (0.3 x uniform)")
    print(json.dumps({"rows": len(rows["rewards"]), **ends}))


def qlearning_dataset(f):
    """d4rl.qlearning_dataset(env, dataset, terminate_on_end=False), its loop."""
    n = f["rewards"].shape[0]
    obs_, next_obs_, action_, reward_, done_, episode_, t_ = [], [], [], [], [], [], []
    episode, t = 0, 0
    for i in range(n - 1):
        obs = f["observations"][i].astype(np.float32)
        new_obs = f["observations"][i + 1].astype(np.float32)
        done_bool = bool(f["terminals"][i])
        final_timestep = bool(f["timeouts"][i])
        if final_timestep:
            # Dropped; it ends its episode.
            if t > 0:
                episode, t = episode + 1, 0
            continue
        obs_.append(obs)
        next_obs_.append(new_obs)
        action_.append(f["actions"][i])
        reward_.append(f["rewards"][i])
        done_.append(done_bool)
        episode_.append(episode)
        t_.append(t)
        t += 1
        if done_bool:
            episode, t = episode + 1, 0
    keep = [i for i in range(n - 1) if not f["timeouts"][i]]
    return obs_, next_obs_, action_, reward_, done_, episode_, t_, keep


def every_row(f):
    """With next_observations: every row, its own next observation."""
    n = f["rewards"].shape[0]
    terminals, timeouts = f["terminals"][()], f["timeouts"][()]
    episode_, t_ = [], []
    episode, t = 0, 0
    for i in range(n):
        episode_.append(episode)
        t_.append(t)
        t += 1
        if terminals[i] or timeouts[i]:
            episode, t = episode + 1, 0
    done = terminals & ~timeouts
    return (f["observations"][()], f["next_observations"][()], f["actions"][()],
            f["rewards"][()], done, episode_, t_, list(range(n)))


def check(h5, npz_path):
    ours = np.load(npz_path)
    with h5py.File(h5, "r") as f:
        rule = every_row if "next_observations" in f else qlearning_dataset
        obs, next_obs, action, reward, done, episode, t, keep = rule(f)
        want = {
            "obs": np.array(obs, dtype=np.float32),
            "next_obs": np.array(next_obs, dtype=np.float32),
            "action": np.array(action, dtype=np.float32),
            "reward": np.array(reward, dtype=np.float32),
            "not_done": (~np.array(done, dtype=bool)).astype(np.uint8),
            "episode": np.array(episode, dtype=np.uint32),
            "t": np.array(t, dtype=np.uint32),
        }
        for key, expected in want.items():
            got = ours[key]
            if got.dtype != expected.dtype or got.shape != expected.shape \
                    or not np.array_equal(got, expected):
                sys.exit(f"{key}: ours {got.dtype}{got.shape} differs from D4RL's "
                         f"{expected.dtype}{expected.shape}")
        state = ours["state"]
        if "infos/qpos" in f:
            qpos, qvel = f["infos/qpos"][()][keep], f["infos/qvel"][()][keep]
            nq, nv = qpos.shape[1], qvel.shape[1]
            # mjSTATE_TIME | QPOS | QVEL | ...: time, then qpos, then qvel.
            if state.shape[0] != len(keep) or not np.array_equal(state[:, 1:1 + nq], qpos):
                sys.exit("state: its qpos columns differ from the file's infos/qpos")
            if not np.array_equal(state[:, 1 + nq:1 + nq + nv], qvel):
                sys.exit("state: its qvel columns differ from the file's infos/qvel")
        elif state.size != 0:
            sys.exit(f"state: {state.shape}, but the file has no physics state")
        print(json.dumps({
            "transitions": len(keep),
            "terminals": int(np.sum(done)),
            "episodes": int(want["episode"][-1]) + 1,
            "physics_state": "infos/qpos" in f,
        }))


def corrupt(src, dst, defect):
    shutil.copyfile(src, dst)
    with h5py.File(dst, "a") as f:
        if defect == "nan":
            obs = f["observations"][()]
            obs[4, 2] = np.nan
            f["observations"][...] = obs
        elif defect == "ragged":
            rewards = f["rewards"][:-1]
            del f["rewards"]
            f.create_dataset("rewards", data=rewards)
        elif defect == "no-actions":
            del f["actions"]
        elif defect == "float-terminals":
            # Floats are read as flags where they are 0 or 1 (older D4RL files).
            terminals = f["terminals"][()].astype(np.float32)
            terminals[3] = 0.5
            del f["terminals"]
            f.create_dataset("terminals", data=terminals)
        elif defect == "ok-float-flags":
            for k in ("terminals", "timeouts"):
                flags = f[k][()].astype(np.float32)
                del f[k]
                f.create_dataset(k, data=flags)
        else:
            sys.exit(f"unknown defect {defect}")


if __name__ == "__main__":
    mode, args = sys.argv[1], sys.argv[2:]
    {"make": make, "check": check, "corrupt": corrupt}[mode](*args)
