"""Workspace analysis speed: the core against the independent NumPy tests of
tests/numpy_spatial.py, in the same run (IPAnema 2, constant orientation,
0.1 m grid, x in [-4, 4], y in [-3, 3], z in {2, 3, 4}: 14,823 poses).

    .venv/bin/python benchmarks/workspace_bench.py [--reference-poses 1500]

The NumPy reference runs on an evenly spaced subset of the grid
(``--reference-poses``) and its time is scaled per pose; the yes/no answers
are compared on that subset.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import cdpr_env  # noqa: E402
from numpy_spatial import Spatial, closure_by_null_space_angles, feasible_by_enumeration  # noqa: E402

ID = np.array([1.0, 0.0, 0.0, 0.0])
GRID = [(-4, 4, 0.1), (-3, 3, 0.1), (2, 4, 1)]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--reference-poses", type=int, default=1500)
    a = p.parse_args(argv)
    d = cdpr_env.robot_description("ipanema2")
    ref = Spatial(d)
    g = np.array([0, 0, -ref.m * ref.g, 0, 0, 0])
    print("| test | poses | core, yes/no (s) | core, with margins (s) | NumPy reference (s per 1000 poses) | core per 1000 poses, yes/no (s) | ratio | disagreements |")
    print("|---|---|---|---|---|---|---|---|")
    for kind, oracle in (("closure", lambda W: closure_by_null_space_angles(W)),
                         ("feasible", lambda W: feasible_by_enumeration(W, g, d["t_min"], d["t_max"]))):
        fast = min((cdpr_env.workspace("ipanema2", kind, grid=GRID, margins=False) for _ in range(3)),
                   key=lambda w: w.wall_s)
        full = cdpr_env.workspace("ipanema2", kind, grid=GRID)
        n = len(fast.points)
        idx = np.linspace(0, n - 1, min(a.reference_poses, n)).astype(int)
        t0 = time.perf_counter()
        answers = []
        for i in idx:
            _, J = ref.lengths(fast.points[i], ID)
            answers.append(oracle(J.T))
        t_ref = (time.perf_counter() - t0) / len(idx) * 1000
        t_core = fast.wall_s / n * 1000
        near = np.abs(full.margin[idx]) < (1e-4 if kind == "closure" else 1e-3)
        wrong = int(np.sum((np.array(answers) != fast.inside[idx]) & ~near))
        print(f"| {kind} | {n} | {fast.wall_s:.3f} | {full.wall_s:.3f} | {t_ref:.3f} | {t_core:.5f} | "
              f"{t_ref / t_core:.0f}x | {wrong} of {len(idx)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
