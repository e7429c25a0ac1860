"""Type stubs of the Rust extension (kept by hand)."""
from typing import Any, Callable

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
Settings = list[tuple[str, list[float]]]

class CdprError(ValueError): ...
class InvalidParameterError(CdprError): ...
class UnknownParameterError(CdprError): ...
class SingularGeometryError(CdprError): ...

__version__: str
INFO_COLUMNS: list[str]
GAIN_NAMES: list[str]
PLANT_NAMES: list[str]
PLANT_RANGES: list[tuple[str, tuple[float, float]]]
REFERENCE_FAMILIES: list[str]
TERMINATION_REASONS: list[str]
CERTIFIED_LO: list[list[float]]
CERTIFIED_HI: list[list[float]]
SPATIAL_INFO_COLUMNS: list[str]
SPATIAL_PLANT_NAMES: list[str]
PLANAR_PLANT_NAMES: list[str]
RANDOMIZE_NAMES: list[str]

def simulate(
    controller: str,
    trajectory: str,
    duration: float,
    stiffness: float,
    settings: Settings = ...,
    trajectory_params: dict[str, list[float]] = ...,
    progress: Callable[[float], object] | None = None,
) -> dict[str, Any]:
    """Keys: t (n,), state (n, 14), x_ref (n, 3), tension (n, 4), rho (n, 3),
    u (n, 4), diverged (bool), reason (str | None), t_end (float),
    substeps (int), core_s (float, wall time of the Rust run)."""

def initial_condition(stiffness: float, settings: Settings = ...) -> tuple[F64, F64]: ...
def parameter_names() -> list[str]: ...
def env_size_bytes() -> int: ...
def hold_spectral_radius(
    stiffness: float, settings: Settings = ..., lambda_mult: float = ..., kv_mult: float = ...,
    gain_mult: float = ...,
) -> float: ...
def gain_bounds(
    configs: list[tuple[float, Settings]], pairs: list[tuple[float, float]],
    gain_grid: tuple[float, float, float], radius_max: float,
) -> list[tuple[float, float]]: ...
def _env_from_bytes(data: bytes) -> CoreEnv: ...

class EnvConfig:
    """A planar env's configuration, checked when made (``CoreEnv``, ``CoreBatch``)."""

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
        settings: Settings = ...,
        env_settings: Settings = ...,
        controller: str = "composite",
    ) -> None: ...

class ResetOptions:
    """``reset()``'s options, for every core's ``reset`` and ``reset_one``."""

    def __init__(
        self,
        task: str | None = None,
        trajectory: str | None = None,
        trajectory_params: dict[str, list[float]] = ...,
        stiffness: float | None = None,
        settings: Settings = ...,
    ) -> None: ...

class SpatialEnvConfig:
    """The configuration of an env on a robot file (spatial, or planar beyond
    the planar core), checked when made (``CoreSpatialEnv``,
    ``CoreSpatialBatch``)."""

    def __init__(
        self,
        robot: str,
        action_mode: str = "gains",
        task: str = "random",
        randomize_plant: bool = True,
        stiffness: float | None = None,
        agent_dt: float = 0.02,
        episode_seconds: float = 20.0,
        obs_noise: float = 0.0,
        disturbance: float = 0.0,
        settings: Settings = ...,
        env_settings: Settings = ...,
        controller: str = "composite",
        tension_method: str = "min_norm",
    ) -> None: ...

class CoreEnv:
    obs_dim: int
    act_dim: int
    max_steps: int
    steps: int
    floor_rate: list[float]
    release_rate: float
    def __init__(self, config: EnvConfig, seed: int = 0) -> None: ...
    def seed(self, seed: int) -> None: ...
    def reset(
        self,
        options: ResetOptions | None = None,
    ) -> F32: ...
    def step(self, action: F64) -> tuple[F32, float, bool, bool, dict[str, Any]]: ...
    def state(self) -> F64: ...
    def time(self) -> float: ...
    def current_gains(self) -> list[float]: ...
    def episode_plant(self) -> list[tuple[str, float]]: ...
    def frame(self) -> tuple[F64, F64, F64]: ...
    def reference(self, times: F64) -> F64: ...
    def _bench_steps(self, n: int, action: list[float]) -> float: ...
    def __copy__(self) -> CoreEnv: ...
    def __deepcopy__(self, memo: Any) -> CoreEnv: ...

class CoreBatch:
    num_envs: int
    obs_dim: int
    act_dim: int
    def __init__(
        self, seeds: list[int], config: EnvConfig, same_step: bool = False,
        num_threads: int = 0,
    ) -> None: ...
    def seed(self, seeds: npt.NDArray[np.uint64]) -> None: ...
    def reset(
        self,
        obs: F32,
        options: ResetOptions | None = None,
    ) -> None: ...
    def reset_one(
        self,
        index: int,
        obs: F32,
        options: ResetOptions | None = None,
    ) -> None: ...
    def step(
        self,
        actions: F64,
        obs: F32,
        reward: F64,
        terminated: npt.NDArray[np.bool_],
        truncated: npt.NDArray[np.bool_],
        info: F64,
        final_obs: F32,
        has_final: npt.NDArray[np.bool_],
    ) -> None: ...
    def _bench(self, steps: int) -> float: ...
    def episode_plants(self, out: F64) -> None: ...
    def current_gains(self, out: F64) -> None: ...
    def state(self, index: int) -> F64: ...
    def env(self, index: int) -> CoreEnv: ...

class CoreSpatialEnv:
    """One RL env on a robot file, spatial or planar (``cdpr_env.spatial_env``)."""

    obs_dim: int
    act_dim: int
    max_steps: int
    steps: int
    cables: int
    floor_rate: list[float]
    plant_names: list[str]
    axes: list[str]
    planar: bool
    def __init__(self, config: SpatialEnvConfig, seed: int = 0) -> None: ...
    def seed(self, seed: int) -> None: ...
    def reset(
        self,
        options: ResetOptions | None = None,
    ) -> F32: ...
    def step(self, action: F64) -> tuple[F32, float, bool, bool, dict[str, Any]]: ...
    def state(self) -> F64: ...
    def time(self) -> float: ...
    def current_gains(self) -> list[float]: ...
    def episode_plant(self) -> list[tuple[str, float]]: ...
    def frame(self) -> tuple[F64, F64, F64]: ...
    def reference(self, times: F64) -> F64: ...

def _spatial_env_from_bytes(data: bytes) -> CoreSpatialEnv: ...
def spatial_hold_radius(
    robot: str,
    m_lambda: float = 1.0,
    m_kv: float = 1.0,
    m_gain: float = 1.0,
    stiffness: float | None = None,
    settings: Settings = ...,
) -> float: ...
def spatial_certify(robot: str, grid_points: int = 9, stiffnesses: int = 5) -> dict[str, Any]: ...

class CoreSpatialBatch:
    """N RL envs on one robot file stepped by one call (``cdpr_env.vector``)."""

    num_envs: int
    obs_dim: int
    act_dim: int
    plant_names: list[str]
    def __init__(
        self, seeds: list[int], config: SpatialEnvConfig, same_step: bool = False,
        num_threads: int = 0,
    ) -> None: ...
    def seed(self, seeds: npt.NDArray[np.uint64]) -> None: ...
    def reset(
        self,
        obs: F32,
        options: ResetOptions | None = None,
    ) -> None: ...
    def reset_one(
        self,
        index: int,
        obs: F32,
        options: ResetOptions | None = None,
    ) -> None: ...
    def step(
        self,
        actions: F64,
        obs: F32,
        reward: F64,
        terminated: npt.NDArray[np.bool_],
        truncated: npt.NDArray[np.bool_],
        info: F64,
        final_obs: F32,
        has_final: npt.NDArray[np.bool_],
    ) -> None: ...
    def _bench(self, steps: int) -> float: ...
    def episode_plants(self, out: F64) -> None: ...
    def current_gains(self, out: F64) -> None: ...
    def state(self, index: int) -> F64: ...
    def env(self, index: int) -> CoreSpatialEnv: ...

def robot_description(robot: str) -> dict[str, Any]: ...
def open_loop(
    robot: str, torques: F64, control_dt: float = 1e-3, dt: float = 0.0
) -> dict[str, Any]: ...
def robot_simulate(
    robot: str,
    controller: str = "composite",
    duration: float = 20.0,
    stiffness: float | None = None,
    dt: float = 0.0,
    settings: Settings = ...,
    tension_method: str = "min_norm",
    trajectory: str | None = None,
    trajectory_params: dict[str, list[float]] = ...,
    spatial_trajectory: tuple[str, dict[str, list[float]]] | None = None,
) -> dict[str, Any]: ...
def spatial_parameter_names() -> list[str]: ...
def planar_settings(robot: str) -> list[tuple[str, list[float]]]: ...
def workspace(
    robot: str,
    kind: str,
    positions: F64,
    orientation: list[float],
    model: str = "true",
    margins: bool = True,
    wrench: list[float] = ...,
) -> tuple[npt.NDArray[np.bool_], F64]: ...
def parameter_table() -> list[tuple[str, list[float], str, str, str]]: ...
def robot_parameter_table(spec: str) -> list[tuple[str, list[float], str, str, str]]: ...
