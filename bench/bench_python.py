#!/usr/bin/env python3
"""Env steps per second from Python (otter_dock) beside the C++ bench_env, in one run.

    PYTHONPATH=build/python /usr/bin/python3 bench/bench_python.py [--build build] [--envs 4096]
        [--threads 1] [--seconds 3]

Rows: bench_env's BM_EnvStep (C++, the same default task and batch), otter_dock's raw
`_core.Env.step` (the binding alone), and `DockingVecEnv.step` (the Gymnasium-style API with its
info dicts). Each Python row steps with a pool of 64 random action arrays, float32 C-contiguous.
The ratio column is each row's rate over bench_env's; the machine is shared, so compare ratios
from one run.
"""
import argparse
import json
import os
import subprocess
import time

import numpy as np

import otter_dock
from otter_dock import _core


def cpp_rate(build, envs, threads, seconds):
    exe = os.path.join(build, "bench_env")
    out = subprocess.run([exe, f"--benchmark_filter=^BM_EnvStep/N:{envs}/threads:{threads}/real_time$",
                          "--benchmark_format=json", f"--benchmark_min_time={seconds}"],
                         check=True, capture_output=True, text=True).stdout
    rows = json.loads(out)["benchmarks"]
    if not rows:
        raise SystemExit(f"bench_env has no BM_EnvStep/N:{envs}/threads:{threads}")
    return rows[0]["items_per_second"]


def py_rate(step, envs, seconds):
    rng = np.random.default_rng(0)
    pool = [rng.uniform(-1, 1, (envs, 2)).astype(np.float32) for _ in range(64)]
    for a in pool[:8]:
        step(a)  # warm-up
    k, t0 = 0, time.perf_counter()
    while True:
        for a in pool:
            step(a)
        k += len(pool)
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return k * envs / dt


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--build", default=os.environ.get("OTTER_BUILD_DIR", "build"))
    ap.add_argument("--envs", type=int, default=4096)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seconds", type=float, default=3.0)
    a = ap.parse_args()
    env = otter_dock.DockingVecEnv(num_envs=a.envs, seed=1, threads=a.threads)
    env.reset()
    raw = _core.Env([], [], a.envs, 1, a.threads)
    raw.reset(1)
    rows = [("bench_env BM_EnvStep (C++)", cpp_rate(a.build, a.envs, a.threads, a.seconds)),
            ("otter_dock _core.Env.step", py_rate(raw.step, a.envs, a.seconds)),
            ("otter_dock DockingVecEnv.step", py_rate(env.step, a.envs, a.seconds))]
    base = rows[0][1]
    print(f"{a.envs} envs, {a.threads} env thread(s), default task (case 3, measured current)")
    print(f"{'':34s} {'env steps/s':>14s} {'ratio':>7s}")
    for name, r in rows:
        print(f"{name:34s} {r:14.4g} {r / base:7.2f}")


if __name__ == "__main__":
    main()
