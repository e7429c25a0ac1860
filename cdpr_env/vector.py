"""Native batched vector env: one Python call steps all N envs in Rust (GIL
released, thread pool), writing into preallocated buffers."""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from cdpr_env import _core
from cdpr_env._core import InvalidParameterError
from cdpr_env.env import (
    OBS_CLIP, TERMINATION_REASONS, V1_DEFAULTS, check_seed, core_kwargs, derive_core_seed,
    guard_concurrent, parse_reset_options, file_env_class, v1_core_settings,
    v1_env_settings,
)


class _ClosedCore:
    """What a closed vector env steps: a clear error instead of an AttributeError."""

    def __getattr__(self, name):
        raise InvalidParameterError(
            "invalid value for parameter 'env': the vector env is closed (make a new one)")


def core_seeds(seed: int | Sequence[int] | None, n: int) -> np.ndarray:
    """Rust-stream seeds of sub-envs seeded like SyncVectorEnv: ``seed + i``."""
    if seed is None:
        base = [None] * n
    elif isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
        base = [check_seed(seed) + i for i in range(n)]
    elif isinstance(seed, (list, tuple, np.ndarray)):
        base = [check_seed(s) for s in seed]
        if len(base) != n:
            raise InvalidParameterError(
                f"invalid value for parameter 'seed': {len(base)} seeds for {n} envs"
            )
    else:
        check_seed(seed)  # raises: not an integer
    return np.array([derive_core_seed(s) for s in base], dtype=np.uint64)


class CableRobotVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`cdpr_env.env.CableRobotEnv` (same arguments,
    no rendering) stepped together in Rust.

    Gymnasium 1.x semantics: next-step autoreset (the step after an episode
    ends resets that sub-env, ignores its action, and returns reward 0); infos
    are dicts of arrays with ``_key`` masks, with the keys a
    ``SyncVectorEnv`` of single envs reports: every step-info column
    (``_core.INFO_COLUMNS``), ``termination_reason`` (strings) and ``gains``
    (a dict of arrays); ``reset`` gives ``time``, ``gains``, ``plant`` (a dict
    of arrays, one per setting) and ``stiffness``. On an autoreset step the
    new episode's plant is in :meth:`episode_plants`. Sub-env ``i`` reset with
    ``seed=s`` equals a single env reset with ``seed=s + i``, bit for bit,
    whatever ``num_threads`` (0 = all cores) or ``num_envs``.

    With ``copy=False`` the returned arrays are the env's own buffers, which the
    next ``step`` overwrites (no allocation per step).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        *,
        num_threads: int = 0,
        copy: bool = True,
        action_mode: str = "gains",
        task: str = "case_a",
        randomize_plant: bool = False,
        stiffness: float | None = None,
        agent_dt: float = 0.02,
        episode_seconds: float = 10.0,
        obs_noise: float = 0.0,
        disturbance: float = 0.0,
        settings: dict[str, Any] | None = None,
        render_mode: str | None = None,
        same_step: bool = False,
        _env_settings: list | tuple = (),
        controller: str = "composite",
    ):
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise InvalidParameterError(
                f"invalid value for parameter 'num_envs': must be a positive integer, got {num_envs!r}"
            )
        if render_mode is not None:
            raise InvalidParameterError(
                "invalid value for parameter 'render_mode': the native vector env does not render"
            )
        if not isinstance(num_threads, (int, np.integer)) or num_threads < 0:
            raise InvalidParameterError(
                f"invalid value for parameter 'num_threads': must be >= 0, got {num_threads!r}"
            )
        self.num_envs = int(num_envs)
        self.copy = copy
        self.render_mode = None
        self._core = self._make_core(
            num_threads=num_threads, same_step=same_step, action_mode=action_mode, task=task,
            randomize_plant=randomize_plant, stiffness=stiffness, agent_dt=agent_dt,
            episode_seconds=episode_seconds, obs_noise=obs_noise, disturbance=disturbance,
            settings=settings, env_settings=_env_settings, controller=controller)
        n, d, a = self.num_envs, self._core.obs_dim, self._core.act_dim
        self.single_observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (d,), np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (a,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self.action_mode, self.task = action_mode, task
        self._obs = np.zeros((n, d), np.float32)
        self._final = np.zeros((n, d), np.float32)
        self._reward = np.zeros(n, np.float64)
        self._term = np.zeros(n, bool)
        self._trunc = np.zeros(n, bool)
        self._has_final = np.zeros(n, bool)
        self._info = np.zeros((n, len(self.info_columns)), np.float64)
        self._mask = np.ones(n, bool)
        self._reasons = np.array(TERMINATION_REASONS, dtype=object)
        self._termination_col = self.info_columns.index("termination")
        self._seeded = False

    #: Names of the step-info columns and of the episode plant's entries.
    info_columns = tuple(_core.INFO_COLUMNS)
    plant_names = tuple(_core.PLANT_NAMES)

    def _make_core(self, *, num_threads, same_step, action_mode, task, randomize_plant,
                   stiffness, agent_dt, episode_seconds, obs_noise, disturbance, settings,
                   env_settings, controller):
        return _core.CoreBatch(
            [0] * self.num_envs, _core.EnvConfig(**core_kwargs(
                action_mode, task, randomize_plant, stiffness, agent_dt, episode_seconds,
                obs_noise, disturbance, settings, env_settings, controller)),
            same_step=same_step, num_threads=int(num_threads))

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None):
        # Checked before anything moves: seeds, then options.
        seeds = core_seeds(seed, self.num_envs) if seed is not None or not self._seeded else None
        opts = parse_reset_options(options)
        super().reset(seed=int(seed) if isinstance(seed, (int, np.integer)) else None)
        if seeds is not None:
            self._core.seed(seeds)
            self._seeded = True
        guard_concurrent(self._core.reset, self._obs, opts)
        plants = self.episode_plants()
        info = {"time": np.zeros(self.num_envs), "gains": self._dict_of_columns(
                    _core.GAIN_NAMES, self.current_gains()),
                "plant": self._dict_of_columns(self.plant_names, plants),
                "stiffness": plants[:, self.plant_names.index("plant.K")].copy()}
        return self._out(self._obs), self._masked(info)

    def _dict_of_columns(self, names, mat: np.ndarray) -> dict[str, Any]:
        return self._masked({name: mat[:, j] for j, name in enumerate(names)})

    def _masked(self, info: dict[str, Any]) -> dict[str, Any]:
        info.update({"_" + k: self._mask for k in list(info)})
        return info

    def episode_plants(self) -> np.ndarray:
        """``(num_envs, k)``: each sub-env's simulated plant this episode, in
        the order of ``plant_names`` (the planar core: ``_core.PLANT_NAMES``, kg,
        kg m^2, kg m^2, m, m, N/m; spatial robots: ``_core.SPATIAL_PLANT_NAMES``;
        other planar files: ``_core.PLANAR_PLANT_NAMES``)."""
        out = np.zeros((self.num_envs, len(self.plant_names)))
        self._core.episode_plants(out)
        return out

    def current_gains(self) -> np.ndarray:
        """``(num_envs, 5)``: each sub-env's gains in force (``_core.GAIN_NAMES``)."""
        out = np.zeros((self.num_envs, len(_core.GAIN_NAMES)))
        self._core.current_gains(out)
        return out

    def _out(self, a: np.ndarray) -> np.ndarray:
        return a.copy() if self.copy else a

    def step(self, actions):
        if np.iscomplexobj(actions):
            raise InvalidParameterError(
                "invalid value for parameter 'actions': complex values (expected real numbers)")
        a = np.ascontiguousarray(actions, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise InvalidParameterError(
                f"invalid value for parameter 'actions': shape {a.shape}, expected {self.action_space.shape}"
            )
        guard_concurrent(self._core.step, a, self._obs, self._reward, self._term, self._trunc,
                         self._info, self._final, self._has_final)
        infos: dict[str, Any] = {}
        gains: dict[str, Any] = {}
        for j, name in enumerate(self.info_columns):
            infos[name] = self._info[:, j].copy() if self.copy else self._info[:, j]
            if name.startswith("gain_"):
                gains[name[5:]] = infos[name]
        infos["termination_reason"] = self._reasons[self._info[:, self._termination_col].astype(np.intp)]
        infos["gains"] = self._masked(gains)
        self._masked(infos)
        return (self._out(self._obs), self._out(self._reward), self._out(self._term),
                self._out(self._trunc), infos)

    def state(self, index: int) -> np.ndarray:
        """Plant state of sub-env ``index``."""
        return self._core.state(int(index))

    def close_extras(self, **kwargs):
        # Drop the core now: its worker threads end here, not at garbage collection.
        self._core = _ClosedCore()


class CableRobotVectorEnvV1(CableRobotVectorEnv):
    """``num_envs`` copies of :class:`cdpr_env.env.CableRobotEnvV1` stepped
    together in Rust (same arguments and defaults; see that docstring). With a
    spatial ``robot`` this is a :class:`SpatialCableRobotVectorEnvV1`; with a
    planar robot file that the planar core does not run, a
    :class:`PlanarFileCableRobotVectorEnvV1`."""

    def __new__(cls, *args, robot=None, **kwargs):
        if cls is CableRobotVectorEnvV1 and robot is not None:
            from cdpr_env.spatial_env import SpatialCableRobotEnvV1

            single = file_env_class(robot)
            if single is not None:
                return super().__new__(SpatialCableRobotVectorEnvV1
                                       if single is SpatialCableRobotEnvV1
                                       else PlanarFileCableRobotVectorEnvV1)
        return super().__new__(cls)

    def __init__(
        self,
        num_envs: int = 1,
        *,
        num_threads: int = 0,
        copy: bool = True,
        action_mode: str = "gains",
        task: str = "random",
        randomize_plant: bool = True,
        stiffness: float | None = None,
        agent_dt: float = 0.02,
        episode_seconds: float = 20.0,
        obs_noise: float = 0.0,
        disturbance: float = 0.0,
        settings: dict[str, Any] | None = None,
        render_mode: str | None = None,
        same_step: bool = False,
        certified: bool = V1_DEFAULTS["certified"],
        stiffness_range: tuple[float, float] | None = V1_DEFAULTS["stiffness_range"],
        w_tension: float = V1_DEFAULTS["w_tension"],
        w_overload: float = V1_DEFAULTS["w_overload"],
        t_max: float = V1_DEFAULTS["t_max"],
        w_vibration: float = V1_DEFAULTS["w_vibration"],
        w_chatter: float = V1_DEFAULTS["w_chatter"],
        termination_penalty: float = V1_DEFAULTS["termination_penalty"],
        max_episode_steps: int | None = None,
        controller: str = "composite",
        reset_noise_scale: float = V1_DEFAULTS["reset_noise_scale"],
        plant_ranges: dict[str, tuple[float, float]] | None = V1_DEFAULTS["plant_ranges"],
        reference_families: Sequence[str] = V1_DEFAULTS["reference_families"],
        robot: str | None = None,
        fast_term_floor: bool = False,
        release_limit: bool | str = False,
        symlog_obs: bool = False,
        widen_layer: bool = False,
        tension_method: str | None = None,
    ):
        from cdpr_env.simulation import check_core_tension_method

        check_core_tension_method(tension_method)
        # max_episode_steps: passed by gymnasium.make_vec from the spec; the
        # core truncates at episode_seconds, which the spec is derived from.
        self.robot = robot
        settings = v1_core_settings(settings, robot)
        super().__init__(
            num_envs, num_threads=num_threads, copy=copy, action_mode=action_mode, task=task,
            randomize_plant=randomize_plant, stiffness=stiffness, agent_dt=agent_dt,
            episode_seconds=episode_seconds, obs_noise=obs_noise, disturbance=disturbance,
            settings=settings, render_mode=render_mode,
            same_step=same_step,
            _env_settings=v1_env_settings(certified, stiffness_range, w_tension, w_overload,
                                          t_max, w_vibration, w_chatter, termination_penalty,
                                          reset_noise_scale, plant_ranges, reference_families,
                                          fast_term_floor, release_limit, symlog_obs,
                                          widen_layer),
            controller=controller,
        )


class RobotFileCableRobotVectorEnvV1(CableRobotVectorEnvV1):
    """``num_envs`` copies of :class:`cdpr_env.spatial_env.RobotFileCableRobotEnvV1`
    (``CableRobot-v1`` on a robot file that the planar core does not run;
    same arguments and defaults) stepped together in Rust: the
    implementation of :class:`SpatialCableRobotVectorEnvV1` and
    :class:`PlanarFileCableRobotVectorEnvV1`. Infos as the planar vector
    env's, with the columns of ``_core.SPATIAL_INFO_COLUMNS``."""

    info_columns = tuple(_core.SPATIAL_INFO_COLUMNS)
    plant_names = tuple(_core.SPATIAL_PLANT_NAMES)
    _kind, _default_robot = None, "ipanema2"

    def __init__(
        self,
        num_envs: int = 1,
        *,
        num_threads: int = 0,
        copy: bool = True,
        action_mode: str = "gains",
        task: str = "random",
        randomize_plant: bool = True,
        stiffness: float | None = None,
        agent_dt: float = 0.02,
        episode_seconds: float = 20.0,
        obs_noise: float = 0.0,
        disturbance: float = 0.0,
        settings: dict[str, Any] | None = None,
        render_mode: str | None = None,
        same_step: bool = False,
        certified: bool | None = None,
        stiffness_range: tuple[float, float] | None = None,
        w_tension: float = V1_DEFAULTS["w_tension"],
        w_overload: float = V1_DEFAULTS["w_overload"],
        t_max: float | None = None,
        w_vibration: float = V1_DEFAULTS["w_vibration"],
        w_chatter: float = V1_DEFAULTS["w_chatter"],
        termination_penalty: float = V1_DEFAULTS["termination_penalty"],
        max_episode_steps: int | None = None,
        controller: str = "composite",
        reset_noise_scale: float = V1_DEFAULTS["reset_noise_scale"],
        plant_ranges: dict[str, tuple[float, float]] | None = None,
        reference_families: Sequence[str] = V1_DEFAULTS["reference_families"],
        robot: str | None = None,
        tension_method: str = "min_norm",
        fast_term_floor: bool = True,
        release_limit: bool | str = False,
        symlog_obs: bool = False,
        widen_layer: bool = False,
    ):
        from cdpr_env.robot import _spec, robot_description
        from cdpr_env.spatial_env import check_robot_kind, spatial_env_settings

        robot = check_robot_kind(self._default_robot if robot is None else robot, self._kind)
        self.robot, self._tension_method = _spec(robot), tension_method
        if certified is None:  # certified wherever the robot file has a table
            certified = bool(robot_description(self.robot)["certified"])
        CableRobotVectorEnv.__init__(
            self, num_envs, num_threads=num_threads, copy=copy, action_mode=action_mode,
            task=task, randomize_plant=randomize_plant, stiffness=stiffness, agent_dt=agent_dt,
            episode_seconds=episode_seconds, obs_noise=obs_noise, disturbance=disturbance,
            settings=settings, render_mode=render_mode, same_step=same_step,
            _env_settings=spatial_env_settings(
                certified, stiffness_range, w_tension, w_overload, t_max, w_vibration,
                w_chatter, termination_penalty, reset_noise_scale, plant_ranges,
                reference_families, fast_term_floor, release_limit, symlog_obs, widen_layer),
            controller=controller,
        )
        self.plant_names = tuple(self._core.plant_names)

    def _make_core(self, *, num_threads, same_step, action_mode, task, randomize_plant,
                   stiffness, agent_dt, episode_seconds, obs_noise, disturbance, settings,
                   env_settings, controller):
        from cdpr_env.spatial_env import spatial_vector_core

        return spatial_vector_core(self.num_envs, num_threads, same_step, self.robot,
                                   action_mode, task, randomize_plant, stiffness, agent_dt,
                                   episode_seconds, obs_noise, disturbance, settings,
                                   env_settings, controller, self._tension_method)


class SpatialCableRobotVectorEnvV1(RobotFileCableRobotVectorEnvV1):
    """``num_envs`` copies of :class:`cdpr_env.spatial_env.SpatialCableRobotEnvV1`
    (``CableRobot-v1`` on a spatial robot; same arguments and defaults)
    stepped together in Rust. Infos as the planar vector env's, with the
    columns of ``_core.SPATIAL_INFO_COLUMNS`` and the plant entries of
    ``_core.SPATIAL_PLANT_NAMES``."""

    plant_names = tuple(_core.SPATIAL_PLANT_NAMES)
    _kind, _default_robot = "spatial", "ipanema2"


class PlanarFileCableRobotVectorEnvV1(RobotFileCableRobotVectorEnvV1):
    """``num_envs`` copies of :class:`cdpr_env.spatial_env.PlanarFileCableRobotEnvV1`
    (``CableRobot-v1`` on a planar robot file that the planar core does not
    run; same arguments and defaults) stepped together in Rust. Infos as the
    spatial vector env's (``mse_z`` is 0), with the plant entries of
    ``_core.PLANAR_PLANT_NAMES``."""

    plant_names = tuple(_core.PLANAR_PLANT_NAMES)
    _kind, _default_robot = "planar", None
