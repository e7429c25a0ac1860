//! The reinforcement-learning task around the closed loop: one agent step runs
//! several 1 kHz control periods of the composite controller, whose gains the
//! agent schedules (or to whose Cartesian force it adds a bounded residual).
//! The stability-backed controller, its fast term and its internal-force step
//! stay in the loop whatever the action.

use crate::control::ControllerKind;
use crate::error::{CdprError, Result};
use crate::geometry::{wrench_closure, Pose};
use crate::params::{Gains, SimConfig};
use crate::rng::Rng;
use crate::sim::Simulation;
use crate::trajectory::Trajectory;
use serde::{Deserialize, Serialize};

/// What the action means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ActionMode {
    /// 5 entries in `[-1, 1]`: log-scale multipliers of `Lambda, k, eps, Gamma, Kv`.
    Gains,
    /// 3 entries in `[-1, 1]`: a Cartesian correction added to `F`.
    Residual,
}

impl ActionMode {
    /// A residual an env of this mode can hold (a restored one's check): an
    /// action in `[-1, 1]` times `scale` in residual mode (exact: rounding
    /// keeps `|a s| <= |s|`), none in gain mode.
    pub fn holds_residual(self, residual: &[f64], scale: &[f64]) -> bool {
        match self {
            ActionMode::Residual => {
                residual.len() == scale.len()
                    && residual.iter().zip(scale).all(|(r, s)| r.abs() <= s.abs())
            }
            ActionMode::Gains => residual.iter().all(|&r| r == 0.0),
        }
    }

    pub fn from_name(name: &str) -> Result<Self> {
        match name {
            "gains" => Ok(ActionMode::Gains),
            "residual" => Ok(ActionMode::Residual),
            _ => Err(CdprError::UnknownChoice {
                what: "action_mode".into(),
                name: name.into(),
                expected: "gains, residual".into(),
            }),
        }
    }
    pub fn dim(&self) -> usize {
        match self {
            ActionMode::Gains => 5,
            ActionMode::Residual => 3,
        }
    }
}

/// Which references an episode tracks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Task {
    CaseA,
    CaseB,
    /// Circles, Lissajous curves and minimum-jerk moves drawn inside the
    /// wrench-closure workspace.
    Random,
}

impl Task {
    pub fn from_name(name: &str) -> Result<Self> {
        match name {
            "case_a" => Ok(Task::CaseA),
            "case_b" => Ok(Task::CaseB),
            "random" => Ok(Task::Random),
            _ => Err(CdprError::UnknownChoice {
                what: "task".into(),
                name: name.into(),
                expected: "case_a, case_b, random".into(),
            }),
        }
    }
    /// The paper's stiffness for the case (N/m); 1e4 for random references.
    pub fn default_stiffness(&self) -> f64 {
        match self {
            Task::CaseA => 1000.0,
            _ => 10000.0,
        }
    }
}

/// Why an episode terminated.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Termination {
    #[default]
    None = 0,
    Diverged = 1,
    Slack = 2,
    LeftWorkspace = 3,
}

impl Termination {
    /// Every reason, in code order (`termination` in the info is the index).
    pub const ALL: [Termination; 4] = [
        Termination::None,
        Termination::Diverged,
        Termination::Slack,
        Termination::LeftWorkspace,
    ];

    pub fn name(&self) -> &'static str {
        match self {
            Termination::None => "",
            Termination::Diverged => "diverged",
            Termination::Slack => "cable_slack",
            Termination::LeftWorkspace => "left_workspace",
        }
    }
}

/// Names of the gain groups scaled by a `gains` action, in order.
pub const GAIN_NAMES: [&str; 5] = ["Lambda", "k", "eps", "Gamma", "Kv"];

const OBS_BASE: usize = 26;
/// Entries v1 adds: `log10(K / 1e4)` of the episode's nominal stiffness and the
/// episode's phase `t / episode_seconds`.
const OBS_V1_EXTRA: usize = 2;
/// Longest observation of any mode and version.
pub const OBS_MAX: usize = OBS_BASE + OBS_V1_EXTRA + 5;
/// Observations are scaled to order one and clipped to `[-OBS_CLIP, OBS_CLIP]`.
pub const OBS_CLIP: f32 = 10.0;

/// Largest reward weight, and largest termination penalty: every reward stays finite.
pub const MAX_WEIGHT: f64 = 1e6;
pub const MAX_PENALTY: f64 = 1e9;

/// Most control periods per agent step (100 s at 1 kHz): one `step` call's cost.
pub const MAX_PERIODS_PER_STEP: u32 = 100_000;

/// Control periods between looks at a step's stop flag ([`CableEnv::step_until`]).
const STOP_CHECK_PERIODS: usize = 1024;

/// A stop flag nobody sets, for steps that run to the end.
static NEVER: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Largest observation-noise std (m, rad): 1 m is 100 times the error scale.
pub const OBS_NOISE_LIMIT: f64 = 1.0;

/// Every setting of the task (see the Python env's docstring for the table).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EnvConfig {
    pub action_mode: ActionMode,
    pub task: Task,
    pub randomize_plant: bool,
    /// Cable stiffness (N/m); `None` takes the task's.
    pub stiffness: Option<f64>,
    /// Control periods per agent step (`agent_dt / control_dt`).
    pub periods_per_step: u32,
    /// Agent steps per episode (`episode_seconds / agent_dt`).
    pub max_steps: u32,
    /// Std of Gaussian noise on the observed pose error (m, rad); rates get 10x.
    pub obs_noise: f64,
    /// Magnitude of a constant external force drawn per episode (N); its moment
    /// is up to `0.05 m` times that.
    pub disturbance: f64,
    /// Largest multiplier (and 1/smallest) of each gain group at action +-1.
    pub gain_range: [f64; 5],
    /// Largest change of a gain action entry per agent step (action units).
    pub gain_rate: f64,
    /// Residual force at action +-1 (drum-side units of `F`, N m).
    pub residual_scale: Pose,
    /// Weight of the tension-margin cost.
    pub w_tension: f64,
    /// Weight of the action-change (chatter) cost.
    pub w_chatter: f64,
    /// Penalty per remaining agent step on termination.
    pub termination_penalty: f64,
    /// A cable slack longer than this (s) ends the episode.
    pub slack_limit_s: f64,
    /// Margin (m) inside the anchors' box that the platform must keep.
    pub workspace_margin: f64,
    /// Paper-mode simulation settings plus user overrides.
    pub base: SimConfig,
    /// v1: map gain actions onto the certified set (docs/certified_gains.md).
    pub certified: bool,
    /// v1: stiffness drawn log-uniformly in this range (N/m) with a randomised
    /// plant, instead of the task's stiffness times `logU[0.5, 2]`.
    pub stiffness_range: Option<(f64, f64)>,
    /// Weight of the tension cost above `t_max` (v1).
    pub w_overload: f64,
    /// Tension above which `w_overload` charges (N).
    pub t_max: f64,
    /// Weight of the cable-vibration cost (v1).
    pub w_vibration: f64,
    /// Termination penalty scaled by the steps left (v0) or fixed (v1).
    pub penalty_per_step_left: bool,
    /// Observation layout: 0 (v0: hard clip), 1 (v1: stiffness and phase
    /// entries, rates rescaled, smooth squashing instead of the clip) or 2
    /// (v3: v1's with its physical entries, 0-25, through `symlog`).
    pub obs_version: u8,
    /// Controller in the loop. Gain actions scale the composite law's gains,
    /// so `gains` mode needs [`ControllerKind::Composite`]; the others (the
    /// paper's baselines) run under `residual` actions.
    pub controller: ControllerKind,
    /// Half-width of the uniform perturbation of the initial pose (m for x and
    /// y, rad for phi; 0: start at the origin). The platform starts at rest,
    /// balanced at the perturbed pose; the draws come after every other draw
    /// of the reset, so 0 leaves the episode stream as it was.
    pub reset_noise_scale: f64,
    /// With `randomize_plant`: uniform ranges `(lo, hi)` of the simulated
    /// plant's `m` (kg), `Iz` (kg m^2), `Im` (kg m^2), anchor box width `xA`
    /// and height `yA` (m), in the order of [`PLANT_RANGE_NAMES`].
    pub plant_ranges: [(f64, f64); 5],
    /// Random-task reference families that may be drawn (circle, Lissajous
    /// curve, minimum-jerk move), each equally likely.
    pub reference_families: [bool; 3],
    /// Raise the internal-force floor with the platform's speed to cover the
    /// fast term's error under the plant box's anchor error
    /// ([`planar_floor_rate`]).
    pub fast_term_floor: bool,
    /// Limit how fast the internal force may fall, at a rate set once per
    /// episode from the gains the agent can reach, so that its release does
    /// not ring the cables' common mode into slack.
    #[serde(default)]
    pub release_limit: ReleaseLimit,
    /// With `certified`: keep each axis' boundary-layer gain in the certified
    /// range by widening the layer (v4, [`crate::certify::certified_axis`])
    /// rather than by capping `k` and `rho` ([`crate::certify::bound_axis`]).
    #[serde(default)]
    pub widen_layer: bool,
}

/// Which bound sets the internal force's release rate (`env.release_limit`:
/// 0, 1, 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum ReleaseLimit {
    /// The paper's release within one period (v0, v1).
    #[default]
    Off,
    /// [`crate::control::release_rate`], v2's energy bound.
    Energy,
    /// [`crate::control::release_rate_peak`], the exact peak bound (opt-in).
    Peak,
}

/// The plant settings that `plant_ranges` randomises, in order.
pub const PLANT_RANGE_NAMES: [&str; 5] =
    ["plant.m", "plant.Iz", "plant.Im", "plant.xA", "plant.yA"];

/// Default plant ranges: the paper's uncertainty ranges around the nominal
/// model, which the certified gain set is computed over.
pub const PLANT_RANGES: [(f64, f64); 5] =
    [(2.0, 3.0), (0.02, 0.04), (0.5, 0.7), (1.8, 2.2), (1.8, 2.2)];

/// Names of the random-task reference families, in order.
pub const REFERENCE_FAMILIES: [&str; 3] = ["circle", "lissajous", "minjerk"];

impl EnvConfig {
    pub fn paper(action_mode: ActionMode, task: Task) -> Self {
        EnvConfig {
            action_mode,
            task,
            randomize_plant: false,
            stiffness: None,
            periods_per_step: 20,
            max_steps: 500,
            obs_noise: 0.0,
            disturbance: 0.0,
            gain_range: [3.0, 4.0, 4.0, 10.0, 3.0],
            gain_rate: 0.2,
            residual_scale: Pose::new(1.0, 1.0, 0.1),
            w_tension: 1.0,
            w_chatter: 0.1,
            termination_penalty: 2.0,
            slack_limit_s: 0.05,
            workspace_margin: 0.15,
            base: SimConfig::paper(1000.0),
            certified: false,
            stiffness_range: None,
            w_overload: 0.0,
            t_max: 1000.0,
            w_vibration: 0.0,
            penalty_per_step_left: true,
            obs_version: 0,
            controller: ControllerKind::Composite,
            reset_noise_scale: 0.0,
            plant_ranges: PLANT_RANGES,
            reference_families: [true; 3],
            fast_term_floor: false,
            release_limit: ReleaseLimit::Off,
            widen_layer: false,
        }
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        OBS_BASE
            + if self.obs_version >= 1 {
                OBS_V1_EXTRA
            } else {
                0
            }
            + if self.action_mode == ActionMode::Gains {
                5
            } else {
                0
            }
    }

    /// Set one v1 setting by name (`env.<field>`): the constructor arguments of
    /// `CableRobot-v1` that the v0 argument list does not have.
    pub fn set(&mut self, name: &str, v: &[f64]) -> Result<()> {
        let one = || crate::params::scalar(name, v);
        let flag = |x: f64| -> Result<bool> {
            if x == 0.0 || x == 1.0 {
                Ok(x == 1.0)
            } else {
                Err(CdprError::invalid(
                    name,
                    format!("must be 0 or 1, got {x:?}"),
                ))
            }
        };
        match name {
            "env.certified" => self.certified = flag(one()?)?,
            "env.fast_term_floor" => self.fast_term_floor = flag(one()?)?,
            "env.widen_layer" => self.widen_layer = flag(one()?)?,
            "env.release_limit" => {
                self.release_limit = match one()? {
                    0.0 => ReleaseLimit::Off,
                    1.0 => ReleaseLimit::Energy,
                    2.0 => ReleaseLimit::Peak,
                    x => {
                        let rules = "0 (off), 1 (v2's energy bound) or 2 (the peak bound)";
                        return Err(CdprError::invalid(
                            name,
                            format!("must be {rules}, got {x:?}"),
                        ));
                    }
                }
            }
            "env.stiffness_range" => match v {
                [lo, hi] => self.stiffness_range = Some((*lo, *hi)),
                _ => {
                    return Err(CdprError::WrongLength {
                        name: name.into(),
                        expected: "2".into(),
                        got: v.len(),
                    })
                }
            },
            "env.w_tension" => self.w_tension = one()?,
            "env.w_chatter" => self.w_chatter = one()?,
            "env.w_overload" => self.w_overload = one()?,
            "env.t_max" => self.t_max = one()?,
            "env.w_vibration" => self.w_vibration = one()?,
            "env.termination_penalty" => self.termination_penalty = one()?,
            "env.penalty_per_step_left" => self.penalty_per_step_left = flag(one()?)?,
            "env.obs_version" => {
                let x = one()?;
                if x != 0.0 && x != 1.0 && x != 2.0 {
                    return Err(CdprError::invalid(
                        name,
                        format!("must be 0, 1 or 2, got {x:?}"),
                    ));
                }
                self.obs_version = x as u8;
            }
            "env.gain_rate" => self.gain_rate = one()?,
            "env.slack_limit_s" => self.slack_limit_s = one()?,
            "env.workspace_margin" => self.workspace_margin = one()?,
            "env.reset_noise_scale" => self.reset_noise_scale = one()?,
            "env.plant_ranges" => {
                if v.len() != 10 {
                    return Err(CdprError::WrongLength {
                        name: name.into(),
                        expected: "10 (lo, hi for m, Iz, Im, xA, yA)".into(),
                        got: v.len(),
                    });
                }
                for (r, pair) in self.plant_ranges.iter_mut().zip(v.chunks_exact(2)) {
                    *r = (pair[0], pair[1]);
                }
            }
            "env.reference_families" => {
                if v.len() != 3 {
                    return Err(CdprError::WrongLength {
                        name: name.into(),
                        expected: "3 (circle, lissajous, minjerk flags)".into(),
                        got: v.len(),
                    });
                }
                for (f, &x) in self.reference_families.iter_mut().zip(v) {
                    *f = flag(x)?;
                }
            }
            "env.residual_scale" => match v {
                [a, b, c] => self.residual_scale = Pose::new(*a, *b, *c),
                _ => {
                    return Err(CdprError::WrongLength {
                        name: name.into(),
                        expected: "3".into(),
                        got: v.len(),
                    })
                }
            },
            _ => {
                return Err(CdprError::UnknownParameter {
                    name: name.into(),
                    known: ENV_SETTING_NAMES.join(", "),
                })
            }
        }
        Ok(())
    }

    pub fn validate(&self) -> Result<()> {
        let pos = |name: &str, v: f64| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(CdprError::invalid(name, format!("must be > 0, got {v:?}")))
            }
        };
        let nonneg = |name: &str, v: f64| {
            if v >= 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(CdprError::invalid(name, format!("must be >= 0, got {v:?}")))
            }
        };
        if let Some(k) = self.stiffness {
            pos("stiffness", k)?;
        }
        if self.periods_per_step == 0 || self.periods_per_step > MAX_PERIODS_PER_STEP {
            return Err(CdprError::invalid(
                "agent_dt",
                format!(
                    "must be between 1 and {MAX_PERIODS_PER_STEP} control periods, got {:?}",
                    self.periods_per_step
                ),
            ));
        }
        if self.max_steps == 0 {
            return Err(CdprError::invalid(
                "episode_seconds",
                "must be at least one agent step",
            ));
        }
        nonneg("obs_noise", self.obs_noise)?;
        if self.obs_noise > OBS_NOISE_LIMIT {
            // Beyond this the noise alone saturates every observed error entry.
            return Err(CdprError::invalid(
                "obs_noise",
                format!(
                    "must be <= {OBS_NOISE_LIMIT} (m, rad), got {:?}",
                    self.obs_noise
                ),
            ));
        }
        nonneg("disturbance", self.disturbance)?;
        for g in self.gain_range {
            if !(g >= 1.0 && g.is_finite()) {
                return Err(CdprError::invalid("gain_range", "entries must be >= 1"));
            }
        }
        pos("gain_rate", self.gain_rate)?;
        for v in self.residual_scale.iter() {
            nonneg("residual_scale", *v)?;
        }
        nonneg("w_tension", self.w_tension)?;
        nonneg("w_chatter", self.w_chatter)?;
        nonneg("termination_penalty", self.termination_penalty)?;
        pos("slack_limit_s", self.slack_limit_s)?;
        nonneg("workspace_margin", self.workspace_margin)?;
        nonneg("w_overload", self.w_overload)?;
        pos("t_max", self.t_max)?;
        nonneg("w_vibration", self.w_vibration)?;
        // Bounds that keep every reward term finite (a weight of 1e308 or a
        // t_max of 5e-324 overflows a single step's cost).
        for (name, v) in [
            ("w_tension", self.w_tension),
            ("w_chatter", self.w_chatter),
            ("w_overload", self.w_overload),
            ("w_vibration", self.w_vibration),
        ] {
            if v > MAX_WEIGHT {
                return Err(CdprError::invalid(
                    name,
                    format!("must be <= {MAX_WEIGHT}, got {v:?}"),
                ));
            }
        }
        if self.termination_penalty > MAX_PENALTY {
            return Err(CdprError::invalid(
                "termination_penalty",
                format!(
                    "must be <= {MAX_PENALTY}, got {:?}",
                    self.termination_penalty
                ),
            ));
        }
        if !(1.0..=1e6).contains(&self.t_max) {
            return Err(CdprError::invalid(
                "t_max",
                format!("must be in [1, 1e6] N, got {:?}", self.t_max),
            ));
        }
        if !(0.0..=0.2).contains(&self.reset_noise_scale) {
            return Err(CdprError::invalid(
                "reset_noise_scale",
                format!("must be in [0, 0.2], got {:?}", self.reset_noise_scale),
            ));
        }
        if let Some((lo, hi)) = self.stiffness_range {
            pos("stiffness_range", lo)?;
            pos("stiffness_range", hi)?;
            if lo > hi {
                return Err(CdprError::invalid(
                    "stiffness_range",
                    format!("low end {lo} is above the high end {hi}"),
                ));
            }
        }
        for ((name, (lo, hi)), (dlo, dhi)) in PLANT_RANGE_NAMES
            .iter()
            .zip(self.plant_ranges)
            .zip(PLANT_RANGES)
        {
            let what = format!("plant_ranges['{name}']");
            pos(&what, lo)?;
            pos(&what, hi)?;
            if lo > hi {
                return Err(CdprError::invalid(
                    &what,
                    format!("low end {lo:?} is above the high end {hi:?}"),
                ));
            }
            if self.certified && (lo < dlo * (1.0 - 1e-9) || hi > dhi * (1.0 + 1e-9)) {
                return Err(CdprError::invalid(
                    &what,
                    format!(
                        "[{lo:?}, {hi:?}] is outside [{dlo:?}, {dhi:?}], the plant box the certified gain set covers (pass certified=False to leave it)"
                    ),
                ));
            }
        }
        if !self.reference_families.iter().any(|&f| f) {
            return Err(CdprError::invalid(
                "reference_families",
                format!("name at least one of {REFERENCE_FAMILIES:?}"),
            ));
        }
        if self.action_mode == ActionMode::Gains && self.controller != ControllerKind::Composite {
            return Err(CdprError::invalid(
                "controller",
                format!(
                    "gain actions scale the composite law; '{}' runs with action_mode='residual'",
                    self.controller.name()
                ),
            ));
        }
        if self.certified {
            let (lo, hi) = crate::certified_table::STIFFNESS_RANGE;
            // A stiffness given fixes K (see `reset`); otherwise the range's.
            let (a, b) = match (self.stiffness, self.stiffness_range) {
                (Some(k), _) => (k, k),
                (None, Some(range)) => range,
                (None, None) => (self.task.default_stiffness(), self.task.default_stiffness()),
            };
            if a < lo * (1.0 - 1e-9) || b > hi * (1.0 + 1e-9) {
                let name = if self.stiffness.is_some() {
                    "stiffness"
                } else {
                    "stiffness_range"
                };
                return Err(CdprError::invalid(
                    name,
                    format!(
                        "[{a:?}, {b:?}] N/m is outside [{lo:?}, {hi:?}] N/m, the range the certified gain set covers (pass certified=False to leave it)"
                    ),
                ));
            }
            if self.action_mode == ActionMode::Gains
                && (self.gain_range[0] > crate::certified_table::LAMBDA_RANGE
                    || self.gain_range[4] > crate::certified_table::KV_RANGE)
            {
                return Err(CdprError::invalid(
                    "gain_range",
                    "the certified set covers Lambda and Kv multipliers up to 3",
                ));
            }
        }
        self.base.validate()
    }
}

/// Names accepted by [`EnvConfig::set`].
pub const ENV_SETTING_NAMES: [&str; 19] = [
    "env.certified",
    "env.fast_term_floor",
    "env.widen_layer",
    "env.release_limit",
    "env.stiffness_range",
    "env.w_tension",
    "env.w_chatter",
    "env.w_overload",
    "env.t_max",
    "env.w_vibration",
    "env.termination_penalty",
    "env.penalty_per_step_left",
    "env.obs_version",
    "env.gain_rate",
    "env.slack_limit_s",
    "env.workspace_margin",
    "env.reset_noise_scale",
    "env.plant_ranges",
    "env.reference_families",
];

/// Rates `[c_v, c_w]` (1/s, m/s) of the speed-dependent internal-force floor
/// ([`crate::control::speed_floor`]) for plants whose anchor rectangle is
/// `xA x yA` with `xA`, `yA` in `boxes` (m): the largest translational and
/// rotational differences between the model's and such a plant's Jacobian
/// rows over the random references' reach (`|x|, |y| <= 0.5` m, `|phi| <=
/// 0.15` rad), at the box's corners, over the drum radius. The planar version
/// of [`crate::robot_env::fast_term_floor_rate`] (docs/spatial_env.md).
pub fn planar_floor_rate(base: &SimConfig, boxes: [(f64, f64); 2]) -> Result<[f64; 2]> {
    let (mut bv, mut bw) = (0.0f64, 0.0f64);
    for xa in [boxes[0].0, boxes[0].1] {
        for ya in [boxes[1].0, boxes[1].1] {
            let mut c = *base;
            c.set("plant.xA", &[xa])?;
            c.set("plant.yA", &[ya])?;
            for i in 0..5 {
                for j in 0..5 {
                    for phi in [-0.15, 0.0, 0.15] {
                        let p = Pose::new(-0.5 + 0.25 * i as f64, -0.5 + 0.25 * j as f64, phi);
                        let d = c.model.geometry.kinematics(&p).jac
                            - c.plant.geometry.kinematics(&p).jac;
                        for k in 0..4 {
                            bv = bv.max((d[(k, 0)].powi(2) + d[(k, 1)].powi(2)).sqrt());
                            bw = bw.max(d[(k, 2)].abs());
                        }
                    }
                }
            }
        }
    }
    Ok([bv / base.model.r, bw / base.model.r])
}

/// Per-reset choices that `reset(options=...)` can fix for held-out evaluation.
#[derive(Debug, Clone, Default)]
pub struct ResetOptions {
    pub task: Option<Task>,
    pub trajectory: Option<Trajectory>,
    pub stiffness: Option<f64>,
    /// `(name, values)` applied after randomisation (e.g. a fixed held-out plant).
    pub settings: Vec<(String, Vec<f64>)>,
}

/// What one agent step reports besides the observation. The four reward terms
/// are weighted and signed; `reward` is their sum in this order.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct StepInfo {
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub termination: Termination,
    /// `-mean(|e_xy| / 1 cm + |e_phi| / 0.1 rad)` over the step's periods.
    pub reward_tracking: f64,
    /// `-w_tension mean(sum_i max(0, t_min - t_i) / t_min)` over the periods.
    pub reward_tension: f64,
    /// `-w_chatter mean((a - a_prev)^2)`.
    pub reward_chatter: f64,
    /// `-termination_penalty (steps left + 1)` on termination (v0), or
    /// `-termination_penalty` (v1); else 0.
    pub reward_termination: f64,
    /// `-w_vibration mean(sum_i |L1dot_i - L2dot_i| / 1 cm/s)` (v1; 0 in v0).
    pub reward_vibration: f64,
    /// Largest cable tension seen during the step (N).
    pub max_tension: f64,
    /// Mean squared pose error `x - x_d` over the step's control periods, per
    /// axis (m^2, m^2, rad^2): RMS errors over any window follow exactly.
    pub mse: [f64; 3],
    /// Time at the end of the step (s).
    pub time: f64,
    /// Smallest cable tension seen during the step (N).
    pub min_tension: f64,
    /// Gains in force after projection: `Lambda_x, k_x, eps_x, Gamma_x, Kv_1`
    /// (axis/cable 1 shown; every axis/cable is scaled alike).
    pub gains: [f64; 5],
}

/// One environment: a closed-loop simulation plus the task around it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CableEnv {
    pub cfg: EnvConfig,
    pub sim: Simulation,
    rng: Rng,
    steps: u32,
    slack_time: f64,
    /// Gain action in force (after rate limiting), action units.
    gain_action: [f64; 5],
    prev_action: [f64; 5],
    /// Gain action after the certified projection (what the observation shows).
    applied_action: [f64; 5],
    nominal: Gains,
    last: StepInfo,
}

impl CableEnv {
    pub fn new(mut cfg: EnvConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        if cfg.fast_term_floor && cfg.controller.fast_term() {
            let boxes = if cfg.randomize_plant {
                [cfg.plant_ranges[3], cfg.plant_ranges[4]]
            } else {
                let (x0, x1, y0, y1) = cfg.base.plant.geometry.anchor_box();
                [(x1 - x0, x1 - x0), (y1 - y0, y1 - y0)]
            };
            cfg.base.gains.floor_rate = planar_floor_rate(&cfg.base, boxes)?;
        }
        let sim = Simulation::new(cfg.base, cfg.controller, Trajectory::CaseA)?;
        let mut env = CableEnv {
            nominal: cfg.base.gains,
            cfg,
            sim,
            rng: Rng::new(seed),
            steps: 0,
            slack_time: 0.0,
            gain_action: [0.0; 5],
            prev_action: [0.0; 5],
            applied_action: [0.0; 5],
            last: StepInfo::default(),
        };
        env.reset(&ResetOptions::default())?;
        Ok(env)
    }

    /// Checks a deserialised env (`pickle`) as construction checks a new one.
    pub fn check_restored(&mut self) -> Result<()> {
        self.cfg.validate()?;
        self.sim.check_restored()?;
        let bad = |what: &str| CdprError::invalid("pickle", format!("restored {what} is invalid"));
        let in_box = |a: &[f64; 5]| a.iter().all(|v| v.is_finite() && v.abs() <= 1.0);
        if !(in_box(&self.gain_action) && in_box(&self.prev_action) && in_box(&self.applied_action))
        {
            return Err(bad("gain action"));
        }
        let residual = self.sim.controller.gains().residual;
        if !self
            .cfg
            .action_mode
            .holds_residual(residual.as_slice(), self.cfg.residual_scale.as_slice())
        {
            return Err(bad("residual action"));
        }
        if !(self.slack_time.is_finite() && self.slack_time >= 0.0)
            || self.steps > self.cfg.max_steps
        {
            return Err(bad("episode progress"));
        }
        Ok(())
    }

    /// Restart this env's random stream.
    pub fn seed(&mut self, seed: u64) {
        self.rng = Rng::new(seed);
    }

    pub fn steps(&self) -> u32 {
        self.steps
    }

    pub fn last_info(&self) -> &StepInfo {
        &self.last
    }

    /// Start an episode. Every draw happens in a fixed order whatever the options,
    /// so the stream stays aligned across envs and option sets.
    pub fn reset(&mut self, opts: &ResetOptions) -> Result<()> {
        // A refused reset leaves the env as it was, its random stream included.
        let saved = self.rng.clone();
        let result = self.try_reset(opts);
        if result.is_err() {
            self.rng = saved;
        }
        result
    }

    fn try_reset(&mut self, opts: &ResetOptions) -> Result<()> {
        // Per-episode options change the simulated plant only: anything else
        // (control period, gains, model) is fixed by the constructor's checks.
        if let Some((name, _)) = opts.settings.iter().find(|(n, _)| !n.starts_with("plant.")) {
            return Err(CdprError::invalid(
                "options.plant",
                format!(
                    "'{name}' is not a plant setting (plant.*); other settings belong in the \
                     constructor's settings"
                ),
            ));
        }
        let task = opts.task.unwrap_or(self.cfg.task);
        let mut config = self.cfg.base;
        let mut k = opts
            .stiffness
            .or(self.cfg.stiffness)
            .unwrap_or(task.default_stiffness());
        // Plant draws (paper-mode uncertainty ranges around the nominal model).
        let r = self.cfg.plant_ranges;
        let draws = [
            self.rng.range(r[0].0, r[0].1),
            self.rng.range(r[1].0, r[1].1),
            self.rng.range(r[2].0, r[2].1),
            self.rng.range(r[3].0, r[3].1),
            self.rng.range(r[4].0, r[4].1),
            self.rng.log_range(0.5, 2.0),
        ];
        let dist = [
            self.rng.range(0.0, 2.0 * std::f64::consts::PI),
            self.rng.range(-1.0, 1.0),
        ];
        let traj_draw = self.draw_trajectory(&config);
        if self.cfg.randomize_plant {
            let p = &mut config.plant;
            p.m = draws[0];
            p.iz = draws[1];
            p.im = crate::geometry::Cables::repeat(draws[2]);
            config.set("plant.xA", &[draws[3]])?;
            config.set("plant.yA", &[draws[4]])?;
            if opts.stiffness.is_none() {
                match self.cfg.stiffness_range {
                    // A stiffness given to the constructor fixes K, as the
                    // reset option does (v0, without a range, scatters it).
                    Some(_) if self.cfg.stiffness.is_some() => {}
                    // The same draw, mapped log-uniformly onto the range.
                    Some((lo, hi)) => {
                        let u = (draws[5].ln() - 0.5f64.ln()) / 4f64.ln();
                        k = (lo.ln() + u * (hi / lo).ln()).exp().clamp(lo, hi);
                    }
                    None => k *= draws[5],
                }
            }
        }
        config.set("plant.K", &[k])?;
        if self.cfg.disturbance > 0.0 {
            let d = self.cfg.disturbance;
            config.extras.td = Pose::new(d * dist[0].cos(), d * dist[0].sin(), 0.05 * d * dist[1]);
        }
        for (name, v) in &opts.settings {
            config.set(name, v)?;
        }
        config.validate()?;
        let traj = match (opts.trajectory, task) {
            (Some(t), _) => t,
            (None, Task::CaseA) => Trajectory::CaseA,
            (None, Task::CaseB) => Trajectory::CaseB,
            (None, Task::Random) => traj_draw,
        };
        if self.cfg.release_limit != ReleaseLimit::Off {
            config.gains.release_rate = self.release_rate_for(&config);
        }
        let mut sim = Simulation::new(config, self.cfg.controller, traj)?;
        if self.cfg.reset_noise_scale > 0.0 {
            let s = self.cfg.reset_noise_scale;
            let pose = Pose::new(
                self.rng.range(-s, s),
                self.rng.range(-s, s),
                self.rng.range(-s, s),
            );
            sim.start_at(&pose)?;
        }
        // Nothing below can fail: the env changes only from here on.
        self.nominal = config.gains;
        self.sim = sim;
        self.steps = 0;
        self.slack_time = 0.0;
        self.gain_action = [0.0; 5];
        self.prev_action = [0.0; 5];
        self.applied_action = [0.0; 5];
        self.last = StepInfo {
            time: 0.0,
            min_tension: self.sim.plant.tensions(&self.sim.state).min(),
            max_tension: self.sim.plant.tensions(&self.sim.state).max(),
            gains: self.applied_gains(),
            ..Default::default()
        };
        Ok(())
    }

    /// A reference from the random families that starts at the origin (where
    /// the platform rests) and stays inside the nominal wrench-closure workspace.
    fn draw_trajectory(&mut self, config: &SimConfig) -> Trajectory {
        let geometry = config.model.geometry;
        for _ in 0..20 {
            // The allowed families split [0, 1) evenly, in their order (with
            // all three: u < 1/3 circle, u < 2/3 Lissajous, else minimum jerk).
            let u = self.rng.uniform();
            let allowed = self.cfg.reference_families.iter().filter(|&&f| f).count();
            let slot = (0..allowed)
                .find(|&j| u < (j + 1) as f64 / allowed as f64)
                .unwrap_or(allowed - 1);
            let family = (0..3)
                .filter(|&j| self.cfg.reference_families[j])
                .nth(slot)
                .unwrap_or(2);
            let tr = if family == 0 {
                let radius = self.rng.range(0.05, 0.25);
                let theta = self.rng.range(0.0, 2.0 * std::f64::consts::PI);
                Trajectory::Circle {
                    centre: Pose::new(-radius * theta.cos(), -radius * theta.sin(), 0.0),
                    radius,
                    period: self.rng.range(5.0, 15.0),
                    phase: theta,
                }
            } else if family == 1 {
                Trajectory::Lissajous {
                    centre: Pose::zeros(),
                    amp: Pose::new(
                        self.rng.range(0.05, 0.25),
                        self.rng.range(0.05, 0.25),
                        self.rng.range(0.0, 0.15),
                    ),
                    freq: Pose::new(
                        self.rng.range(0.05, 0.25),
                        self.rng.range(0.05, 0.25),
                        self.rng.range(0.05, 0.25),
                    ),
                    phase: Pose::zeros(),
                }
            } else {
                Trajectory::MinJerk {
                    start: Pose::zeros(),
                    goal: Pose::new(
                        self.rng.range(-0.35, 0.35),
                        self.rng.range(-0.35, 0.35),
                        self.rng.range(-0.15, 0.15),
                    ),
                    t0: self.rng.range(0.0, 1.0),
                    duration: self.rng.range(1.5, 4.0),
                }
            };
            let horizon =
                self.cfg.max_steps as f64 * self.cfg.periods_per_step as f64 * config.control_dt;
            let inside = (0..=100).all(|i| {
                let p = tr.eval(horizon * i as f64 / 100.0).pos;
                p[0].abs() < 0.5
                    && p[1].abs() < 0.5
                    && wrench_closure(&geometry.kinematics(&p).jac, 0.05)
            });
            if inside {
                return tr;
            }
        }
        Trajectory::Setpoint {
            pose: Pose::zeros(),
        }
    }

    /// Names of [`CableEnv::episode_plant`]'s entries, in order.
    pub const PLANT_NAMES: [&'static str; 6] = [
        "plant.m", "plant.Iz", "plant.Im", "plant.xA", "plant.yA", "plant.K",
    ];

    /// The episode's simulated plant, drawn or fixed, in the order of
    /// [`CableEnv::PLANT_NAMES`]: platform mass (kg), inertia (kg m^2), drum
    /// inertia (kg m^2), anchor box width and height (m), cable stiffness (N/m).
    pub fn episode_plant(&self) -> [f64; 6] {
        let p = self.sim.plant.robot();
        let (lo, hi) = self.sim.plant.anchor_box();
        [
            p.m,
            p.inertia,
            p.im[0],
            hi.x - lo.x,
            hi.y - lo.y,
            p.stiffness[0],
        ]
    }

    /// The episode's release rate under `release_limit`, from the drums the
    /// env may draw, the episode's stiffness (the observation's) and the
    /// smallest fast-term gain the agent can reach: the limit holds on every
    /// episode where some action leaves the common mode underdamped, whatever
    /// the action now (gating on the gain in force lets a release made under
    /// a large Kv ring on once the agent lowers it).
    fn release_rate_for(&self, config: &SimConfig) -> f64 {
        let im = if self.cfg.randomize_plant {
            self.cfg.plant_ranges[2]
        } else {
            (config.plant.im.min(), config.plant.im.max())
        };
        let kv_nominal = config.gains.kv.min();
        let kv_reach = match self.cfg.action_mode {
            ActionMode::Gains => {
                (kv_nominal / self.cfg.gain_range[4]).max(1.05 * config.model.im.max())
            }
            ActionMode::Residual => kv_nominal,
        };
        let (t_min, r, k) = (
            config.gains.t_min,
            config.model.r,
            config.cable.stiffness.max(),
        );
        match self.cfg.release_limit {
            ReleaseLimit::Off => f64::INFINITY,
            ReleaseLimit::Energy => crate::control::release_rate(t_min, r, k, kv_reach, im),
            ReleaseLimit::Peak => crate::control::release_rate_peak(t_min, r, k, kv_reach, im.1),
        }
    }

    /// Fastest fall (N/s) of the internal force in force (`inf`: no limit).
    pub fn release_rate(&self) -> f64 {
        self.sim.controller.gains().release_rate
    }

    /// Gains in force: `Lambda_x, k_x, eps_x, Gamma_x, Kv_1`.
    pub fn applied_gains(&self) -> [f64; 5] {
        let g = self.sim.controller.gains();
        [g.lambda[0], g.k[0], g.eps[0], g.gamma[0], g.kv[0]]
    }

    /// Check an action without touching the env.
    pub fn check_action(&self, a: &[f64]) -> Result<()> {
        let n = self.cfg.action_mode.dim();
        if a.len() != n {
            return Err(CdprError::WrongLength {
                name: "action".into(),
                expected: n.to_string(),
                got: a.len(),
            });
        }
        for (i, &v) in a.iter().enumerate() {
            if !v.is_finite() || !(-1.0..=1.0).contains(&v) {
                return Err(CdprError::invalid(
                    &format!("action[{i}]"),
                    format!("{v} is outside the action space [-1, 1]"),
                ));
            }
        }
        Ok(())
    }

    /// Keep each axis' boundary-layer gain `(k + rho) / eps` inside the
    /// certified multipliers `range` of the paper's: cap `k` and bound the
    /// adaptation, or (v4) widen the layer ([`crate::certify::certified_axis`]).
    fn bound_layer(&self, gains: &mut Gains, range: (f64, f64)) {
        let n = &self.nominal;
        for i in 0..3 {
            let g_paper = (n.k[i] + n.rho0[i]) / n.eps[i];
            (
                gains.k[i],
                gains.rho_min[i],
                gains.rho_max[i],
                gains.slope_cap[i],
            ) = crate::certify::certified_axis(
                self.cfg.widen_layer,
                gains.k[i],
                gains.eps[i],
                g_paper,
                (n.rho_min[i], n.rho_max[i]),
                range,
            );
        }
    }

    fn apply_action(&mut self, a: &[f64]) -> f64 {
        let mut gains = self.nominal;
        let mut chatter = 0.0;
        for (i, &v) in a.iter().enumerate() {
            chatter += (v - self.prev_action[i]).powi(2);
            self.prev_action[i] = v;
        }
        chatter /= a.len() as f64;
        match self.cfg.action_mode {
            ActionMode::Gains => {
                let rate = self.cfg.gain_rate;
                for (g, &ai) in self.gain_action.iter_mut().zip(a) {
                    *g += (ai - *g).clamp(-rate, rate);
                }
                self.applied_action = self.gain_action;
                let mut interval = None;
                if self.cfg.certified {
                    let (al, ak) = (self.gain_action[0], self.gain_action[4]);
                    interval = crate::certify::certified_interval(al, ak);
                    if interval.is_none() {
                        // Pull (a_Lambda, a_Kv) towards the paper's gains (always
                        // certified) until the point is: bisection on the segment.
                        let ok = crate::certify::pull_fraction(|t| {
                            crate::certify::certified_interval(t * al, t * ak).is_some()
                        });
                        self.applied_action[0] = ok * al;
                        self.applied_action[4] = ok * ak;
                        interval = crate::certify::certified_interval(ok * al, ok * ak)
                            .or(Some((0.0, 1.0)));
                    }
                }
                // exp(0) is exactly 1: a zero action is the paper's gains, bit for bit.
                let m: [f64; 5] = std::array::from_fn(|i| {
                    (self.applied_action[i] * self.cfg.gain_range[i].ln()).exp()
                });
                gains.lambda *= m[0];
                gains.k *= m[1];
                gains.eps *= m[2];
                gains.gamma *= m[3];
                gains.kv *= m[4];
                // Stability conditions of section 4: Lambda, k, eps, Gamma > 0 hold
                // by construction; W of eq. (33) needs Kv > Im.
                let im = self.sim.config.model.im;
                for i in 0..4 {
                    gains.kv[i] = gains.kv[i].max(1.05 * im[i]);
                }
                if let Some(range) = interval {
                    self.bound_layer(&mut gains, range);
                }
            }
            ActionMode::Residual => {
                gains.residual =
                    Pose::new(a[0], a[1], a[2]).component_mul(&self.cfg.residual_scale);
            }
        }
        self.sim.controller.set_gains(gains);
        chatter
    }

    /// One agent step. The action must already be valid ([`Self::check_action`]).
    pub fn step(&mut self, a: &[f64]) -> StepInfo {
        self.step_until(a, &NEVER).0
    }

    /// As [`Self::step`], but looking at `stop` every 1024 control periods
    /// (and before the first): once it is set the step gives up and returns
    /// `false`, leaving the episode part-way through a step, to be reset.
    pub fn step_until(
        &mut self,
        a: &[f64],
        stop: &std::sync::atomic::AtomicBool,
    ) -> (StepInfo, bool) {
        let chatter = self.apply_action(a);
        let t_min = self.sim.config.gains.t_min.max(1e-9);
        let dt = self.sim.config.control_dt;
        let (x0, x1, y0, y1) = self.sim.config.plant.geometry.anchor_box();
        let margin = self.cfg.workspace_margin;
        let mut tracking = 0.0;
        let mut sq_error = [0.0; 3];
        let mut tension_cost = 0.0;
        let mut overload_cost = 0.0;
        let mut vibration = 0.0;
        let t_max = self.cfg.t_max;
        let (w_over, w_vib) = (self.cfg.w_overload, self.cfg.w_vibration);
        let mut min_tension = f64::INFINITY;
        let mut max_tension = f64::NEG_INFINITY;
        let mut reason = Termination::None;
        let mut n = 0;
        let mut finished = true;
        for _ in 0..self.cfg.periods_per_step {
            if n % STOP_CHECK_PERIODS == 0 && stop.load(std::sync::atomic::Ordering::Relaxed) {
                finished = false;
                break;
            }
            self.sim.advance();
            n += 1;
            let s = &self.sim.state;
            let e = s.pose - self.sim.reference().pos;
            tracking += (e[0] * e[0] + e[1] * e[1]).sqrt() / 0.01 + e[2].abs() / 0.1;
            for (acc, ei) in sq_error.iter_mut().zip(e.iter()) {
                *acc += ei * ei;
            }
            let t = self.sim.plant.tensions(s);
            min_tension = min_tension.min(t.min());
            max_tension = max_tension.max(t.max());
            tension_cost += t
                .iter()
                .map(|&ti| (t_min - ti).max(0.0) / t_min)
                .sum::<f64>();
            if w_over > 0.0 {
                overload_cost += t
                    .iter()
                    .map(|&ti| (ti - t_max).max(0.0) / t_max)
                    .sum::<f64>();
            }
            if w_vib > 0.0 {
                vibration += self.stretch_rate().iter().map(|v| v.abs()).sum::<f64>() / 0.01;
            }
            if t.iter().any(|&ti| ti <= 0.0) {
                self.slack_time += dt;
            } else {
                self.slack_time = 0.0;
            }
            if self.sim.diverged().is_some() {
                reason = Termination::Diverged;
            } else if self.slack_time > self.cfg.slack_limit_s {
                reason = Termination::Slack;
            } else if s.pose[0] < x0 + margin
                || s.pose[0] > x1 - margin
                || s.pose[1] < y0 + margin
                || s.pose[1] > y1 - margin
            {
                reason = Termination::LeftWorkspace;
            }
            if reason != Termination::None {
                break;
            }
        }
        self.steps += 1;
        let n = n.max(1) as f64;
        let terminated = reason != Termination::None;
        let termination_cost = if !terminated {
            0.0
        } else if self.cfg.penalty_per_step_left {
            self.cfg.termination_penalty
                * (self.cfg.max_steps.saturating_sub(self.steps) + 1) as f64
        } else {
            self.cfg.termination_penalty
        };
        let mut tension_term = -(self.cfg.w_tension * (tension_cost / n));
        if w_over > 0.0 {
            tension_term -= w_over * (overload_cost / n);
        }
        let terms = [
            -(tracking / n),
            tension_term,
            -(self.cfg.w_chatter * chatter),
            -termination_cost,
            if w_vib > 0.0 {
                -(w_vib * vibration / n)
            } else {
                0.0
            },
        ];
        self.last = StepInfo {
            // v0 sums four terms; v1's vibration term is added last, so a
            // zero weight leaves v0's rewards bit for bit.
            reward: if w_vib > 0.0 {
                terms[0] + terms[1] + terms[2] + terms[3] + terms[4]
            } else {
                terms[0] + terms[1] + terms[2] + terms[3]
            },
            terminated,
            truncated: !terminated && self.steps >= self.cfg.max_steps,
            termination: reason,
            reward_tracking: terms[0],
            reward_tension: terms[1],
            reward_chatter: terms[2],
            reward_termination: terms[3],
            reward_vibration: terms[4],
            time: self.sim.time(),
            min_tension,
            max_tension,
            mse: sq_error.map(|v| v / n),
            gains: self.applied_gains(),
        };
        (self.last, finished)
    }

    /// Cable stretch rates `L1dot - L2dot` (m/s) as the controller estimates them.
    fn stretch_rate(&self) -> crate::geometry::Cables {
        let s = &self.sim.state;
        let model = &self.sim.config.model;
        model.geometry.kinematics(&s.pose).jac * s.twist - s.qd * model.r
    }

    /// Write the observation (see the env docstring's table) into `out`.
    pub fn observe(&mut self, out: &mut [f32]) {
        let sim = &self.sim;
        let s = sim.state;
        let t = sim.time();
        let r = *sim.reference();
        let mut xt = s.pose - r.pos;
        let mut xtd = s.twist - r.vel;
        if self.cfg.obs_noise > 0.0 {
            let sd = self.cfg.obs_noise;
            for i in 0..3 {
                xt[i] += sd * self.rng.normal();
                xtd[i] += 10.0 * sd * self.rng.normal();
            }
        }
        let g = sim.controller.gains();
        let surface = xtd + g.lambda.component_mul(&xt);
        let rho = sim.controller.rho().unwrap_or(Pose::repeat(1.0));
        let tension = sim.plant.tensions(&s);
        let stretch_rate = self.stretch_rate();
        let v1 = self.cfg.obs_version >= 1;
        // v1 scales: tensions and stretch rates stay inside the knee under every
        // family of the falsification suite; the pose error and the sliding
        // surface of a bad gain do not (v3's symlog is for them).
        let (tension_scale, stretch_scale) = if v1 { (300.0, 0.1) } else { (100.0, 0.01) };
        let next = sim
            .trajectory
            .eval(t + self.cfg.periods_per_step as f64 * sim.config.control_dt);
        let mut v = [0.0f64; OBS_MAX];
        let mut k = 0;
        let mut push = |x: f64| {
            v[k] = x;
            k += 1;
        };
        for i in 0..3 {
            push(xt[i] / 0.01);
        }
        for i in 0..3 {
            push(xtd[i] / 0.1);
        }
        for i in 0..3 {
            push(surface[i] / 0.1);
        }
        for i in 0..3 {
            push(rho[i].max(1e-30).ln() / 5.0);
        }
        for i in 0..4 {
            push(tension[i] / tension_scale);
        }
        for i in 0..4 {
            push(stretch_rate[i] / stretch_scale);
        }
        for i in 0..3 {
            push(next.pos[i]);
        }
        for i in 0..3 {
            push(next.vel[i]);
        }
        if v1 {
            push((sim.plant.robot().stiffness.mean() / 1e4).log10());
            let horizon = self.cfg.max_steps as f64
                * self.cfg.periods_per_step as f64
                * sim.config.control_dt;
            push(t / horizon);
        }
        if self.cfg.action_mode == ActionMode::Gains {
            for i in 0..5 {
                push(self.applied_action[i]);
            }
        }
        if self.cfg.obs_version >= 2 {
            // Linear near zero, logarithmic beyond one unit: the decimetre
            // errors of a bad gain stay far from the bound, and resolved.
            for x in &mut v[..OBS_BASE] {
                *x = x.signum() * x.abs().ln_1p();
            }
        }
        if v1 {
            // Smooth and one-to-one: nothing is lost at the bound.
            for (o, x) in out.iter_mut().zip(v.iter()) {
                *o = (OBS_CLIP as f64 * (*x / OBS_CLIP as f64).tanh()) as f32;
            }
        } else {
            for (o, x) in out.iter_mut().zip(v.iter()) {
                *o = (*x as f32).clamp(-OBS_CLIP, OBS_CLIP);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_gain_action_is_the_paper_composite_run() {
        let cfg = EnvConfig::paper(ActionMode::Gains, Task::CaseA);
        let mut env = CableEnv::new(cfg, 3).unwrap();
        let mut sim = Simulation::new(
            SimConfig::paper(1000.0),
            ControllerKind::Composite,
            Trajectory::CaseA,
        )
        .unwrap();
        for _ in 0..50 {
            env.step(&[0.0; 5]);
            for _ in 0..20 {
                sim.advance();
            }
            assert_eq!(env.sim.state.to_array(), sim.state.to_array());
        }
    }

    #[test]
    fn actions_outside_the_space_are_refused() {
        let env = CableEnv::new(EnvConfig::paper(ActionMode::Residual, Task::CaseB), 1).unwrap();
        assert!(env.check_action(&[0.0, 0.5, -1.0]).is_ok());
        assert!(env.check_action(&[0.0, 1.5, 0.0]).is_err());
        assert!(env.check_action(&[f64::NAN, 0.0, 0.0]).is_err());
        assert!(env.check_action(&[0.0, 0.0]).is_err());
    }

    #[test]
    fn gains_are_rate_limited_and_projected() {
        let mut env = CableEnv::new(EnvConfig::paper(ActionMode::Gains, Task::CaseB), 1).unwrap();
        let info = env.step(&[1.0, 1.0, 1.0, 1.0, -1.0]);
        // One step moves the action by gain_rate = 0.2 only.
        let lam = info.gains[0] / 10.0;
        assert!((lam - 3f64.powf(0.2)).abs() < 1e-12, "{lam}");
        let kv = info.gains[4] / 600.0;
        assert!((kv - 3f64.powf(-0.2)).abs() < 1e-12);
        assert!(info.gains[4] > 0.6);
    }

    #[test]
    fn random_references_start_at_rest_pose_and_stay_inside() {
        let mut cfg = EnvConfig::paper(ActionMode::Gains, Task::Random);
        cfg.randomize_plant = true;
        let mut env = CableEnv::new(cfg, 11).unwrap();
        for _ in 0..30 {
            env.reset(&ResetOptions::default()).unwrap();
            let r = env.sim.trajectory.eval(0.0);
            assert!(r.pos.norm() < 1e-12, "{:?}", env.sim.trajectory);
        }
    }
}
