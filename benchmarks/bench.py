"""Benchmarks of the core and the environments, each against a reference run in
the same process (these machines are shared and noisy: the ratios are what to
read). Run from a checkout:

    .venv/bin/cdpr-sim bench [--json FILE] [--quick]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import gymnasium as gym  # noqa: E402

import numpy_reference as ref  # noqa: E402
from cdpr_env import simulate  # noqa: E402
from cdpr_env.env import CableRobotEnv  # noqa: E402
from cdpr_env.vector import CableRobotVectorEnv  # noqa: E402

ENV_KW = dict(action_mode="gains", task="case_b", episode_seconds=10.0)


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def core_vs_numpy(quick: bool) -> list[dict]:
    dur = 4.0 if quick else 20.0
    rust = best_of(lambda: simulate("B", "composite", duration=dur), 5)
    t0 = time.perf_counter()
    ref.run(K=10000.0, traj=ref.case_b, duration=dur)
    numpy_s = time.perf_counter() - t0
    return [{
        "workload": f"single simulation: Case B, {dur:g} s, composite",
        "figure": f"{rust * 1e3:.1f} ms ({dur / rust:.0f}x real time)",
        "reference": f"NumPy reference {numpy_s:.2f} s",
        "ratio": numpy_s / rust,
        "value": rust,
    }]


def single_env_step(quick: bool) -> list[dict]:
    n = 2000 if quick else 10000
    env = CableRobotEnv(**ENV_KW)
    env.reset(seed=0)
    a = np.zeros(5, np.float32)
    rust = env._core._bench_steps(n, [0.0] * 5) / n

    def py_loop():
        for _ in range(n):
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()

    py = best_of(py_loop, 3) / n
    return [{
        "workload": "single env step from Python (20 control periods)",
        "figure": f"{py * 1e6:.1f} us per step",
        "reference": f"the same steps in a Rust loop {rust * 1e6:.1f} us",
        "ratio": py / rust,
        "value": py,
        "overhead_us": (py - rust) * 1e6,
    }]


def vector_vs_sync(quick: bool) -> list[dict]:
    rows = []
    sizes = (1, 64, 256) if quick else (1, 64, 1024)
    for n in sizes:
        steps = max(5, min(400, 20000 // n))
        venv = CableRobotVectorEnv(n, copy=False, **ENV_KW)
        venv.reset(seed=0)
        act = np.zeros((n, 5), np.float32)
        native = best_of(lambda: [venv.step(act) for _ in range(steps)], 3) / steps
        sync = gym.vector.SyncVectorEnv([lambda: CableRobotEnv(**ENV_KW) for _ in range(n)])
        sync.reset(seed=0)
        s_steps = max(3, steps // 10)
        ref_s = best_of(lambda: [sync.step(act) for _ in range(s_steps)], 2) / s_steps
        sync.close()
        rows.append({
            "workload": f"native vector env, N = {n}",
            "figure": f"{n / native:,.0f} env-steps/s ({20 * n / native:,.0f} control periods/s)",
            "reference": f"SyncVectorEnv {n / ref_s:,.0f} env-steps/s",
            "ratio": ref_s / native,
            "value": n / native,
        })
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="cdpr-sim bench")
    p.add_argument("--json", type=Path)
    p.add_argument("--quick", action="store_true", help="smaller workloads (a smoke run)")
    a = p.parse_args(argv)
    rows = core_vs_numpy(a.quick) + single_env_step(a.quick) + vector_vs_sync(a.quick)
    print(f"cores: {os.cpu_count()}")
    print("| workload | figure | reference (same run) | ratio |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {r['workload']} | {r['figure']} | {r['reference']} | {r['ratio']:.1f}x |")
    if a.json:
        a.json.write_text(json.dumps({"cores": os.cpu_count(), "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
