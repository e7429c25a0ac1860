"""Python API over the Rust core: run one closed-loop simulation, get arrays and
the paper's metrics back.

Paper mode (docs/paper_mode.md) is the default of every argument: the true
plant differs from the controller's nominal model by the paper's uncertainty,
``K = 1000 N/m`` for Case A and ``10000 N/m`` for Case B, a 1 kHz
zero-order-hold controller, and RK4 with its step chosen from the stiffest mode
(``settings={"sim.dt": 1e-4}`` gives paper mode's literal 0.1 ms stepping; the two
agree to within 1e-8 m on the paper's runs).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence, Union

import numpy as np

from cdpr_env import _core
from cdpr_env._core import InvalidParameterError, UnknownParameterError

CONTROLLERS = ("composite", "adaptive_robust", "composite_pid", "composite_ctc")
#: The controller that holds a torque schedule (``simulate(..., torques=...)``):
#: no feedback, so not one of :data:`CONTROLLERS` (which the reproduction runs).
OPEN_LOOP = "open_loop"
#: The shipped robot file of paper mode's robot (an open-loop run's default).
PAPER_ROBOT = "kntu_planar"
CASES = {"A": ("case_a", 1000.0), "B": ("case_b", 10000.0)}
#: Metrics that look at the tracking error skip the first 5 s of transient.
TRANSIENT_S = 5.0

Values = Union[float, Sequence[float], np.ndarray]
Settings = Union[Mapping[str, Values], Sequence[tuple[str, Values]]]


def as_numbers(value: Any, name: str) -> np.ndarray:
    """``value`` as a flat float64 array, or an error naming ``name``: no
    silent NaN for ``None``, no dropped imaginary part, no numpy message."""
    if value is None or isinstance(value, (str, bytes)) or np.iscomplexobj(value):
        raise InvalidParameterError(
            f"invalid value for parameter '{name}': expected real numbers, got {value!r}")
    try:
        return np.atleast_1d(np.asarray(value, dtype=np.float64))
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"invalid value for parameter '{name}': expected real numbers, got {value!r}") from None


def _trajectory_params(params) -> dict[str, list[float]]:
    return {str(key): np.atleast_1d(np.asarray(v, dtype=np.float64)).tolist()
            for key, v in (params or {}).items()}


def _as_pairs(settings: Settings | None) -> list[tuple[str, list[float]]]:
    if settings is None:
        return []
    if isinstance(settings, (str, bytes)):
        raise InvalidParameterError(
            f"invalid value for parameter 'settings': expected {{name: value}}, got the string {settings!r}")
    items = settings.items() if isinstance(settings, Mapping) else settings
    pairs = []
    for item in items:
        try:
            name, value = item
        except (TypeError, ValueError):
            raise InvalidParameterError(
                f"invalid value for parameter 'settings': expected (name, value) pairs, got {item!r}"
            ) from None
        arr = as_numbers(value, str(name))
        if arr.ndim != 1:
            raise InvalidParameterError(
                f"invalid value for parameter '{name}': expected a scalar or a flat list"
            )
        pairs.append((str(name), arr.tolist()))
    return pairs


@dataclass(frozen=True)
class SimResult:
    """One run, sampled once per control period from ``t = 0`` to :attr:`t_end`.

    Arrays have one row per sample. ``x``, ``x_ref`` (also ``pose``,
    ``pose_ref``, the names a spatial run's result uses): pose ``[x (m), y (m),
    phi (rad)]``; ``q``: drum angles (rad); ``tension``: cable tensions (N, positive pulling); ``u``: motor
    torques (N m, negative while holding a cable in tension); ``rho``: adaptive
    gains in force (``None`` for non-adaptive controllers).
    """

    case: str | None
    controller: str
    stiffness: float
    t: np.ndarray
    state: np.ndarray
    x_ref: np.ndarray
    tension: np.ndarray
    u: np.ndarray
    rho: np.ndarray | None
    diverged: bool
    reason: str | None
    t_end: float
    wall_s: float
    settings: list[tuple[str, list[float]]] = field(default_factory=list)

    @property
    def x(self) -> np.ndarray:
        return self.state[:, 0:3]

    #: Pose column names, as :class:`cdpr_env.robot.RobotResult` has them.
    pose_names = ("x", "y", "phi")

    @property
    def pose(self) -> np.ndarray:
        """The pose, under the name the spatial result uses (same as ``x``)."""
        return self.x

    @property
    def pose_ref(self) -> np.ndarray:
        """The reference pose (same as ``x_ref``)."""
        return self.x_ref

    @property
    def xd(self) -> np.ndarray:
        return self.state[:, 3:6]

    @property
    def q(self) -> np.ndarray:
        return self.state[:, 6:10]

    @property
    def qd(self) -> np.ndarray:
        return self.state[:, 10:14]

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``x - x_d``."""
        return self.x - self.x_ref

    def window(self, start: float, stop: float = math.inf) -> np.ndarray:
        """Boolean mask of the samples with ``start <= t <= stop``."""
        return (self.t >= start - 1e-12) & (self.t <= stop + 1e-12)

    def metrics(self) -> dict[str, Any]:
        """The command line's JSON metrics. Error metrics are over ``t >= 5 s``
        and ``null`` when the run diverged or never got there; any other
        non-finite number (a tension of a diverging run) is ``null`` too, so
        the JSON stays valid."""
        return _finite_or_none(self._metrics())

    def _metrics(self) -> dict[str, Any]:
        after = self.window(TRANSIENT_S)
        ok = not self.diverged and bool(after.any())
        e = self.error[after] if ok else None
        return {
            "diverged": self.diverged,
            "reason": self.reason,
            "t_end": self.t_end,
            "rms_error_after_5s": np.sqrt(np.mean(e**2, axis=0)).tolist() if ok else None,
            "max_abs_error_after_5s": np.max(np.abs(e), axis=0).tolist() if ok else None,
            "min_tension": float(self.tension.min()),
            "max_tension": float(self.tension.max()),
            "final_rho": self.rho[-1].tolist() if self.rho is not None else None,
            "wall_s": self.wall_s,
        }

    def csv_rows(self) -> tuple[list[str], np.ndarray]:
        """Header and rows of the CSV export (rho columns NaN when absent). The
        drum angles ``q1..q4`` come last, after paper mode's original columns,
        so that those keep their places."""
        rho = self.rho if self.rho is not None else np.full((len(self.t), 3), np.nan)
        data = np.column_stack([self.t, self.x, self.x_ref, self.tension, rho, self.u, self.q])
        return CSV_COLUMNS, data


def _open_loop(robot, torques, duration, control_dt: float = 1e-3, dt: float = 0.0,
               **closed_loop_only):
    """:func:`simulate`'s ``"open_loop"`` (and the command line's): the
    schedule, or the holding torques for ``duration``, on ``robot``'s true
    plant (paper mode's by default)."""
    from cdpr_env import robot as robots

    for name, value in closed_loop_only.items():
        if value is not None:
            raise InvalidParameterError(
                f"invalid value for parameter '{name}': the '{OPEN_LOOP}' controller holds a "
                f"torque schedule on the robot file's plant and takes no {name} (change the "
                f"plant in the robot file)")
    robot = PAPER_ROBOT if robot is None else robot
    if torques is None:
        try:
            duration = float(duration)
        except (TypeError, ValueError):
            raise InvalidParameterError(
                f"invalid value for parameter 'duration': {duration!r} is not a number") from None
        if not 0.0 < duration <= 3600.0:
            raise InvalidParameterError(
                f"invalid value for parameter 'duration': must be in (0, 3600] s, got {duration}")
        steps = max(1, round(duration / control_dt)) if control_dt > 0 else 1
        torques = np.tile(robots.holding_torques(robot), (steps, 1))
    return robots.open_loop(robot, torques, control_dt=control_dt, dt=dt)


def _finite_or_none(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _finite_or_none(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite_or_none(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


CSV_COLUMNS = [
    "t", "x", "y", "phi", "x_d", "y_d", "phi_d", "t1", "t2", "t3", "t4",
    "rho_x", "rho_y", "rho_phi", "u1", "u2", "u3", "u4", "q1", "q2", "q3", "q4",
]  # fmt: skip


def check_core_tension_method(
        tension_method,
        otherwise: str = "for 'min_norm' or 'closed_form' give a robot file beyond the planar core",
) -> None:
    """The planar core (paper mode, its env) has one internal-force step, the
    paper's, ``"null_shift"``; anything else is refused, saying ``otherwise``
    (by default the envs' alternative)."""
    if tension_method not in (None, "null_shift"):
        raise InvalidParameterError(
            f"invalid value for parameter 'tension_method': the planar core's internal-force "
            f"step, paper mode's for the paper's robot and 4-cable files at the origin, is "
            f"'null_shift', got {tension_method!r} (leave it out, or {otherwise})")


def simulate(
    case: str | None = "A",
    controller: str = "composite",
    *,
    duration: float = 20.0,
    stiffness: float | None = None,
    settings: Settings | None = None,
    trajectory: str | Mapping[str, Any] | None = None,
    trajectory_params: Mapping[str, Values] | None = None,
    robot: str | None = None,
    progress=None,
    tension_method: str | None = None,
    torques=None,
):
    """Run one closed-loop simulation in paper mode unless told otherwise,
    or, with ``controller="open_loop"``, hold a torque schedule.

    Args:
        case: ``"A"`` or ``"B"`` (the paper's trajectory and stiffness; a
            robot file run through the law of any robot keeps its own
            stiffness), or ``None`` together with ``trajectory``.
        controller: one of :data:`CONTROLLERS`, or :data:`OPEN_LOOP`
            (``"open_loop"``): ``torques`` held on the robot's true plant from
            rest at its home pose (``robot``, by default ``"kntu_planar"``,
            paper mode's robot; :func:`cdpr_env.open_loop`, which this calls,
            returning its :class:`cdpr_env.robot.OpenLoopResult`). An
            open-loop run has no reference, so ``case`` and ``progress`` do not
            apply to it, ``duration`` only without ``torques`` (a schedule sets
            its own), and it takes no ``stiffness``, ``settings``,
            ``trajectory`` or ``tension_method`` (set the plant in the robot
            file).
        duration: simulated time (s), > 0.
        stiffness: cable stiffness ``K`` (N/m); defaults to the case's value
            (to the file's, for a robot file run through the law of any robot).
        settings: ``{name: value}`` overrides applied in order; names from
            :func:`cdpr_env.parameter_names` (e.g. ``"ctrl.Kv"``, ``"plant.m"``).
            Scalars broadcast to every axis or cable.
        trajectory: ``case_a``, ``case_b``, ``setpoint``, ``circle``, ``lissajous``
            or ``minjerk``; overrides the case's trajectory.
        trajectory_params: e.g. ``{"centre": [0, 0, 0], "radius": 0.2,
            "period": 10}`` for ``circle``.
        progress: called as ``progress(simulated_seconds)`` every 20,000
            control periods of a planar run (what the command line's
            progress bar uses).
        robot: a shipped robot name or a robot file path (docs/robot_files.md).
            A planar robot's file with 4 cables and home at the origin sets
            the plant and model of the paper-mode run (``settings`` apply on
            top). Any other robot file runs through the law written for every
            robot (:func:`cdpr_env.robot.simulate_robot`): a planar one (5 to
            8 cables, a home off the origin, or ``EA`` cables) on ``case``
            ``"A"`` or ``"B"``'s trajectory about its home at the file's
            stiffness, a spatial one (``"ipanema2"``) on ``case="S"``, with
            any of the four controllers. Both return a
            :class:`cdpr_env.robot.RobotResult`; its ``settings`` names are
            :func:`cdpr_env.robot.spatial_parameter_names`; a ``trajectory``
            there replaces Case S (:func:`cdpr_env.robot.simulate_robot`): a
            planar reference's name (in ``x``, ``y`` and yaw), or a dict
            ``{"name": ..., params}`` for the six-coordinate families.
        tension_method: the tension distribution of a robot file run through
            the law of any robot, ``"min_norm"`` (the default: the exact
            minimum 2-norm tensions within the limits), ``"closed_form"``
            (Pott's improved closed-form method) or ``"null_shift"`` (the
            paper's shift along the null vector, one degree of redundancy
            only). Paper mode's internal-force step is the paper's
            ``null_shift`` and takes no other.
        torques: ``"open_loop"`` only: the schedule, a ``(periods, cables)``
            array of drum torques (N m), one row per 1 ms control period; by
            default the torques that hold the rest state, for ``duration`` s.

    Raises:
        CdprError: a subclass of ``ValueError`` naming the bad parameter.
    """
    if controller == OPEN_LOOP:
        return _open_loop(robot, torques, duration, stiffness=stiffness, settings=settings,
                          trajectory=trajectory, trajectory_params=trajectory_params,
                          tension_method=tension_method)
    if torques is not None:
        raise InvalidParameterError(
            f"invalid value for parameter 'torques': a torque schedule is held by the "
            f"'{OPEN_LOOP}' controller only, not by {controller!r}")
    if robot is not None:
        from cdpr_env import robot as robots

        spec = robots._spec(robot)
        d = robots.robot_description(spec)
        # The planar core runs planar robots with 4 cables, home at the
        # origin and a constant K (the core says); every other robot runs
        # through the law of any robot.
        if not d["planar_core"]:
            return robots.simulate_robot(spec, case, controller,
                                         duration=duration, stiffness=stiffness, settings=settings,
                                         tension_method=tension_method or "min_norm",
                                         trajectory=trajectory, trajectory_params=trajectory_params)
        if case == "S":
            raise InvalidParameterError(
                f"invalid value for parameter 'case': 'S' needs a spatial robot, {robot!r} is planar")
        settings = [*_core.planar_settings(spec), *_as_pairs(settings)]
    check_core_tension_method(tension_method, "run the robot file through "
                                              "cdpr_env.simulate_robot for another")
    if case is not None:
        if case not in CASES:
            raise UnknownParameterError(
                f"unknown case '{case}' (expected one of: {', '.join(CASES)})"
            )
        traj_name, k_default = CASES[case]
    elif trajectory is None:
        raise InvalidParameterError(
            "invalid value for parameter 'trajectory': needed when case is None"
        )
    else:
        traj_name, k_default = trajectory, 1000.0
    traj_name = trajectory or traj_name
    k = float(k_default if stiffness is None else stiffness)
    pairs = _as_pairs(settings)
    tparams = _trajectory_params(trajectory_params)
    try:
        duration = float(duration)
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"invalid value for parameter 'duration': {duration!r} is not a number"
        ) from None
    start = time.perf_counter()
    out = _core.simulate(controller, traj_name, duration, k, pairs, tparams, progress)
    wall = time.perf_counter() - start
    adaptive = controller in ("composite", "adaptive_robust")
    return SimResult(
        case=case,
        controller=controller,
        stiffness=k,
        t=out["t"],
        state=out["state"],
        x_ref=out["x_ref"],
        tension=out["tension"],
        u=out["u"],
        rho=out["rho"] if adaptive else None,
        diverged=bool(out["diverged"]),
        reason=out["reason"],
        t_end=float(out["t_end"]),
        wall_s=wall,
        settings=pairs,
    )
