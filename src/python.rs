//! Thin PyO3 binding: extract inputs, release the GIL for the work, wrap outputs.

use crate::control::ControllerKind;
use crate::dynamics::Plant;
use crate::error::CdprError as CoreError;
use crate::params::{SimConfig, PARAMETER_NAMES};
use crate::sim::{initial_state, Recording, Simulation};
use crate::trajectory::Trajectory;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::collections::HashMap;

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

fn to_py(e: CoreError) -> PyErr {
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

/// Paper-mode config with `stiffness` and then every `(name, values)` applied in order.
fn build_config(stiffness: f64, settings: &[(String, Vec<f64>)]) -> PyResult<SimConfig> {
    let mut c = SimConfig::paper(1000.0);
    c.set("plant.K", &[stiffness]).map_err(to_py)?;
    for (name, v) in settings {
        c.set(name, v).map_err(to_py)?;
    }
    c.validate().map_err(to_py)?;
    Ok(c)
}

fn build_trajectory(name: &str, params: &HashMap<String, Vec<f64>>) -> PyResult<Trajectory> {
    Trajectory::from_name(name, &|k: &str| params.get(k).cloned()).map_err(to_py)
}

fn table<'py, const W: usize>(
    py: Python<'py>,
    rec: &Recording,
    row: impl Fn(&crate::sim::Sample) -> [f64; W],
) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = rec.samples.iter().flat_map(row).collect();
    Array2::from_shape_vec((rec.samples.len(), W), flat)
        .expect("rows have a fixed width")
        .into_pyarray(py)
}

/// Run one closed-loop simulation; returns a dict of arrays and the run's outcome.
#[pyfunction]
#[pyo3(signature = (controller, trajectory, duration, stiffness, settings=Vec::new(), trajectory_params=HashMap::new()))]
fn simulate<'py>(
    py: Python<'py>,
    controller: &str,
    trajectory: &str,
    duration: f64,
    stiffness: f64,
    settings: Vec<(String, Vec<f64>)>,
    trajectory_params: HashMap<String, Vec<f64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let kind = ControllerKind::from_name(controller).map_err(to_py)?;
    let traj = build_trajectory(trajectory, &trajectory_params)?;
    let config = build_config(stiffness, &settings)?;
    let mut sim = Simulation::new(config, kind, traj).map_err(to_py)?;
    let rec = py.detach(|| sim.run(duration)).map_err(to_py)?;
    let d = PyDict::new(py);
    let t: Vec<f64> = rec.samples.iter().map(|s| s.t).collect();
    d.set_item("t", PyArray1::from_vec(py, t))?;
    d.set_item("state", table(py, &rec, |s| s.state.to_array()))?;
    d.set_item(
        "x_ref",
        table(py, &rec, |s| {
            [s.reference[0], s.reference[1], s.reference[2]]
        }),
    )?;
    d.set_item("tension", table(py, &rec, |s| s.tension.into()))?;
    d.set_item("rho", table(py, &rec, |s| s.rho.into()))?;
    d.set_item("u", table(py, &rec, |s| s.u.into()))?;
    d.set_item("diverged", rec.diverged.is_some())?;
    d.set_item("reason", rec.diverged.map(|r| r.name()))?;
    d.set_item("t_end", rec.t_end)?;
    Ok(d)
}

type Array1Py<'py> = Bound<'py, PyArray1<f64>>;

/// Initial state `[x, y, phi, xd, yd, phid, q1..q4, qd1..qd4]` and holding torques.
#[pyfunction]
#[pyo3(signature = (stiffness, settings=Vec::new()))]
fn initial_condition<'py>(
    py: Python<'py>,
    stiffness: f64,
    settings: Vec<(String, Vec<f64>)>,
) -> PyResult<(Array1Py<'py>, Array1Py<'py>)> {
    let c = build_config(stiffness, &settings)?;
    let plant = Plant::new(c.plant, c.cable, c.extras);
    let (s, u) = initial_state(&plant, c.init_min_tension).map_err(to_py)?;
    Ok((
        PyArray1::from_slice(py, &s.to_array()),
        PyArray1::from_slice(py, u.as_slice()),
    ))
}

/// Every parameter name accepted in `settings`.
#[pyfunction]
fn parameter_names() -> Vec<&'static str> {
    PARAMETER_NAMES.to_vec()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(initial_condition, m)?)?;
    m.add_function(wrap_pyfunction!(parameter_names, m)?)?;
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
