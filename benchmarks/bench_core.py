"""Speed of the Rust core against the NumPy reference on the same work.

Case B, 20 s, composite, paper mode. Both run in this process, one after the
other; the figure that matters is the ratio. Usage:

    .venv/bin/python benchmarks/bench_core.py [--duration 20] [--repeats 5]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
import numpy_reference as ref  # noqa: E402

from cdpr_env import simulate  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    rust = []
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        r = simulate("B", "composite", duration=a.duration)
        rust.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    _, s_ref = ref.run(K=10000.0, traj=ref.case_b, duration=a.duration)
    numpy_s = time.perf_counter() - t0
    diff = float(np.abs(r.state - s_ref).max())
    best = min(rust)
    print(f"cores: {os.cpu_count()}")
    print(f"Case B, {a.duration:g} s simulated, composite, paper mode")
    print(f"rust core : best {best * 1e3:.1f} ms, median {statistics.median(rust) * 1e3:.1f} ms "
          f"({a.duration / best:.0f}x real time)")
    print(f"numpy ref : {numpy_s:.2f} s")
    print(f"speed-up  : {numpy_s / best:.0f}x (max state difference {diff:.1e})")


if __name__ == "__main__":
    main()
