#!/usr/bin/env python3
"""Training iterations per second of d3rlpy's TD3+BC, IQL, CQL and BCQ, the
library a user would pick instead of batchrl, on one thread at Hopper's sizes
(11-dim states, 3-dim actions, batch 256, d3rlpy's default networks), for
comparison with `batchrl bench agent` on the same CPU (docs/PERFORMANCE.md).

Not part of the tests; d3rlpy is not pinned in tests/requirements.txt:

    python3 -m venv /tmp/d3 && /tmp/d3/bin/pip install d3rlpy==2.8.1
    /tmp/d3/bin/python scripts/bench_d3rlpy.py [--seconds 20] [--algos TD3+BC,IQL,CQL,BCQ]
"""

import argparse
import platform
import time

import numpy as np
import torch

import d3rlpy


def dataset(n=100_000, obs_dim=11, act_dim=3, seed=0):
    """Random transitions in episodes of 1000 steps, actions in [-1, 1]."""
    rng = np.random.default_rng(seed)
    terminals = np.zeros(n, dtype=np.float32)
    timeouts = np.zeros(n, dtype=np.float32)
    timeouts[999::1000] = 1.0
    return d3rlpy.dataset.MDPDataset(
        observations=rng.standard_normal((n, obs_dim)).astype(np.float32),
        actions=rng.uniform(-1.0, 1.0, (n, act_dim)).astype(np.float32),
        rewards=rng.standard_normal(n).astype(np.float32),
        terminals=terminals,
        timeouts=timeouts,
    )


CONFIGS = {
    "TD3+BC": lambda: d3rlpy.algos.TD3PlusBCConfig(batch_size=256),
    "IQL": lambda: d3rlpy.algos.IQLConfig(batch_size=256),
    "CQL": lambda: d3rlpy.algos.CQLConfig(batch_size=256),
    "BCQ": lambda: d3rlpy.algos.BCQConfig(batch_size=100),
}


def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def iterations_per_s(name, data, seconds):
    algo = CONFIGS[name]().create(device="cpu:0")
    algo.build_with_dataset(data)
    batch_size = algo.config.batch_size
    for _ in range(20):  # warm-up
        algo.update(data.sample_transition_batch(batch_size))
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        algo.update(data.sample_transition_batch(batch_size))
        n += 1
    return n / (time.perf_counter() - start)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--algos", default=",".join(CONFIGS))
    args = parser.parse_args()
    torch.set_num_threads(1)
    data = dataset()
    print(f"d3rlpy {d3rlpy.__version__}, torch {torch.__version__}, one thread, on {cpu_model()}")
    for name in args.algos.split(","):
        rate = iterations_per_s(name, data, args.seconds)
        print(f"{name:<8}{rate:>8.1f} it/s")


if __name__ == "__main__":
    main()
