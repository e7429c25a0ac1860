"""Type stubs of the Rust extension (kept by hand)."""
import numpy as np
import numpy.typing as npt

class CdprError(ValueError): ...
class InvalidParameterError(CdprError): ...
class UnknownParameterError(CdprError): ...
class SingularGeometryError(CdprError): ...

def simulate(
    controller: str,
    trajectory: str,
    duration: float,
    stiffness: float,
    settings: list[tuple[str, list[float]]] = ...,
    trajectory_params: dict[str, list[float]] = ...,
) -> dict[str, object]:
    """Keys: t (n,), state (n, 14), x_ref (n, 3), tension (n, 4), rho (n, 3),
    u (n, 4), diverged (bool), reason (str | None), t_end (float)."""

def initial_condition(
    stiffness: float, settings: list[tuple[str, list[float]]] = ...
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
def parameter_names() -> list[str]: ...
