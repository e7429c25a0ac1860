"""Integrator accuracy on the IPAnema 2 (outside ``make test``): Case S under
the composite law at the automatic RK4 step against a converged reference
(the same run at a 10 us step), at each stiffness.

    .venv/bin/python benchmarks/spatial_accuracy.py [--duration 20] [--reference-dt 1e-5]

Prints, per stiffness, the RK4 steps per 1 ms period of the automatic step
and the largest position difference (m) and orientation difference (rad)
over the run, and exits 1 if a position difference reaches 1e-6 m.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

import cdpr_env
from cdpr_env.robot import _angle

STIFFNESSES = (1e4, 5e4, 1e5, 3e5, 1e6)
GOAL_M = 1e-6


def difference(k: float, duration: float, reference_dt: float) -> tuple[int, float, float]:
    """Steps per period of the automatic step, and its largest position and
    orientation differences from the reference run."""
    auto = cdpr_env.simulate_robot("ipanema2", "S", "composite", duration=duration, stiffness=k)
    ref = cdpr_env.simulate_robot("ipanema2", "S", "composite", duration=duration, stiffness=k,
                                  settings={"sim.dt": reference_dt})
    if auto.diverged or ref.diverged:
        raise SystemExit(f"K = {k:g}: a run diverged ({auto.diverged or ref.diverged})")
    pos = float(np.abs(auto.pose[:, :3] - ref.pose[:, :3]).max())
    rot = float(_angle(auto.pose[:, 3:], ref.pose[:, 3:]).max())
    return auto.substeps, pos, rot


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    p.add_argument("--reference-dt", type=float, default=1e-5, help="the reference's RK4 step (s)")
    a = p.parse_args(argv)
    worst = 0.0
    print(f"{'K (N/m)':>9} {'steps/period':>12} {'position (m)':>13} {'orientation (rad)':>17}")
    for k in STIFFNESSES:
        n, pos, rot = difference(k, a.duration, a.reference_dt)
        worst = max(worst, pos)
        print(f"{k:9.0e} {n:12d} {pos:13.1e} {rot:17.1e}")
    ok = worst < GOAL_M
    print(f"largest position difference {worst:.1e} m: the {GOAL_M:g} m goal is "
          f"{'met' if ok else 'NOT met'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
