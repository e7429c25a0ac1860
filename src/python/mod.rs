//! Thin PyO3 binding: extract inputs, release the GIL for the work, wrap outputs.

mod robot;
mod spatial_env;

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

/// Batched steps of at least this many control periods (all envs together,
/// about a quarter of a second) watch for Ctrl-C while they run.
const WATCHED_STEP_PERIODS: u64 = 400_000;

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
#[pyo3(signature = (controller, trajectory, duration, stiffness, settings=Vec::new(), trajectory_params=HashMap::new(), progress=None))]
#[allow(clippy::too_many_arguments)]
fn simulate<'py>(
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
fn initial_condition<'py>(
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
fn hold_spectral_radius(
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
fn gain_bounds(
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

/// Bytes of one environment's state in the batched core (it owns no heap memory).
#[pyfunction]
fn env_size_bytes() -> usize {
    std::mem::size_of::<CableEnv>()
}

/// Every parameter name accepted in `settings`.
/// Every planar parameter with its paper-mode default (Case A stiffness),
/// unit, range and meaning: `[(name, default, unit, range, meaning)]`.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn parameter_table() -> PyResult<
    Vec<(
        &'static str,
        Vec<f64>,
        &'static str,
        &'static str,
        &'static str,
    )>,
> {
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

#[pyfunction]
fn parameter_names() -> Vec<&'static str> {
    PARAMETER_NAMES.to_vec()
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

/// Constructor arguments of the RL env, shared by the single and batched cores.
#[allow(clippy::too_many_arguments)]
fn env_config(
    action_mode: &str,
    task: &str,
    randomize_plant: bool,
    stiffness: Option<f64>,
    agent_dt: f64,
    episode_seconds: f64,
    obs_noise: f64,
    disturbance: f64,
    settings: &[(String, Vec<f64>)],
    env_settings: &[(String, Vec<f64>)],
    controller: &str,
) -> PyResult<EnvConfig> {
    let mode = ActionMode::from_name(action_mode).map_err(to_py)?;
    let task = Task::from_name(task).map_err(to_py)?;
    let mut cfg = EnvConfig::paper(mode, task);
    cfg.controller = ControllerKind::from_name(controller).map_err(to_py)?;
    for (name, v) in settings {
        cfg.base.set(name, v).map_err(to_py)?;
    }
    cfg.base.validate().map_err(to_py)?;
    let cdt = cfg.base.control_dt;
    cfg.periods_per_step = whole("agent_dt", agent_dt, cdt)?;
    cfg.max_steps = whole(
        "episode_seconds",
        episode_seconds,
        cfg.periods_per_step as f64 * cdt,
    )?;
    cfg.randomize_plant = randomize_plant;
    cfg.stiffness = stiffness;
    cfg.obs_noise = obs_noise;
    cfg.disturbance = disturbance;
    for (name, v) in env_settings {
        cfg.set(name, v).map_err(to_py)?;
    }
    cfg.validate().map_err(to_py)?;
    Ok(cfg)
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

/// A batched step's output arrays, in the order `step` takes them.
pub(crate) type StepArrays<'a> = (
    PyReadwriteArray2<'a, f32>,
    PyReadwriteArray1<'a, f64>,
    PyReadwriteArray1<'a, bool>,
    PyReadwriteArray1<'a, bool>,
    PyReadwriteArray2<'a, f64>,
    PyReadwriteArray2<'a, f32>,
    PyReadwriteArray1<'a, bool>,
);

/// One batched step of any batch into the caller's arrays. The actions are
/// copied into `store` before the GIL is released: another Python thread may
/// write into that array while the workers run (kept between calls, so the
/// copy allocates nothing after the first step).
pub(crate) fn batch_step<E: crate::batch::AgentEnv + Sync>(
    py: Python<'_>,
    b: &mut BatchEnv<E>,
    store: &mut Vec<f64>,
    actions: PyReadonlyArray2<'_, f64>,
    arrays: StepArrays<'_>,
) -> PyResult<()> {
    let (
        mut obs,
        mut reward,
        mut terminated,
        mut truncated,
        mut info,
        mut final_obs,
        mut has_final,
    ) = arrays;
    let a = actions.as_slice().map_err(|_| not_contiguous("actions"))?;
    store.clear();
    store.extend_from_slice(a);
    let out = StepBuffers {
        obs: obs.as_slice_mut().map_err(|_| not_contiguous("obs"))?,
        reward: reward
            .as_slice_mut()
            .map_err(|_| not_contiguous("reward"))?,
        terminated: terminated
            .as_slice_mut()
            .map_err(|_| not_contiguous("terminated"))?,
        truncated: truncated
            .as_slice_mut()
            .map_err(|_| not_contiguous("truncated"))?,
        info: info.as_slice_mut().map_err(|_| not_contiguous("info"))?,
        final_obs: final_obs
            .as_slice_mut()
            .map_err(|_| not_contiguous("final_obs"))?,
        has_final: has_final
            .as_slice_mut()
            .map_err(|_| not_contiguous("has_final"))?,
    };
    let a = &*store;
    if b.periods_per_step() < WATCHED_STEP_PERIODS {
        return py.detach(|| b.step(a, out)).map_err(to_py);
    }
    // A long step runs on a helper thread while this one looks for
    // Ctrl-C every 20 ms, so that an interrupt stops it within a fraction
    // of a second (the envs are then to be reset).
    let stop = AtomicBool::new(false);
    let mut signal: Option<PyErr> = None;
    let done = py.detach(|| {
        std::thread::scope(|scope| {
            let h = scope.spawn(|| b.step_until(a, out, &stop));
            while !h.is_finished() {
                std::thread::sleep(std::time::Duration::from_millis(20));
                if signal.is_none() {
                    if let Err(e) = Python::attach(|py| py.check_signals()) {
                        signal = Some(e);
                        stop.store(true, Ordering::Relaxed);
                    }
                }
            }
            h.join().unwrap_or_else(|p| std::panic::resume_unwind(p))
        })
    });
    match (signal, done) {
        (Some(e), _) => Err(e),
        (None, r) => r.map(|_| ()).map_err(to_py),
    }
}

/// `steps` batched steps with zero actions into internal buffers; wall
/// seconds. The GIL is taken back every few steps (outside the timed part)
/// so that Ctrl-C stops a long run.
pub(crate) fn batch_bench<E: crate::batch::AgentEnv + Sync>(
    py: Python<'_>,
    b: &mut BatchEnv<E>,
    steps: usize,
) -> PyResult<f64> {
    let (n, (d, a)) = (b.len(), b.dims());
    let mut out = crate::batch::OwnedBuffers::with_info(n, d, E::INFO_WIDTH);
    let act = vec![0.0; n * a];
    // About 2e5 env-steps between signal checks.
    let chunk = (200_000 / n.max(1)).max(1);
    let mut total = 0.0;
    let mut done = 0;
    while done < steps {
        let k = chunk.min(steps - done);
        total += py
            .detach(|| {
                let t0 = std::time::Instant::now();
                for _ in 0..k {
                    b.step(&act, out.views())?;
                }
                Ok(t0.elapsed().as_secs_f64())
            })
            .map_err(to_py)?;
        py.check_signals()?;
        done += k;
    }
    Ok(total)
}

/// One RL environment (the closed loop plus the task); see `cdpr_env.env`.
#[pyclass(module = "cdpr_env._core")]
#[derive(Clone)]
struct CoreEnv {
    env: CableEnv,
}

#[pymethods]
impl CoreEnv {
    #[new]
    #[pyo3(signature = (action_mode="gains", task="case_a", randomize_plant=false, stiffness=None,
        agent_dt=0.02, episode_seconds=10.0, obs_noise=0.0, disturbance=0.0, settings=Vec::new(), seed=0, env_settings=Vec::new(),
        controller="composite"))]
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
        seed: u64,
        env_settings: Vec<(String, Vec<f64>)>,
        controller: &str,
    ) -> PyResult<Self> {
        let cfg = env_config(
            action_mode,
            task,
            randomize_plant,
            stiffness,
            agent_dt,
            episode_seconds,
            obs_noise,
            disturbance,
            &settings,
            &env_settings,
            controller,
        )?;
        Ok(CoreEnv {
            env: CableEnv::new(cfg, seed).map_err(to_py)?,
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

    #[pyo3(signature = (task=None, trajectory=None, trajectory_params=HashMap::new(), stiffness=None, settings=Vec::new()))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        task: Option<&str>,
        trajectory: Option<&str>,
        trajectory_params: HashMap<String, Vec<f64>>,
        stiffness: Option<f64>,
        settings: Vec<(String, Vec<f64>)>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let opts = reset_options(task, trajectory, &trajectory_params, stiffness, settings)?;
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
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f32>>,
        f64,
        bool,
        bool,
        Bound<'py, PyDict>,
    )> {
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
        let info = PyDict::new(py);
        let gains = PyDict::new(py);
        // Every column flat (as the vector envs report them), the gains also
        // as a dict.
        for (name, v) in INFO_COLUMNS.iter().zip(row) {
            if *name == "termination" {
                info.set_item(PyString::intern(py, name), s.termination as u8)?;
                continue;
            }
            info.set_item(PyString::intern(py, name), v)?;
            if let Some(g) = name.strip_prefix("gain_") {
                gains.set_item(PyString::intern(py, g), v)?;
            }
        }
        info.set_item(
            pyo3::intern!(py, "termination_reason"),
            PyString::intern(py, s.termination.name()),
        )?;
        info.set_item(pyo3::intern!(py, "gains"), gains)?;
        Ok((
            PyArray1::from_slice(py, &obs[..n]),
            s.reward,
            s.terminated,
            s.truncated,
            info,
        ))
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
        let bytes = bincode::serialize(&self.env)
            .map_err(|e| CdprError::new_err(format!("cannot pickle the env: {e}")))?;
        let f = py.import("cdpr_env._core")?.getattr("_env_from_bytes")?;
        Ok((f, (PyBytes::new(py, &bytes),)))
    }
}

#[pyfunction]
fn _env_from_bytes(data: &[u8]) -> PyResult<CoreEnv> {
    let mut env: CableEnv = bincode::deserialize(data)
        .map_err(|e| CdprError::new_err(format!("cannot unpickle the env: {e}")))?;
    env.check_restored().map_err(to_py)?;
    Ok(CoreEnv { env })
}

/// N environments stepped by one call on a thread pool, writing into
/// caller-owned numpy buffers.
#[pyclass(module = "cdpr_env._core")]
struct CoreBatch {
    b: BatchEnv,
    /// The caller's actions, copied before the GIL is released: another Python
    /// thread may write into that array while the workers run (kept between
    /// calls, so the copy allocates nothing after the first step).
    actions: Vec<f64>,
}

#[pymethods]
impl CoreBatch {
    #[new]
    #[pyo3(signature = (seeds, action_mode="gains", task="case_a", randomize_plant=false, stiffness=None,
        agent_dt=0.02, episode_seconds=10.0, obs_noise=0.0, disturbance=0.0, settings=Vec::new(),
        same_step=false, num_threads=0, env_settings=Vec::new(), controller="composite"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        seeds: Vec<u64>,
        action_mode: &str,
        task: &str,
        randomize_plant: bool,
        stiffness: Option<f64>,
        agent_dt: f64,
        episode_seconds: f64,
        obs_noise: f64,
        disturbance: f64,
        settings: Vec<(String, Vec<f64>)>,
        same_step: bool,
        num_threads: usize,
        env_settings: Vec<(String, Vec<f64>)>,
        controller: &str,
    ) -> PyResult<Self> {
        let cfg = env_config(
            action_mode,
            task,
            randomize_plant,
            stiffness,
            agent_dt,
            episode_seconds,
            obs_noise,
            disturbance,
            &settings,
            &env_settings,
            controller,
        )?;
        let mode = if same_step {
            Autoreset::SameStep
        } else {
            Autoreset::NextStep
        };
        Ok(CoreBatch {
            b: BatchEnv::new(cfg, &seeds, mode, num_threads).map_err(to_py)?,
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

    #[pyo3(signature = (obs, task=None, trajectory=None, trajectory_params=HashMap::new(), stiffness=None, settings=Vec::new()))]
    #[allow(clippy::too_many_arguments)]
    fn reset(
        &mut self,
        py: Python<'_>,
        mut obs: PyReadwriteArray2<'_, f32>,
        task: Option<&str>,
        trajectory: Option<&str>,
        trajectory_params: HashMap<String, Vec<f64>>,
        stiffness: Option<f64>,
        settings: Vec<(String, Vec<f64>)>,
    ) -> PyResult<()> {
        let opts = reset_options(task, trajectory, &trajectory_params, stiffness, settings)?;
        let o = obs.as_slice_mut().map_err(|_| not_contiguous("obs"))?;
        let b = &mut self.b;
        py.detach(|| b.reset(&opts, o)).map_err(to_py)
    }

    #[pyo3(signature = (index, obs, task=None, trajectory=None, trajectory_params=HashMap::new(), stiffness=None, settings=Vec::new()))]
    #[allow(clippy::too_many_arguments)]
    fn reset_one(
        &mut self,
        index: usize,
        mut obs: PyReadwriteArray1<'_, f32>,
        task: Option<&str>,
        trajectory: Option<&str>,
        trajectory_params: HashMap<String, Vec<f64>>,
        stiffness: Option<f64>,
        settings: Vec<(String, Vec<f64>)>,
    ) -> PyResult<()> {
        let opts = reset_options(task, trajectory, &trajectory_params, stiffness, settings)?;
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

    /// Benchmark helper: `steps` batched steps with zero actions, entirely in
    /// Rust into internal buffers; wall seconds.
    fn _bench(&mut self, py: Python<'_>, steps: usize) -> PyResult<f64> {
        batch_bench(py, &mut self.b, steps)
    }

    /// Every sub-env's episode plant, `(n, 6)` in the order of
    /// `PLANT_NAMES`, into `out`.
    fn episode_plants(&self, mut out: PyReadwriteArray2<'_, f64>) -> PyResult<()> {
        let o = out.as_slice_mut().map_err(|_| not_contiguous("out"))?;
        let w = CableEnv::PLANT_NAMES.len();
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

    /// Every sub-env's gains in force, `(n, 5)` in the order of `GAIN_NAMES`,
    /// into `out`.
    fn current_gains(&self, mut out: PyReadwriteArray2<'_, f64>) -> PyResult<()> {
        let o = out.as_slice_mut().map_err(|_| not_contiguous("out"))?;
        if o.len() != self.b.len() * GAIN_NAMES.len() {
            return Err(InvalidParameterError::new_err(format!(
                "invalid value for parameter 'out': expected {} x {} entries",
                self.b.len(),
                GAIN_NAMES.len()
            )));
        }
        for (row, e) in o.chunks_exact_mut(GAIN_NAMES.len()).zip(&self.b.envs) {
            row.copy_from_slice(&e.applied_gains());
        }
        Ok(())
    }

    /// State of sub-env `index` (14,).
    fn state<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let e = self.b.envs.get(index).ok_or_else(|| {
            InvalidParameterError::new_err(format!(
                "invalid value for parameter 'index': {index} is out of range"
            ))
        })?;
        Ok(PyArray1::from_slice(py, &e.sim.state.to_array()))
    }

    /// A standalone copy of sub-env `index`.
    fn env(&self, index: usize) -> PyResult<CoreEnv> {
        let e = self.b.envs.get(index).ok_or_else(|| {
            InvalidParameterError::new_err(format!(
                "invalid value for parameter 'index': {index} is out of range"
            ))
        })?;
        Ok(CoreEnv { env: e.clone() })
    }
}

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
    m.add_function(wrap_pyfunction!(robot::spatial_simulate, m)?)?;
    m.add_function(wrap_pyfunction!(robot::planar_settings, m)?)?;
    m.add_function(wrap_pyfunction!(robot::workspace, m)?)?;
    m.add_function(wrap_pyfunction!(robot::spatial_parameter_names, m)?)?;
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
