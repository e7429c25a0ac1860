//! The Python exceptions, the one mapping of core errors onto them, and
//! the input checks every binding shares.

use super::*;

create_exception!(
    cdpr_env,
    CdprError,
    PyValueError,
    "Base class of every input error raised by cdpr_env (a ValueError)."
);
create_exception!(
    cdpr_env,
    InvalidParameterError,
    CdprError,
    "A parameter value is out of range, NaN or infinite."
);
create_exception!(
    cdpr_env,
    UnknownParameterError,
    CdprError,
    "A parameter, controller or trajectory name that does not exist."
);
create_exception!(
    cdpr_env,
    SingularGeometryError,
    CdprError,
    "The cable geometry cannot hold the platform (no wrench closure)."
);

pub(crate) fn to_py(e: CoreError) -> PyErr {
    let msg = e.to_string();
    match e {
        CoreError::InvalidParameter { .. } | CoreError::WrongLength { .. } => {
            InvalidParameterError::new_err(msg)
        }
        CoreError::UnknownParameter { .. } | CoreError::UnknownChoice { .. } => {
            UnknownParameterError::new_err(msg)
        }
        CoreError::SingularGeometry { .. } => SingularGeometryError::new_err(msg),
    }
}

pub(crate) fn not_contiguous(name: &str) -> PyErr {
    InvalidParameterError::new_err(format!(
        "invalid value for parameter '{name}': the array must be C-contiguous"
    ))
}

/// `x` (s) as a whole number of `unit` (s) steps, at least one.
pub(crate) fn whole(name: &str, x: f64, unit: f64) -> PyResult<u32> {
    let ratio = x / unit;
    if !(x > 0.0 && x.is_finite())
        || (ratio - ratio.round()).abs() > 1e-6 * ratio.max(1.0)
        || ratio.round() < 1.0
        || ratio > 1e9
    {
        return Err(InvalidParameterError::new_err(format!(
            "invalid value for parameter '{name}': must be a positive whole multiple of {unit} s, got {x:?}"
        )));
    }
    Ok(ratio.round() as u32)
}

/// An env's `agent_dt` and `episode_seconds` as control periods per agent
/// step and agent steps per episode, each checked by [`whole`].
pub(crate) fn episode_steps(
    agent_dt: f64,
    episode_seconds: f64,
    control_dt: f64,
) -> PyResult<(u32, u32)> {
    let per_step = whole("agent_dt", agent_dt, control_dt)?;
    let steps = whole(
        "episode_seconds",
        episode_seconds,
        per_step as f64 * control_dt,
    )?;
    Ok((per_step, steps))
}
