//! Many environments stepped by one call, in parallel, writing into buffers the
//! caller preallocated (no allocation per step). Each env owns its random
//! stream, so results do not depend on the thread count or on N.

use crate::env::{CableEnv, EnvConfig, ResetOptions, StepInfo};
use crate::error::{CdprError, Result};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// When a finished sub-env restarts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Autoreset {
    /// Gymnasium 1.x default: the step after the last one resets (its action is
    /// ignored, reward 0, not done).
    NextStep,
    /// stable-baselines3: reset inside the finishing step; the last observation
    /// goes to `final_obs`.
    SameStep,
}

/// Columns of the per-step info matrix, in order.
pub const INFO_COLUMNS: [&str; 17] = [
    "reward_tracking",
    "reward_tension",
    "reward_chatter",
    "reward_termination",
    "reward_vibration",
    "termination",
    "time",
    "min_tension",
    "max_tension",
    "mse_x",
    "mse_y",
    "mse_phi",
    "gain_Lambda",
    "gain_k",
    "gain_eps",
    "gain_Gamma",
    "gain_Kv",
];

/// Write a step info into an info row: the reward terms, termination and
/// time, the tensions, the per-axis squared errors `mse`, then the five
/// gains. Any struct with [`StepInfo`]'s field names will do (the spatial
/// env's too), so both envs share one layout.
#[macro_export]
macro_rules! write_info_row {
    ($info:expr, $row:expr) => {{
        let (info, row) = ($info, $row);
        row[..5].copy_from_slice(&[
            info.reward_tracking,
            info.reward_tension,
            info.reward_chatter,
            info.reward_termination,
            info.reward_vibration,
        ]);
        row[5] = info.termination as u8 as f64;
        row[6] = info.time;
        row[7] = info.min_tension;
        row[8] = info.max_tension;
        let n = info.mse.len();
        row[9..9 + n].copy_from_slice(&info.mse);
        row[9 + n..14 + n].copy_from_slice(&info.gains);
    }};
}

/// Write one env's step info into an info row.
pub fn info_row(info: &StepInfo, row: &mut [f64]) {
    crate::write_info_row!(info, row);
}

/// Output buffers of one batched step, each with one row per env.
pub struct StepBuffers<'a> {
    pub obs: &'a mut [f32],
    pub reward: &'a mut [f64],
    pub terminated: &'a mut [bool],
    pub truncated: &'a mut [bool],
    pub info: &'a mut [f64],
    /// Same-step mode only: the observation that ended the episode.
    pub final_obs: &'a mut [f32],
    pub has_final: &'a mut [bool],
}

/// Output buffers owned in one place, for Rust callers (benchmarks, tests).
pub struct OwnedBuffers {
    pub obs: Vec<f32>,
    pub reward: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    pub info: Vec<f64>,
    pub final_obs: Vec<f32>,
    pub has_final: Vec<bool>,
}

impl OwnedBuffers {
    /// Buffers for `n` envs with observations of length `obs_dim`.
    pub fn new(n: usize, obs_dim: usize) -> Self {
        Self::with_info(n, obs_dim, INFO_COLUMNS.len())
    }

    /// As [`Self::new`], with info rows of `info_width` columns.
    pub fn with_info(n: usize, obs_dim: usize, info_width: usize) -> Self {
        OwnedBuffers {
            obs: vec![0.0; n * obs_dim],
            reward: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            info: vec![0.0; n * info_width],
            final_obs: vec![0.0; n * obs_dim],
            has_final: vec![false; n],
        }
    }

    pub fn views(&mut self) -> StepBuffers<'_> {
        StepBuffers {
            obs: &mut self.obs,
            reward: &mut self.reward,
            terminated: &mut self.terminated,
            truncated: &mut self.truncated,
            info: &mut self.info,
            final_obs: &mut self.final_obs,
            has_final: &mut self.has_final,
        }
    }
}

/// What a batch needs of one environment (planar [`CableEnv`] or spatial
/// [`crate::robot_env::AnyRobotEnv`]).
pub trait AgentEnv: Clone + Send {
    /// Per-reset options.
    type Options: Default + Sync;
    /// Width of an info row.
    const INFO_WIDTH: usize;
    fn obs_dim(&self) -> usize;
    fn act_dim(&self) -> usize;
    /// Control periods per agent step.
    fn periods_per_step(&self) -> u32;
    fn seed(&mut self, seed: u64);
    fn reset(&mut self, opts: &Self::Options) -> Result<()>;
    fn check_action(&self, a: &[f64]) -> Result<()>;
    /// One agent step, looking at `stop` every 1024 control periods:
    /// `(reward, terminated, truncated)` and whether the step finished.
    fn step_until(&mut self, a: &[f64], stop: &AtomicBool) -> ((f64, bool, bool), bool);
    fn observe(&mut self, out: &mut [f32]);
    /// The last step's info row.
    fn info_row(&self, row: &mut [f64]);
}

impl AgentEnv for CableEnv {
    type Options = ResetOptions;
    const INFO_WIDTH: usize = INFO_COLUMNS.len();
    fn obs_dim(&self) -> usize {
        self.cfg.obs_dim()
    }
    fn act_dim(&self) -> usize {
        self.cfg.action_mode.dim()
    }
    fn periods_per_step(&self) -> u32 {
        self.cfg.periods_per_step
    }
    fn seed(&mut self, seed: u64) {
        CableEnv::seed(self, seed)
    }
    fn reset(&mut self, opts: &ResetOptions) -> Result<()> {
        CableEnv::reset(self, opts)
    }
    fn check_action(&self, a: &[f64]) -> Result<()> {
        CableEnv::check_action(self, a)
    }
    fn step_until(&mut self, a: &[f64], stop: &AtomicBool) -> ((f64, bool, bool), bool) {
        let (s, finished) = CableEnv::step_until(self, a, stop);
        ((s.reward, s.terminated, s.truncated), finished)
    }
    fn observe(&mut self, out: &mut [f32]) {
        CableEnv::observe(self, out)
    }
    fn info_row(&self, row: &mut [f64]) {
        info_row(self.last_info(), row)
    }
}

pub struct BatchEnv<E: AgentEnv = CableEnv> {
    pub envs: Vec<E>,
    needs_reset: Vec<bool>,
    mode: Autoreset,
    pool: Arc<rayon::ThreadPool>,
    /// Threads asked for (0 = all cores), to rebuild the pool after a fork.
    threads: usize,
    /// Process that built `pool`. A child forked from it has the pool's memory
    /// but none of its threads: installing work there would wait forever.
    pool_pid: u32,
    obs_dim: usize,
    act_dim: usize,
    /// A step was stopped part-way ([`BatchEnv::step_until`]): the envs are
    /// mid-step until the next [`BatchEnv::reset`].
    interrupted: bool,
}

fn build_pool(threads: usize) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| CdprError::invalid("num_threads", e.to_string()))
}

impl BatchEnv<CableEnv> {
    /// `n` envs seeded with `seeds[i]`, stepped on `threads` threads (0 = all cores).
    pub fn new(cfg: EnvConfig, seeds: &[u64], mode: Autoreset, threads: usize) -> Result<Self> {
        let envs = seeds
            .iter()
            .map(|&s| CableEnv::new(cfg.clone(), s))
            .collect::<Result<Vec<_>>>()?;
        Self::from_envs(envs, mode, threads)
    }
}

impl<E: AgentEnv + Sync> BatchEnv<E> {
    /// A batch of `envs` (each seeded and reset already), stepped on
    /// `threads` threads (0 = all cores).
    pub fn from_envs(envs: Vec<E>, mode: Autoreset, threads: usize) -> Result<Self> {
        if envs.is_empty() {
            return Err(CdprError::invalid("num_envs", "must be at least 1"));
        }
        let pool = build_pool(threads)?;
        let (obs_dim, act_dim) = (envs[0].obs_dim(), envs[0].act_dim());
        Ok(BatchEnv {
            needs_reset: vec![false; envs.len()],
            envs,
            mode,
            pool: Arc::new(pool),
            threads,
            pool_pid: std::process::id(),
            obs_dim,
            act_dim,
            interrupted: false,
        })
    }

    /// Control periods one step of every env simulates together.
    pub fn periods_per_step(&self) -> u64 {
        self.envs
            .iter()
            .map(|e| u64::from(e.periods_per_step()))
            .sum()
    }

    /// The thread pool, rebuilt first if this process is a fork of the one
    /// that built it (the parent's pool threads do not exist in the child).
    fn live_pool(&mut self) -> Result<Arc<rayon::ThreadPool>> {
        let pid = std::process::id();
        if pid != self.pool_pid {
            let stale = std::mem::replace(&mut self.pool, Arc::new(build_pool(self.threads)?));
            // Dropping it would signal threads that only exist in the parent.
            std::mem::forget(stale);
            self.pool_pid = pid;
        }
        Ok(self.pool.clone())
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    pub fn dims(&self) -> (usize, usize) {
        (self.obs_dim, self.act_dim)
    }

    fn check_rows(&self, name: &str, got: usize, width: usize) -> Result<()> {
        if got != self.len() * width {
            return Err(CdprError::WrongLength {
                name: name.into(),
                expected: format!("{} x {}", self.len(), width),
                got,
            });
        }
        Ok(())
    }

    /// Restart env `i`'s random stream with `seeds[i]` (all envs).
    pub fn seed(&mut self, seeds: &[u64]) -> Result<()> {
        self.check_rows("seeds", seeds.len(), 1)?;
        for (e, &s) in self.envs.iter_mut().zip(seeds) {
            e.seed(s);
        }
        Ok(())
    }

    /// Reset every env with the same options; observations into `obs`.
    pub fn reset(&mut self, opts: &E::Options, obs: &mut [f32]) -> Result<()> {
        self.check_rows("obs", obs.len(), self.obs_dim)?;
        let d = self.obs_dim;
        let pool = self.live_pool()?;
        // On copies: if any env refuses (options valid for one drawn plant but
        // not another), no env and no random stream has moved.
        let mut envs = self.envs.clone();
        pool.install(|| {
            envs.par_iter_mut()
                .zip(obs.par_chunks_mut(d))
                .try_for_each(|(e, o)| {
                    e.reset(opts)?;
                    e.observe(o);
                    Ok(())
                })
        })?;
        self.envs = envs;
        self.needs_reset.iter_mut().for_each(|r| *r = false);
        self.interrupted = false;
        Ok(())
    }

    /// Reset env `i` alone.
    pub fn reset_one(&mut self, i: usize, opts: &E::Options, obs: &mut [f32]) -> Result<()> {
        let e = self
            .envs
            .get_mut(i)
            .ok_or_else(|| CdprError::invalid("index", format!("{i} is out of range")))?;
        e.reset(opts)?;
        e.observe(obs);
        self.needs_reset[i] = false;
        Ok(())
    }

    /// Step every env with its row of `actions`. All actions are checked before
    /// any env moves, so a refused batch changes nothing.
    pub fn step(&mut self, actions: &[f64], out: StepBuffers<'_>) -> Result<()> {
        static NEVER: AtomicBool = AtomicBool::new(false);
        self.step_until(actions, out, &NEVER).map(|_| ())
    }

    /// As [`Self::step`], giving up soon after `stop` is set (every env looks
    /// at it every 1024 control periods): then `Ok(false)`, the outputs are
    /// not meaningful and every step is refused until [`Self::reset`].
    pub fn step_until(
        &mut self,
        actions: &[f64],
        out: StepBuffers<'_>,
        stop: &AtomicBool,
    ) -> Result<bool> {
        if self.interrupted {
            return Err(CdprError::invalid(
                "step",
                "the previous step was interrupted before every sub-env finished it; call reset() first",
            ));
        }
        let (d, a) = (self.obs_dim, self.act_dim);
        self.check_rows("actions", actions.len(), a)?;
        self.check_rows("obs", out.obs.len(), d)?;
        self.check_rows("final_obs", out.final_obs.len(), d)?;
        self.check_rows("reward", out.reward.len(), 1)?;
        self.check_rows("terminated", out.terminated.len(), 1)?;
        self.check_rows("truncated", out.truncated.len(), 1)?;
        self.check_rows("has_final", out.has_final.len(), 1)?;
        self.check_rows("info", out.info.len(), E::INFO_WIDTH)?;
        for (i, (e, act)) in self.envs.iter().zip(actions.chunks(a)).enumerate() {
            e.check_action(act).map_err(|err| match err {
                CdprError::InvalidParameter { name, reason } => CdprError::InvalidParameter {
                    name: format!("actions[{i}]: {name}"),
                    reason,
                },
                other => other,
            })?;
        }
        let mode = self.mode;
        let nc = E::INFO_WIDTH;
        let none = E::Options::default();
        let work =
            |(e, needs, act, obs, fin, rew, term, trunc, has, info): Slot<'_, E>| -> Result<()> {
                *has = false;
                if *needs {
                    e.reset(&none)?;
                    e.observe(obs);
                    *needs = false;
                    *rew = 0.0;
                    *term = false;
                    *trunc = false;
                    e.info_row(info);
                    return Ok(());
                }
                let ((reward, terminated, truncated), finished) = e.step_until(act, stop);
                if !finished {
                    return Ok(());
                }
                e.observe(obs);
                *rew = reward;
                *term = terminated;
                *trunc = truncated;
                e.info_row(info);
                if terminated || truncated {
                    match mode {
                        Autoreset::NextStep => *needs = true,
                        Autoreset::SameStep => {
                            fin.copy_from_slice(obs);
                            *has = true;
                            e.reset(&none)?;
                            e.observe(obs);
                        }
                    }
                }
                Ok(())
            };
        let pool = self.live_pool()?;
        let envs = &mut self.envs;
        let resets = &mut self.needs_reset;
        let done = if envs.len() < PARALLEL_FROM || pool.current_num_threads() == 1 {
            // Waking a pool costs more than a few envs' work; the result is the same.
            envs.iter_mut()
                .zip(resets.iter_mut())
                .zip(actions.chunks(a))
                .zip(out.obs.chunks_mut(d))
                .zip(out.final_obs.chunks_mut(d))
                .zip(out.reward.iter_mut())
                .zip(out.terminated.iter_mut())
                .zip(out.truncated.iter_mut())
                .zip(out.has_final.iter_mut())
                .zip(out.info.chunks_mut(nc))
                .try_for_each(
                    |(((((((((e, n), act), obs), fin), rew), term), trunc), has), info)| {
                        work((e, n, act, obs, fin, rew, term, trunc, has, info))
                    },
                )
        } else {
            pool.install(|| {
                (
                    envs.par_iter_mut(),
                    resets.par_iter_mut(),
                    actions.par_chunks(a),
                    out.obs.par_chunks_mut(d),
                    out.final_obs.par_chunks_mut(d),
                    out.reward.par_iter_mut(),
                    out.terminated.par_iter_mut(),
                    out.truncated.par_iter_mut(),
                    out.has_final.par_iter_mut(),
                    out.info.par_chunks_mut(nc),
                )
                    .into_par_iter()
                    .try_for_each(work)
            })
        };
        done?;
        if stop.load(Ordering::Relaxed) {
            // Some envs may have finished their step, others not: none of
            // the outputs describes a whole batched step.
            self.interrupted = true;
            return Ok(false);
        }
        Ok(true)
    }
}

/// One env's share of a batched step: the env, its reset flag, its action and
/// its rows of the output buffers.
type Slot<'a, E> = (
    &'a mut E,
    &'a mut bool,
    &'a [f64],
    &'a mut [f32],
    &'a mut [f32],
    &'a mut f64,
    &'a mut bool,
    &'a mut bool,
    &'a mut bool,
    &'a mut [f64],
);

/// Batches smaller than this step on the calling thread.
const PARALLEL_FROM: usize = 4;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{ActionMode, Task};

    fn run(n: usize, threads: usize, steps: usize) -> Vec<f32> {
        let mut cfg = EnvConfig::paper(ActionMode::Gains, Task::Random);
        cfg.randomize_plant = true;
        cfg.max_steps = 7; // exercise autoreset
        let seeds: Vec<u64> = (0..n as u64).collect();
        let mut b = BatchEnv::new(cfg, &seeds, Autoreset::NextStep, threads).unwrap();
        let (d, a) = b.dims();
        let mut out = OwnedBuffers::new(n, d);
        b.reset(&ResetOptions::default(), &mut out.obs).unwrap();
        let mut trace = Vec::new();
        for k in 0..steps {
            let act: Vec<f64> = (0..n * a)
                .map(|j| ((j + k) % 7) as f64 / 3.5 - 1.0)
                .collect();
            b.step(&act, out.views()).unwrap();
            trace.extend_from_slice(&out.obs[..d]);
            trace.push(out.reward[0] as f32);
        }
        trace
    }

    #[test]
    fn a_stopped_step_is_refused_until_reset() {
        let cfg = EnvConfig::paper(ActionMode::Gains, Task::Random);
        let mut b = BatchEnv::new(cfg, &[1, 2, 3], Autoreset::NextStep, 1).unwrap();
        let (d, a) = b.dims();
        let mut out = OwnedBuffers::new(3, d);
        b.seed(&[1, 2, 3]).unwrap();
        b.reset(&ResetOptions::default(), &mut out.obs).unwrap();
        let fresh = out.obs.clone();
        let act = vec![0.0; 3 * a];
        let stop = AtomicBool::new(true);
        assert!(!b.step_until(&act, out.views(), &stop).unwrap());
        let e = b.step(&act, out.views()).unwrap_err();
        assert!(e.to_string().contains("reset()"), "{e}");
        b.seed(&[1, 2, 3]).unwrap();
        b.reset(&ResetOptions::default(), &mut out.obs).unwrap();
        assert_eq!(out.obs, fresh);
        let go = AtomicBool::new(false);
        assert!(b.step_until(&act, out.views(), &go).unwrap());
    }

    #[test]
    fn thread_count_does_not_change_results() {
        assert_eq!(run(5, 1, 12), run(5, 2, 12));
        // Env 0 is the same whether it has 4 neighbours or none.
        assert_eq!(run(5, 2, 12), run(1, 1, 12));
    }
}
