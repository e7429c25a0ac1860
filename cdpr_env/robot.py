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
    arrays, one row per cable)."""
    return _core.robot_description(_spec(robot))


@dataclass(frozen=True)
class OpenLoopResult:
    """One row per control period, the first at ``t = 0``."""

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


def open_loop(robot: str | os.PathLike, torques, control_dt: float = 1e-3,
              dt: float = 0.0) -> OpenLoopResult:
    """Hold ``torques`` (``(steps, cables)``, N m, one row per control period of
    ``control_dt`` s) on the robot's true plant, from rest at the home pose
    balanced with the minimum-norm tensions of at least ``t_min``. ``dt`` is
    the RK4 step (0: from the stiffest cable mode, ``h omega <= 0.5``).
    :func:`holding_torques` gives the torques that keep that state at rest."""
    t = np.asarray(torques, dtype=np.float64)
    if t.ndim != 2:
        raise _core.InvalidParameterError(
            f"invalid value for parameter 'torques': expected a 2-D array (steps, cables), "
            f"got shape {t.shape}")
    r = _core.open_loop(_spec(robot), np.ascontiguousarray(t), float(control_dt), float(dt))
    return OpenLoopResult(**r)


def holding_torques(robot: str | os.PathLike) -> np.ndarray:
    """Drum torques (N m) that hold the true plant at rest at home."""
    n = robot_description(robot)["cables"]
    return _core.open_loop(_spec(robot), np.zeros((1, n)))["holding"]
