#!/usr/bin/env python3
"""Checks models/*.xml against Gymnasium 1.4.0's reference models and writes the
trajectory fixtures that crates/mjenv/tests/gym_reference.rs replays.

Needs `pip install mujoco==3.17.0 gymnasium==1.4.0` (a developer tool: neither
the build nor the tests need Python). For each task it
  1. compiles our MJCF and Gymnasium's and compares every numeric array of the two
     mjModels that the physics reads (visual-only arrays are skipped), bit for bit;
  2. runs Gymnasium's model from a fixed perturbed state under a fixed action
     sequence, `frame_skip` mj_step calls per env step as Gymnasium's do_simulation,
     and writes actions and the resulting qpos/qvel to crates/mjenv/tests/data/.
"""
import os
import sys

import numpy as np
import mujoco
import gymnasium

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GYM_ASSETS = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets")
TASKS = {  # our file -> (Gymnasium's file, frame_skip)
    "hopper.xml": ("hopper.xml", 4),
    "walker2d.xml": ("walker2d.xml", 4),
    "half_cheetah.xml": ("half_cheetah.xml", 5),
    "reacher.xml": ("reacher.xml", 2),
    "inverted_pendulum.xml": ("inverted_pendulum.xml", 2),
}
VISUAL_PREFIXES = ("tex_", "mat_", "light_", "cam_", "name_", "skin_", "vis", "geom_rgba",
                   "geom_matid", "site_rgba", "tendon_rgba", "names", "paths", "text_", "stat")
STEPS = 100


def numeric_arrays(m):
    out = {}
    for attr in dir(m):
        # Visual-only arrays and the user-data slots (nuser_*) play no part in the physics.
        if attr.startswith("_") or attr.startswith(VISUAL_PREFIXES) or attr.endswith("_user"):
            continue
        try:
            a = getattr(m, attr)
        except Exception:
            continue
        if isinstance(a, np.ndarray) and a.dtype.kind in "fiu":
            out[attr] = a
    return out


def compare(ours, theirs):
    a, b = numeric_arrays(ours), numeric_arrays(theirs)
    bad = []
    for k in sorted(set(a) | set(b)):
        if k not in a or k not in b:
            bad.append(f"{k}: only in one model")
        elif a[k].shape != b[k].shape:
            bad.append(f"{k}: shape {a[k].shape} vs {b[k].shape}")
        elif not np.array_equal(a[k], b[k], equal_nan=True):
            bad.append(f"{k}: max |diff| {np.abs(a[k].astype(float) - b[k].astype(float)).max():.3g}")
    for field in ("timestep", "integrator", "gravity", "wind", "density", "viscosity",
                  "impratio", "tolerance", "iterations", "ls_iterations", "cone", "solver",
                  "jacobian", "noslip_iterations", "disableflags", "enableflags"):
        if not np.array_equal(getattr(ours.opt, field), getattr(theirs.opt, field)):
            bad.append(f"opt.{field}: {getattr(ours.opt, field)} vs {getattr(theirs.opt, field)}")
    return bad


def fixture(model, frame_skip, path):
    data = mujoco.MjData(model)
    mujoco.mj_resetData(model, data)
    i = np.arange(model.nq)
    data.qpos[:] = model.qpos0 + 0.01 * np.sin(1.0 + i)
    data.qvel[:] = 0.1 * np.cos(2.0 + np.arange(model.nv))
    mujoco.mj_forward(model, data)
    hi = model.actuator_ctrlrange[:, 1]
    rows = [" ".join(repr(float(x)) for x in np.concatenate([data.qpos, data.qvel]))]
    for t in range(STEPS):
        u = np.arange(model.nu)
        # Deliberately exceeds the control range now and then: MuJoCo clamps ctrl.
        action = 1.2 * hi * np.sin(0.37 * t + 1.7 * u) * np.cos(0.11 * t * (u + 1))
        data.ctrl[:] = action
        mujoco.mj_step(model, data, nstep=frame_skip)
        rows.append(" ".join(repr(float(x)) for x in np.concatenate([action, data.qpos, data.qvel])))
    with open(path, "w") as f:
        f.write(f"# {os.path.basename(path)}: Gymnasium 1.4.0 model, MuJoCo {mujoco.__version__}, "
                f"frame_skip {frame_skip}, nu {model.nu} nq {model.nq} nv {model.nv}\n")
        f.write("# first row: the start state qpos, qvel (qpos0 + 0.01 sin(1 + i), 0.1 cos(2 + i)); "
                "then per env step: action, then qpos and qvel after the step\n")
        f.write("\n".join(rows) + "\n")


def main():
    failed = False
    for ours_file, (gym_file, frame_skip) in TASKS.items():
        ours = mujoco.MjModel.from_xml_path(os.path.join(ROOT, "models", ours_file))
        theirs = mujoco.MjModel.from_xml_path(os.path.join(GYM_ASSETS, gym_file))
        bad = compare(ours, theirs)
        print(f"{ours_file}: {'identical physics' if not bad else 'DIFFERS'}")
        for line in bad:
            print("   ", line)
        failed |= bool(bad)
        name = ours_file.replace(".xml", ".traj")
        fixture(theirs, frame_skip, os.path.join(ROOT, "crates", "mjenv", "tests", "data", name))
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
