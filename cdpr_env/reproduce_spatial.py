"""The spatial reproduction: Case S on a spatial robot (docs/spatial_mode.md)
under the four laws, plus a stiffness sweep of the composite law and its
adaptive-robust baseline: does the fast term still decide stability on this
robot?

Writes into ``out``: one CSV per main run, ``metrics.json`` (keys
``"S/composite"``, ``"sweep/composite/K=1e+04"``, ...), ``summary.md`` and
the figures ``figS1_pose_<controller>.png`` (pose against the reference and
the orientation error), ``figS2_tensions_<controller>.png`` (cable tensions
with ``t_min``) and ``figS3_sweep.png`` (error and survival against ``K``).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from cdpr_env.io import write_json, write_text
from cdpr_env.robot import SPATIAL_CONTROLLERS, RobotResult, robot_description, simulate_robot

#: The stiffness sweep (N/m), and the laws it compares.
SWEEP = (1e4, 3e4, 1e5, 3e5, 1e6)
SWEEP_CONTROLLERS = ("composite", "adaptive_robust")


def run_all(robot: str = "ipanema2", duration: float = 20.0,
            progress: Callable[[int, int, str], None] | None = None):
    jobs = [("S", c, None) for c in SPATIAL_CONTROLLERS]
    jobs += [("sweep", c, k) for c in SWEEP_CONTROLLERS for k in SWEEP]
    main, sweep = {}, {}
    for i, (kind, ctrl, k) in enumerate(jobs):
        label = f"S/{ctrl}" if k is None else f"sweep/{ctrl}/K={k:.0e}"
        if progress:
            progress(i, len(jobs), label)
        r = simulate_robot(robot, "S", ctrl, duration=duration, stiffness=k)
        (main if k is None else sweep)[label] = r
    if progress:
        progress(len(jobs), len(jobs), "done")
    return main, sweep


def _row(key: str, r: RobotResult) -> str:
    m = r.metrics()
    if m["diverged"]:
        return (f"| {key} | yes ({m['reason']}) | {m['t_end']:.3f} | n/a | n/a | "
                f"{m['min_tension']:.2f} / {m['max_tension']:.4g} | {m['infeasible_periods']} |")
    e = np.array(m["rms_position_error_after_5s"]) * 1e3
    return (f"| {key} | no | {m['t_end']:.3f} | {e[0]:.3f}, {e[1]:.3f}, {e[2]:.3f} | "
            f"{m['rms_orientation_error_after_5s'] * 1e3:.3f} | "
            f"{m['min_tension']:.2f} / {m['max_tension']:.4g} | {m['infeasible_periods']} |")


def summary_markdown(robot: str, main: dict, sweep: dict) -> str:
    d = robot_description(robot)
    head = ["| run | diverged | t_end (s) | RMS err x, y, z (mm) | RMS orientation err (mrad) "
            "| min / max tension (N) | infeasible periods |", "|---|---|---|---|---|---|---|"]
    lines = [f"# Spatial reproduction: Case S on {d['name']}", "",
             f"Case S, 20 s, true plant m = {d['true']['mass']} kg against the nominal "
             f"{d['nominal']['mass']} kg, anchors 5 % off; control at 1 kHz; tension floor "
             f"{d['t_min']} N. Errors after t = 5 s.", "", *head]
    lines += [_row(k, r) for k, r in main.items()]
    lines += ["", "## Stiffness sweep", "", *head]
    lines += [_row(k, r) for k, r in sweep.items()]
    comp = [r for k, r in sweep.items() if "/composite/" in k]
    bare = [r for k, r in sweep.items() if "/adaptive_robust/" in k]
    lines += ["", "## Does the fast term decide stability?", "",
              f"- composite: stable in {sum(r.diverged is None for r in comp)} of {len(comp)} stiffnesses;",
              f"- adaptive_robust (no fast term): stable in {sum(r.diverged is None for r in bare)} "
              f"of {len(bare)}."]
    return "\n".join(lines) + "\n"


def _figures(main: dict, sweep: dict, stage: Path, t_min: float) -> list[str]:
    from cdpr_env.plots import _save, _subplots

    names = []
    for key, r in main.items():
        ctrl = key.split("/")[1]
        tail = f" (diverged at {r.t[-1]:.2f} s: {r.diverged})" if r.diverged else ""
        fig, axs = _subplots(4, 1, figsize=(7, 8), sharex=True)
        for i, (ax, lab) in enumerate(zip(axs[:3], ("x (m)", "y (m)", "z (m)"))):
            ax.plot(r.t, r.pose_ref[:, i], "k--", lw=1.2, label="reference")
            ax.plot(r.t, r.pose[:, i], lw=1.0, label="simulated")
            ax.set_ylabel(lab)
            ax.grid(alpha=0.3)
        axs[0].legend(loc="upper left", fontsize=8)
        axs[3].plot(r.t, r.orientation_error * 1e3, lw=1.0)
        axs[3].set_ylabel("orientation\nerror (mrad)")
        axs[3].set_xlabel("t (s)")
        axs[3].grid(alpha=0.3)
        fig.suptitle(f"Case S, {ctrl}: pose{tail}", fontsize=11)
        names.append(_save(fig, stage / f"figS1_pose_{ctrl}.png").name)
        fig, ax = _subplots(1, 1, figsize=(7, 4))
        for i in range(r.tension.shape[1]):
            ax.plot(r.t, r.tension[:, i], lw=0.9, label=f"t{i + 1}")
        ax.axhline(t_min, color="k", ls=":", lw=1.0, label=f"t_min = {t_min:g} N")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("tension (N)")
        ax.grid(alpha=0.3)
        ax.legend(ncol=5, fontsize=7, loc="upper right")
        fig.suptitle(f"Case S, {ctrl}: cable tensions{tail}", fontsize=11)
        names.append(_save(fig, stage / f"figS2_tensions_{ctrl}.png").name)
    fig, axs = _subplots(1, 2, figsize=(9, 3.6))
    for ctrl, marker in (("composite", "o-"), ("adaptive_robust", "s--")):
        ks = [float(k.split("K=")[1]) for k in sweep if f"/{ctrl}/" in k]
        rs = [r for k, r in sweep.items() if f"/{ctrl}/" in k]
        err = [np.nan if r.diverged else np.linalg.norm(r.metrics()["rms_position_error_after_5s"]) * 1e3
               for r in rs]
        axs[0].semilogx(ks, err, marker, label=ctrl)
        axs[1].semilogx(ks, [r.t[-1] for r in rs], marker, label=ctrl)
    axs[0].set_xlabel("K (N/m)")
    axs[0].set_ylabel("RMS position error after 5 s (mm)")
    axs[1].set_xlabel("K (N/m)")
    axs[1].set_ylabel("time survived (s)")
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Case S stiffness sweep (no point: diverged)", fontsize=11)
    names.append(_save(fig, stage / "figS3_sweep.png").name)
    return names


def write_outputs(robot: str, main: dict, sweep: dict, out: Path) -> list[Path]:
    from cdpr_env.reproduce import publish, write_run_csvs

    t_min = robot_description(robot)["t_min"]

    def build(stage: Path) -> list[str]:
        names = write_run_csvs(stage, main)
        names.append(write_json(stage / "metrics.json",
                                {k: r.metrics() for k, r in {**main, **sweep}.items()}).name)
        names.append(write_text(stage / "summary.md", summary_markdown(robot, main, sweep)).name)
        names += _figures(main, sweep, stage, t_min)
        return names

    return publish(out, build)
