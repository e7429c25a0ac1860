//! N environments stepped by one call (`CoreBatch`), and the batched step
//! and bench shared with the spatial batch.

use super::env::{PyEnvConfig, PyResetOptions};
use super::*;

/// Batched steps of at least this many control periods (all envs together,
/// about a quarter of a second) watch for Ctrl-C while they run.
const WATCHED_STEP_PERIODS: u64 = 400_000;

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

/// N environments stepped by one call on a thread pool, writing into
/// caller-owned numpy buffers.
#[pyclass(module = "cdpr_env._core")]
pub(super) struct CoreBatch {
    b: BatchEnv,
    /// The caller's actions, copied before the GIL is released: another Python
    /// thread may write into that array while the workers run (kept between
    /// calls, so the copy allocates nothing after the first step).
    actions: Vec<f64>,
}

#[pymethods]
impl CoreBatch {
    #[new]
    #[pyo3(signature = (seeds, config, same_step=false, num_threads=0))]
    fn new(
        seeds: Vec<u64>,
        config: PyRef<'_, PyEnvConfig>,
        same_step: bool,
        num_threads: usize,
    ) -> PyResult<Self> {
        let cfg = config.cfg.clone();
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

    #[pyo3(signature = (obs, options=None))]
    fn reset(
        &mut self,
        py: Python<'_>,
        mut obs: PyReadwriteArray2<'_, f32>,
        options: Option<PyRef<'_, PyResetOptions>>,
    ) -> PyResult<()> {
        let opts = PyResetOptions::planar(options.as_deref())?;
        let o = obs.as_slice_mut().map_err(|_| not_contiguous("obs"))?;
        let b = &mut self.b;
        py.detach(|| b.reset(&opts, o)).map_err(to_py)
    }

    #[pyo3(signature = (index, obs, options=None))]
    fn reset_one(
        &mut self,
        index: usize,
        mut obs: PyReadwriteArray1<'_, f32>,
        options: Option<PyRef<'_, PyResetOptions>>,
    ) -> PyResult<()> {
        let opts = PyResetOptions::planar(options.as_deref())?;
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
