//! Bindings of the env on robot files (`cdpr_env.spatial_env`: spatial robots
//! and planar files the planar core does not take): one env and a batch.

use super::{batch_bench, batch_step, not_contiguous, to_py, InvalidParameterError};
use crate::batch::{Autoreset, BatchEnv};
use crate::env::ActionMode;
use crate::error::CdprError as CoreError;
use crate::law::{Law, Path};
use crate::robot_env::{
    AnyRobotEnv, RobotEnvConfig, RobotResetOptions, RobotTask, CONTROL_DT, PLANAR_PLANT_NAMES,
    ROBOT_INFO_COLUMNS, SPATIAL_PLANT_NAMES,
};
use crate::robot_file::Kind;
use crate::spatial_trajectory::SpatialTrajectory;
use crate::tension::TensionMethod;
use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadwriteArray1,
    PyReadwriteArray2,
};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use std::collections::HashMap;

/// The configuration of an env on a robot file (spatial, or planar beyond
/// the planar core), checked once when it is made: what `CoreSpatialEnv`
/// and `CoreSpatialBatch` are built from.
#[pyclass(name = "SpatialEnvConfig", module = "cdpr_env._core", frozen)]
pub(crate) struct PySpatialEnvConfig {
    cfg: RobotEnvConfig,
}

#[pymethods]
impl PySpatialEnvConfig {
    #[new]
    #[pyo3(signature = (robot, action_mode="gains", task="random", randomize_plant=true, stiffness=None,
        agent_dt=0.02, episode_seconds=20.0, obs_noise=0.0, disturbance=0.0, settings=Vec::new(),
        env_settings=Vec::new(), controller="composite", tension_method="min_norm"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        robot: &str,
        action_mode: &str,
        task: &str,
        randomize_plant: bool,
        stiffness: Option<f64>,
        agent_dt: f64,
        episode_seconds: f64,
        obs_noise: f64,
        disturbance: f64,
        settings: Vec<(String, Vec<f64>)>,
        env_settings: Vec<(String, Vec<f64>)>,
        controller: &str,
        tension_method: &str,
    ) -> PyResult<Self> {
        let file = super::robot::load(robot)?;
        let mode = ActionMode::from_name(action_mode).map_err(to_py)?;
        let task = RobotTask::from_name(task).map_err(to_py)?;
        let mut cfg = RobotEnvConfig::v1(file, mode, task).map_err(to_py)?;
        cfg.controller = Law::from_name(controller).map_err(to_py)?;
        cfg.tension_method = TensionMethod::parse(tension_method).map_err(to_py)?;
        for (name, v) in &settings {
            cfg.set_robot(name, v).map_err(to_py)?;
        }
        (cfg.periods_per_step, cfg.max_steps) =
            super::episode_steps(agent_dt, episode_seconds, CONTROL_DT)?;
        cfg.randomize_plant = randomize_plant;
        cfg.stiffness = stiffness;
        cfg.obs_noise = obs_noise;
        cfg.disturbance = disturbance;
        for (name, v) in &env_settings {
            cfg.set(name, v).map_err(to_py)?;
        }
        cfg.validate().map_err(to_py)?;
        Ok(PySpatialEnvConfig { cfg })
    }
}

fn vec_of<const N: usize>(
    params: &HashMap<String, Vec<f64>>,
    key: &str,
    default: Option<[f64; N]>,
) -> PyResult<[f64; N]> {
    match (params.get(key), default) {
        (Some(v), _) if v.len() == N => Ok(std::array::from_fn(|i| v[i])),
        (Some(v), _) if v.len() == 1 => Ok([v[0]; N]),
        (Some(v), _) => Err(InvalidParameterError::new_err(format!(
            "invalid value for parameter 'trajectory.{key}': expected 1 or {N} values, got {}",
            v.len()
        ))),
        (None, Some(d)) => Ok(d),
        (None, None) => Err(InvalidParameterError::new_err(format!(
            "invalid value for parameter 'trajectory.{key}': missing"
        ))),
    }
}

/// A spatial reference by name and parameters (see `SpatialTrajectory`).
pub(crate) fn spatial_trajectory(
    name: &str,
    params: &HashMap<String, Vec<f64>>,
) -> PyResult<SpatialTrajectory> {
    let known: &[&str] = match name {
        "case_s" => &[],
        "setpoint" => &["pose"],
        "circle" => &["centre", "radius", "period", "phase"],
        "lissajous" => &["centre", "amp", "freq", "phase"],
        "minjerk" => &["start", "goal", "t0", "duration"],
        _ => {
            return Err(to_py(CoreError::UnknownChoice {
                what: "trajectory".into(),
                name: name.into(),
                expected: "case_s, setpoint, circle, lissajous, minjerk (spatial robots)".into(),
            }))
        }
    };
    if let Some(k) = params.keys().find(|k| !known.contains(&k.as_str())) {
        return Err(to_py(CoreError::UnknownParameter {
            name: format!("trajectory.{k}"),
            known: known.join(", "),
        }));
    }
    let t = match name {
        "case_s" => SpatialTrajectory::CaseS,
        "setpoint" => SpatialTrajectory::Setpoint {
            pose: vec_of(params, "pose", Some([0.0; 6]))?,
        },
        "circle" => SpatialTrajectory::Circle {
            centre: vec_of(params, "centre", Some([0.0; 3]))?,
            radius: vec_of::<1>(params, "radius", None)?[0],
            period: vec_of::<1>(params, "period", None)?[0],
            phase: vec_of(params, "phase", Some([0.0]))?[0],
        },
        "lissajous" => SpatialTrajectory::Lissajous {
            centre: vec_of(params, "centre", Some([0.0; 6]))?,
            amp: vec_of(params, "amp", None)?,
            freq: vec_of(params, "freq", None)?,
            phase: vec_of(params, "phase", Some([0.0; 6]))?,
        },
        _ => SpatialTrajectory::MinJerk {
            start: vec_of(params, "start", Some([0.0; 6]))?,
            goal: vec_of(params, "goal", None)?,
            t0: vec_of(params, "t0", Some([0.0]))?[0],
            duration: vec_of::<1>(params, "duration", None)?[0],
        },
    };
    t.validate().map_err(to_py)?;
    Ok(t)
}

/// Reset options for a robot of `kind`, whose trajectory is one of its
/// platform's families (planar: about the file's home).
pub(super) fn reset_options(
    kind: Kind,
    task: Option<&str>,
    traj: Option<&str>,
    params: &HashMap<String, Vec<f64>>,
    stiffness: Option<f64>,
    settings: Vec<(String, Vec<f64>)>,
) -> PyResult<RobotResetOptions> {
    let trajectory = match (traj, kind) {
        (None, _) => None,
        (Some(t), Kind::Spatial) => Some(Path::Six(spatial_trajectory(t, params)?)),
        (Some(t), Kind::Planar) => Some(Path::Lifted(super::sim::build_trajectory(t, params)?)),
    };
    Ok(RobotResetOptions {
        task: task.map(RobotTask::from_name).transpose().map_err(to_py)?,
        trajectory,
        stiffness,
        settings,
    })
}

/// One RL environment on a robot file; see `cdpr_env.spatial_env`.
#[pyclass(module = "cdpr_env._core")]
#[derive(Clone)]
pub(crate) struct CoreSpatialEnv {
    env: AnyRobotEnv,
}

#[pymethods]
impl CoreSpatialEnv {
    #[new]
    #[pyo3(signature = (config, seed=0))]
    fn new(config: PyRef<'_, PySpatialEnvConfig>, seed: u64) -> PyResult<Self> {
        Ok(CoreSpatialEnv {
            env: AnyRobotEnv::new(config.cfg.clone(), seed).map_err(to_py)?,
        })
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.env.cfg().obs_dim()
    }

    #[getter]
    fn act_dim(&self) -> usize {
        self.env.cfg().act_dim()
    }

    #[getter]
    fn max_steps(&self) -> u32 {
        self.env.cfg().max_steps
    }

    #[getter]
    fn steps(&self) -> u32 {
        self.env.steps()
    }

    #[getter]
    fn cables(&self) -> usize {
        self.env.cables()
    }

    /// `[c_v, c_w]` of the law's speed-dependent internal-force floor.
    #[getter]
    fn floor_rate(&self) -> [f64; 2] {
        self.env.floor_rate()
    }

    fn seed(&mut self, seed: u64) {
        crate::batch::AgentEnv::seed(&mut self.env, seed);
    }

    #[pyo3(signature = (options=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        options: Option<PyRef<'_, super::env::PyResetOptions>>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let kind = self.env.cfg().file.kind;
        let opts = super::env::PyResetOptions::robot(options.as_deref(), kind)?;
        crate::batch::AgentEnv::reset(&mut self.env, &opts).map_err(to_py)?;
        let mut obs = vec![0f32; self.obs_dim()];
        crate::batch::AgentEnv::observe(&mut self.env, &mut obs);
        Ok(PyArray1::from_vec(py, obs))
    }

    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<super::env::StepTuple<'py>> {
        let a = action.as_slice().map_err(|_| not_contiguous("action"))?;
        crate::batch::AgentEnv::check_action(&self.env, a).map_err(to_py)?;
        let s = self.env.step(a);
        let mut obs = [0f32; 128];
        let n = self.obs_dim();
        crate::batch::AgentEnv::observe(&mut self.env, &mut obs[..n]);
        let mut row = [0.0; ROBOT_INFO_COLUMNS.len()];
        crate::robot_env::robot_info_row(&s, &mut row);
        super::env::step_tuple(
            py,
            &obs[..n],
            &ROBOT_INFO_COLUMNS,
            &row,
            s.reward,
            s.terminated,
            s.truncated,
            s.termination,
        )
    }

    /// `[pose, twist, q (m), qd (m)]` now: spatial `[p (3), quat (4), v (3),
    /// omega_body (3), ...]`, planar `[x, y, phi, xd, yd, phid, ...]`.
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.env.state_vec())
    }

    fn time(&self) -> f64 {
        self.env.time()
    }

    fn current_gains(&self) -> [f64; 5] {
        self.env.applied_gains()
    }

    fn episode_plant(&self) -> Vec<(&'static str, f64)> {
        self.env
            .plant_names()
            .iter()
            .copied()
            .zip(self.env.episode_plant())
            .collect()
    }

    /// Names of `episode_plant`'s entries.
    #[getter]
    fn plant_names(&self) -> Vec<&'static str> {
        self.env.plant_names().to_vec()
    }

    /// The error axes (planar `x, y, phi`; spatial `x, y, z, rx, ry, rz`).
    #[getter]
    fn axes(&self) -> Vec<&'static str> {
        self.env.axis_names().to_vec()
    }

    /// `True` on a planar robot.
    #[getter]
    fn planar(&self) -> bool {
        self.env.cfg().file.kind == Kind::Planar
    }

    /// Anchors (m, 3), attachment points in the world (m, 3), tensions (m,);
    /// planar robots have `z = 0`.
    #[allow(clippy::type_complexity)]
    fn frame<'py>(
        &self,
        py: Python<'py>,
    ) -> (
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray1<f64>>,
    ) {
        let (a, b, t) = self.env.frame();
        let m = t.len();
        (
            Array2::from_shape_vec((m, 3), a)
                .expect("m x 3")
                .into_pyarray(py),
            Array2::from_shape_vec((m, 3), b)
                .expect("m x 3")
                .into_pyarray(py),
            PyArray1::from_vec(py, t),
        )
    }

    /// Reference positions (world; planar `z = 0`) at `times`, `(n, 3)`.
    fn reference<'py>(
        &self,
        py: Python<'py>,
        times: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let ts = times.as_slice().map_err(|_| not_contiguous("times"))?;
        Ok(
            Array2::from_shape_vec((ts.len(), 3), self.env.reference_positions(ts))
                .expect("n x 3")
                .into_pyarray(py),
        )
    }

    fn __copy__(&self) -> Self {
        self.clone()
    }

    fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> Self {
        self.clone()
    }

    fn __reduce__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let bytes = super::to_pickle(&self.env)?;
        let f = py
            .import("cdpr_env._core")?
            .getattr("_spatial_env_from_bytes")?;
        Ok((f, (PyBytes::new(py, &bytes),)))
    }
}

#[pyfunction]
fn _spatial_env_from_bytes(data: &[u8]) -> PyResult<CoreSpatialEnv> {
    let mut env: AnyRobotEnv = super::from_pickle(data)?;
    env.check_restored().map_err(to_py)?;
    Ok(CoreSpatialEnv { env })
}

/// N environments on one robot file stepped by one call on a thread pool.
#[pyclass(module = "cdpr_env._core")]
pub(crate) struct CoreSpatialBatch {
    b: BatchEnv<AnyRobotEnv>,
    actions: Vec<f64>,
}

impl CoreSpatialBatch {
    fn kind(&self) -> Kind {
        self.b.envs[0].cfg().file.kind
    }
}

#[pymethods]
impl CoreSpatialBatch {
    #[new]
    #[pyo3(signature = (seeds, config, same_step=false, num_threads=0))]
    fn new(
        seeds: Vec<u64>,
        config: PyRef<'_, PySpatialEnvConfig>,
        same_step: bool,
        num_threads: usize,
    ) -> PyResult<Self> {
        let cfg = &config.cfg;
        let envs = seeds
            .iter()
            .map(|&s| AnyRobotEnv::new(cfg.clone(), s))
            .collect::<crate::error::Result<Vec<_>>>()
            .map_err(to_py)?;
        let mode = if same_step {
            Autoreset::SameStep
        } else {
            Autoreset::NextStep
        };
        Ok(CoreSpatialBatch {
            b: BatchEnv::from_envs(envs, mode, num_threads).map_err(to_py)?,
            actions: Vec::new(),
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.b.len()
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.b.dims().0
    }

    #[getter]
    fn act_dim(&self) -> usize {
        self.b.dims().1
    }

    fn seed(&mut self, seeds: PyReadonlyArray1<'_, u64>) -> PyResult<()> {
        let s = seeds.as_slice().map_err(|_| not_contiguous("seeds"))?;
        self.b.seed(s).map_err(to_py)
    }

    #[pyo3(signature = (obs, options=None))]
    fn reset(
        &mut self,
        py: Python<'_>,
        mut obs: PyReadwriteArray2<'_, f32>,
        options: Option<PyRef<'_, super::env::PyResetOptions>>,
    ) -> PyResult<()> {
        let opts = super::env::PyResetOptions::robot(options.as_deref(), self.kind())?;
        let o = obs.as_slice_mut().map_err(|_| not_contiguous("obs"))?;
        let b = &mut self.b;
        py.detach(|| b.reset(&opts, o)).map_err(to_py)
    }

    #[pyo3(signature = (index, obs, options=None))]
    fn reset_one(
        &mut self,
        index: usize,
        mut obs: PyReadwriteArray1<'_, f32>,
        options: Option<PyRef<'_, super::env::PyResetOptions>>,
    ) -> PyResult<()> {
        let opts = super::env::PyResetOptions::robot(options.as_deref(), self.kind())?;
        let o = obs.as_slice_mut().map_err(|_| not_contiguous("obs"))?;
        self.b.reset_one(index, &opts, o).map_err(to_py)
    }

    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        py: Python<'_>,
        actions: PyReadonlyArray2<'_, f64>,
        obs: PyReadwriteArray2<'_, f32>,
        reward: PyReadwriteArray1<'_, f64>,
        terminated: PyReadwriteArray1<'_, bool>,
        truncated: PyReadwriteArray1<'_, bool>,
        info: PyReadwriteArray2<'_, f64>,
        final_obs: PyReadwriteArray2<'_, f32>,
        has_final: PyReadwriteArray1<'_, bool>,
    ) -> PyResult<()> {
        batch_step(
            py,
            &mut self.b,
            &mut self.actions,
            actions,
            (
                obs, reward, terminated, truncated, info, final_obs, has_final,
            ),
        )
    }

    fn _bench(&mut self, py: Python<'_>, steps: usize) -> PyResult<f64> {
        batch_bench(py, &mut self.b, steps)
    }

    /// Names of `episode_plants`' columns.
    #[getter]
    fn plant_names(&self) -> Vec<&'static str> {
        self.b.envs[0].plant_names().to_vec()
    }

    /// Every sub-env's episode plant, `(n, w)` in the order of `plant_names`
    /// (spatial: `SPATIAL_PLANT_NAMES`, 7; planar: `PLANAR_PLANT_NAMES`, 5).
    fn episode_plants(&self, mut out: PyReadwriteArray2<'_, f64>) -> PyResult<()> {
        let o = out.as_slice_mut().map_err(|_| not_contiguous("out"))?;
        let w = self.b.envs[0].plant_names().len();
        if o.len() != self.b.len() * w {
            return Err(InvalidParameterError::new_err(format!(
                "invalid value for parameter 'out': expected {} x {w} entries",
                self.b.len()
            )));
        }
        for (row, e) in o.chunks_exact_mut(w).zip(&self.b.envs) {
            row.copy_from_slice(&e.episode_plant());
        }
        Ok(())
    }

    /// Every sub-env's gains in force, `(n, 5)`.
    fn current_gains(&self, mut out: PyReadwriteArray2<'_, f64>) -> PyResult<()> {
        let o = out.as_slice_mut().map_err(|_| not_contiguous("out"))?;
        if o.len() != self.b.len() * 5 {
            return Err(InvalidParameterError::new_err(format!(
                "invalid value for parameter 'out': expected {} x 5 entries",
                self.b.len()
            )));
        }
        for (row, e) in o.chunks_exact_mut(5).zip(&self.b.envs) {
            row.copy_from_slice(&e.applied_gains());
        }
        Ok(())
    }

    fn state<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let e = self.b.envs.get(index).ok_or_else(|| {
            InvalidParameterError::new_err(format!(
                "invalid value for parameter 'index': {index} is out of range"
            ))
        })?;
        Ok(PyArray1::from_vec(py, e.state_vec()))
    }

    fn env(&self, index: usize) -> PyResult<CoreSpatialEnv> {
        let e = self.b.envs.get(index).ok_or_else(|| {
            InvalidParameterError::new_err(format!(
                "invalid value for parameter 'index': {index} is out of range"
            ))
        })?;
        Ok(CoreSpatialEnv { env: e.clone() })
    }
}

/// Spectral radius of the linearised loop of a robot file holding home (see
/// `spatial_certify`), on the robot file's true plant at `stiffness` (N/m;
/// `None`: the file's), gains scaled by `m_lambda`, `m_kv` and the
/// boundary-layer multiplier `m_gain`.
#[pyfunction]
#[pyo3(signature = (robot, m_lambda=1.0, m_kv=1.0, m_gain=1.0, stiffness=None, settings=Vec::new()))]
fn spatial_hold_radius(
    py: Python<'_>,
    robot: &str,
    m_lambda: f64,
    m_kv: f64,
    m_gain: f64,
    stiffness: Option<f64>,
    settings: Vec<(String, Vec<f64>)>,
) -> PyResult<f64> {
    let mut file = super::robot::load(robot)?;
    for (name, v) in &settings {
        file.set_field(name, v).map_err(to_py)?;
    }
    for (name, v) in [("m_lambda", m_lambda), ("m_kv", m_kv), ("m_gain", m_gain)] {
        if !(v > 0.0 && v.is_finite()) {
            return Err(InvalidParameterError::new_err(format!(
                "invalid value for parameter '{name}': must be > 0, got {v:?}"
            )));
        }
    }
    if let Some(k) = stiffness {
        file.set_field("plant.K", &[k]).map_err(to_py)?;
    }
    py.detach(|| -> crate::error::Result<f64> {
        crate::with_robot!(file, radius_m(&file, m_lambda, m_kv, m_gain))
    })
    .map_err(to_py)
}

fn radius_m<P: crate::robot_env::EnvPlatform<N>, const N: usize, const M: usize>(
    file: &crate::robot_file::RobotFile,
    ml: f64,
    mk: f64,
    mg: f64,
) -> crate::error::Result<f64> {
    let (t, n) = file.robots::<P, N, M>()?;
    let (g, rho) = crate::spatial_certify::scaled(&file.law_gains(P::default_gains())?, ml, mk, mg);
    crate::spatial_certify::spatial_hold_radius(t, n, &g, &rho, file.t_min, file.t_max)
}

/// The certified table of a robot file (spatial, or planar beyond the planar
/// core; `spatial_certify::certify`):
/// `{grid, lo, hi}` over `grid_points` action values per axis and
/// `stiffnesses` log-spaced stiffnesses of the file's range.
#[pyfunction]
#[pyo3(signature = (robot, grid_points=9, stiffnesses=5))]
fn spatial_certify<'py>(
    py: Python<'py>,
    robot: &str,
    grid_points: usize,
    stiffnesses: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let file = super::robot::load(robot)?;
    let scan = crate::spatial_certify::ScanSettings {
        grid_points,
        stiffnesses,
        ..Default::default()
    };
    let cert = py
        .detach(|| crate::spatial_certify::certify(&file, &scan))
        .map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("grid", cert.grid)?;
    d.set_item("lo", cert.lo)?;
    d.set_item("hi", cert.hi)?;
    d.set_item("digest", cert.digest)?;
    Ok(d)
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(spatial_hold_radius, m)?)?;
    m.add_function(wrap_pyfunction!(spatial_certify, m)?)?;
    m.add_class::<PySpatialEnvConfig>()?;
    m.add_class::<CoreSpatialEnv>()?;
    m.add_class::<CoreSpatialBatch>()?;
    m.add_function(wrap_pyfunction!(_spatial_env_from_bytes, m)?)?;
    m.add("SPATIAL_INFO_COLUMNS", ROBOT_INFO_COLUMNS.to_vec())?;
    m.add("SPATIAL_PLANT_NAMES", SPATIAL_PLANT_NAMES.to_vec())?;
    m.add("PLANAR_PLANT_NAMES", PLANAR_PLANT_NAMES.to_vec())?;
    m.add(
        "RANDOMIZE_NAMES",
        crate::robot_file::RANDOMIZE_NAMES.to_vec(),
    )?;
    Ok(())
}
