//! Bindings for robot files and open-loop runs.

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PySlice};

use super::{not_contiguous, to_py};
use crate::error::CdprError;
use crate::law::LawRun;
use crate::open_loop::OpenLoopRun;
use crate::record::Record;
use crate::robot_file::{Body, Kind, RobotFile};

/// A shipped robot's name, or the path of a robot file.
pub(crate) fn load(spec: &str) -> PyResult<RobotFile> {
    if crate::robot_file::SHIPPED.iter().any(|(n, _)| *n == spec) {
        return RobotFile::shipped(spec).map_err(to_py);
    }
    if !spec.ends_with(".toml") && !spec.contains(std::path::MAIN_SEPARATOR) {
        // Neither a shipped name nor a path: say which names exist.
        return Err(to_py(RobotFile::shipped(spec).unwrap_err()));
    }
    let text = std::fs::read_to_string(spec).map_err(|e| {
        to_py(CdprError::invalid(
            "robot",
            format!("cannot read robot file {spec:?}: {e}"),
        ))
    })?;
    RobotFile::parse(&text, spec).map_err(to_py)
}

fn body<'py>(py: Python<'py>, b: &Body, kind: Kind) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let dim = if kind == Kind::Planar { 2 } else { 3 };
    let pts = |p: &Vec<Vec<f64>>| -> PyResult<Bound<'py, PyArray2<f64>>> {
        let flat: Vec<f64> = p.iter().flatten().copied().collect();
        PyArray1::from_vec(py, flat).reshape([p.len(), dim])
    };
    d.set_item("mass", b.mass)?;
    if kind == Kind::Planar {
        d.set_item("inertia", b.inertia[0])?;
    } else {
        d.set_item(
            "inertia",
            PyArray1::from_slice(py, &b.inertia).reshape([3, 3])?,
        )?;
    }
    d.set_item("drum_radius", b.drum_radius)?;
    d.set_item("drum_inertia", PyArray1::from_slice(py, &b.drum_inertia))?;
    d.set_item("stiffness", PyArray1::from_slice(py, &b.stiffness))?;
    d.set_item("axial_stiffness", PyArray1::from_slice(py, &b.axial))?;
    d.set_item("damping", PyArray1::from_slice(py, &b.damping))?;
    d.set_item("anchors", pts(&b.anchors)?)?;
    d.set_item("attach", pts(&b.attach)?)?;
    Ok(d)
}

/// The checked contents of a robot file, as a dict.
#[pyfunction]
pub(crate) fn robot_description<'py>(py: Python<'py>, robot: &str) -> PyResult<Bound<'py, PyDict>> {
    let f = load(robot)?;
    let d = PyDict::new(py);
    d.set_item("name", &f.name)?;
    d.set_item("source", &f.source)?;
    let kind = if f.kind == Kind::Planar {
        "planar"
    } else {
        "spatial"
    };
    d.set_item("kind", kind)?;
    d.set_item("dof", f.kind.dof())?;
    d.set_item("cables", f.cables())?;
    d.set_item("gravity", f.gravity)?;
    d.set_item("home", PyArray1::from_slice(py, &f.home))?;
    d.set_item("t_min", f.t_min)?;
    d.set_item("pretension", f.pretension())?;
    d.set_item("t_max", f.t_max)?;
    d.set_item("nominal", body(py, &f.nominal, f.kind)?)?;
    d.set_item("true", body(py, &f.truth, f.kind)?)?;
    let r = PyDict::new(py);
    for (name, range) in crate::robot_file::RANDOMIZE_NAMES
        .iter()
        .zip(f.randomize.as_array())
    {
        r.set_item(name, range)?;
    }
    d.set_item("randomize", r)?;
    d.set_item("certified", f.certificate.is_some())?;
    let gains = PyDict::new(py);
    for (name, v) in &f.gains {
        gains.set_item(name, PyArray1::from_slice(py, v))?;
    }
    d.set_item("gains", gains)?;
    d.set_item("planar_core", f.planar_core_fit().is_ok())?;
    Ok(d)
}

/// Hold `torques` (one row of drum torques per control period) on the
/// robot's true plant from rest at home; a dict of arrays.
#[pyfunction]
#[pyo3(signature = (robot, torques, control_dt=1e-3, dt=0.0))]
pub(crate) fn open_loop<'py>(
    py: Python<'py>,
    robot: &str,
    torques: PyReadonlyArray2<'py, f64>,
    control_dt: f64,
    dt: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let f = load(robot)?;
    let m = f.cables();
    if torques.shape()[1] != m {
        return Err(to_py(CdprError::invalid(
            "torques",
            format!(
                "{} columns, expected {m} (one per cable of {})",
                torques.shape()[1],
                f.name
            ),
        )));
    }
    let tq = torques.as_slice().map_err(|_| not_contiguous("torques"))?;
    let run = py
        .detach(|| crate::open_loop::run(&f, tq, control_dt, dt))
        .map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("pose_names", run.pose_names.to_vec())?;
    set_views(&d, &OpenLoopRun::BLOCKS, run.record)?;
    d.set_item("holding", PyArray1::from_vec(py, run.holding))?;
    d.set_item("substeps", run.substeps)?;
    d.set_item("diverged", run.diverged)?;
    Ok(d)
}

/// A record's blocks into `d` under `names`: one array owns the record and
/// each block is a view into it (block 0, the time, one-dimensional, the
/// others `rows x width`), so the buffer goes back to the allocator whole
/// ([`crate::record`]).
fn set_views<const B: usize>(
    d: &Bound<'_, PyDict>,
    names: &[&str; B],
    record: Record<B>,
) -> PyResult<()> {
    let py = d.py();
    let rows = record.rows();
    let layout: [(usize, usize); B] = std::array::from_fn(|b| record.layout(b));
    let all = PyArray1::from_vec(py, record.into_data());
    for (b, (name, (start, w))) in names.iter().zip(layout).enumerate() {
        let end = start + rows * w;
        let view = all.get_item(PySlice::new(py, start as isize, end as isize, 1))?;
        if b == 0 {
            d.set_item(*name, view)?;
        } else {
            d.set_item(
                *name,
                view.call_method1(intern!(py, "reshape"), ((rows, w),))?,
            )?;
        }
    }
    Ok(())
}

/// A closed-loop run of any robot file under `controller` (Case S on a
/// spatial robot unless a trajectory is given); a dict of arrays.
#[pyfunction]
#[pyo3(signature = (robot, controller="composite", duration=20.0, stiffness=None, dt=0.0, settings=Vec::new(), tension_method="min_norm", trajectory=None, trajectory_params=std::collections::HashMap::new(), spatial_trajectory=None))]
// One argument per Python keyword argument.
#[allow(clippy::too_many_arguments)]
pub(crate) fn robot_simulate<'py>(
    py: Python<'py>,
    robot: &str,
    controller: &str,
    duration: f64,
    stiffness: Option<f64>,
    dt: f64,
    settings: Vec<(String, Vec<f64>)>,
    tension_method: &str,
    trajectory: Option<&str>,
    trajectory_params: std::collections::HashMap<String, Vec<f64>>,
    spatial_trajectory: Option<(String, std::collections::HashMap<String, Vec<f64>>)>,
) -> PyResult<Bound<'py, PyDict>> {
    use crate::law::Path;
    let f = load(robot)?;
    let traj = match (trajectory, spatial_trajectory) {
        (Some(_), Some(_)) => {
            return Err(to_py(CdprError::invalid(
                "trajectory",
                "give a planar reference's name or a six-coordinate one, not both",
            )))
        }
        (Some(name), None) => Some(Path::Lifted(super::build_trajectory(
            name,
            &trajectory_params,
        )?)),
        (None, Some((name, params))) => Some(Path::Six(super::spatial_env::spatial_trajectory(
            &name, &params,
        )?)),
        (None, None) => None,
    };
    let controller = controller.to_string();
    let method = tension_method.to_string();
    let run = py
        .detach(|| {
            crate::law::run(
                &f,
                &controller,
                duration,
                stiffness,
                dt,
                &settings,
                &method,
                traj,
            )
        })
        .map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("pose_names", run.pose_names.to_vec())?;
    d.set_item("axes", run.axes.to_vec())?;
    set_views(&d, &LawRun::BLOCKS, run.record)?;
    d.set_item("feasible", PyArray1::from_vec(py, run.feasible))?;
    d.set_item("substeps", run.substeps)?;
    d.set_item("diverged", run.diverged)?;
    Ok(d)
}

/// A planar robot file as the planar core's settings, `[(name, values)]`.
#[pyfunction]
pub(crate) fn planar_settings(robot: &str) -> PyResult<Vec<(String, Vec<f64>)>> {
    let f = load(robot)?;
    f.planar_config(f.truth.stiffness[0]).map_err(to_py)?;
    Ok(f.planar_settings())
}

/// `(inside, margin)` arrays of a workspace evaluation.
type WorkspaceArrays<'py> = (Bound<'py, PyArray1<bool>>, Bound<'py, PyArray1<f64>>);

/// Wrench closure or feasibility at `positions` (rows of 2 or 3) and a fixed
/// orientation; `(inside, margin)` arrays.
#[pyfunction]
#[pyo3(signature = (robot, kind, positions, orientation, model="true", margins=true, wrench=Vec::new()))]
// One argument per Python keyword argument.
#[allow(clippy::too_many_arguments)]
pub(crate) fn workspace<'py>(
    py: Python<'py>,
    robot: &str,
    kind: &str,
    positions: PyReadonlyArray2<'py, f64>,
    orientation: Vec<f64>,
    model: &str,
    margins: bool,
    wrench: Vec<f64>,
) -> PyResult<WorkspaceArrays<'py>> {
    use crate::workspace::{evaluate, Model, WorkspaceKind};
    let f = load(robot)?;
    let kind = WorkspaceKind::from_name(kind).map_err(to_py)?;
    let model = match model {
        "true" => Model::True,
        "nominal" => Model::Nominal,
        other => {
            return Err(to_py(CdprError::UnknownChoice {
                what: "model".into(),
                name: other.into(),
                expected: "true, nominal".into(),
            }))
        }
    };
    let p = positions
        .as_slice()
        .map_err(|_| not_contiguous("positions"))?;
    let r = py
        .detach(|| evaluate(&f, kind, model, p, &orientation, margins, &wrench))
        .map_err(to_py)?;
    let inside: Vec<bool> = r.iter().map(|x| x.inside).collect();
    let margin: Vec<f64> = r.iter().map(|x| x.margin).collect();
    Ok((
        PyArray1::from_vec(py, inside),
        PyArray1::from_vec(py, margin),
    ))
}

/// Setting names a spatial robot's run takes.
#[pyfunction]
pub(crate) fn spatial_parameter_names() -> Vec<&'static str> {
    crate::robot_file::SPATIAL_SETTING_NAMES.to_vec()
}

/// Every setting of a robot file's run with the file's value (empty where
/// it has none), unit, range and meaning: `cdpr-sim params --robot`.
#[pyfunction]
pub(crate) fn robot_parameter_table(spec: &str) -> PyResult<Vec<super::ParameterRow>> {
    let f = load(spec)?;
    let values = f.setting_values().map_err(to_py)?;
    Ok(crate::robot_file::ROBOT_SETTINGS
        .iter()
        .zip(values)
        .map(|(s, v)| (s.name, v, s.unit, s.range, s.meaning))
        .collect())
}
