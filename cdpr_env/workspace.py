"""Workspace analysis of any robot file (docs/workspace.md): wrench closure
and wrench feasibility on a grid of positions at a fixed orientation, with
the margin at every point.

    ws = cdpr_env.workspace("ipanema2", "closure",
                            grid=[(-4, 4, 0.1), (-3, 3, 0.1), (2, 4, 1)])
    ws.points[ws.inside]          # the positions in wrench closure
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from cdpr_env import _core
from cdpr_env.robot import _spec, robot_description

KINDS = ("closure", "feasible")
#: At most this many grid points per call (a 0.1 m grid over a 10 m cube).
MAX_POINTS = 1_000_000


@dataclass(frozen=True)
class WorkspaceResult:
    robot: str
    kind: str
    model: str
    orientation: np.ndarray
    #: ``(n, 2)`` (planar: x, y) or ``(n, 3)`` (spatial: x, y, z), m.
    points: np.ndarray
    inside: np.ndarray
    #: closure: the least tension of a wrench-free set with the largest at 1
    #: (0 outside); feasible: tension-limit margin (N), negative outside;
    #: NaN when computed with ``margins=False``.
    margin: np.ndarray
    wall_s: float
    #: the external wrench box, ``(dof, 2)`` rows ``(lo, hi)``, or None.
    wrench: np.ndarray | None = None

    def figure(self, path) -> Path:
        """A map of the margin over the grid: one panel for a planar robot,
        one per ``z`` level (up to six) for a spatial one; points outside are
        grey, the anchors are drawn as squares. Needs grid points."""
        from cdpr_env.plots import _subplots

        d = robot_description(self.robot)
        anchors = np.asarray(d["true" if self.model == "true" else "nominal"]["anchors"])
        pts = self.points
        levels = [None] if pts.shape[1] == 2 else sorted(set(np.round(pts[:, 2], 9)))[:6]
        fig, axs = _subplots(1, len(levels), figsize=(4.6 * len(levels), 4.2), squeeze=False)
        label = ("closure margin (least / largest tension)" if self.kind == "closure"
                 else "tension-limit margin (N)")
        m = np.where(self.inside, self.margin, np.nan)
        finite = m[np.isfinite(m)]
        vmax = float(finite.max()) if finite.size else 1.0
        for j, (ax, z) in enumerate(zip(axs[0], levels)):
            sel = np.ones(len(pts), bool) if z is None else np.isclose(pts[:, 2], z)
            out = sel & ~self.inside
            ax.scatter(pts[out, 0], pts[out, 1], s=6, c="0.85", marker="s", linewidths=0)
            inside = sel & self.inside
            sc = ax.scatter(pts[inside, 0], pts[inside, 1], s=8, c=m[inside], cmap="viridis",
                            vmin=0.0, vmax=vmax, marker="s", linewidths=0)
            ax.plot(anchors[:, 0], anchors[:, 1], "ks", ms=5)
            ax.set_aspect("equal")
            ax.set_xlabel("x (m)")
            if j == 0:
                ax.set_ylabel("y (m)")
            ax.set_title(f"z = {z:g} m" if z is not None else d["name"], fontsize=10)
        fig.colorbar(sc, ax=list(axs[0]), label=label, shrink=0.9)
        fig.suptitle(f"{d['name']}: wrench-{'closure' if self.kind == 'closure' else 'feasible'} "
                     f"workspace ({self.model} model; grey: outside)", fontsize=11)
        return _save_no_tight(fig, Path(path))

    def point_cloud(self, path, max_points: int = 20_000) -> Path:
        """A 3-D view of a spatial robot's workspace: the poses inside as a
        point cloud coloured by margin (at most ``max_points``, evenly
        thinned), the anchors as squares and the frame's edges (anchor box)
        as lines."""
        from cdpr_env.plots import _subplots

        d = robot_description(self.robot)
        if self.points.shape[1] != 3:
            raise _core.InvalidParameterError(
                "invalid value for parameter 'point_cloud': a planar robot's workspace is a map "
                "(use figure())")
        if not isinstance(max_points, int) or max_points < 1:
            raise _core.InvalidParameterError(
                f"invalid value for parameter 'max_points': {max_points!r} (a positive integer)")
        anchors = np.asarray(d["true" if self.model == "true" else "nominal"]["anchors"])
        fig, ax = _subplots(1, 1, figsize=(7.5, 6.0), subplot_kw={"projection": "3d"})
        idx = np.flatnonzero(self.inside)
        if len(idx) > max_points:
            idx = idx[np.linspace(0, len(idx) - 1, max_points).astype(int)]
        pts = self.points[idx]
        m = self.margin[idx]
        colour = m if np.isfinite(m).all() and len(m) else "tab:blue"
        sc = ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c=colour, s=3, cmap="viridis",
                        depthshade=False, linewidths=0)
        ax.scatter(anchors[:, 0], anchors[:, 1], anchors[:, 2], c="k", marker="s", s=25)
        lo, hi = anchors.min(axis=0), anchors.max(axis=0)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                            for z in (lo[2], hi[2])])
        for i in range(8):
            for j in range(i + 1, 8):
                if np.count_nonzero(corners[i] != corners[j]) == 1:
                    ax.plot(*corners[[i, j]].T, color="0.6", lw=0.8)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_box_aspect(np.maximum(hi - lo, 1e-3))
        if not isinstance(colour, str):
            label = ("closure margin (least / largest tension)" if self.kind == "closure"
                     else "tension-limit margin (N)")
            fig.colorbar(sc, ax=ax, label=label, shrink=0.7, pad=0.12)
        ax.set_title(f"{d['name']}: wrench-{'closure' if self.kind == 'closure' else 'feasible'} "
                     f"workspace, {int(self.inside.sum())} of {len(self.points)} poses inside",
                     fontsize=10)
        return _save_no_tight(fig, Path(path))

    def csv_rows(self) -> tuple[list[str], np.ndarray]:
        axes = ["x", "y"] if self.points.shape[1] == 2 else ["x", "y", "z"]
        return [*axes, "inside", "margin"], np.column_stack(
            [self.points, self.inside.astype(np.float64), self.margin])


def grid_points(grid: Sequence[Sequence[float]]) -> np.ndarray:
    """Every point of ``grid``, one ``(start, stop, step)`` per axis, both ends
    included (up to round-off in ``step``), the last axis varying fastest."""
    axes = []
    for i, g in enumerate(grid):
        try:
            a, b, h = (float(v) for v in g)
        except (TypeError, ValueError):
            raise _core.InvalidParameterError(
                f"invalid value for parameter 'grid': axis {i} must be (start, stop, step), got {g!r}") from None
        if not all(np.isfinite([a, b, h])) or h <= 0 or b < a:
            raise _core.InvalidParameterError(
                f"invalid value for parameter 'grid': axis {i} needs start <= stop and step > 0, got {g!r}")
        n = int(np.floor((b - a) / h + 1e-9)) + 1
        if n > MAX_POINTS:
            raise _core.InvalidParameterError(
                f"invalid value for parameter 'grid': axis {i} has {n} points")
        axes.append(a + h * np.arange(n))
    total = int(np.prod([len(x) for x in axes]))
    if total > MAX_POINTS:
        raise _core.InvalidParameterError(
            f"invalid value for parameter 'grid': {total} points, at most {MAX_POINTS}")
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([m.ravel() for m in mesh])


def workspace(robot: str | os.PathLike, kind: str = "closure", *,
              grid: Sequence[Sequence[float]] | None = None, points=None,
              orientation=None, model: str = "true", margins: bool = True,
              wrench=None) -> WorkspaceResult:
    """Wrench closure (``kind="closure"``) or wrench feasibility against
    gravity with tensions in the file's ``[t_min, t_max]``
    (``kind="feasible"``) at ``points`` (``(n, 2)`` planar, ``(n, 3)``
    spatial) or every point of ``grid``; ``orientation`` is ``phi`` (rad) or a
    quaternion ``(qw, qx, qy, qz)`` (default: the home orientation); ``model``
    ``"true"`` (the simulated plant, default) or ``"nominal"``; ``margins=False``
    skips the margins' bisection (NaN) for the yes/no alone, about 20 times
    faster. ``wrench`` (feasibility only) is a box of external wrenches on
    the platform at its centre of mass, world frame: ``(dof, 2)`` rows
    ``(lo, hi)`` for ``Fx, Fy, Mz`` (planar) or ``Fx, Fy, Fz, Mx, My, Mz``
    (spatial), N and N m; a point is inside when tensions in the limits hold
    gravity plus every wrench of the box (tested at its vertices)."""
    import time

    spec = _spec(robot)
    d = robot_description(spec)
    dim = 2 if d["kind"] == "planar" else 3
    if (grid is None) == (points is None):
        raise _core.InvalidParameterError(
            "invalid value for parameter 'grid': give exactly one of grid and points")
    if grid is not None:
        if len(grid) != dim:
            raise _core.InvalidParameterError(
                f"invalid value for parameter 'grid': {len(grid)} axes, {d['name']} needs {dim}")
        pts = grid_points(grid)
    else:
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        if pts.ndim != 2 or pts.shape[1] != dim:
            raise _core.InvalidParameterError(
                f"invalid value for parameter 'points': expected (n, {dim}), got shape {pts.shape}")
    if orientation is None:
        orientation = [0.0] if dim == 2 else [1.0, 0.0, 0.0, 0.0]
    o = np.atleast_1d(np.asarray(orientation, dtype=np.float64)).tolist()
    box = _wrench_box(wrench, d["dof"])
    t0 = time.perf_counter()
    inside, margin = _core.workspace(spec, kind, np.ascontiguousarray(pts), o, model, bool(margins), box)
    return WorkspaceResult(robot=spec, kind=kind, model=model, orientation=np.array(o),
                           points=pts, inside=inside, margin=margin,
                           wall_s=time.perf_counter() - t0,
                           wrench=None if not box else np.asarray(box).reshape(-1, 2))


#: Rotation axes of :func:`orientation_range` (world frame).
AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def orientation_range(robot: str | os.PathLike, kind: str = "closure", *, position=None,
                      axis: str = "z", model: str = "true", wrench=None,
                      max_angle: float = np.pi, step: float = np.radians(1.0),
                      tol: float = 1e-7) -> tuple[float, float]:
    """The range of rotations ``(lo, hi)`` (rad, ``lo <= 0 <= hi``) about
    ``axis`` (``"x"``, ``"y"``, ``"z"``, world frame, applied to the home
    orientation; a planar robot turns about ``z`` only) through which the
    platform at ``position`` (default: home) stays inside the ``kind``
    workspace: a scan outwards from 0 in ``step`` increments up to
    ``max_angle``, then bisection to ``tol`` at each end. A side that stays
    inside up to ``max_angle`` reports ``+-max_angle``; ``(nan, nan)`` when
    the home orientation itself is outside."""
    spec = _spec(robot)
    d = robot_description(spec)
    planar = d["kind"] == "planar"
    if axis not in AXES or (planar and axis != "z"):
        raise _core.InvalidParameterError(
            f"invalid value for parameter 'axis': {axis!r} (expected "
            f"{'z for a planar robot' if planar else 'x, y or z'})")
    for name, v, lo, hi in (("max_angle", max_angle, 1e-6, np.pi), ("step", step, 1e-6, np.pi),
                            ("tol", tol, 1e-12, 1e-2)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo <= v <= hi):
            raise _core.InvalidParameterError(
                f"invalid value for parameter '{name}': {v!r} (rad, in [{lo:g}, {hi:g}])")
    p = np.asarray(d["home"] if position is None else position, dtype=np.float64).reshape(1, -1)
    u = np.asarray(AXES[axis])
    orient = (lambda th: [th]) if planar else (lambda th: [np.cos(th / 2), *(np.sin(th / 2) * u)])
    # The first test goes through workspace(), which checks every argument;
    # the scan then asks the core directly.
    if not workspace(spec, kind, points=p, orientation=orient(0.0), model=model, margins=False,
                     wrench=wrench).inside[0]:
        return (float("nan"), float("nan"))
    p, box = np.ascontiguousarray(p), _wrench_box(wrench, d["dof"])

    def inside(theta: float) -> bool:
        return bool(_core.workspace(spec, kind, p, orient(theta), model, False, box)[0][0])

    ends = []
    for sign in (-1.0, 1.0):
        a = 0.0
        while a < max_angle:
            b = min(a + step, max_angle)
            if not inside(sign * b):
                while b - a > tol:
                    mid = 0.5 * (a + b)
                    if inside(sign * mid):
                        a = mid
                    else:
                        b = mid
                break
            a = b
        ends.append(sign * a)
    return (ends[0], ends[1])


def _wrench_box(wrench, dof: int) -> list[float]:
    """``wrench`` as the core takes it: ``[lo_0, hi_0, lo_1, ...]`` (empty: none)."""
    if wrench is None:
        return []
    try:
        w = np.asarray(wrench, dtype=np.float64)
    except (TypeError, ValueError):
        raise _core.InvalidParameterError(
            f"invalid value for parameter 'wrench': {wrench!r} is not a number array") from None
    if w.shape != (dof, 2):
        raise _core.InvalidParameterError(
            f"invalid value for parameter 'wrench': expected ({dof}, 2) rows (lo, hi), "
            f"got shape {w.shape}")
    return w.ravel().tolist()


def _save_no_tight(fig, path: Path) -> Path:
    # A colour bar shared by several panels does not go with tight_layout.
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return path
