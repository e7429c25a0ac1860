"""``CableRobot-v1`` on a robot file that the planar core does not run: a
spatial robot (``robot="ipanema2"`` or a spatial robot file), or a planar
robot file with more than 4 cables, a home off the origin or EA cables. The
planar env's task and conventions, with observation and action sizes that
follow from the robot's degrees of freedom (3 or 6) and ``m`` cables.

Made by ``gymnasium.make("cdpr_env/CableRobot-v1", robot=...)``,
``CableRobotEnvV1(robot=...)`` or ``CableRobotVectorEnvV1(n, robot=...)``,
which return the classes here for such a robot:
:class:`SpatialCableRobotEnvV1` and :class:`PlanarFileCableRobotEnvV1`, two
faces of one implementation (:class:`RobotFileCableRobotEnvV1`) over the
core's env on robot files.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from gymnasium import spaces

from cdpr_env import _core
from cdpr_env._core import InvalidParameterError
from cdpr_env.env import OBS_CLIP, V1_DEFAULTS, CableRobotEnvV1, core_kwargs


def observation_names(m: int, action_mode: str = "gains", planar: bool = False) -> list[str]:
    """Names of the observation entries, in order, for ``m`` cables on a
    spatial robot (``planar=True``: a planar one)."""
    ax = ["x", "y", "phi"] if planar else ["x", "y", "z", "rx", "ry", "rz"]
    names = [f"error_{a}" for a in ax] + [f"rate_{a}" for a in ax] + [f"surface_{a}" for a in ax]
    names += [f"log_rho_{a}" for a in ax] + [f"tension_{i + 1}" for i in range(m)]
    names += [f"stretch_rate_{i + 1}" for i in range(m)]
    names += [f"ref_{a}" for a in ax]
    if planar:
        names += ["ref_vx", "ref_vy", "ref_vphi"]
    else:
        names += [f"ref_v{a}" for a in ["x", "y", "z"]] + [f"ref_w{a}" for a in ["x", "y", "z"]]
    names += ["log10_K_ratio", "phase"]
    if action_mode == "gains":
        names += [f"gain_action_{g}" for g in _core.GAIN_NAMES]
    return names


def check_robot_kind(robot, kind: str | None):
    """``robot``, checked to be one the env on robot files takes: not one the
    planar core runs, and of ``kind`` (``"planar"``, ``"spatial"``, or
    ``None``: either)."""
    from cdpr_env.env import file_env_kind

    got = file_env_kind(robot)
    if got is None:
        raise InvalidParameterError(
            f"invalid value for parameter 'robot': {robot!r} is a planar robot that the planar "
            "core runs; make it with CableRobotEnvV1(robot=...) or gymnasium.make")
    if kind is not None and got != kind:
        other = "SpatialCableRobotEnvV1" if got == "spatial" else "PlanarFileCableRobotEnvV1"
        raise InvalidParameterError(
            f"invalid value for parameter 'robot': {robot!r} is {got}; this env takes a "
            f"{kind} robot ({other} takes it, or make it with gymnasium.make)")
    return robot


def spatial_env_settings(certified, stiffness_range, w_tension, w_overload, t_max, w_vibration,
                         w_chatter, termination_penalty, reset_noise_scale, plant_ranges,
                         reference_families, fast_term_floor=True,
                         release_limit=False, symlog_obs=False,
                         widen_layer=False) -> list[tuple[str, list[float]]]:
    """The v1 arguments of an env on a robot file as the core's ``env.*`` settings."""
    from cdpr_env.env import v1_env_settings

    planar_only = {"release_limit": (release_limit, "the release limit (v2, v3)"),
                   "symlog_obs": (symlog_obs, "the symlog observation (v3)"),
                   "widen_layer": (widen_layer, "the widened boundary layer (v4)")}
    for name, (v, what) in planar_only.items():
        if v is not False:
            raise InvalidParameterError(
                f"invalid value for parameter '{name}': {what} is the planar core's "
                f"(the paper's robot, 4-cable files at the origin); this robot takes False, "
                f"got {v!r}")
    out = v1_env_settings(certified, stiffness_range, w_tension, w_overload, t_max, w_vibration,
                          w_chatter, termination_penalty, reset_noise_scale, None,
                          reference_families, fast_term_floor)
    if plant_ranges is not None:
        if not isinstance(plant_ranges, dict):
            raise InvalidParameterError(
                "invalid value for parameter 'plant_ranges': expected {name: (low, high)}, "
                f"got {plant_ranges!r}")
        unknown = [k for k in plant_ranges if k not in _core.RANDOMIZE_NAMES]
        if unknown:
            raise InvalidParameterError(
                f"invalid value for parameter 'plant_ranges': unknown name {unknown[0]!r} "
                f"(a robot file's env takes some of {list(_core.RANDOMIZE_NAMES)})")
        for key, pair in plant_ranges.items():
            vals = list(pair) if isinstance(pair, (list, tuple, np.ndarray)) else [pair]
            if len(vals) != 2:
                raise InvalidParameterError(
                    f"invalid value for parameter 'plant_ranges[{key!r}]': expected (low, high), got {pair!r}")
            try:
                lo, hi = float(vals[0]), float(vals[1])
            except (TypeError, ValueError):
                raise InvalidParameterError(
                    f"invalid value for parameter 'plant_ranges[{key!r}]': expected numbers, got {pair!r}"
                ) from None
            out.append((f"env.plant_range.{key}", [lo, hi]))
    return out


def spatial_core_kwargs(robot, action_mode, task, randomize_plant, stiffness, agent_dt,
                        episode_seconds, obs_noise, disturbance, settings, env_settings,
                        controller, tension_method) -> dict[str, Any]:
    kw = core_kwargs(action_mode, task, randomize_plant, stiffness, agent_dt, episode_seconds,
                     obs_noise, disturbance, settings, env_settings, controller)
    return dict(robot=str(robot), tension_method=str(tension_method), **kw)


class RobotFileCableRobotEnvV1(CableRobotEnvV1):
    """``CableRobot-v1`` on any robot file that the planar core does not run:
    the implementation of :class:`SpatialCableRobotEnvV1` and
    :class:`PlanarFileCableRobotEnvV1` (whose docstrings give the spaces and
    tables), over the core's env on robot files (one implementation for
    both platforms)."""

    _kind: str | None = None
    _default_robot: str | None = "ipanema2"

    def __init__(
        self,
        action_mode: str = "gains",
        task: str = "random",
        randomize_plant: bool = True,
        stiffness: float | None = None,
        agent_dt: float = 0.02,
        episode_seconds: float = 20.0,
        obs_noise: float = 0.0,
        disturbance: float = 0.0,
        render_mode: str | None = None,
        settings: dict[str, Any] | None = None,
        certified: bool | None = None,
        stiffness_range: tuple[float, float] | None = None,
        w_tension: float = V1_DEFAULTS["w_tension"],
        w_overload: float = V1_DEFAULTS["w_overload"],
        t_max: float | None = None,
        w_vibration: float = V1_DEFAULTS["w_vibration"],
        w_chatter: float = V1_DEFAULTS["w_chatter"],
        termination_penalty: float = V1_DEFAULTS["termination_penalty"],
        controller: str = "composite",
        reset_noise_scale: float = V1_DEFAULTS["reset_noise_scale"],
        plant_ranges: dict[str, tuple[float, float]] | None = None,
        reference_families: Sequence[str] = V1_DEFAULTS["reference_families"],
        *,
        robot: str | None = None,
        tension_method: str = "min_norm",
        fast_term_floor: bool = True,
        release_limit: bool | str = False,
        symlog_obs: bool = False,
        widen_layer: bool = False,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidParameterError(
                f"invalid value for parameter 'render_mode': {render_mode!r} "
                f"(expected None or one of {self.metadata['render_modes']})")
        from cdpr_env.robot import _spec, robot_description

        robot = check_robot_kind(self._default_robot if robot is None else robot, self._kind)
        self.robot = _spec(robot)
        if certified is None:  # certified wherever the robot file has a table
            certified = bool(robot_description(self.robot)["certified"])
        self.certified = bool(certified)
        self.render_mode = render_mode
        env_settings = spatial_env_settings(
            certified, stiffness_range, w_tension, w_overload, t_max, w_vibration, w_chatter,
            termination_penalty, reset_noise_scale, plant_ranges, reference_families,
            fast_term_floor, release_limit, symlog_obs, widen_layer)
        self._core = _core.CoreSpatialEnv(_core.SpatialEnvConfig(**spatial_core_kwargs(
            self.robot, action_mode, task, randomize_plant, stiffness, agent_dt, episode_seconds,
            obs_noise, disturbance, settings, env_settings, controller, tension_method)))
        self.controller = controller
        self.action_mode, self.task, self.agent_dt = action_mode, task, float(agent_dt)
        self.dt = self.agent_dt
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.agent_dt))}
        self.max_episode_steps = self._core.max_steps
        self.cables = self._core.cables
        self.action_space = spaces.Box(-1.0, 1.0, (self._core.act_dim,), np.float32)
        self._act_shape = self.action_space.shape
        self.observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (self._core.obs_dim,), np.float32)
        self._seeded = False
        self._figure = None
        self._attach = robot_description(self.robot)["true"]["attach"]

    @property
    def release_rate(self) -> float:
        """``inf``: the law on robot files releases its internal force without a
        limit (``release_limit`` is the planar core's)."""
        return float("inf")

    @property
    def planar(self) -> bool:
        """``True`` on a planar robot."""
        return bool(self._core.planar)

    def state(self) -> np.ndarray:
        """Plant state: spatial ``[p (3), quat (4), v (3), omega_body (3), q (m),
        qd (m)]``; planar ``[x, y, phi, xd, yd, phid, q (m), qd (m)]``."""
        return self._core.state()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self.planar:
            from cdpr_env import render

            if self._figure is None:
                self._figure = render.new_figure()
            horizon = np.linspace(0.0, self.max_episode_steps * self.agent_dt, 400)
            return render.draw(self._figure, self._core, horizon)
        from cdpr_env.video import spatial_frame

        anchors, _, tension = self._core.frame()
        s = self._core.state()
        horizon = np.linspace(0.0, self.max_episode_steps * self.agent_dt, 400)
        ref = self._core.reference(np.ascontiguousarray(horizon))
        return spatial_frame(anchors, s[:7], self._attach, tension, reference=ref,
                             t=self._core.time(), tension_scale=_core.robot_description(
                                 self.robot)["t_max"] / 4.0)


class SpatialCableRobotEnvV1(RobotFileCableRobotEnvV1):
    """
    ## Description

    ``CableRobot-v1`` on a spatial robot: a 6-DOF platform on ``m`` elastic
    cables (8 for the shipped ``ipanema2``) wound on motor drums tracks a
    reference under the spatial composite law (docs/spatial_mode.md): the
    adaptive robust sliding-mode law on the pose error (position, and the
    rotation vector of ``R R_d^T``), the tension distribution as its
    internal-force step (every commanded tension in ``[t_min, t_max]`` of the
    robot file, the floor raised with the platform's speed to cover the fast
    term's error under the anchors' error: ``fast_term_floor``), and the fast
    term ``Kv (L1dot - L2dot)``. One env step is
    ``agent_dt`` (20 ms) of the 1 kHz loop. The agent schedules the law's
    gains or adds a bounded generalised-force residual; no action removes the
    fast term or the tension distribution.

    ## Action Space

    ``action_mode="gains"``: ``Box(-1, 1, (5,), float32)``, log-scale
    multipliers of ``Lambda, k, eps, Gamma, Kv`` (every axis alike) at
    ``x/ 3, 4, 4, 10, 3`` around the robot's gains (the file's ``[gains]``
    over the IPAnema 2's: ``Lambda = 10``, ``k = (2, 2, 2, 1, 1, 1)``, ``eps =
    (0.05 x3, 0.1 x3)``, ``Gamma = (0.25 x3, 0.05 x3)``, ``Kv = 70``), rate-limited to 0.2 per
    step, with ``Kv >= 1.05 Im``; ``rho`` bounded in ``[1e-3, 5]``. The zero
    action is the core's composite run bit for bit.

    ``action_mode="residual"``: ``Box(-1, 1, (6,), float32)``, a generalised
    force ``a * (1, 1, 1, 0.1, 0.1, 0.1)`` (drum-side units of ``F``: N m,
    and N m per rad for the moments) added to ``F`` before the tension
    distribution.

    **Certified set** (``certified``, default: wherever the robot file has a
    ``[certified]`` table, as the shipped ``ipanema2`` does): the planar
    mapping on the robot's own table (docs/spatial_env.md): ``(a_Lambda,
    a_Kv)`` pulled into a certified cell, the boundary-layer gain ``(k + rho)
    / eps`` kept in the cell's range: from below by capping ``k`` and bounding
    law (9), from above by widening the layer to ``(k + rho) / cap`` (so that
    the saturated force ``k + rho`` may still grow), and ``eps`` kept at or
    above its default. On ``ipanema2`` the range at the default gains is 1.41
    times their boundary-layer gain, so the zero action is the default gains
    with that floor and cap (``ctrl.rho_min``, ``ctrl.gain_cap``); with
    ``certified=False`` the zero action is the core's composite run (with the
    speed floor) bit for bit. In residual mode a certified env bounds the
    default gains' adaptation the same way.

    ## Observation Space

    ``Box(-10, 10, (38 + 2 m,), float32)`` (``+ 5`` in gains mode: 59 for
    ``ipanema2``), every entry squashed by ``10 tanh(x / 10)``
    (``observation_names(m)`` lists them):

    | Entries | Observation | Scale |
    |---------|-------------|-------|
    | 0-5 | pose error: ``p - p_d`` and the rotation vector of ``R R_d^T`` (world) | 1 cm, 0.01 rad |
    | 6-11 | its rate: ``v - v_d``, ``R omega - omega_d`` (world) | 0.1 m/s, 0.1 rad/s |
    | 12-17 | sliding surface ``rate + Lambda error`` (world) | 0.1 |
    | 18-23 | ``ln(rho)`` | 5 |
    | 24 .. 23+m | cable tensions | 300 N |
    | next m | cable stretch rates ``L1dot - L2dot`` (as the controller estimates them) | 10 cm/s |
    | next 6 | reference at the next step: position offset from home, rotation vector | 1 m, 1 rad |
    | next 6 | its linear and angular velocity (world) | 1 m/s, 1 rad/s |
    | next 2 | ``log10(K / K_file)`` of the episode's stiffness, phase ``t / episode_seconds`` | 1 |
    | last 5 | gains mode only: the gain action in force | 1 |

    ## Rewards

    As the planar v1, with ``reward_tracking = -mean(|e_p| / 1 cm + |e_R| /
    0.1 rad)``; ``t_min`` is the robot file's, ``t_max`` (overload cost)
    defaults to the robot file's. ``info`` has the terms, ``min_tension``,
    ``max_tension``, ``mse_x``, ``mse_y``, ``mse_z`` (m^2), ``mse_rot``
    (squared orientation error angle, rad^2) and ``gains``.

    ## Starting State and Episode End

    At rest at home, balanced with the smallest tension at ``t_min``
    (``reset_noise_scale``: position and rotation vector drawn within +-
    that). Terminated on divergence (a step that would leave the state
    non-finite, which ends the episode at its last finite state with a
    finite observation and reward; the centre of mass outside the anchors'
    box; a rotation beyond pi/2), a cable slack for
    50 ms, or the centre of mass within ``workspace_margin`` of the anchors'
    box; truncated after ``episode_seconds``.

    ## Tasks and randomisation

    ``task="case_s"``: the Case S reference (docs/spatial_mode.md);
    ``task="random"``: circles, Lissajous curves (in all six coordinates)
    and minimum-jerk moves (position and ZYX orientation), each kept only if
    every pose sampled along the episode is held by tensions in ``[t_min,
    t_max / 2]`` against gravity plus the reference's inertial force, 0.5 m
    inside the anchors' box. ``randomize_plant=True`` draws the true plant
    from the robot file's ``[randomize]`` ranges (``plant_ranges`` overrides
    some: ``mass``, ``inertia_scale``, ``drum_inertia``, ``frame_scale``,
    ``stiffness``; ``stiffness_range`` is the last). ``reset(options=...)``
    takes ``task``, ``trajectory`` (``"case_s"`` or ``{"name": "circle" |
    "lissajous" | "minjerk" | "setpoint", params}``), ``stiffness`` and
    ``plant`` (``plant.*`` settings).

    ## Arguments

    Those of :class:`cdpr_env.env.CableRobotEnvV1` (``disturbance``: a
    constant force of that magnitude (N) per episode, its direction uniform
    on the sphere, with a world moment of up to 0.05 m times it per axis;
    drawn after the rest, so the plant and reference are the undisturbed
    env's), plus ``robot``, ``tension_method`` (``"min_norm"``,
    ``"closed_form"`` or, with ``m = n + 1`` cables, ``"null_shift"``) and ``fast_term_floor`` (default ``True``: the
    distribution's floor is ``t_min + Kv (c_v s(|v|) + c_w s(|w|))``, ``s(x) =
    sqrt(x^2 + 0.05^2) - 0.05``, with ``(c_v, c_w) = env.floor_rate`` the
    largest Jacobian-row error over the plant box's frame scales and the
    references' reach, divided by the drum radius; docs/spatial_env.md. The
    stretch-rate estimate's error under a frame 10 % off otherwise slackens
    cables during fast moves. ``False``: the plain law, ``t_min`` only);
    ``settings`` takes the spatial names (``cdpr_env.robot`` docs:
    ``plant.*``, ``model.*``, ``ctrl.*``).

    ## Version History

    * v1: first version on spatial robots; the speed-dependent tension floor
      (``fast_term_floor``) added before any release.
    """

    _kind = "spatial"


class PlanarFileCableRobotEnvV1(RobotFileCableRobotEnvV1):
    """
    ## Description

    ``CableRobot-v1`` on a planar robot file that the planar core does not
    run (5 to 8 cables, a home off the origin, or EA cables; 4-cable files at
    the origin with a constant stiffness get :class:`cdpr_env.env.CableRobotEnvV1`
    itself): a 3-DOF platform ``(x, y, phi)`` on ``m`` elastic cables wound on
    motor drums tracks a reference under the composite law written once for
    any robot (docs/robot_files.md): the adaptive robust sliding-mode law on
    ``(x, y, phi)``, the tension distribution as its internal-force step
    (every commanded tension in ``[t_min, t_max]`` of the robot file, the
    floor raised with the platform's speed: ``fast_term_floor``), and the fast
    term ``Kv (L1dot - L2dot)``. The gains are the file's ``[gains]`` over the
    paper's Table 1, which is not tuned for the file's robot
    (docs/robot_files.md). One env step is ``agent_dt``
    (20 ms) of the 1 kHz loop; the agent schedules the law's gains or adds a
    bounded generalised-force residual; no action removes the fast term or
    the tension distribution.

    ## Action Space

    ``action_mode="gains"``: ``Box(-1, 1, (5,), float32)``, log-scale
    multipliers of ``Lambda, k, eps, Gamma, Kv`` (every axis alike) at
    ``x/ 3, 4, 4, 10, 3`` around those gains, rate-limited to 0.2 per
    step, with ``Kv >= 1.05 Im``; ``rho`` bounded in ``[1e-3, 5]`` (unless the
    file sets the bounds) as in the planar v1 (without the bound ``rho_phi`` grows without limit on a
    setpoint in 5 of 20 random episodes on the six-cable test robot). The
    zero action is the core's closed-loop run of the file
    (``cdpr_env.robot.simulate_robot`` with ``ctrl.rho_min = 1e-3``,
    ``ctrl.rho_max = 5`` where the file leaves them, and the env's
    ``ctrl.floor_rate``) bit for bit.

    ``action_mode="residual"``: ``Box(-1, 1, (3,), float32)``, a generalised
    force ``a * (1, 1, 0.1)`` (drum-side units of ``F``) added to ``F``
    before the tension distribution.

    **Certified set** (``certified``, default: wherever the robot file has a
    ``[certified]`` table): the spatial robot's analysis and mapping on the
    planar loop (``python -m cdpr_env.certify --robot FILE --write``,
    docs/spatial_env.md). On the six-cable test robot the linearised hold is
    unstable at the paper's gains, and the table caps the boundary-layer gain
    at the default ``Lambda`` and ``Kv`` to half the paper's. There, at the
    paper's gains, 234 of the falsification suite's 12,800 episodes end with
    a slack cable; a file's ``[gains]`` can take that to none
    (``ctrl.Kv = 900`` and ``ctrl.floor_release = 30.0``, the speed floor
    released at 30 N/s, at 1.9 times the zero action's tracking error;
    docs/spatial_env.md).

    ## Observation Space

    ``Box(-10, 10, (20 + 2 m,), float32)`` (``+ 5`` in gains mode: 37 for six
    cables), every entry squashed by ``10 tanh(x / 10)``
    (``observation_names(m, planar=True)`` lists them):

    | Entries | Observation | Scale |
    |---------|-------------|-------|
    | 0-2 | pose error ``x - x_d, y - y_d, phi - phi_d`` | 1 cm, 0.01 rad |
    | 3-5 | its rate | 0.1 m/s, 0.1 rad/s |
    | 6-8 | sliding surface ``rate + Lambda error`` | 0.1 |
    | 9-11 | ``ln(rho)`` | 5 |
    | 12 .. 11+m | cable tensions | 300 N |
    | next m | cable stretch rates ``L1dot - L2dot`` (as the controller estimates them) | 10 cm/s |
    | next 3 | reference at the next step: offset from home, ``phi_d`` | 1 m, 1 rad |
    | next 3 | its velocity | 1 m/s, 1 rad/s |
    | next 2 | ``log10(K / K_file)`` of the episode's stiffness, phase ``t / episode_seconds`` | 1 |
    | last 5 | gains mode only: the gain action in force | 1 |

    ## Rewards

    As the spatial env's, with ``reward_tracking = -mean(|e_p| / 1 cm +
    |phi - phi_d| / 0.1 rad)``; ``info`` has ``mse_z = 0`` and ``mse_rot``
    the squared orientation error (rad^2); the reset's ``info["plant"]`` has
    ``_core.PLANAR_PLANT_NAMES``.

    ## Starting State and Episode End

    At rest at the file's home, balanced with the smallest tension at
    ``t_min`` (``reset_noise_scale``: ``x, y`` and ``phi`` drawn within +-
    that). Ends as the spatial env's, in the plane.

    ## Tasks and randomisation

    ``task="case_a"`` / ``"case_b"``: the paper's Case A / B about the file's
    home; ``task="random"`` (default): the planar env's circles, Lissajous
    curves and minimum-jerk moves about home (reach 0.5 m in ``x`` and ``y``,
    0.15 rad), each kept only if every pose sampled along the episode is
    held by tensions in ``[t_min, t_max / 2]`` against gravity plus the
    reference's inertial force, 0.25 m inside the anchors' box.
    ``randomize_plant=True`` draws the true plant from the robot file's
    ``[randomize]`` ranges (``inertia_scale`` scales ``Iz``; the frame scale
    moves the anchors' ``x, y``). ``reset(options=...)`` takes ``task``,
    ``trajectory`` (the planar families: ``"case_a"``, ``"case_b"`` or
    ``{"name": "circle" | "lissajous" | "minjerk" | "setpoint", params}``,
    about home), ``stiffness`` and ``plant``. ``disturbance``: a constant
    force of that magnitude in a uniform direction in the plane, with a
    moment of up to 0.05 m times it.

    ## Arguments

    As :class:`SpatialCableRobotEnvV1`'s; ``robot`` (a planar robot file) is
    required.

    ## Version History

    * v1: first version on planar robot files beyond the planar core.
    """

    _kind, _default_robot = "planar", None


def spatial_vector_core(num_envs, num_threads, same_step, robot, action_mode, task,
                        randomize_plant, stiffness, agent_dt, episode_seconds, obs_noise,
                        disturbance, settings, env_settings, controller, tension_method):
    return _core.CoreSpatialBatch(
        [0] * num_envs, _core.SpatialEnvConfig(**spatial_core_kwargs(
            robot, action_mode, task, randomize_plant, stiffness, agent_dt, episode_seconds,
            obs_noise, disturbance, settings, env_settings, controller, tension_method)),
        same_step=same_step, num_threads=int(num_threads))

