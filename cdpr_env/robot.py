"""Robot files and open-loop runs (docs/robot_files.md).

A robot is a shipped name (``"kntu_planar"``, the paper's planar robot in
paper mode; ``"ipanema2"``, the spatial 6-DOF, 8-cable reference robot) or the
path of a TOML robot file. The core parses and checks it; every error names
the file and the field.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_env import _core

#: Where the shipped robot files are (copy one to start your own).
ROBOTS_DIR = Path(__file__).parent / "robots"
#: Names of the shipped robots.
SHIPPED_ROBOTS = ("kntu_planar", "ipanema2")


def _spec(robot: str | os.PathLike) -> str:
    if isinstance(robot, os.PathLike):
        return os.fspath(robot)
    if not isinstance(robot, str):
        raise _core.InvalidParameterError(
            f"invalid value for parameter 'robot': expected a name or a path, got {robot!r}")
    return robot


def robot_description(robot: str | os.PathLike) -> dict[str, Any]:
    """The checked contents of a robot file: ``name``, ``kind`` (``planar`` or
    ``spatial``), ``dof``, ``cables``, ``gravity``, ``home``, ``t_min``,
    ``t_max`` and the ``nominal`` and ``true`` sections (mass, inertia, drum
    radius and inertia, stiffness, damping, anchors and attachment points as
    arrays, one row per cable), ``gains`` (the ``[gains]`` section, ``{name:
    values}``); ``planar_core``: whether the planar core
    (paper mode, the planar env) runs it (4 cables, home at the origin, a
    constant stiffness), where :func:`cdpr_env.simulate` sends it."""
    return _core.robot_description(_spec(robot))


@dataclass(frozen=True)
class OpenLoopResult:
    """One row per control period, the first at ``t = 0``. ``t``, ``pose``,
    ``q`` and ``tension`` are C-contiguous views of one array (one allocation
    for the whole record); a view kept alive keeps that whole buffer, so
    ``.copy()`` a column to keep it alone."""

    pose_names: list[str]
    t: np.ndarray
    #: ``x, y, phi`` (planar) or ``x, y, z, qw, qx, qy, qz`` (spatial).
    pose: np.ndarray
    #: Drum angles (rad).
    q: np.ndarray
    #: Cable tensions (N).
    tension: np.ndarray
    #: The torques that hold the initial state (N m).
    holding: np.ndarray
    #: RK4 steps per control period.
    substeps: int
    #: Why the run stopped early (``non_finite``, ``left_workspace``,
    #: ``rotation_beyond_pi_over_2``), or ``None``.
    diverged: str | None
    #: The torques held in each row's period (N m); NaN in the last row,
    #: which only reports the state the schedule ended in.
    u: np.ndarray | None = None

    def csv_rows(self) -> tuple[list[str], np.ndarray]:
        """Header and rows of the CSV export: ``t``, the pose, tensions
        ``t1..tm``, drum angles ``q1..qm`` and torques ``u1..um``."""
        m = self.tension.shape[1]
        u = self.u if self.u is not None else np.full(self.tension.shape, np.nan)
        header = (["t", *self.pose_names] + [f"t{i + 1}" for i in range(m)]
                  + [f"q{i + 1}" for i in range(m)] + [f"u{i + 1}" for i in range(m)])
        return header, np.column_stack([self.t, self.pose, self.tension, self.q, u])

    def metrics(self) -> dict[str, Any]:
        """The command line's JSON: ``periods`` held, ``substeps``,
        ``diverged``, ``final_pose`` by coordinate, ``min_tension``,
        ``max_tension`` (N) and ``holding_torques`` (N m)."""
        from cdpr_env.simulation import _finite_or_none

        return _finite_or_none({
            "periods": len(self.t) - 1, "substeps": self.substeps, "diverged": self.diverged,
            "final_pose": dict(zip(self.pose_names, self.pose[-1].tolist())),
            "min_tension": float(self.tension.min()), "max_tension": float(self.tension.max()),
            "holding_torques": self.holding.tolist()})


def open_loop(robot: str | os.PathLike, torques, control_dt: float = 1e-3,
              dt: float = 0.0) -> OpenLoopResult:
    """Hold ``torques`` (``(steps, cables)``, N m, one row per control period of
    ``control_dt`` s) on the robot's true plant, from rest at the home pose
    balanced with the minimum-norm tensions of at least ``t_min``. ``dt`` is
    the RK4 step (0: from the stiffest cable mode, ``h omega <= 0.5``).
    :func:`holding_torques` gives the torques that keep that state at rest."""
    try:
        t = np.asarray(torques, dtype=np.float64)
    except (TypeError, ValueError):
        raise _core.InvalidParameterError(
            "invalid value for parameter 'torques': expected a 2-D array of numbers (steps, "
            "cables)") from None
    if t.ndim != 2:
        raise _core.InvalidParameterError(
            f"invalid value for parameter 'torques': expected a 2-D array (steps, cables), "
            f"got shape {t.shape}")
    r = _core.open_loop(_spec(robot), np.ascontiguousarray(t), float(control_dt), float(dt))
    rows = len(r["t"])
    u = np.full((rows, t.shape[1]), np.nan)
    u[:rows - 1] = t[:rows - 1]
    return OpenLoopResult(**r, u=u)


def read_torques(path: str | os.PathLike, cables: int) -> np.ndarray:
    """A torque schedule from a CSV file: one row of ``cables`` numbers per
    control period, an optional header line first."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise _core.InvalidParameterError(
            f"invalid value for parameter 'torques': cannot read {str(path)!r}: {e.strerror}") from None
    rows = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        fields = line.split(",")
        try:
            vals = [float(v) for v in fields]
        except ValueError:
            if i == 0 and not rows:
                continue  # a header
            raise _core.InvalidParameterError(
                f"invalid value for parameter 'torques': {path} line {i + 1} is not numbers") from None
        if len(vals) != cables:
            raise _core.InvalidParameterError(
                f"invalid value for parameter 'torques': {path} line {i + 1} has {len(vals)} "
                f"values, expected {cables} (one per cable)")
        rows.append(vals)
    if not rows:
        raise _core.InvalidParameterError(
            f"invalid value for parameter 'torques': {path} has no rows")
    return np.array(rows, dtype=np.float64)


def holding_torques(robot: str | os.PathLike) -> np.ndarray:
    """Drum torques (N m) that hold the true plant at rest at home."""
    n = robot_description(robot)["cables"]
    return _core.open_loop(_spec(robot), np.zeros((1, n)))["holding"]


#: Spatial reference cases (docs/spatial_mode.md): Case S, K = 5e4 N/m.
SPATIAL_CASES = ("S",)
#: A planar robot file's cases in :func:`simulate_robot`: the paper's
#: trajectories (about the file's home, at the file's stiffness).
PLANAR_CASES = ("A", "B")
SPATIAL_CONTROLLERS = ("composite", "adaptive_robust", "composite_pid", "composite_ctc")
#: Error metrics skip the first 5 s, as the planar ones do.
TRANSIENT_S = 5.0


def _angle(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between orientation quaternions, row by row:
    ``2 atan2(|v|, |w|)`` of ``qd* q = (w, v)``, exact to round-off at small
    angles, where ``2 arccos(w)`` cannot resolve below about 3e-8 rad."""
    q = q / np.linalg.norm(q, axis=1)[:, None]
    qd = qd / np.linalg.norm(qd, axis=1)[:, None]
    w = np.sum(q * qd, axis=1)
    v = qd[:, :1] * q[:, 1:] - q[:, :1] * qd[:, 1:] - np.cross(qd[:, 1:], q[:, 1:])
    return 2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w))


@dataclass(frozen=True)
class RobotResult:
    """A closed-loop run on a robot file's robot, one row per control period
    from ``t = 0``. ``pose``, ``pose_ref``: the columns of ``pose_names``
    (planar ``x, y, phi``; spatial ``x, y, z, qw, qx, qy, qz``); ``q``: drum
    angles (rad); ``tension``: cable tensions (N); ``u``: drum torques (N m);
    ``rho``: adaptive gains in force, one per error axis (planar ``x, y,
    phi``; spatial ``x, y, z, rx, ry, rz``; NaN for the non-adaptive laws);
    ``feasible``: the tension distribution found tensions in ``[t_min,
    t_max]`` that period. ``t`` to ``rho`` are C-contiguous views of one
    array (one allocation for the whole record, whose pages the allocator
    reuses for a later run once it is freed); a view kept alive keeps that
    whole buffer, so ``.copy()`` a column to keep it alone."""

    robot: str
    case: str
    controller: str
    tension_method: str
    stiffness: float | None
    t: np.ndarray
    pose: np.ndarray
    pose_ref: np.ndarray
    q: np.ndarray
    tension: np.ndarray
    u: np.ndarray
    rho: np.ndarray
    feasible: np.ndarray
    substeps: int
    diverged: str | None
    wall_s: float
    pose_names: tuple[str, ...] = ("x", "y", "z", "qw", "qx", "qy", "qz")
    #: The error axes (the columns of ``rho``), as the core names them.
    axes: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz")

    @property
    def planar(self) -> bool:
        return len(self.axes) == 3

    @property
    def position_error(self) -> np.ndarray:
        n = 2 if self.planar else 3
        return self.pose[:, :n] - self.pose_ref[:, :n]

    @property
    def orientation_error(self) -> np.ndarray:
        """Angle (rad) of the rotation from the reference orientation."""
        if self.planar:
            return np.abs(self.pose[:, 2] - self.pose_ref[:, 2])
        return _angle(self.pose[:, 3:], self.pose_ref[:, 3:])

    def csv_rows(self) -> tuple[list[str], np.ndarray]:
        """Header and rows of the CSV export: ``t``, the pose, the reference
        pose (suffix ``_d``), tensions ``t1..tm``, drum angles ``q1..qm``,
        torques ``u1..um``, ``rho`` per error axis, and ``feasible`` (1 when
        the tension distribution found tensions in bounds that period, 0 when
        it fell back to the clamped solution)."""
        m = self.tension.shape[1]
        header = (["t", *self.pose_names, *(f"{n}_d" for n in self.pose_names)]
                  + [f"t{i + 1}" for i in range(m)] + [f"q{i + 1}" for i in range(m)]
                  + [f"u{i + 1}" for i in range(m)]
                  + [f"rho_{a}" for a in self.axes] + ["feasible"])
        data = np.column_stack([self.t, self.pose, self.pose_ref, self.tension, self.q, self.u,
                                self.rho, self.feasible.astype(np.float64)])
        return header, data

    def metrics(self) -> dict[str, Any]:
        """Position RMS and max error per axis (m) and orientation error angle
        (rad) over ``t >= 5 s`` (``None`` for a diverged run), tensions, and
        the periods whose tension distribution was infeasible."""
        from cdpr_env.simulation import _finite_or_none

        late = self.t >= TRANSIENT_S
        ok = self.diverged is None and bool(late.any())
        e, a = self.position_error[late], self.orientation_error[late]
        adaptive = len(self.rho) > 0 and not np.isnan(self.rho[-1]).all()
        return _finite_or_none({
            "diverged": self.diverged is not None, "reason": self.diverged or "",
            "t_end": float(self.t[-1]) if len(self.t) else 0.0,
            "rms_position_error_after_5s": np.sqrt(np.mean(e ** 2, axis=0)).tolist() if ok else None,
            "max_abs_position_error_after_5s": np.abs(e).max(axis=0).tolist() if ok else None,
            "rms_orientation_error_after_5s": float(np.sqrt(np.mean(a ** 2))) if ok else None,
            "max_orientation_error_after_5s": float(a.max()) if ok else None,
            "min_tension": float(self.tension.min()), "max_tension": float(self.tension.max()),
            "infeasible_periods": int((~self.feasible).sum()),
            "tension_method": self.tension_method,
            "final_rho": self.rho[-1].tolist() if adaptive else None,
            "wall_s": self.wall_s,
        })


def spatial_parameter_names() -> list[str]:
    """Setting names a run of :func:`simulate_robot` takes, on a spatial robot
    or a planar one: ``plant.*`` and ``model.*`` (``m``, ``inertia``, ``r``,
    ``Im``, ``K``, ``EA``, ``damping``, ``anchors``, ``attach``; a planar
    robot's ``inertia`` is ``Iz`` and its points have 2 coordinates),
    ``ctrl.t_min``, ``ctrl.t_max``, the gains (``ctrl.Kv``, ``ctrl.Lambda``,
    ...: per error axis, 1 or 6 values ``x, y, z, rx, ry, rz`` on a spatial
    robot, 1 or 3 ``x, y, phi`` on a planar one) and ``sim.dt``."""
    return list(_core.spatial_parameter_names())


def simulate_robot(robot: str | os.PathLike = "ipanema2", case: str | None = None,
                   controller: str = "composite", *, duration: float = 20.0,
                   stiffness: float | None = None, dt: float = 0.0,
                   settings=None, tension_method: str = "min_norm",
                   trajectory=None, trajectory_params=None) -> RobotResult:
    """Run a robot file's robot on a reference case under ``controller`` (one
    of :data:`SPATIAL_CONTROLLERS`; ``settings`` ``{name: value}`` from
    :func:`spatial_parameter_names`, applied in order), through the one
    composite law of every robot (docs/robot_files.md, "Closed loop").

    ``case``: a spatial robot's ``"S"`` (the default), a planar robot's
    ``"A"`` (the default) or ``"B"``, the paper's trajectories about the
    robot's home at the file's stiffness; gains are the file's ``[gains]``
    over docs/spatial_mode.md's on a spatial robot and over the paper's Table
    1 on a planar one (docs/robot_files.md). ``phi`` errors of a planar robot are ``phi - phi_d``.
    ``stiffness`` (N/m) replaces the true plant's cable stiffness;
    ``tension_method`` is ``"min_norm"`` (exact minimum 2-norm tensions in
    ``[t_min, t_max]``), ``"closed_form"`` (Pott's improved closed-form
    method, docs/spatial_mode.md) or ``"null_shift"`` (the paper's shift
    along the null vector, for ``m = n + 1`` cables only). ``trajectory`` (any planar reference:
    ``setpoint``, ``circle``, ``lissajous``, ``minjerk``, ``case_a``,
    ``case_b``, with ``trajectory_params`` as for the planar robot) replaces
    the case: about the home pose on a planar robot; on a spatial one its
    ``x``, ``y`` about the home position, at the home height, and its third
    coordinate as a yaw about ``z``. A ``trajectory`` given as a
    dict, ``{"name": "setpoint" | "circle" | "lissajous" | "minjerk", params}``
    (the spatial env's reset option), is one of the six-coordinate families
    instead: position offsets ``x, y, z`` (m) and ZYX angles ``yaw, pitch,
    roll`` (rad) about home (``setpoint``: ``pose`` (6); ``circle``:
    ``centre`` (3), ``radius``, ``period``, ``phase``; ``lissajous``:
    ``centre``, ``amp``, ``freq`` (Hz), ``phase`` (6 each); ``minjerk``:
    ``start``, ``goal`` (6 each), ``t0``, ``duration``; docs/spatial_env.md)."""
    import time
    from collections.abc import Mapping

    from cdpr_env.simulation import _as_pairs, _trajectory_params

    spec = _spec(robot)
    planar = robot_description(spec)["kind"] == "planar"
    six = None
    if isinstance(trajectory, Mapping):
        if trajectory_params:
            raise _core.InvalidParameterError(
                "invalid value for parameter 'trajectory_params': a six-coordinate trajectory "
                "takes its parameters in its dict")
        params = dict(trajectory)
        name = params.pop("name", None)
        if not isinstance(name, str):
            raise _core.InvalidParameterError(
                "invalid value for parameter 'trajectory': a dict needs a 'name'")
        six = (name, _trajectory_params(params))
        case, trajectory = name, None
    elif trajectory is not None and not isinstance(trajectory, str):
        raise _core.InvalidParameterError(
            f"invalid value for parameter 'trajectory': expected a name or a dict, got {trajectory!r}")
    elif trajectory is not None:
        case = trajectory
    elif trajectory_params:
        raise _core.InvalidParameterError(
            "invalid value for parameter 'trajectory_params': given without a trajectory")
    elif planar:
        from cdpr_env.simulation import CASES

        case = "A" if case is None else case
        if case == "S":
            raise _core.InvalidParameterError(
                f"invalid value for parameter 'case': 'S' needs a spatial robot, {spec!r} is planar")
        if case not in PLANAR_CASES:
            raise _core.UnknownParameterError(
                f"unknown case '{case}' for a planar robot (expected one of: "
                f"{', '.join(PLANAR_CASES)})")
        trajectory = CASES[case][0]
    elif case is None:
        case = "S"
    elif case != "S":
        raise _core.UnknownParameterError(
            f"unknown case '{case}' for a spatial robot (expected one of: S)")
    t0 = time.perf_counter()
    r = _core.robot_simulate(spec, controller, float(duration),
                             None if stiffness is None else float(stiffness), float(dt),
                             _as_pairs(settings), str(tension_method), trajectory,
                             _trajectory_params(trajectory_params), six)
    wall = time.perf_counter() - t0
    r["pose_names"], r["axes"] = tuple(r["pose_names"]), tuple(r["axes"])
    return RobotResult(robot=spec, case=case, controller=controller,
                       tension_method=str(tension_method),
                       stiffness=None if stiffness is None else float(stiffness),
                       wall_s=wall, **r)
