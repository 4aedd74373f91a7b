"""Minari datasets for the import tests, made and read by the real minari (0.5.4).

    minari_datasets.py make ID FORMAT PHYSICS   a Hopper-v5 dataset from minari.DataCollector
    minari_datasets.py check ID NPZ             minari's loader against `batchrl batch export --npz`
    minari_datasets.py corrupt SRC DST DEFECT   a copy of dataset dir SRC with one defect (h5py)

MINARI_DATASETS_PATH must name the (temporary) directory the datasets live in.
`make` prints the dataset's directory; `check` prints a JSON summary and exits
non-zero, naming the array, on the first difference.
"""

import json
import os
import shutil
import sys

import gymnasium as gym
import numpy as np


class PhysicsState:
    """A StepDataCallback that adds the physics state to every step's infos."""

    def __new__(cls):
        from minari import StepDataCallback

        class WithState(StepDataCallback):
            def __call__(self, env, **kwargs):
                step = super().__call__(env, **kwargs)
                data = env.unwrapped.data
                # Only these keys: minari needs the same info keys at reset and
                # at every step, and Hopper-v5's reset info has fewer.
                step["info"] = {"qpos": data.qpos.copy(), "qvel": data.qvel.copy()}
                return step

        return WithState()


def make(dataset_id, data_format, physics):
    import minari
    from minari import DataCollector, StepDataCallback

    # 30 steps: a random Hopper falls (terminates) before it in some episodes
    # and is cut by the time limit (truncated) in others.
    env = gym.make("Hopper-v5", max_episode_steps=30)
    callback = type(PhysicsState()) if physics == "qpos" else StepDataCallback
    env = DataCollector(
        env,
        step_data_callback=callback,
        record_infos=physics == "qpos",
        data_format=data_format,
    )
    env.action_space.seed(0)
    ends = {"terminated": 0, "truncated": 0}
    episode = 0
    while min(ends.values()) < 2 or episode < 5:
        if episode >= 200:
            sys.exit(f"no mix of terminated and truncated episodes after {episode}: {ends}")
        env.reset(seed=episode)
        while True:
            # Small actions keep the hopper up for longer.
            action = 0.3 * env.action_space.sample()
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                ends["terminated" if terminated else "truncated"] += 1
                break
        episode += 1
    dataset = env.create_dataset(
        dataset_id=dataset_id,
        algorithm_name="random (0.3 x uniform)",
        code_permalink="https://example.org/batchrl/tests/python/minari_datasets.py",
        ref_min_score=0.0,
        ref_max_score=1000.0,
    )
    print(dataset.storage.data_path.parent)


def check(dataset_id, npz_path):
    import minari

    dataset = minari.load_dataset(dataset_id)
    ours = np.load(npz_path)
    rows = {k: [] for k in ("obs", "next_obs", "action", "reward", "not_done", "episode", "t")}
    qpos, qvel = [], []
    for k, ep in enumerate(dataset.iterate_episodes()):
        steps = len(ep.rewards)
        assert ep.observations.shape[0] == steps + 1
        rows["obs"].append(ep.observations[:-1])
        rows["next_obs"].append(ep.observations[1:])
        rows["action"].append(ep.actions)
        rows["reward"].append(ep.rewards)
        # A termination cuts the bootstrap; a truncation (the time limit) does not,
        # nor does a termination on the time limit's step (our batches' rule).
        rows["not_done"].append(~(ep.terminations & ~ep.truncations))
        rows["episode"].append(np.full(steps, k))
        rows["t"].append(np.arange(steps))
        if ep.infos and "qpos" in ep.infos:
            qpos.append(ep.infos["qpos"][:-1])
            qvel.append(ep.infos["qvel"][:-1])
    want = {k: np.concatenate(v) for k, v in rows.items()}
    casts = {"obs": np.float32, "next_obs": np.float32, "action": np.float32,
             "reward": np.float32, "not_done": np.uint8, "episode": np.uint32, "t": np.uint32}
    for key, dtype in casts.items():
        expected = want[key].astype(dtype)
        got = ours[key]
        if got.dtype != expected.dtype or got.shape != expected.shape or not np.array_equal(got, expected):
            sys.exit(f"{key}: ours {got.dtype}{got.shape} differs from minari's {expected.dtype}{expected.shape}")
    state = ours["state"]
    if qpos:
        qpos, qvel = np.concatenate(qpos), np.concatenate(qvel)
        nq, nv = qpos.shape[1], qvel.shape[1]
        # The physics state column is MuJoCo's mjSTATE_TIME | QPOS | QVEL | ACT |
        # WARMSTART: time, then qpos, then qvel.
        if state.shape[0] != qpos.shape[0] or not np.array_equal(state[:, 1:1 + nq], qpos):
            sys.exit(f"state: its qpos columns differ from minari's infos/qpos")
        if not np.array_equal(state[:, 1 + nq:1 + nq + nv], qvel):
            sys.exit(f"state: its qvel columns differ from minari's infos/qvel")
    elif state.size != 0:
        sys.exit(f"state: {state.shape}, but the dataset has no physics state")
    print(json.dumps({
        "episodes": dataset.total_episodes,
        "steps": int(dataset.total_steps),
        "terminals": int((want["not_done"] == 0).sum()),
        "truncations": int(sum(e.truncations.sum() for e in dataset.iterate_episodes())),
        "terminations": int(sum(e.terminations.sum() for e in dataset.iterate_episodes())),
        "physics_state": bool(len(qpos)),
    }))


def corrupt(src, dst, defect):
    import h5py

    shutil.rmtree(dst, ignore_errors=True)
    shutil.copytree(src, dst)
    data = os.path.join(dst, "data", "main_data.hdf5")
    if defect == "no-metadata":
        os.remove(os.path.join(dst, "data", "metadata.json"))
        return
    if defect == "arrow-no-episode":
        shutil.rmtree(os.path.join(dst, "data", "1"))
        return
    with h5py.File(data, "a") as f:
        ep = f["episode_1"]
        if defect == "obs-rows":
            # T rows of observations instead of T + 1.
            obs = ep["observations"][:-1]
            del ep["observations"]
            ep.create_dataset("observations", data=obs)
        elif defect == "nan":
            rewards = ep["rewards"][()]
            rewards[2] = np.nan
            ep["rewards"][...] = rewards
        elif defect == "int-actions":
            actions = ep["actions"][()]
            del ep["actions"]
            ep.create_dataset("actions", data=actions.astype(np.int32))
        elif defect == "ragged":
            terminations = ep["terminations"][:-1]
            del ep["terminations"]
            ep.create_dataset("terminations", data=terminations)
        else:
            sys.exit(f"unknown defect {defect}")


if __name__ == "__main__":
    mode, args = sys.argv[1], sys.argv[2:]
    {"make": make, "check": check, "corrupt": corrupt}[mode](*args)
