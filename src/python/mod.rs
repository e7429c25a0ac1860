//! Thin PyO3 binding: extract inputs, release the GIL for the work, wrap outputs.
//!
//! By domain: `errors` (the exceptions and shared input checks), `sim`
//! (planar simulations and parameters), `env` and `batch` (the planar RL
//! env, single and batched), `robot` (robot files, open loop, workspace,
//! spatial simulations) and `spatial_env`. The imports they share are
//! here (each takes them with `use super::*`), and so is the module
//! registration.

mod batch;
mod env;
mod errors;
mod robot;
mod sim;
mod spatial_env;

use batch::CoreBatch;
pub(crate) use batch::{batch_bench, batch_step};
use env::{_env_from_bytes, env_size_bytes, CoreEnv, PyEnvConfig, PyResetOptions};
pub(crate) use errors::{
    episode_steps, not_contiguous, to_py, CdprError, InvalidParameterError, SingularGeometryError,
    UnknownParameterError,
};
pub(crate) use sim::build_trajectory;
use sim::{
    gain_bounds, hold_spectral_radius, initial_condition, parameter_names, parameter_table,
    simulate,
};

use crate::batch::{Autoreset, BatchEnv, StepBuffers, INFO_COLUMNS};
use crate::control::ControllerKind;
use crate::dynamics::Plant;
use crate::env::{ActionMode, CableEnv, EnvConfig, ResetOptions, Task, Termination, GAIN_NAMES};
use crate::error::CdprError as CoreError;
use crate::params::{SimConfig, PARAMETER_NAMES};
use crate::sim::{initial_state, Recording, Simulation};
use crate::trajectory::Trajectory;
use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadwriteArray1,
    PyReadwriteArray2,
};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyString};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};

/// What a pickled env's bytes start with: the package's version and the
/// pickled type's name and size. bincode writes no field names, so bytes of
/// a build whose layout differs would decode into shifted fields; these are
/// refused by name instead (most layout changes change the size).
fn pickle_tag<T>() -> String {
    format!(
        "cdpr_env {} {} {};",
        env!("CARGO_PKG_VERSION"),
        std::any::type_name::<T>(),
        std::mem::size_of::<T>()
    )
}

/// `value`'s pickle bytes: [`pickle_tag`], then bincode.
fn to_pickle<T: serde::Serialize>(value: &T) -> PyResult<Vec<u8>> {
    let mut out = pickle_tag::<T>().into_bytes();
    bincode::serialize_into(&mut out, value)
        .map_err(|e| CdprError::new_err(format!("cannot pickle the env: {e}")))?;
    Ok(out)
}

/// The value of [`to_pickle`]'s bytes, refused (one clear error) when they
/// come from another build or are not a whole pickle.
fn from_pickle<T: serde::de::DeserializeOwned>(data: &[u8]) -> PyResult<T> {
    let tag = pickle_tag::<T>();
    let body = data.strip_prefix(tag.as_bytes()).ok_or_else(|| {
        CdprError::new_err(format!(
            "cannot unpickle the env: the bytes are not this build's pickle of it (it \
             expects them to start with {tag:?}: pickled by another version of cdpr_env, or \
             not an env)"
        ))
    })?;
    bincode::deserialize(body)
        .map_err(|e| CdprError::new_err(format!("cannot unpickle the env: {e}")))
}

/// A row of `cdpr-sim params`: name, values, unit, range, meaning.
type ParameterRow = (
    &'static str,
    Vec<f64>,
    &'static str,
    &'static str,
    &'static str,
);

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(initial_condition, m)?)?;
    m.add_function(wrap_pyfunction!(parameter_names, m)?)?;
    m.add_function(wrap_pyfunction!(parameter_table, m)?)?;
    m.add_function(wrap_pyfunction!(_env_from_bytes, m)?)?;
    m.add_function(wrap_pyfunction!(env_size_bytes, m)?)?;
    m.add_function(wrap_pyfunction!(hold_spectral_radius, m)?)?;
    m.add_function(wrap_pyfunction!(gain_bounds, m)?)?;
    m.add_function(wrap_pyfunction!(robot::robot_description, m)?)?;
    m.add_function(wrap_pyfunction!(robot::open_loop, m)?)?;
    m.add_function(wrap_pyfunction!(robot::robot_simulate, m)?)?;
    m.add_function(wrap_pyfunction!(robot::planar_settings, m)?)?;
    m.add_function(wrap_pyfunction!(robot::workspace, m)?)?;
    m.add_function(wrap_pyfunction!(robot::spatial_parameter_names, m)?)?;
    m.add_function(wrap_pyfunction!(robot::robot_parameter_table, m)?)?;
    m.add_class::<PyEnvConfig>()?;
    m.add_class::<PyResetOptions>()?;
    m.add_class::<CoreEnv>()?;
    m.add_class::<CoreBatch>()?;
    spatial_env::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("INFO_COLUMNS", INFO_COLUMNS.to_vec())?;
    m.add("GAIN_NAMES", GAIN_NAMES.to_vec())?;
    m.add("PLANT_NAMES", CableEnv::PLANT_NAMES.to_vec())?;
    let ranges: Vec<(&str, (f64, f64))> = crate::env::PLANT_RANGE_NAMES
        .into_iter()
        .zip(crate::env::PLANT_RANGES)
        .collect();
    m.add("PLANT_RANGES", ranges)?;
    m.add(
        "REFERENCE_FAMILIES",
        crate::env::REFERENCE_FAMILIES.to_vec(),
    )?;
    let table = |t: &[[f64; crate::certified_table::N]]| -> Vec<Vec<f64>> {
        t.iter().map(|r| r.to_vec()).collect()
    };
    m.add("CERTIFIED_LO", table(&crate::certified_table::LO))?;
    m.add("CERTIFIED_HI", table(&crate::certified_table::HI))?;
    let reasons: Vec<&str> = Termination::ALL.iter().map(|t| t.name()).collect();
    m.add("TERMINATION_REASONS", reasons)?;
    m.add("CdprError", py.get_type::<CdprError>())?;
    m.add(
        "InvalidParameterError",
        py.get_type::<InvalidParameterError>(),
    )?;
    m.add(
        "UnknownParameterError",
        py.get_type::<UnknownParameterError>(),
    )?;
    m.add(
        "SingularGeometryError",
        py.get_type::<SingularGeometryError>(),
    )?;
    Ok(())
}
