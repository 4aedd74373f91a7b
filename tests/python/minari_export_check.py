"""`batchrl batch export --minari` checked with the real minari (0.5.4).

    minari_export_check.py batch ID NPZ ENV QPOS_AT     the dataset ID against the batch's --npz export
    minari_export_check.py roundtrip ORIGINAL EXPORTED  a DataCollector dataset against its import, exported
    minari_export_check.py same NPZ_A NPZ_B QPOS_AT NQ NV  two --npz exports hold the same transitions

MINARI_DATASETS_PATH must name the directory the datasets live in (for
`roundtrip`, ORIGINAL and EXPORTED are `ROOT:ID` pairs). QPOS_AT is the
column of the batch's physics state where qpos starts (1 for MuJoCo tasks:
time, qpos, qvel, ...). Each mode prints a JSON summary and exits non-zero,
naming the array, on the first difference.
"""

import json
import os
import sys

import numpy as np


def fail(message):
    sys.exit(message)


def same(name, got, want):
    """`got` must have `want`'s dtype, shape and values."""
    got, want = np.asarray(got), np.asarray(want)
    if got.dtype != want.dtype or got.shape != want.shape or not np.array_equal(got, want):
        fail(f"{name}: got {got.dtype}{got.shape}, expected {want.dtype}{want.shape}"
             f"{'' if got.shape != want.shape else ' with other values'}")


def load(root, dataset_id):
    import minari

    os.environ["MINARI_DATASETS_PATH"] = root
    return minari.load_dataset(dataset_id)


def episodes_of(npz):
    """Index ranges of the batch's episodes (runs of one episode index)."""
    episode = npz["episode"]
    cuts = np.flatnonzero(np.diff(episode.astype(np.int64)) != 0) + 1
    bounds = [0, *cuts.tolist(), len(episode)]
    return [range(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def check_batch(dataset_id, npz_path, env, qpos_at):
    qpos_at = int(qpos_at)
    dataset = load(os.environ["MINARI_DATASETS_PATH"], dataset_id)
    ours = np.load(npz_path)
    ranges = episodes_of(ours)
    meta = dataset.storage.metadata
    if dataset.total_episodes != len(ranges):
        fail(f"total_episodes: {dataset.total_episodes}, the batch has {len(ranges)} episodes")
    if dataset.total_steps != len(ours["reward"]):
        fail(f"total_steps: {dataset.total_steps}, the batch has {len(ours['reward'])} transitions")
    if dataset.spec.env_spec is None or dataset.spec.env_spec.id != env:
        fail(f"env_spec: {dataset.spec.env_spec}, expected the id {env}")
    for key in ("dataset_id", "algorithm_name", "minari_version", "dataset_size", "data_format"):
        if key not in meta:
            fail(f"metadata.json: no {key}")
    if meta["dataset_id"] != dataset_id:
        fail(f"dataset_id: {meta['dataset_id']}")
    if str(dataset.observation_space.dtype) != "float64" or str(dataset.action_space.dtype) != "float32":
        fail(f"spaces: {dataset.observation_space}, {dataset.action_space}")
    state = ours["state"]
    terminations = truncations = 0
    physics = False
    for ep, r in zip(dataset.iterate_episodes(), ranges):
        name = f"episode {ep.id}"
        last = r.stop - 1
        same(f"{name} observations", ep.observations,
             np.concatenate([ours["obs"][r], ours["next_obs"][last:last + 1]]).astype(np.float64))
        same(f"{name} actions", ep.actions, ours["action"][r])
        same(f"{name} rewards", ep.rewards, ours["reward"][r].astype(np.float64))
        terminal = ours["not_done"][r] == 0
        same(f"{name} terminations", ep.terminations, terminal)
        cut = np.zeros(len(r), dtype=bool)
        cut[-1] = not terminal[-1]
        same(f"{name} truncations", ep.truncations, cut)
        terminations += int(terminal.sum())
        truncations += int(cut.sum())
        if state.shape[1] == 0:
            if ep.infos:
                fail(f"{name} infos: {list(ep.infos)}, but the batch has no physics state")
            continue
        physics = True
        qpos, qvel = ep.infos["qpos"], ep.infos["qvel"]
        nq, nv = qpos.shape[1], qvel.shape[1]
        same(f"{name} infos/qpos", qpos[:-1], state[r, qpos_at:qpos_at + nq])
        same(f"{name} infos/qvel", qvel[:-1], state[r, qpos_at + nq:qpos_at + nq + nv])
        if qpos.shape[0] != len(r) + 1 or not np.isfinite(qpos[-1]).all():
            fail(f"{name} infos/qpos: {qpos.shape}, its last row the state after the last step")
        if env.startswith("Hopper"):
            # Hopper observes qpos[1:]: the replayed state after the last step
            # must give the observation recorded after it.
            same(f"{name} infos/qpos after the last step", qpos[:, 1:].astype(np.float32),
                 ep.observations[:, :nq - 1].astype(np.float32))
    print(json.dumps({
        "episodes": dataset.total_episodes,
        "steps": int(dataset.total_steps),
        "terminations": terminations,
        "truncations": truncations,
        "physics_state": physics,
        "data_format": meta["data_format"],
        "dataset_id": meta["dataset_id"],
        "algorithm_name": meta["algorithm_name"],
        "code_permalink": meta.get("code_permalink"),
        "ref_scores": "ref_min_score" in meta or "ref_max_score" in meta,
        "ref_min_score": meta.get("ref_min_score"),
        "ref_max_score": meta.get("ref_max_score"),
    }))


def check_roundtrip(original, exported):
    a = load(*original.split(":", 1))
    a_episodes = list(a.iterate_episodes())
    a_meta = a.storage.metadata
    b = load(*exported.split(":", 1))
    b_meta = b.storage.metadata
    if (b.total_episodes, b.total_steps) != (a.total_episodes, a.total_steps):
        fail(f"counts: {b.total_episodes} episodes, {b.total_steps} steps; the original "
             f"{a.total_episodes}, {a.total_steps}")
    f32 = lambda x: np.asarray(x).astype(np.float32).astype(np.float64)
    final_state_diff = 0.0
    both = 0
    for x, y in zip(a_episodes, b.iterate_episodes()):
        name = f"episode {x.id}"
        # A batch holds f32 observations and rewards: they come back widened.
        same(f"{name} observations", y.observations, f32(x.observations))
        same(f"{name} actions", y.actions, x.actions)
        same(f"{name} rewards", y.rewards, f32(x.rewards))
        # A termination on the time limit's step is a truncation in a batch.
        same(f"{name} terminations", y.terminations, x.terminations & ~x.truncations)
        same(f"{name} truncations", y.truncations, x.truncations)
        both += int((x.terminations & x.truncations).sum())
        for key in ("qpos", "qvel"):
            same(f"{name} infos/{key}", y.infos[key][:-1], x.infos[key][:-1])
            final_state_diff = max(final_state_diff,
                                   float(np.abs(y.infos[key][-1] - x.infos[key][-1]).max()))
    # The state after an episode's last step is replayed from the state before
    # it, whose solver warm start the dataset does not record: close, not equal.
    if final_state_diff > 1e-9:
        fail(f"infos: the replayed state after the last step is {final_state_diff} off")
    for key in ("ref_min_score", "ref_max_score", "algorithm_name", "dataset_id"):
        if b_meta.get(key) != a_meta.get(key):
            fail(f"metadata.json {key}: {b_meta.get(key)!r}, the original {a_meta.get(key)!r}")
    if b.spec.env_spec.id != a.spec.env_spec.id:
        fail(f"env_spec: {b.spec.env_spec.id}, the original {a.spec.env_spec.id}")
    env = b.recover_environment()
    env.close()
    print(json.dumps({
        "episodes": b.total_episodes,
        "steps": int(b.total_steps),
        "data_format": b_meta["data_format"],
        "terminated_on_truncation": both,
        "final_state_diff": final_state_diff,
    }))


def check_same(npz_a, npz_b, qpos_at, nq, nv):
    a, b = np.load(npz_a), np.load(npz_b)
    for key in ("obs", "action", "reward", "next_obs", "not_done", "episode", "t"):
        same(key, b[key], a[key])
    cols = slice(int(qpos_at), int(qpos_at) + int(nq) + int(nv))
    same("state qpos and qvel", b["state"][:, cols], a["state"][:, cols])
    print(json.dumps({"transitions": len(a["reward"])}))


if __name__ == "__main__":
    mode, args = sys.argv[1], sys.argv[2:]
    {"batch": check_batch, "roundtrip": check_roundtrip, "same": check_same}[mode](*args)
