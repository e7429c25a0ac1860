"""cdpr_env: elastic-cable cable-driven parallel robot simulator."""
from cdpr_env._core import (
    CdprError,
    InvalidParameterError,
    SingularGeometryError,
    UnknownParameterError,
    initial_condition,
    parameter_names,
)

__all__ = [
    "CdprError",
    "InvalidParameterError",
    "SingularGeometryError",
    "UnknownParameterError",
    "initial_condition",
    "parameter_names",
]
