//! The single RL environment of the planar core (`CoreEnv`), its settings
//! and its pickling.

use super::*;

/// A planar env's configuration, checked once when it is made: what
/// `CoreEnv` and `CoreBatch` are built from (one object across the boundary
/// instead of the same argument list on each constructor).
#[pyclass(name = "EnvConfig", module = "cdpr_env._core", frozen)]
pub(super) struct PyEnvConfig {
    pub(super) cfg: EnvConfig,
}

#[pymethods]
impl PyEnvConfig {
    #[new]
    #[pyo3(signature = (action_mode="gains", task="case_a", randomize_plant=false, stiffness=None,
        agent_dt=0.02, episode_seconds=10.0, obs_noise=0.0, disturbance=0.0, settings=Vec::new(),
        env_settings=Vec::new(), controller="composite"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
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
    ) -> PyResult<Self> {
        let mode = ActionMode::from_name(action_mode).map_err(to_py)?;
        let task = Task::from_name(task).map_err(to_py)?;
        let mut cfg = EnvConfig::paper(mode, task);
        cfg.controller = ControllerKind::from_name(controller).map_err(to_py)?;
        for (name, v) in &settings {
            cfg.base.set(name, v).map_err(to_py)?;
        }
        cfg.base.validate().map_err(to_py)?;
        (cfg.periods_per_step, cfg.max_steps) =
            super::episode_steps(agent_dt, episode_seconds, cfg.base.control_dt)?;
        cfg.randomize_plant = randomize_plant;
        cfg.stiffness = stiffness;
        cfg.obs_noise = obs_noise;
        cfg.disturbance = disturbance;
        for (name, v) in &env_settings {
            cfg.set(name, v).map_err(to_py)?;
        }
        cfg.validate().map_err(to_py)?;
        Ok(PyEnvConfig { cfg })
    }
}

/// `reset()`'s options (`cdpr_env.env.parse_reset_options` makes them): one
/// object for the single and batched envs of both platforms, read by each
/// as its own reset options.
#[pyclass(name = "ResetOptions", module = "cdpr_env._core", frozen)]
pub(super) struct PyResetOptions {
    task: Option<String>,
    trajectory: Option<String>,
    trajectory_params: HashMap<String, Vec<f64>>,
    stiffness: Option<f64>,
    settings: Vec<(String, Vec<f64>)>,
}

#[pymethods]
impl PyResetOptions {
    #[new]
    #[pyo3(signature = (task=None, trajectory=None, trajectory_params=HashMap::new(), stiffness=None, settings=Vec::new()))]
    fn new(
        task: Option<String>,
        trajectory: Option<String>,
        trajectory_params: HashMap<String, Vec<f64>>,
        stiffness: Option<f64>,
        settings: Vec<(String, Vec<f64>)>,
    ) -> Self {
        PyResetOptions {
            task,
            trajectory,
            trajectory_params,
            stiffness,
            settings,
        }
    }
}

impl PyResetOptions {
    /// `options` as a planar env's reset options (none given: the defaults).
    pub(super) fn planar(options: Option<&Self>) -> PyResult<ResetOptions> {
        let Some(o) = options else {
            return Ok(ResetOptions::default());
        };
        reset_options(
            o.task.as_deref(),
            o.trajectory.as_deref(),
            &o.trajectory_params,
            o.stiffness,
            o.settings.clone(),
        )
    }

    /// `options` as the reset options of an env on a robot file of `kind`,
    /// whose trajectory is one of its platform's families (none given: the
    /// defaults).
    pub(super) fn robot(
        options: Option<&Self>,
        kind: crate::robot_file::Kind,
    ) -> PyResult<crate::robot_env::RobotResetOptions> {
        let Some(o) = options else {
            return Ok(crate::robot_env::RobotResetOptions::default());
        };
        super::spatial_env::reset_options(
            kind,
            o.task.as_deref(),
            o.trajectory.as_deref(),
            &o.trajectory_params,
            o.stiffness,
            o.settings.clone(),
        )
    }
}

/// What a single env's `step` returns: `(obs, reward, terminated, truncated,
/// info)`.
pub(super) type StepTuple<'py> = (
    Bound<'py, PyArray1<f32>>,
    f64,
    bool,
    bool,
    Bound<'py, PyDict>,
);

/// A single env's step result from its step-info `row` under `columns`: the
/// info dict (interned keys, since it is most of the per-step cost from
/// Python) holds every column flat, as the vector envs report them, the
/// termination's reason by name, and the `gain_*` columns also as a `gains`
/// dict.
#[allow(clippy::too_many_arguments)]
pub(super) fn step_tuple<'py>(
    py: Python<'py>,
    obs: &[f32],
    columns: &[&str],
    row: &[f64],
    reward: f64,
    terminated: bool,
    truncated: bool,
    termination: crate::env::Termination,
) -> PyResult<StepTuple<'py>> {
    let info = PyDict::new(py);
    let gains = PyDict::new(py);
    for (name, &v) in columns.iter().zip(row) {
        if *name == "termination" {
            info.set_item(PyString::intern(py, name), termination as u8)?;
            continue;
        }
        info.set_item(PyString::intern(py, name), v)?;
        if let Some(g) = name.strip_prefix("gain_") {
            gains.set_item(PyString::intern(py, g), v)?;
        }
    }
    info.set_item(
        pyo3::intern!(py, "termination_reason"),
        PyString::intern(py, termination.name()),
    )?;
    info.set_item(pyo3::intern!(py, "gains"), gains)?;
    Ok((
        PyArray1::from_slice(py, obs),
        reward,
        terminated,
        truncated,
        info,
    ))
}

fn reset_options(
    task: Option<&str>,
    trajectory: Option<&str>,
    trajectory_params: &HashMap<String, Vec<f64>>,
    stiffness: Option<f64>,
    settings: Vec<(String, Vec<f64>)>,
) -> PyResult<ResetOptions> {
    Ok(ResetOptions {
        task: task.map(Task::from_name).transpose().map_err(to_py)?,
        trajectory: trajectory
            .map(|t| build_trajectory(t, trajectory_params))
            .transpose()?,
        stiffness: match stiffness {
            Some(k) if !(k > 0.0 && k.is_finite()) => {
                return Err(InvalidParameterError::new_err(format!(
                    "invalid value for parameter 'stiffness': must be > 0, got {k:?}"
                )))
            }
            k => k,
        },
        settings,
    })
}

/// Bytes of one environment's state in the batched core (it owns no heap memory).
#[pyfunction]
pub(super) fn env_size_bytes() -> usize {
    std::mem::size_of::<CableEnv>()
}

/// One RL environment (the closed loop plus the task); see `cdpr_env.env`.
#[pyclass(module = "cdpr_env._core")]
#[derive(Clone)]
pub(super) struct CoreEnv {
    pub(super) env: CableEnv,
}

#[pymethods]
impl CoreEnv {
    #[new]
    #[pyo3(signature = (config, seed=0))]
    fn new(config: PyRef<'_, PyEnvConfig>, seed: u64) -> PyResult<Self> {
        Ok(CoreEnv {
            env: CableEnv::new(config.cfg.clone(), seed).map_err(to_py)?,
        })
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.env.cfg.obs_dim()
    }

    #[getter]
    fn act_dim(&self) -> usize {
        self.env.cfg.action_mode.dim()
    }

    #[getter]
    fn max_steps(&self) -> u32 {
        self.env.cfg.max_steps
    }

    /// `[c_v, c_w]` of the law's speed-dependent internal-force floor.
    #[getter]
    fn floor_rate(&self) -> [f64; 2] {
        self.env.sim.config.gains.floor_rate
    }

    /// Fastest fall (N/s) of the law's internal force in force (`inf`: no limit).
    #[getter]
    fn release_rate(&self) -> f64 {
        self.env.release_rate()
    }

    #[getter]
    fn steps(&self) -> u32 {
        self.env.steps()
    }

    fn seed(&mut self, seed: u64) {
        self.env.seed(seed);
    }

    #[pyo3(signature = (options=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        options: Option<PyRef<'_, PyResetOptions>>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let opts = PyResetOptions::planar(options.as_deref())?;
        // A failed reset leaves the env as it was.
        let mut next = self.env.clone();
        next.reset(&opts).map_err(to_py)?;
        self.env = next;
        let mut obs = vec![0f32; self.obs_dim()];
        self.env.observe(&mut obs);
        Ok(PyArray1::from_vec(py, obs))
    }

    /// Returns `(obs, reward, terminated, truncated, info)`, the info dict built
    /// here (interned keys) since it is most of the per-step cost from Python.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<StepTuple<'py>> {
        let a = action.as_slice().map_err(|_| not_contiguous("action"))?;
        self.env.check_action(a).map_err(to_py)?;
        let s = self.env.step(a);
        let mut obs = [0f32; crate::env::OBS_MAX];
        let n = self.obs_dim();
        self.env.observe(&mut obs[..n]);
        // Keys come from INFO_COLUMNS, GAIN_NAMES and Termination::name, the
        // same names the batched env reports.
        let mut row = [0.0; INFO_COLUMNS.len()];
        crate::batch::info_row(&s, &mut row);
        step_tuple(
            py,
            &obs[..n],
            &INFO_COLUMNS,
            &row,
            s.reward,
            s.terminated,
            s.truncated,
            s.termination,
        )
    }

    /// `[x, y, phi, xd, yd, phid, q1..q4, qd1..qd4]` now.
    fn state<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.env.sim.state.to_array())
    }

    fn time(&self) -> f64 {
        self.env.sim.time()
    }

    /// Gains in force: `Lambda_x, k_x, eps_x, Gamma_x, Kv_1`.
    fn current_gains(&self) -> [f64; 5] {
        self.env.applied_gains()
    }

    /// The episode's simulated plant as `{setting name: value}` (drawn or fixed).
    fn episode_plant(&self) -> Vec<(&'static str, f64)> {
        CableEnv::PLANT_NAMES
            .into_iter()
            .zip(self.env.episode_plant())
            .collect()
    }

    /// Anchors (4, 2), platform attachment points in the world (4, 2), tensions (4,).
    #[allow(clippy::type_complexity)]
    fn frame<'py>(
        &self,
        py: Python<'py>,
    ) -> (
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray1<f64>>,
    ) {
        let sim = &self.env.sim;
        let g = &sim.config.plant.geometry;
        let k = g.kinematics(&sim.state.pose);
        let anchors: Vec<f64> = g.anchors.iter().flat_map(|a| [a.x, a.y]).collect();
        let pts: Vec<f64> = (0..4)
            .flat_map(|i| {
                let b = g.anchors[i] + k.units[i] * k.lengths[i];
                [b.x, b.y]
            })
            .collect();
        let t = sim.plant.tensions(&sim.state);
        (
            Array2::from_shape_vec((4, 2), anchors)
                .expect("4x2")
                .into_pyarray(py),
            Array2::from_shape_vec((4, 2), pts)
                .expect("4x2")
                .into_pyarray(py),
            PyArray1::from_slice(py, t.as_slice()),
        )
    }

    /// Reference poses at `times` (n, 3).
    fn reference<'py>(
        &self,
        py: Python<'py>,
        times: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let ts = times.as_slice().map_err(|_| not_contiguous("times"))?;
        let flat: Vec<f64> = ts
            .iter()
            .flat_map(|&t| {
                let p = self.env.sim.trajectory.eval(t).pos;
                [p[0], p[1], p[2]]
            })
            .collect();
        Ok(Array2::from_shape_vec((ts.len(), 3), flat)
            .expect("n x 3")
            .into_pyarray(py))
    }

    /// Benchmark helper: `n` steps of a copy of this env with a constant
    /// action, entirely in Rust (resetting when an episode ends); wall seconds.
    fn _bench_steps(&self, py: Python<'_>, n: usize, action: Vec<f64>) -> PyResult<f64> {
        self.env.check_action(&action).map_err(to_py)?;
        let mut env = self.env.clone();
        let none = ResetOptions::default();
        let mut obs = vec![0f32; self.obs_dim()];
        py.detach(|| {
            let t0 = std::time::Instant::now();
            for _ in 0..n {
                let s = env.step(&action);
                env.observe(&mut obs);
                if s.terminated || s.truncated {
                    env.reset(&none)?;
                }
            }
            Ok(t0.elapsed().as_secs_f64())
        })
        .map_err(to_py)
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
        let f = py.import("cdpr_env._core")?.getattr("_env_from_bytes")?;
        Ok((f, (PyBytes::new(py, &bytes),)))
    }
}

#[pyfunction]
pub(super) fn _env_from_bytes(data: &[u8]) -> PyResult<CoreEnv> {
    let mut env: CableEnv = super::from_pickle(data)?;
    env.check_restored().map_err(to_py)?;
    Ok(CoreEnv { env })
}
