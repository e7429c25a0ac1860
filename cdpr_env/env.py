"""Gymnasium environment: an agent tunes the paper's adaptive robust law (or adds
a bounded residual to it) while the composite controller stays in the loop."""
from __future__ import annotations

from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cdpr_env import _core
from cdpr_env._core import CdprError, InvalidParameterError, UnknownParameterError
from cdpr_env.simulation import _as_pairs

OBS_CLIP = 10.0
TERMINATION_REASONS = tuple(_core.TERMINATION_REASONS)  # index = info["termination"]
ENV_ID = "cdpr_env/CableRobot-v0"
ENV_ID_V1 = "cdpr_env/CableRobot-v1"
#: ``CableRobot-v1`` with ``action_mode="residual"``.
ENV_ID_V1_RESIDUAL = "cdpr_env/CableRobotResidual-v1"
ENV_ID_V2 = "cdpr_env/CableRobot-v2"
ENV_ID_V2_RESIDUAL = "cdpr_env/CableRobotResidual-v2"
ENV_ID_V3 = "cdpr_env/CableRobot-v3"
ENV_ID_V3_RESIDUAL = "cdpr_env/CableRobotResidual-v3"
ENV_ID_V4 = "cdpr_env/CableRobot-v4"
ENV_ID_V4_RESIDUAL = "cdpr_env/CableRobotResidual-v4"
#: What each version of ``CableRobot`` from v1 on adds to v1's arguments: v2
#: the release limit, v3 that and symlog observations, v4 those and the
#: widened boundary layer.
VERSION_KWARGS: dict[int, dict[str, Any]] = {
    1: {}, 2: {"release_limit": True}, 3: {"release_limit": True, "symlog_obs": True},
    4: {"release_limit": True, "symlog_obs": True, "widen_layer": True}}


class ConcurrentUseError(CdprError):
    """Two threads used one env at once. An env (single or vector) is not
    thread-safe: give each thread its own."""


def guard_concurrent(call, *args, **kwargs):
    """``call(*args, **kwargs)``; pyo3's "Already borrowed" as a typed error."""
    try:
        return call(*args, **kwargs)
    except RuntimeError as exc:
        if "Already borrowed" in str(exc) or "already mutably borrowed" in str(exc):
            raise ConcurrentUseError(
                "invalid value for parameter 'env': it is in use by another thread "
                "(an env is not thread-safe; give each thread its own)") from None
        raise


def check_seed(seed: Any) -> int | None:
    """``None`` or a non-negative integer (numpy integers included)."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidParameterError(
            f"invalid value for parameter 'seed': expected None or an integer >= 0, got {seed!r}")
    return int(seed)


def file_env_kind(robot) -> str | None:
    """``"spatial"`` or ``"planar"`` for a robot that the env on robot files
    runs (a spatial robot, or a planar file beyond the planar core: more than
    4 cables, a home off the origin, EA cables); ``None`` where the planar
    core runs it."""
    from cdpr_env.robot import _spec, robot_description

    d = robot_description(_spec(robot))
    return None if d["kind"] == "planar" and d["planar_core"] else d["kind"]


def file_env_class(robot):
    """The env class that ``CableRobot-v1`` is on ``robot`` when the planar
    core does not run it (:func:`file_env_kind`):
    :class:`cdpr_env.spatial_env.SpatialCableRobotEnvV1` or
    :class:`cdpr_env.spatial_env.PlanarFileCableRobotEnvV1`; ``None`` where
    the planar core runs it."""
    kind = file_env_kind(robot)
    if kind is None:
        return None
    from cdpr_env import spatial_env

    return (spatial_env.SpatialCableRobotEnvV1 if kind == "spatial"
            else spatial_env.PlanarFileCableRobotEnvV1)


def v1_core_settings(settings, robot=None) -> list:
    """The planar v1 core settings: a planar robot file's (if given), then
    ``V1_SETTINGS``, then the user's."""
    from cdpr_env.robot import _spec

    base = _as_pairs({**V1_SETTINGS, **dict(_as_pairs(settings))})
    return base if robot is None else [*_core.planar_settings(_spec(robot)), *base]


def derive_core_seed(seed: int | None) -> int:
    """The Rust stream's seed for an env seeded with ``seed``: the first draw of
    ``gymnasium.utils.seeding.np_random(seed)``. The vector env uses the same
    rule with ``seed + i`` for sub-env ``i``, so the two match bit for bit."""
    rng, _ = gym.utils.seeding.np_random(seed)
    return int(rng.integers(0, 2**63))


def core_kwargs(action_mode, task, randomize_plant, stiffness, agent_dt, episode_seconds,
                obs_noise, disturbance, settings, env_settings=(),
                controller="composite") -> dict[str, Any]:
    """The arguments of the cores' configuration, ``_core.EnvConfig`` (one for
    the single and the batched env)."""
    if not isinstance(randomize_plant, (bool, np.bool_)):
        raise InvalidParameterError(
            f"invalid value for parameter 'randomize_plant': expected True or False, got {randomize_plant!r}")
    return dict(
        action_mode=action_mode, task=task, randomize_plant=bool(randomize_plant),
        stiffness=None if stiffness is None else float(stiffness),
        agent_dt=float(agent_dt), episode_seconds=float(episode_seconds),
        obs_noise=float(obs_noise), disturbance=float(disturbance),
        settings=_as_pairs(settings), env_settings=list(env_settings),
        controller=str(controller),
    )


#: ``CableRobot-v1`` defaults (docstring of :class:`CableRobotEnvV1`).
V1_DEFAULTS: dict[str, Any] = dict(
    certified=True, stiffness_range=(1e3, 1e5), w_tension=1.0, w_overload=1.0, t_max=300.0,
    w_vibration=0.05, w_chatter=0.1, termination_penalty=200.0, reset_noise_scale=0.0,
    plant_ranges=None, reference_families=tuple(_core.REFERENCE_FAMILIES),
)
#: Default ``plant_ranges`` of a randomised plant: the paper's uncertainty
#: ranges around the nominal model (the certified set's plant box).
PLANT_RANGES: dict[str, tuple[float, float]] = dict(_core.PLANT_RANGES)
#: Core settings v1 changes: bounded adaptation, a floor that keeps law (9)
#: alive, and the internal-force floor at the initial pretension (20 N instead
#: of the paper's 5 N): with the anchors 10% off the model, a commanded 5 N
#: leaves real cables slack on slow moves towards the workspace's edge.
V1_SETTINGS: dict[str, Any] = {"ctrl.rho_max": 5.0, "ctrl.rho_min": 1e-3, "ctrl.t_min": 20.0}


#: ``release_limit`` values: off (v1), v2's (and v3's) energy bound, the exact peak bound.
RELEASE_LIMITS = ("off", "energy", "peak")


def release_rule(release_limit) -> int:
    """``release_limit`` (``False``/``"off"``, ``True``/``"energy"``,
    ``"peak"``) as the core's ``env.release_limit`` code 0, 1, 2."""
    if isinstance(release_limit, (bool, np.bool_)):
        return int(bool(release_limit))
    if isinstance(release_limit, str) and release_limit in RELEASE_LIMITS:
        return RELEASE_LIMITS.index(release_limit)
    raise InvalidParameterError(
        f"invalid value for parameter 'release_limit': expected False, True or one of "
        f"{', '.join(map(repr, RELEASE_LIMITS))}, got {release_limit!r}")


def v1_env_settings(certified, stiffness_range, w_tension, w_overload, t_max, w_vibration,
                    w_chatter, termination_penalty, reset_noise_scale=0.0, plant_ranges=None,
                    reference_families=V1_DEFAULTS["reference_families"], fast_term_floor=False,
                    release_limit=False, symlog_obs=False,
                    widen_layer=False) -> list[tuple[str, list[float]]]:
    """The v1 arguments as the core's ``env.*`` settings."""
    def num(name, v):
        try:
            return float(v)
        except (TypeError, ValueError):
            raise InvalidParameterError(
                f"invalid value for parameter '{name}': expected a number, got {v!r}") from None

    switches = {"certified": certified, "fast_term_floor": fast_term_floor,
                "symlog_obs": symlog_obs, "widen_layer": widen_layer}
    for name, v in switches.items():
        if not isinstance(v, (bool, np.bool_)):
            raise InvalidParameterError(
                f"invalid value for parameter '{name}': expected True or False, got {v!r}")
    rule = release_rule(release_limit)
    out = [("env.certified", [float(certified)]), ("env.obs_version", [2.0 if symlog_obs else 1.0]),
           ("env.penalty_per_step_left", [0.0]), ("env.fast_term_floor", [float(fast_term_floor)])]
    # Off is the core's default for these two; spatial cores have neither.
    if rule:
        out.append(("env.release_limit", [float(rule)]))
    if widen_layer:
        out.append(("env.widen_layer", [1.0]))
    if stiffness_range is not None:
        rng = list(stiffness_range)
        if len(rng) != 2:
            raise InvalidParameterError(
                f"invalid value for parameter 'stiffness_range': expected (low, high), got {stiffness_range!r}")
        out.append(("env.stiffness_range", [num("stiffness_range", x) for x in rng]))
    for name, v in [("w_tension", w_tension), ("w_overload", w_overload), ("t_max", t_max),
                    ("w_vibration", w_vibration), ("w_chatter", w_chatter),
                    ("termination_penalty", termination_penalty),
                    ("reset_noise_scale", reset_noise_scale)]:
        if v is None and name == "t_max":
            continue  # the core's default (a spatial robot file's t_max)
        out.append((f"env.{name}", [num(name, v)]))
    if plant_ranges is not None:
        if not isinstance(plant_ranges, dict):
            raise InvalidParameterError(
                "invalid value for parameter 'plant_ranges': expected {setting: (low, high)}, "
                f"got {plant_ranges!r}")
        ranges = dict(PLANT_RANGES)
        for key, pair in plant_ranges.items():
            if key not in ranges:
                raise InvalidParameterError(
                    f"invalid value for parameter 'plant_ranges': unknown setting {key!r} "
                    f"(expected some of {list(ranges)})")
            vals = list(pair) if isinstance(pair, (list, tuple, np.ndarray)) else [pair]
            if len(vals) != 2:
                raise InvalidParameterError(
                    f"invalid value for parameter 'plant_ranges[{key!r}]': expected (low, high), got {pair!r}")
            ranges[key] = (num(f"plant_ranges[{key!r}]", vals[0]), num(f"plant_ranges[{key!r}]", vals[1]))
        out.append(("env.plant_ranges", [x for pair in ranges.values() for x in pair]))
    fams = [reference_families] if isinstance(reference_families, str) else reference_families
    try:
        fams = list(fams)
    except TypeError:
        fams = [fams]
    unknown = [f for f in fams if f not in _core.REFERENCE_FAMILIES]
    if unknown:
        raise InvalidParameterError(
            f"invalid value for parameter 'reference_families': {unknown[0]!r} "
            f"(expected some of {_core.REFERENCE_FAMILIES})")
    out.append(("env.reference_families", [float(f in fams) for f in _core.REFERENCE_FAMILIES]))
    return out


def parse_reset_options(options: dict[str, Any] | None) -> _core.ResetOptions:
    """``reset(options=...)`` keys: ``task`` (str), ``trajectory`` (a name, or a
    dict with ``name`` and its parameters), ``stiffness`` (N/m) and ``plant``
    (``{setting name: value}``, e.g. a held-out true plant ``{"plant.m": 2.2}``),
    as the one object every core's ``reset`` takes."""
    if not options:
        return _core.ResetOptions()
    allowed = {"task", "trajectory", "stiffness", "plant"}
    unknown = set(options) - allowed
    if unknown:
        raise UnknownParameterError(
            f"unknown parameter 'options': keys {sorted(unknown)} (expected some of {sorted(allowed)})"
        )
    out: dict[str, Any] = {}
    if "task" in options:
        out["task"] = str(options["task"])
    traj = options.get("trajectory")
    if traj is not None:
        if isinstance(traj, str):
            out["trajectory"] = traj
        else:
            traj = dict(traj)
            if "name" not in traj:
                raise InvalidParameterError(
                    "invalid value for parameter 'options.trajectory': a dict needs a 'name'"
                )
            out["trajectory"] = str(traj.pop("name"))
            out["trajectory_params"] = {
                k: np.atleast_1d(np.asarray(v, dtype=np.float64)).tolist() for k, v in traj.items()
            }
    if options.get("stiffness") is not None:
        out["stiffness"] = float(options["stiffness"])
    if options.get("plant"):
        out["settings"] = _as_pairs(options["plant"])
    return _core.ResetOptions(**out)


class CableRobotEnv(gym.Env):
    """
    ## Description

    A planar cable-driven parallel robot (3 DOF, 4 elastic cables wound on motor
    drums) tracks a reference under the composite controller of Babaghasabha,
    Khosravi and Taghirad (Nonlinear Dynamics 2016): an adaptive robust
    sliding-mode law, an internal-force step that keeps every commanded tension
    at or above ``t_min``, and the fast term ``Kv (L1dot - L2dot)`` that damps
    the cable vibration. The controller runs at 1 kHz inside the env; one env
    step is ``agent_dt`` (default 20 ms = 20 control periods). The agent either
    schedules the controller's gains or adds a bounded Cartesian residual; no
    action can remove the fast term or the internal force.

    The true plant differs from the controller's nominal model (the paper's
    uncertainty): by default the paper-mode plant (docs/paper_mode.md), or one drawn per
    episode with ``randomize_plant=True``.

    ## Action Space

    ``action_mode="gains"``: ``Box(-1, 1, (5,), float32)``. Entry ``j`` scales
    one gain group on a log scale around the paper's Table 1 value,
    ``gain = nominal * range_j ** a_j`` (0 is the paper's gains exactly):

    | Num | Gain | Table 1 value | range_j (x or /) |
    |-----|------|---------------|------------------|
    | 0 | Lambda (sliding surface) | 10 I3 | 3 |
    | 1 | k (fixed part of K_D) | (2, 2, 1) | 4 |
    | 2 | eps (boundary layer) | (5, 5, 10) 1e-2 | 4 |
    | 3 | Gamma (adaptation) | (25, 25, 5) 1e-2 | 10 |
    | 4 | Kv (fast term) | 600 I4 | 3 |

    Each entry moves at most 0.2 per step towards the action (rate limit), and
    the gains are projected onto the paper's stability conditions (Lambda, k,
    eps, Gamma positive; ``Kv >= 1.05 Im`` so that W of eq. 33 is positive
    definite). ``info["gains"]`` reports what was applied.

    ``action_mode="residual"``: ``Box(-1, 1, (3,), float32)``, a correction
    ``a * (1, 1, 0.1)`` (drum-side units of ``F``, N m) added to ``F`` before the
    internal-force step, so commanded tensions stay at or above ``t_min``.

    An action outside the space, or NaN/inf, raises ``InvalidParameterError``
    (a ``ValueError``); nothing is clipped silently and the env stays usable.

    ## Observation Space

    ``Box(-10, 10, (26,), float32)`` (31 in gains mode), scaled to order one and
    clipped to +-10:

    | Num | Observation | Scale |
    |-----|-------------|-------|
    | 0-2 | pose error ``x - x_d`` (x, y, phi) | 1 cm, 1 cm, 0.01 rad |
    | 3-5 | its rate | 0.1 m/s, 0.1 m/s, 0.1 rad/s |
    | 6-8 | sliding surface ``S = xtdot + Lambda xt`` | 0.1 |
    | 9-11 | ``ln(rho)`` | 5 |
    | 12-15 | cable tensions | 100 N |
    | 16-19 | cable stretch rates ``L1dot - L2dot`` (as the controller estimates them) | 1 cm/s |
    | 20-22 | reference pose at the next step | 1 m, 1 m, 1 rad |
    | 23-25 | reference rate at the next step | 1 m/s, 1 m/s, 1 rad/s |
    | 26-30 | gains mode only: gain actions in force (after rate limiting) | 1 |

    ``obs_noise`` adds Gaussian noise of that std (m, rad) to the observed pose
    error, 10 times that to its rate; the controller itself measures exactly.

    ## Rewards

    ``reward = reward_tracking + reward_tension + reward_chatter + reward_termination``,
    each term in ``info``:

    - ``reward_tracking = -mean(|e_xy| / 1 cm + |e_phi| / 0.1 rad)`` over the step's
      control periods;
    - ``reward_tension = -mean(sum_i max(0, t_min - t_i) / t_min)`` (margin violation
      below ``t_min = 5 N``);
    - ``reward_chatter = -0.1 mean((a - a_prev)^2)``;
    - ``reward_termination = -2 (steps left + 1)`` on termination, so that ending an
      episode early never pays.

    ## Starting State

    At rest at the origin, pretensioned so the smallest tension is 20 N, the
    adaptive gains at ``rho(0) = (0.1, 0.1, 0.01)``. References start at the origin.

    ## Episode End

    Terminated when the simulation diverges (non-finite state, platform outside
    the anchors, ``|phi| > pi/2``), when a cable is slack for more than 50 ms,
    or when the platform comes within 0.15 m of the anchors' box
    (``info["termination_reason"]``). Truncated after ``episode_seconds``
    (``max_episode_steps = episode_seconds / agent_dt``, 500 by default).

    ## Arguments

    | Argument | Default | Meaning |
    |----------|---------|---------|
    | ``action_mode`` | ``"gains"`` | ``"gains"`` or ``"residual"`` |
    | ``task`` | ``"case_a"`` | ``"case_a"``, ``"case_b"`` (the paper's) or ``"random"`` (circles, Lissajous, minimum-jerk moves inside the wrench-closure workspace) |
    | ``randomize_plant`` | ``False`` | draw m, Iz, Im, xA, yA from the paper's ranges and scale K by a log-uniform factor in [0.5, 2] each episode |
    | ``stiffness`` | task's | cable stiffness (N/m): 1e3 for case_a, 1e4 otherwise |
    | ``agent_dt`` | 0.02 | seconds per env step, a whole number of 1 ms control periods |
    | ``episode_seconds`` | 10.0 | episode length (s) |
    | ``obs_noise`` | 0.0 | observation noise std (m, rad) |
    | ``disturbance`` | 0.0 | magnitude (N) of a constant external force of random direction per episode (moment up to 0.05 m times it) |
    | ``render_mode`` | ``None`` | ``"rgb_array"``: the frame, cables coloured by tension, platform, reference path |
    | ``settings`` | ``None`` | ``{name: value}`` core parameters (``cdpr_env.parameter_names()``) |
    | ``controller`` | ``"composite"`` | controller in the loop; the paper's baselines ``composite_pid``, ``composite_ctc`` and ``adaptive_robust`` need ``action_mode="residual"`` (gain actions scale the composite law) |

    ``reset(options=...)`` fixes an episode for held-out evaluation: ``task``,
    ``trajectory`` (a name or ``{"name": ..., params}``), ``stiffness``, and
    ``plant`` (``{setting: value}``, applied after randomisation).

    Randomness: ``reset(seed=s)`` seeds ``self.np_random``; its first draw seeds
    the core's own stream, which every later reset and the observation noise use.

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        action_mode: str = "gains",
        task: str = "case_a",
        randomize_plant: bool = False,
        stiffness: float | None = None,
        agent_dt: float = 0.02,
        episode_seconds: float = 10.0,
        obs_noise: float = 0.0,
        disturbance: float = 0.0,
        render_mode: str | None = None,
        settings: dict[str, Any] | None = None,
        _env_settings: list | tuple = (),
        controller: str = "composite",
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidParameterError(
                f"invalid value for parameter 'render_mode': {render_mode!r} "
                f"(expected None or one of {self.metadata['render_modes']})"
            )
        self.render_mode = render_mode
        self._core = _core.CoreEnv(_core.EnvConfig(**core_kwargs(
            action_mode, task, randomize_plant, stiffness, agent_dt, episode_seconds,
            obs_noise, disturbance, settings, _env_settings, controller)))
        self.controller = controller
        self.action_mode, self.task, self.agent_dt = action_mode, task, float(agent_dt)
        self.dt = self.agent_dt
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.agent_dt))}
        self.max_episode_steps = self._core.max_steps
        self.action_space = spaces.Box(-1.0, 1.0, (self._core.act_dim,), np.float32)
        self._act_shape = self.action_space.shape
        self.observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (self._core.obs_dim,), np.float32)
        self._seeded = False
        self._figure = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=check_seed(seed))
        opts = parse_reset_options(options)
        if seed is not None or not self._seeded:
            # The first draw of a freshly seeded np_random: see derive_core_seed.
            self._core.seed(int(self.np_random.integers(0, 2**63)))
            self._seeded = True
        obs = guard_concurrent(self._core.reset, opts)
        plant = dict(self._core.episode_plant())
        return obs, {"time": 0.0, "gains": self.gains(), "plant": plant,
                     "stiffness": plant["plant.K"]}

    def step(self, action):
        if np.iscomplexobj(action):
            raise InvalidParameterError(
                "invalid value for parameter 'action': complex values (expected real numbers)")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self._act_shape:
            raise InvalidParameterError(
                f"invalid value for parameter 'action': shape {a.shape}, expected {self._act_shape}"
            )
        # The core checks the range, builds the info dict and releases nothing.
        return guard_concurrent(self._core.step,
                                a if a.flags.c_contiguous else np.ascontiguousarray(a))

    def gains(self) -> dict[str, float]:
        """Gains in force now (axis/cable 1; all axes/cables are scaled alike)."""
        return dict(zip(_core.GAIN_NAMES, self._core.current_gains()))

    def state(self) -> np.ndarray:
        """Plant state ``[x, y, phi, xd, yd, phid, q1..q4, qd1..qd4]``."""
        return self._core.state()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from cdpr_env import render

        if self._figure is None:
            self._figure = render.new_figure()
        horizon = np.linspace(0.0, self.max_episode_steps * self.agent_dt, 400)
        return render.draw(self._figure, self._core, horizon)

    def close(self):
        self._figure = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_figure"] = None
        return state


class CableRobotEnvV1(CableRobotEnv):
    """
    ## Description

    ``CableRobot-v1``: the v0 task (see :class:`CableRobotEnv`) made safe to
    explore and set up for learning. What changed, and why, is in the version
    history below; the derivation of the certified set is in
    ``docs/certified_gains.md``.

    ## Action Space

    As v0 (``gains``: 5 log-scale multipliers of ``Lambda, k, eps, Gamma, Kv``
    at ``x/ 3, 4, 4, 10, 3``; ``residual``: 3 entries), but in ``gains`` mode
    the action is mapped onto the **certified gain set** (``certified=True``):

    1. ``(a_Lambda, a_Kv)`` is pulled along the segment towards ``(0, 0)`` until
       it lies in a cell of the certified table (some Lambda/Kv pairs have no
       stable boundary-layer gain at all, e.g. ``Lambda x3`` with ``Kv /3``);
    2. the boundary-layer gain ``(k + rho) / eps`` of each axis is kept in the
       certified range ``[lo, hi] x (k0 + rho0) / eps0`` of that cell: ``k`` is
       capped, and the adaptation law (9) is projected onto
       ``[max(rho_min, lo eps - k), min(rho_max, hi eps - k)]``;
    3. ``Kv >= 1.05 Im`` (the paper's condition for W of eq. 33) as in v0.

    The zero action gives Table 1's gains with the adaptation bounded to the
    certified range (``rho_x, rho_y <= 0.50``, ``rho_phi <= 0.20``): bit for bit
    the paper's composite run as long as ``rho`` stays inside those bounds.
    ``info["gains"]`` reports the applied gains; the observation's last five
    entries the applied (projected) gain action.

    ## Observation Space

    ``Box(-10, 10, (28,), float32)`` (33 in gains mode): v0's entries 0-25 with
    tensions scaled by 300 N and stretch rates by 10 cm/s, then
    ``log10(K / 1e4)`` of the episode's cable stiffness and the episode phase
    ``t / episode_seconds``, then (gains mode) the applied gain action. Every
    entry is squashed by ``10 tanh(x / 10)`` instead of being clipped, so no
    information is lost at the bound. With ``symlog_obs=True`` (v3) entries
    0-25 first go through ``symlog(x) = sign(x) ln(1 + |x|)``: about linear
    below one unit of the scale, logarithmic above, so the decimetre errors of a
    bad gain (up to 70 times the 1 cm scale in the falsification suite, where
    v1's squash flattens 8-10 % of a family's steps) stay resolved, far below
    the squash's knee.

    ## Rewards

    ``reward = reward_tracking + reward_tension + reward_chatter +
    reward_termination + reward_vibration`` (each in ``info``):

    - ``reward_tracking``: as v0, ``-mean(|e_xy| / 1 cm + |e_phi| / 0.1 rad)``;
    - ``reward_tension``: ``-w_tension mean(sum_i max(0, t_min - t_i) / t_min)
      - w_overload mean(sum_i max(0, t_i - t_max) / t_max)``;
    - ``reward_vibration``: ``-w_vibration mean(sum_i |L1dot_i - L2dot_i| / 1 cm/s)``,
      the cable stretch rates the fast term damps;
    - ``reward_chatter``: ``-w_chatter mean((a - a_prev)^2)``;
    - ``reward_termination``: ``-termination_penalty`` on termination (fixed,
      not scaled by the steps left).

    ## Starting State and Episode End

    As v0 (at rest at the origin), or with ``reset_noise_scale > 0`` at rest
    and balanced (smallest tension 20 N) at a pose drawn uniformly within that
    half-width of the origin, so that episodes start with an error to remove.
    Truncation comes from ``spec.max_episode_steps`` (``TimeLimit``) as well as
    from the env itself at ``episode_seconds``.

    ## Arguments

    v0's arguments with these defaults changed: ``task="random"``,
    ``randomize_plant=True``, ``episode_seconds=20.0``; ``settings`` defaults
    to ``{"ctrl.rho_max": 5.0, "ctrl.rho_min": 1e-3, "ctrl.t_min": 20.0}``
    (user settings are applied on top). New:

    | Argument | Default | Meaning |
    |----------|---------|---------|
    | ``certified`` | ``True`` | map gain actions onto the certified set |
    | ``stiffness_range`` | ``(1e3, 1e5)`` | with ``randomize_plant`` and no ``stiffness``, K drawn log-uniformly in it (N/m); must lie inside ``[1e3, 1e5]`` while ``certified`` (as must a ``stiffness`` given, which fixes K) |
    | ``w_tension`` | 1.0 | weight of the cost below ``t_min`` |
    | ``w_overload`` | 1.0 | weight of the cost above ``t_max`` |
    | ``t_max`` | 300.0 | tension (N) above which ``w_overload`` charges |
    | ``w_vibration`` | 0.05 | weight of the cable-vibration cost |
    | ``w_chatter`` | 0.1 | weight of the action-change cost |
    | ``termination_penalty`` | 200.0 | fixed penalty on termination |
    | ``controller`` | ``"composite"`` | as v0: a baseline controller in the loop (``residual`` mode), for comparisons on the same episodes |
    | ``reset_noise_scale`` | 0.0 | start at rest, balanced at a pose drawn uniformly within +- this of the origin (m, m, rad; at most 0.2) |
    | ``plant_ranges`` | ``None`` | with ``randomize_plant``, uniform ranges ``{setting: (low, high)}`` overriding some of ``PLANT_RANGES`` (``plant.m`` 2-3 kg, ``plant.Iz`` 0.02-0.04 kg m^2, ``plant.Im`` 0.5-0.7 kg m^2, anchor box ``plant.xA``, ``plant.yA`` 1.8-2.2 m); inside those while ``certified`` |
    | ``reference_families`` | all three | random-task references drawn (equally likely) from these of ``"circle"``, ``"lissajous"``, ``"minjerk"`` |
    | ``fast_term_floor`` | ``False`` | keyword only: raise the internal-force floor with the platform's speed, ``t_min + max(Kv) (c_v s(abs(v)) + c_w s(abs(phi_dot)))``, to cover the fast term's stretch-rate error under the plant box's anchor error (``floor_rate`` gives ``(c_v, c_w)``; docs/spatial_env.md). Off in v1 to keep its results: on, the falsification suite terminates 81 episodes instead of 199, with more observations beyond the knee (docs/usage.md). On by default on spatial robots |
    | ``release_limit`` | ``False`` (``True`` in v2 and v3) | keyword only: where the smallest ``Kv`` the agent can reach leaves the cables' common mode underdamped (``Kv < 2 sqrt(Im_max K)``), the internal force may fall at most at ``release_rate`` N/s instead of within one period (docs/certified_gains.md, "Releasing the internal force"). ``True`` or ``"energy"``: v2's rate ``t_min r sqrt(K / Im_min) / 4``; the falsification suite then terminates 4 episodes instead of 199, with the same held-out tracking. ``"peak"``: the exact peak bound ``(t_min / 2) w / f(zeta)``, 2.7 times faster at 1e5 N/m and more below; 15 terminations (docs/certified_gains.md) |
    | ``widen_layer`` | ``False`` (``True`` in v4) | keyword only: with ``certified``, keep each axis' boundary-layer gain ``(k + rho) / eps`` at most ``hi g0`` by widening the layer, ``eps = max(eps, (k + rho) / (hi g0))`` every control period, instead of capping ``k`` and ``rho`` (step 2 above); ``k`` and ``rho_max`` stay as asked. The certificate bounds only that gain; the cap left a small ``eps`` with a weak robust force that a held internal force on a mis-modelled plant could overcome (docs/certified_gains.md, "Widening the boundary layer") |
    | ``symlog_obs`` | ``False`` (``True`` in v3 and v4) | keyword only: entries 0-25 of the observation through ``symlog`` before the squash (above), so that no entry reaches the squash's knee under any family of the falsification suite |
    | ``robot`` | ``None`` | keyword only: a robot name or file. A spatial robot (``"ipanema2"``) gives :class:`cdpr_env.spatial_env.SpatialCableRobotEnvV1` (docs/spatial_env.md); a planar file that the planar core runs (4 cables, home at the origin, constant stiffness), this env with the file's settings under ``settings``; any other planar file, :class:`cdpr_env.spatial_env.PlanarFileCableRobotEnvV1` |
    | ``tension_method`` | ``None`` | keyword only: the internal-force step; this env's is the paper's, ``"null_shift"`` (``None`` or that; anything else is refused). The env on robot files (``robot=``) takes ``"min_norm"`` (its default), ``"closed_form"`` or ``"null_shift"`` (docs/robot_files.md) |

    ``reset()`` returns ``info["plant"]`` (the episode's simulated plant,
    ``{setting: value}``) and ``info["stiffness"]`` (N/m). ``step()``'s info
    has the reward terms, ``termination_reason``, ``min_tension`` and
    ``max_tension`` (N), ``mse_x``, ``mse_y``, ``mse_phi`` (the step's mean
    squared pose error over its control periods, m^2 and rad^2, so RMS errors
    over any window follow exactly) and ``gains``; the vector envs report the
    same keys as arrays (``gain_<name>`` for the gains).

    ## Version History

    * v4: v3 with ``widen_layer=True``: the certified mapping widens the
      boundary layer where v3 capped the robust term's gain and force.
      Observations, rewards and the certified ranges are v3's; the zero
      action is v3's run until ``rho`` reaches v3's bound.
      ``cdpr_env/CableRobotResidual-v4`` is registered for a uniform table
      and runs v3's residual dynamics (residual actions bypass the mapping).
    * v3: v2 with ``symlog_obs=True``: the physical observation entries
      compressed logarithmically beyond their scale instead of flattened by
      the squash (no step of the falsification suite has an entry beyond the
      knee; v2: up to 10.5 % of a family's). Dynamics, rewards and the
      certified set are v2's, bit for bit; ``cdpr_env/CableRobotResidual-v3``
      with residual actions.
    * v2: v1 with ``release_limit=True``: on episodes where an action could
      leave the cables' common mode underdamped (stiff cables, small
      ``Kv``), the internal force is released at most at ``release_rate``
      N/s, so that its fall no longer rings that mode into slack; ``cdpr_env/CableRobotResidual-v2`` with residual actions.
      Every other argument, the certified set and the zero action's gains
      are v1's.
    * v1: certified action set (with the kinematic-error scan), bounded
      adaptation, internal-force floor ``t_min = 20`` N (the paper's 5 N lets
      real cables go slack under the anchor error), vibration and overload
      costs, fixed termination penalty, stiffness range 1e3-1e5 in
      distribution, stiffness and phase in the observation, squashing instead
      of clipping, ``dt``/``render_fps`` from ``agent_dt``, plant in the reset
      info, optional reset noise, a baseline ``controller`` in the loop;
      ``cdpr_env/CableRobotResidual-v1`` registers the residual action mode;
      ``robot=`` (spatial robots and planar robot files; planar files beyond
      the planar core get the env on robot files, with no change to this one).
    * v0: initial version.
    """

    def __new__(cls, *args, robot=None, **kwargs):
        # A robot the planar core does not run gets the env on robot files
        # (same task, its own sizes).
        if cls is CableRobotEnvV1 and robot is not None:
            other = file_env_class(robot)
            if other is not None:
                return super().__new__(other)
        return super().__new__(cls)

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
        certified: bool = V1_DEFAULTS["certified"],
        stiffness_range: tuple[float, float] | None = V1_DEFAULTS["stiffness_range"],
        w_tension: float = V1_DEFAULTS["w_tension"],
        w_overload: float = V1_DEFAULTS["w_overload"],
        t_max: float = V1_DEFAULTS["t_max"],
        w_vibration: float = V1_DEFAULTS["w_vibration"],
        w_chatter: float = V1_DEFAULTS["w_chatter"],
        termination_penalty: float = V1_DEFAULTS["termination_penalty"],
        controller: str = "composite",
        reset_noise_scale: float = V1_DEFAULTS["reset_noise_scale"],
        plant_ranges: dict[str, tuple[float, float]] | None = V1_DEFAULTS["plant_ranges"],
        reference_families: Sequence[str] = V1_DEFAULTS["reference_families"],
        *,
        robot: str | None = None,
        fast_term_floor: bool = False,
        release_limit: bool | str = False,
        symlog_obs: bool = False,
        widen_layer: bool = False,
        tension_method: str | None = None,
    ):
        from cdpr_env.simulation import check_core_tension_method

        check_core_tension_method(tension_method)
        self.robot = robot
        super().__init__(
            action_mode, task, randomize_plant, stiffness, agent_dt, episode_seconds, obs_noise,
            disturbance, render_mode, v1_core_settings(settings, robot),
            v1_env_settings(certified, stiffness_range, w_tension, w_overload, t_max,
                            w_vibration, w_chatter, termination_penalty, reset_noise_scale,
                            plant_ranges, reference_families, fast_term_floor, release_limit,
                            symlog_obs, widen_layer),
            controller,
        )

    @property
    def release_rate(self) -> float:
        """Fastest fall (N/s) of the law's internal force in force since the
        last step: ``inf`` (the paper's instant release) unless
        ``release_limit=True`` on a stiff enough episode; the
        ``ctrl.release_rate`` setting of ``simulate`` runs the same law."""
        return float(self._core.release_rate)

    @property
    def floor_rate(self) -> tuple[float, float]:
        """``(c_v, c_w)`` of the law's speed-dependent internal-force floor
        (``(0, 0)`` unless ``fast_term_floor=True``); the ``ctrl.floor_rate``
        setting of ``simulate`` runs the same law."""
        return tuple(self._core.floor_rate)
