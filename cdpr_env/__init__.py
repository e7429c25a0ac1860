"""cdpr_env: a simulator of cable-driven parallel robots with elastic cables.

The physics and the controllers live in the Rust extension ``cdpr_env._core``;
this package re-exports what users need.
"""
from cdpr_env._core import (  # __version__ is Cargo.toml's, the one source
    CdprError,
    InvalidParameterError,
    SingularGeometryError,
    UnknownParameterError,
    __version__,
    initial_condition,
    parameter_names,
)
from cdpr_env.env import ConcurrentUseError
from cdpr_env.robot import (
    ROBOTS_DIR,
    SHIPPED_ROBOTS,
    OpenLoopResult,
    RobotResult,
    holding_torques,
    open_loop,
    robot_description,
    simulate_robot,
)
from cdpr_env.mjcf import to_mjcf
from cdpr_env.simulation import CASES, CONTROLLERS, OPEN_LOOP, SimResult, simulate
from cdpr_env.workspace import WorkspaceResult, orientation_range, workspace


def _register() -> None:
    import gymnasium

    from cdpr_env.env import (ENV_ID, ENV_ID_V1, ENV_ID_V1_RESIDUAL, ENV_ID_V2, ENV_ID_V2_RESIDUAL,
                              ENV_ID_V3, ENV_ID_V3_RESIDUAL, ENV_ID_V4, ENV_ID_V4_RESIDUAL,
                              VERSION_KWARGS)

    # v1: 20 s episodes at 20 ms, so TimeLimit and the env's own truncation
    # agree; the residual ID bakes its action mode in for rl-zoo3 and make().
    v1 = dict(entry_point="cdpr_env.env:CableRobotEnvV1",
              vector_entry_point="cdpr_env.vector:CableRobotVectorEnvV1", max_episode_steps=1000)
    specs = {
        ENV_ID: dict(entry_point="cdpr_env.env:CableRobotEnv",
                     vector_entry_point="cdpr_env.vector:CableRobotVectorEnv"),
        ENV_ID_V1: v1,
        ENV_ID_V1_RESIDUAL: dict(v1, kwargs={"action_mode": "residual"}),
        # v2: v1 with the internal force's release rate-limited.
        ENV_ID_V2: dict(v1, kwargs=dict(VERSION_KWARGS[2])),
        ENV_ID_V2_RESIDUAL: dict(v1, kwargs={"action_mode": "residual", **VERSION_KWARGS[2]}),
        # v3: v2 with symlog observations.
        ENV_ID_V3: dict(v1, kwargs=dict(VERSION_KWARGS[3])),
        ENV_ID_V3_RESIDUAL: dict(v1, kwargs={"action_mode": "residual", **VERSION_KWARGS[3]}),
        # v4: v3 with the boundary layer widened; residual actions do not go
        # through the gain mapping, so the residual ID runs v3's dynamics.
        ENV_ID_V4: dict(v1, kwargs=dict(VERSION_KWARGS[4])),
        ENV_ID_V4_RESIDUAL: dict(v1, kwargs={"action_mode": "residual", **VERSION_KWARGS[4]}),
    }
    for env_id, spec in specs.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, **spec)


_register()

__all__ = [
    "CASES",
    "CONTROLLERS",
    "OPEN_LOOP",
    "CdprError",
    "ConcurrentUseError",
    "InvalidParameterError",
    "OpenLoopResult",
    "ROBOTS_DIR",
    "RobotResult",
    "SHIPPED_ROBOTS",
    "SimResult",
    "SingularGeometryError",
    "UnknownParameterError",
    "WorkspaceResult",
    "holding_torques",
    "initial_condition",
    "open_loop",
    "orientation_range",
    "parameter_names",
    "robot_description",
    "simulate",
    "simulate_robot",
    "to_mjcf",
    "workspace",
]
