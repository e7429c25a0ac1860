//! Closed-loop simulations of the planar core and the parameter registry.

use super::*;

/// Paper-mode config with `stiffness` and then every `(name, values)` applied in order.
pub(super) fn build_config(stiffness: f64, settings: &[(String, Vec<f64>)]) -> PyResult<SimConfig> {
    let mut c = SimConfig::paper(1000.0);
    c.set("plant.K", &[stiffness]).map_err(to_py)?;
    for (name, v) in settings {
        c.set(name, v).map_err(to_py)?;
    }
    c.validate().map_err(to_py)?;
    Ok(c)
}

pub(crate) fn build_trajectory(
    name: &str,
    params: &HashMap<String, Vec<f64>>,
) -> PyResult<Trajectory> {
    if let Some(known) = Trajectory::param_names(name) {
        let mut keys: Vec<&String> = params.keys().collect();
        keys.sort();
        if let Some(k) = keys.into_iter().find(|k| !known.contains(&k.as_str())) {
            return Err(to_py(CoreError::UnknownParameter {
                name: format!("trajectory.{k}"),
                known: if known.is_empty() {
                    format!("none: '{name}' takes no parameters")
                } else {
                    known.join(", ")
                },
            }));
        }
    }
    Trajectory::from_name(name, &|k: &str| params.get(k).cloned()).map_err(to_py)
}

pub(super) fn table<'py, const W: usize>(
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
#[pyo3(signature = (controller, trajectory, duration, stiffness, settings=Vec::new(), trajectory_params=HashMap::new(), progress=None))]
#[allow(clippy::too_many_arguments)]
pub(super) fn simulate<'py>(
    py: Python<'py>,
    controller: &str,
    trajectory: &str,
    duration: f64,
    stiffness: f64,
    settings: Vec<(String, Vec<f64>)>,
    trajectory_params: HashMap<String, Vec<f64>>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let kind = ControllerKind::from_name(controller).map_err(to_py)?;
    let traj = build_trajectory(trajectory, &trajectory_params)?;
    let config = build_config(stiffness, &settings)?;
    let mut sim = Simulation::new(config, kind, traj).map_err(to_py)?;
    // Ctrl-C reaches Python only while it holds the GIL: every 20,000 periods
    // (a few ms of work) the run takes it back to look.
    // The same stop also reports progress, `progress(simulated seconds)`.
    let mut interrupt: Option<PyErr> = None;
    let control_dt = config.control_dt;
    let mut calls = 0u64;
    let (rec, core_s) = py
        .detach(|| {
            let t0 = std::time::Instant::now();
            let stop = || {
                calls += 1;
                Python::attach(|py| {
                    let checked = py.check_signals().and_then(|()| match &progress {
                        Some(cb) => cb
                            .call1(py, (calls as f64 * 20_000.0 * control_dt,))
                            .map(|_| ()),
                        None => Ok(()),
                    });
                    match checked {
                        Ok(()) => false,
                        Err(e) => {
                            interrupt = Some(e);
                            true
                        }
                    }
                })
            };
            sim.run_until(duration, 20_000, stop)
                .map(|r| (r, t0.elapsed().as_secs_f64()))
        })
        .map_err(to_py)?;
    let rec = match (rec, interrupt) {
        (_, Some(e)) => return Err(e),
        (Some(rec), None) => rec,
        (None, None) => return Err(CdprError::new_err("the run stopped without an interrupt")),
    };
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
    d.set_item("substeps", sim.substeps())?;
    d.set_item("core_s", core_s)?;
    Ok(d)
}

type Array1Py<'py> = Bound<'py, PyArray1<f64>>;

/// Initial state `[x, y, phi, xd, yd, phid, q1..q4, qd1..qd4]` and holding torques.
#[pyfunction]
#[pyo3(signature = (stiffness, settings=Vec::new()))]
pub(super) fn initial_condition<'py>(
    py: Python<'py>,
    stiffness: f64,
    settings: Vec<(String, Vec<f64>)>,
) -> PyResult<(Array1Py<'py>, Array1Py<'py>)> {
    let c = build_config(stiffness, &settings)?;
    let plant = Plant::from_config(&c.plant, &c.cable, &c.extras).map_err(to_py)?;
    let (s, u) = initial_state(&plant, c.init_min_tension).map_err(to_py)?;
    Ok((
        PyArray1::from_slice(py, &s.to_array()),
        PyArray1::from_slice(py, u.as_slice()),
    ))
}

/// Spectral radius of the linearised one-period map of the composite loop
/// holding the origin (see `cdpr_env.certify`), with `Lambda`, `Kv` and the
/// boundary-layer gain `(k + rho) / eps` scaled from the config's gains.
#[pyfunction]
#[pyo3(signature = (stiffness, settings=Vec::new(), lambda_mult=1.0, kv_mult=1.0, gain_mult=1.0))]
pub(super) fn hold_spectral_radius(
    py: Python<'_>,
    stiffness: f64,
    settings: Vec<(String, Vec<f64>)>,
    lambda_mult: f64,
    kv_mult: f64,
    gain_mult: f64,
) -> PyResult<f64> {
    for (name, v) in [
        ("lambda_mult", lambda_mult),
        ("kv_mult", kv_mult),
        ("gain_mult", gain_mult),
    ] {
        if !(v > 0.0 && v.is_finite()) {
            return Err(InvalidParameterError::new_err(format!(
                "invalid value for parameter '{name}': must be > 0, got {v:?}"
            )));
        }
    }
    let c = build_config(stiffness, &settings)?;
    let (g, rho) = crate::certify::scaled(&c.gains, lambda_mult, kv_mult, gain_mult);
    py.detach(|| crate::certify::hold_spectral_radius(&c, &g, rho))
        .map_err(to_py)
}

/// `(name, values)` pairs, as `settings` arrive from Python.
type Settings = Vec<(String, Vec<f64>)>;

/// `gain_interval` of `crate::certify` at every `(lambda_mult, kv_mult)` pair, over
/// the configs `(stiffness, settings)`, in parallel: one `(lo, hi)` per pair.
#[pyfunction]
pub(super) fn gain_bounds(
    py: Python<'_>,
    configs: Vec<(f64, Settings)>,
    pairs: Vec<(f64, f64)>,
    gain_grid: (f64, f64, f64),
    radius_max: f64,
) -> PyResult<Vec<(f64, f64)>> {
    use rayon::prelude::*;
    let cs = configs
        .iter()
        .map(|(k, s)| build_config(*k, s))
        .collect::<PyResult<Vec<_>>>()?;
    let base = SimConfig::paper(1000.0).gains;
    py.detach(|| {
        pairs
            .par_iter()
            .map(|&(ml, mk)| {
                crate::certify::gain_interval(&cs, &base, ml, mk, gain_grid, radius_max)
            })
            .collect::<Result<Vec<_>, _>>()
    })
    .map_err(to_py)
}

/// Every planar parameter with its paper-mode default (Case A stiffness),
/// unit, range and meaning: `[(name, default, unit, range, meaning)]`.
#[pyfunction]
pub(super) fn parameter_table() -> PyResult<Vec<super::ParameterRow>> {
    let c = SimConfig::paper(1000.0);
    crate::params::PARAMETER_INFO
        .iter()
        .map(|p| {
            Ok((
                p.name,
                c.get(p.name).map_err(to_py)?,
                p.unit,
                p.range,
                p.meaning,
            ))
        })
        .collect()
}

/// Every parameter name accepted in `settings`.
#[pyfunction]
pub(super) fn parameter_names() -> Vec<&'static str> {
    PARAMETER_NAMES.to_vec()
}
