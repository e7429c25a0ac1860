//! `CableRobot-v1` on a spatial robot: the same task as [`crate::env`] (one
//! agent step runs several 1 kHz periods of the composite law, whose gains
//! the agent schedules or to whose generalised force it adds a bounded
//! residual), with the pose, rates and cables of a 6-DOF, `M`-cable robot
//! from a robot file. The stability-backed law, its fast term and its
//! tension distribution stay in the loop whatever the action.

use nalgebra::{SVector, Vector3, Vector6};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};

use crate::batch::AgentEnv;
use crate::env::{
    ActionMode, Termination, MAX_PENALTY, MAX_PERIODS_PER_STEP, MAX_WEIGHT, OBS_CLIP,
    OBS_NOISE_LIMIT,
};
use crate::error::{CdprError, Result};
use crate::platform::Platform;
use crate::rng::Rng;
use crate::robot_file::{Kind, Randomize, RobotFile};
use crate::spatial::{self, Quat, Spatial, SpatialPlant, SpatialPose, SpatialState};
use crate::spatial_control::{SpatialComposite, SpatialGains, SpatialLaw, SpatialReference};
use crate::spatial_trajectory::SpatialTrajectory;
use crate::tension::{self, TensionMethod};

/// Which references an episode tracks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SpatialTask {
    /// Case S (docs/spatial_mode.md).
    CaseS,
    /// Circles, Lissajous curves and minimum-jerk moves (in position and
    /// orientation) drawn inside the wrench-feasible workspace.
    Random,
}

impl SpatialTask {
    pub fn from_name(name: &str) -> Result<Self> {
        match name {
            "case_s" => Ok(SpatialTask::CaseS),
            "random" => Ok(SpatialTask::Random),
            _ => Err(CdprError::UnknownChoice {
                what: "task".into(),
                name: name.into(),
                expected: "case_s, random (spatial robots)".into(),
            }),
        }
    }
}

/// Observation scales (see the Python env's docstring for the table).
const POSE_SCALE: f64 = 0.01;
const RATE_SCALE: f64 = 0.1;
const TENSION_SCALE: f64 = 300.0;
const STRETCH_SCALE: f64 = 0.1;
/// A reference is kept only if the tensions that hold its pose against
/// gravity plus its inertial force fit in `[t_min, REF_TENSION_SHARE t_max]`
/// and its centre of mass stays `REF_BOX_MARGIN` inside the anchors' box.
const REF_TENSION_SHARE: f64 = 0.5;
const REF_BOX_MARGIN: f64 = 0.5;
/// Control periods between looks at a step's stop flag.
const STOP_CHECK_PERIODS: usize = 1024;

/// Reach of the random references about home: position offsets (m) and ZYX
/// angles (yaw, pitch, roll, rad); the circles reach 1 m (twice their
/// largest radius), the others less.
pub const REF_REACH: [f64; 3] = [1.0, 1.0, 0.4];
pub const REF_TILT: [f64; 3] = [0.15, 0.08, 0.08];

/// Rates `[c_v, c_w]` (1/s, m/s) of the speed-dependent internal-force floor
/// ([`crate::spatial_control::speed_floor`]) that covers the fast term's error
/// on a plant whose anchors are the nominal ones with `x, y` scaled by a
/// factor in `frames`.
///
/// The fast term estimates the stretch rate with the controller's Jacobian,
/// `J_nom V - r qd`; on the plant it is `J V - r qd`, so the term adds
/// `Kv (J - J_nom)_i V / r` (N) of either sign to cable `i`'s commanded
/// tension, however well the cables are damped. That is at most
/// `Kv (b_v |v| + b_w |w|) / r`, with `b_v`, `b_w` the largest translational
/// and rotational row differences over the references' reach (a grid of
/// poses) at both ends of `frames`: `c_v = b_v / r`, `c_w = b_w / r`. Raising
/// the floor by that keeps every commanded tension, fast term included, at
/// `t_min` or above; without it a frame 10 % off slackens cables during fast
/// moves under the default gains (docs/spatial_env.md).
pub fn fast_term_floor_rate<const M: usize>(
    nominal: &spatial::SpatialRobot<M>,
    frames: (f64, f64),
) -> [f64; 2] {
    let (mut bv, mut bw) = (0.0f64, 0.0f64);
    let axis =
        |n: usize, half: f64| (0..n).map(move |i| half * (2.0 * i as f64 / (n - 1) as f64 - 1.0));
    for s in [frames.0, frames.1] {
        let mut truth = *nominal;
        for a in truth.anchors.iter_mut() {
            a.x *= s;
            a.y *= s;
        }
        for x in axis(5, REF_REACH[0]) {
            for y in axis(5, REF_REACH[1]) {
                for z in axis(3, REF_REACH[2]) {
                    for (yaw, pitch, roll) in [
                        (0.0, 0.0, 0.0),
                        (REF_TILT[0], 0.0, 0.0),
                        (-REF_TILT[0], 0.0, 0.0),
                        (0.0, REF_TILT[1], 0.0),
                        (0.0, -REF_TILT[1], 0.0),
                        (0.0, 0.0, REF_TILT[2]),
                        (0.0, 0.0, -REF_TILT[2]),
                    ] {
                        let p = nominal.home + Vector3::new(x, y, z);
                        let u = nalgebra::UnitQuaternion::from_euler_angles(roll, pitch, yaw);
                        let q = Quat::new(u.w, u.i, u.j, u.k);
                        let pose = SpatialPose::new(p, q);
                        let d = nominal.kinematics(&pose).jac - truth.kinematics(&pose).jac;
                        for i in 0..M {
                            let r = d.row(i);
                            bv = bv.max(r.columns(0, 3).norm());
                            bw = bw.max(r.columns(3, 3).norm());
                        }
                    }
                }
            }
        }
    }
    [bv / nominal.r, bw / nominal.r]
}

/// Every setting of the spatial task.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SpatialEnvConfig {
    /// The robot, with the constructor's `plant.*`/`model.*` settings applied.
    pub file: RobotFile,
    pub gains: SpatialGains,
    pub controller: SpatialLaw,
    pub tension_method: TensionMethod,
    pub action_mode: ActionMode,
    pub task: SpatialTask,
    pub randomize_plant: bool,
    /// A stiffness (N/m) that fixes K, randomised plant or not.
    pub stiffness: Option<f64>,
    /// Ranges of a randomised plant (the file's `[randomize]` section).
    pub plant_ranges: Randomize,
    pub periods_per_step: u32,
    pub max_steps: u32,
    /// RK4 step (s); 0 picks it from the stiffest mode at reset.
    pub dt: f64,
    pub obs_noise: f64,
    /// Magnitude (N) of a constant external force of random direction per
    /// episode (uniform on the sphere), with a world moment of up to `0.05`
    /// m times it per axis; 0: none (and no draws for it).
    pub disturbance: f64,
    pub gain_range: [f64; 5],
    pub gain_rate: f64,
    /// Residual at action +-1 per generalised axis (drum-side units of `F`).
    pub residual_scale: [f64; 6],
    pub w_tension: f64,
    pub w_chatter: f64,
    pub w_overload: f64,
    pub t_max: f64,
    pub w_vibration: f64,
    pub termination_penalty: f64,
    pub slack_limit_s: f64,
    pub workspace_margin: f64,
    pub reset_noise_scale: f64,
    pub reference_families: [bool; 3],
    /// Map gain actions onto the robot file's certified set.
    pub certified: bool,
    /// The speed-dependent internal-force floor ([`fast_term_floor_rate`]
    /// over the plants the env draws) on the law's gains.
    pub fast_term_floor: bool,
    /// The constructor's settings changed the robot or the law's gains (which
    /// a certified table does not cover).
    pub changed: Option<String>,
}

/// The 1 kHz control period (s).
pub const CONTROL_DT: f64 = 1e-3;

/// The true anchors' `x` scale over the nominal ones (1 when undefined).
fn frame_ratio<const M: usize>(
    truth: &spatial::SpatialRobot<M>,
    nominal: &spatial::SpatialRobot<M>,
) -> f64 {
    if nominal.anchors[0].x != 0.0 {
        truth.anchors[0].x / nominal.anchors[0].x
    } else {
        1.0
    }
}

impl SpatialEnvConfig {
    /// `CableRobot-v1`'s defaults on `file`.
    pub fn v1(file: RobotFile, action_mode: ActionMode, task: SpatialTask) -> Result<Self> {
        if file.kind != Kind::Spatial {
            return Err(CdprError::invalid(
                "robot",
                format!(
                    "'{}' is planar; the spatial env takes a spatial robot",
                    file.source
                ),
            ));
        }
        Ok(SpatialEnvConfig {
            gains: SpatialGains::ipanema2(),
            controller: SpatialLaw::Adaptive { fast_term: true },
            tension_method: TensionMethod::MinNorm,
            action_mode,
            task,
            randomize_plant: true,
            stiffness: None,
            plant_ranges: file.randomize,
            periods_per_step: 20,
            max_steps: 1000,
            dt: 0.0,
            obs_noise: 0.0,
            disturbance: 0.0,
            gain_range: [3.0, 4.0, 4.0, 10.0, 3.0],
            gain_rate: 0.2,
            residual_scale: [1.0, 1.0, 1.0, 0.1, 0.1, 0.1],
            w_tension: 1.0,
            w_chatter: 0.1,
            w_overload: 1.0,
            t_max: file.t_max,
            w_vibration: 0.05,
            termination_penalty: 200.0,
            slack_limit_s: 0.05,
            workspace_margin: 0.15,
            reset_noise_scale: 0.0,
            reference_families: [true; 3],
            certified: false,
            fast_term_floor: true,
            changed: None,
            file,
        })
    }

    /// Frame scales the floor covers: a certified table's box, else the
    /// randomised range (if any) and the file's own true plant (`ratio`).
    fn floor_frames(&self, ratio: f64) -> (f64, f64) {
        match (&self.file.certificate, self.certified) {
            (Some(c), true) => c.box_[3],
            _ if self.randomize_plant => {
                let (lo, hi) = self.plant_ranges.frame_scale;
                (lo.min(ratio), hi.max(ratio))
            }
            _ => (ratio, ratio),
        }
    }

    /// Residual actions have one entry per generalised axis.
    pub fn act_dim(&self) -> usize {
        match self.action_mode {
            ActionMode::Gains => 5,
            ActionMode::Residual => 6,
        }
    }

    /// `6 (error) + 6 (rate) + 6 (surface) + 6 (ln rho) + m (tensions) + m
    /// (stretch rates) + 12 (next reference) + 2 (stiffness, phase)`, plus 5
    /// applied gain actions in gains mode.
    pub fn obs_dim(&self) -> usize {
        38 + 2 * self.file.cables()
            + if self.action_mode == ActionMode::Gains {
                5
            } else {
                0
            }
    }

    /// A constructor setting by name: robot fields (`plant.*`, `model.*`,
    /// `ctrl.t_min`, `ctrl.t_max`), the law's gains (`ctrl.*`, ...), `sim.dt`.
    pub fn set_robot(&mut self, name: &str, v: &[f64]) -> Result<()> {
        if name != "sim.dt" {
            self.changed = Some(name.to_string());
        }
        if name.starts_with("plant.")
            || name.starts_with("model.")
            || name == "ctrl.t_min"
            || name == "ctrl.t_max"
        {
            self.file.set_field(name, v)
        } else if name == "sim.dt" {
            self.dt = crate::params::scalar(name, v)?;
            Ok(())
        } else {
            self.gains.set(name, v)
        }
    }

    /// An `env.*` setting, by the planar env's names ([`crate::env::ENV_SETTING_NAMES`]);
    /// `env.plant_ranges` takes `(lo, hi)` for each of
    /// [`crate::robot_file::RANDOMIZE_NAMES`].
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
        let wrong = |expected: &str| CdprError::WrongLength {
            name: name.into(),
            expected: expected.into(),
            got: v.len(),
        };
        match name {
            "env.certified" => self.certified = flag(one()?)?,
            "env.fast_term_floor" => self.fast_term_floor = flag(one()?)?,
            // v1's layout and penalty are the only ones on spatial robots.
            "env.obs_version" => {
                if one()? != 1.0 {
                    return Err(CdprError::invalid(
                        name,
                        "spatial robots have v1's observation only",
                    ));
                }
            }
            "env.penalty_per_step_left" => {
                if flag(one()?)? {
                    return Err(CdprError::invalid(
                        name,
                        "spatial robots have v1's fixed penalty only",
                    ));
                }
            }
            "env.stiffness_range" => match v {
                [lo, hi] => self.plant_ranges.stiffness = (*lo, *hi),
                _ => return Err(wrong("2")),
            },
            "env.w_tension" => self.w_tension = one()?,
            "env.w_chatter" => self.w_chatter = one()?,
            "env.w_overload" => self.w_overload = one()?,
            "env.t_max" => self.t_max = one()?,
            "env.w_vibration" => self.w_vibration = one()?,
            "env.termination_penalty" => self.termination_penalty = one()?,
            "env.gain_rate" => self.gain_rate = one()?,
            "env.slack_limit_s" => self.slack_limit_s = one()?,
            "env.workspace_margin" => self.workspace_margin = one()?,
            "env.reset_noise_scale" => self.reset_noise_scale = one()?,
            "env.plant_ranges" => {
                if v.len() != 10 {
                    return Err(wrong(
                        "10 (lo, hi for mass, inertia_scale, drum_inertia, frame_scale, stiffness)",
                    ));
                }
                let mut a = [(0.0, 0.0); 5];
                for (r, pair) in a.iter_mut().zip(v.chunks_exact(2)) {
                    *r = (pair[0], pair[1]);
                }
                self.plant_ranges = Randomize::from_array(a);
            }
            _ if name.starts_with("env.plant_range.") => {
                let key = &name["env.plant_range.".len()..];
                let j = crate::robot_file::RANDOMIZE_NAMES
                    .iter()
                    .position(|n| *n == key)
                    .ok_or_else(|| CdprError::UnknownParameter {
                        name: format!("plant_ranges['{key}']"),
                        known: crate::robot_file::RANDOMIZE_NAMES.join(", "),
                    })?;
                let mut a = self.plant_ranges.as_array();
                match v {
                    [lo, hi] => a[j] = (*lo, *hi),
                    _ => return Err(wrong("2 (lo, hi)")),
                }
                self.plant_ranges = Randomize::from_array(a);
            }
            "env.reference_families" => {
                if v.len() != 3 {
                    return Err(wrong("3 (circle, lissajous, minjerk flags)"));
                }
                for (f, &x) in self.reference_families.iter_mut().zip(v) {
                    *f = flag(x)?;
                }
            }
            "env.residual_scale" => match v.len() {
                6 => self.residual_scale.copy_from_slice(v),
                _ => return Err(wrong("6")),
            },
            _ => {
                return Err(CdprError::UnknownParameter {
                    name: name.into(),
                    known: crate::env::ENV_SETTING_NAMES.join(", "),
                })
            }
        }
        Ok(())
    }

    /// The certified table applies: it exists, covers the plant box and the
    /// stiffnesses, and the robot and the gains are the ones it was computed for.
    fn check_certified(&self) -> Result<()> {
        let f = &self.file;
        let cert = f.certificate.as_ref().ok_or_else(|| {
            CdprError::invalid(
                "certified",
                format!(
                    "'{}' has no certified gain table: compute one with `python -m cdpr_env.certify --robot FILE --write`, or pass certified=False",
                    f.source
                ),
            )
        })?;
        if let Some(name) = &self.changed {
            return Err(CdprError::invalid(
                "settings",
                format!("'{name}' changes the robot or the gains that the certified table covers (pass certified=False to change them)"),
            ));
        }
        if self.action_mode == ActionMode::Gains
            && (self.gain_range[0] > 3.0 || self.gain_range[4] > 3.0)
        {
            return Err(CdprError::invalid(
                "gain_range",
                "the certified table covers Lambda and Kv multipliers up to 3",
            ));
        }
        let inside = |(lo, hi): (f64, f64), (a, b): (f64, f64)| {
            lo >= a * (1.0 - 1e-9) && hi <= b * (1.0 + 1e-9)
        };
        let ranges = self.plant_ranges.as_array();
        let covered = [
            cert.box_[0],
            cert.box_[1],
            cert.box_[2],
            cert.box_[3],
            cert.stiffness,
        ];
        for ((name, r), c) in crate::robot_file::RANDOMIZE_NAMES
            .iter()
            .zip(ranges)
            .zip(covered)
        {
            let r = if *name == "stiffness" {
                self.stiffness.map(|k| (k, k)).unwrap_or(r)
            } else {
                r
            };
            if (self.randomize_plant || *name == "stiffness") && !inside(r, c) {
                return Err(CdprError::invalid(
                    &format!("plant_ranges.{name}"),
                    format!(
                        "[{:?}, {:?}] is outside [{:?}, {:?}], the box the certified table covers (pass certified=False to leave it)",
                        r.0, r.1, c.0, c.1
                    ),
                ));
            }
        }
        if cert.interval(0.0, 0.0).is_none() {
            return Err(CdprError::invalid(
                "certified",
                format!(
                    "the certified table of '{}' does not contain the default gains",
                    f.source
                ),
            ));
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
                    "must be between 1 and {MAX_PERIODS_PER_STEP} control periods, got {}",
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
        if !(self.dt >= 0.0 && self.dt <= CONTROL_DT) {
            return Err(CdprError::invalid(
                "sim.dt",
                format!("must be in [0, 1e-3] s (0: automatic), got {:?}", self.dt),
            ));
        }
        nonneg("obs_noise", self.obs_noise)?;
        nonneg("disturbance", self.disturbance)?;
        if self.obs_noise > OBS_NOISE_LIMIT {
            return Err(CdprError::invalid(
                "obs_noise",
                format!(
                    "must be <= {OBS_NOISE_LIMIT} (m, rad), got {:?}",
                    self.obs_noise
                ),
            ));
        }
        for g in self.gain_range {
            if !(g >= 1.0 && g.is_finite()) {
                return Err(CdprError::invalid("gain_range", "entries must be >= 1"));
            }
        }
        pos("gain_rate", self.gain_rate)?;
        for v in self.residual_scale {
            nonneg("residual_scale", v)?;
        }
        for (name, v) in [
            ("w_tension", self.w_tension),
            ("w_chatter", self.w_chatter),
            ("w_overload", self.w_overload),
            ("w_vibration", self.w_vibration),
        ] {
            nonneg(name, v)?;
            if v > MAX_WEIGHT {
                return Err(CdprError::invalid(
                    name,
                    format!("must be <= {MAX_WEIGHT}, got {v:?}"),
                ));
            }
        }
        nonneg("termination_penalty", self.termination_penalty)?;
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
        pos("slack_limit_s", self.slack_limit_s)?;
        nonneg("workspace_margin", self.workspace_margin)?;
        if !(0.0..=0.2).contains(&self.reset_noise_scale) {
            return Err(CdprError::invalid(
                "reset_noise_scale",
                format!("must be in [0, 0.2], got {:?}", self.reset_noise_scale),
            ));
        }
        self.plant_ranges.check("plant_ranges")?;
        let (flo, fhi) = self.plant_ranges.frame_scale;
        if flo < 0.5 || fhi > 2.0 {
            return Err(CdprError::invalid(
                "plant_ranges.frame_scale",
                "must be in [0.5, 2]: the anchors scale about the frame's centre",
            ));
        }
        let (klo, khi) = self.plant_ranges.stiffness;
        if klo < 1.0 || khi > 1e9 {
            return Err(CdprError::invalid(
                "stiffness_range",
                format!("must lie in [1, 1e9] N/m, got [{klo:?}, {khi:?}]"),
            ));
        }
        if !self.reference_families.iter().any(|&f| f) {
            return Err(CdprError::invalid(
                "reference_families",
                "name at least one of [\"circle\", \"lissajous\", \"minjerk\"]",
            ));
        }
        if self.action_mode == ActionMode::Gains
            && self.controller != (SpatialLaw::Adaptive { fast_term: true })
        {
            return Err(CdprError::invalid(
                "controller",
                "gain actions scale the composite law; the baselines run with action_mode='residual'",
            ));
        }
        if self.certified {
            self.check_certified()?;
        }
        if self.tension_method == TensionMethod::ClosedForm && !self.file.t_max.is_finite() {
            return Err(CdprError::invalid(
                "tension_method",
                "closed_form needs a finite t_max",
            ));
        }
        Ok(())
    }
}

/// Per-reset choices (`reset(options=...)`).
#[derive(Debug, Clone, Default)]
pub struct SpatialResetOptions {
    pub task: Option<SpatialTask>,
    pub trajectory: Option<SpatialTrajectory>,
    pub stiffness: Option<f64>,
    /// `plant.*` settings applied after randomisation.
    pub settings: Vec<(String, Vec<f64>)>,
}

/// What one agent step reports besides the observation (terms as the
/// planar env's; the tracking term is `-mean(|e_p| / 1 cm + |e_R| / 0.1 rad)`).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct SpatialStepInfo {
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub termination: Termination,
    pub reward_tracking: f64,
    pub reward_tension: f64,
    pub reward_chatter: f64,
    pub reward_termination: f64,
    pub reward_vibration: f64,
    pub time: f64,
    pub min_tension: f64,
    pub max_tension: f64,
    /// Mean squared error over the step's periods: `x, y, z` (m^2) and the
    /// orientation error angle (rad^2).
    pub mse: [f64; 4],
    /// `Lambda_x, k_x, eps_x, Gamma_x, Kv` in force.
    pub gains: [f64; 5],
}

/// Columns of a spatial info row, in order.
pub const SPATIAL_INFO_COLUMNS: [&str; 18] = [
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
    "mse_z",
    "mse_rot",
    "gain_Lambda",
    "gain_k",
    "gain_eps",
    "gain_Gamma",
    "gain_Kv",
];

/// Names of [`SpatialEnv::episode_plant`]'s entries.
pub const SPATIAL_PLANT_NAMES: [&str; 7] = [
    "plant.m",
    "plant.Ixx",
    "plant.Iyy",
    "plant.Izz",
    "plant.Im",
    "frame_scale",
    "plant.K",
];

/// One spatial environment with `M` cables.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SpatialEnv<const M: usize> {
    pub cfg: SpatialEnvConfig,
    pub plant: SpatialPlant<M>,
    pub ctrl: SpatialComposite<M>,
    pub state: SpatialState<M>,
    pub trajectory: SpatialTrajectory,
    /// The reference at the current time.
    reference: SpatialReference,
    home: Vector3<f64>,
    /// The anchors' box shrunk by `workspace_margin`: where the centre of mass must stay.
    bounds: (Vector3<f64>, Vector3<f64>),
    frame_scale: f64,
    substeps: usize,
    /// Control periods since the reset.
    periods: u64,
    rng: Rng,
    steps: u32,
    slack_time: f64,
    gain_action: [f64; 5],
    /// The last action (5 or 6 entries used), for the chatter cost.
    prev_action: [f64; 6],
    applied_action: [f64; 5],
    last: SpatialStepInfo,
}

impl<const M: usize> SpatialEnv<M> {
    pub fn new(mut cfg: SpatialEnvConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let (truth, nominal) = cfg.file.spatial::<M>()?;
        if cfg.fast_term_floor && cfg.controller.fast_term() {
            let frames = cfg.floor_frames(frame_ratio(&truth, &nominal));
            cfg.gains.floor_rate = fast_term_floor_rate(&nominal, frames);
        }
        let plant = SpatialPlant::new(truth)?;
        let (state, _) = plant.equilibrium(&Spatial::pose_at(&truth.home), cfg.file.t_min)?;
        let ctrl = SpatialComposite::new(
            nominal,
            cfg.gains,
            cfg.controller,
            cfg.file.t_min,
            cfg.file.t_max,
        );
        let mut env = SpatialEnv {
            reference: SpatialTrajectory::CaseS.eval(0.0, &truth.home),
            home: truth.home,
            bounds: (Vector3::zeros(), Vector3::zeros()),
            frame_scale: 1.0,
            cfg,
            plant,
            ctrl,
            state,
            trajectory: SpatialTrajectory::CaseS,
            substeps: 1,
            periods: 0,
            rng: Rng::new(seed),
            steps: 0,
            slack_time: 0.0,
            gain_action: [0.0; 5],
            prev_action: [0.0; 6],
            applied_action: [0.0; 5],
            last: SpatialStepInfo::default(),
        };
        env.reset(&SpatialResetOptions::default())?;
        Ok(env)
    }

    /// Checks a deserialised env (`pickle`) as construction checks a new one.
    pub fn check_restored(&mut self) -> Result<()> {
        self.cfg.validate()?;
        self.cfg.file.spatial::<M>()?;
        self.trajectory.validate()?;
        let bad = |what: &str| CdprError::invalid("pickle", format!("restored {what} is invalid"));
        let in_box = |a: &[f64]| a.iter().all(|v| v.is_finite() && v.abs() <= 1.0);
        if !(in_box(&self.gain_action) && in_box(&self.prev_action) && in_box(&self.applied_action))
        {
            return Err(bad("gain action"));
        }
        if !(self.state.is_finite() && self.slack_time.is_finite() && self.slack_time >= 0.0)
            || self.steps > self.cfg.max_steps
            || !(1..=crate::sim::MAX_SUBSTEPS).contains(&self.substeps)
        {
            return Err(bad("episode state"));
        }
        // The cached reference follows from the trajectory and the time.
        self.reference = self.trajectory.eval(self.time(), &self.home);
        Ok(())
    }

    pub fn seed(&mut self, seed: u64) {
        self.rng = Rng::new(seed);
    }

    pub fn steps(&self) -> u32 {
        self.steps
    }

    pub fn time(&self) -> f64 {
        self.periods as f64 * CONTROL_DT
    }

    pub fn home(&self) -> Vector3<f64> {
        self.home
    }

    pub fn substeps(&self) -> usize {
        self.substeps
    }

    pub fn last_info(&self) -> &SpatialStepInfo {
        &self.last
    }

    /// Start an episode; a refused reset leaves the env as it was.
    ///
    /// [`Self::try_reset`] changes nothing but the random stream before its
    /// last check, so restoring the stream restores the env; without
    /// `plant.*` options a reset allocates nothing.
    pub fn reset(&mut self, opts: &SpatialResetOptions) -> Result<()> {
        let saved = self.rng.clone();
        let result = self.try_reset(opts);
        if result.is_err() {
            self.rng = saved;
        }
        result
    }

    fn try_reset(&mut self, opts: &SpatialResetOptions) -> Result<()> {
        if let Some((name, _)) = opts.settings.iter().find(|(n, _)| !n.starts_with("plant.")) {
            return Err(CdprError::invalid(
                "options.plant",
                format!("'{name}' is not a plant setting (plant.*)"),
            ));
        }
        if let Some(k) = opts.stiffness {
            if !(k > 0.0 && k.is_finite()) {
                return Err(CdprError::invalid(
                    "stiffness",
                    format!("must be > 0, got {k:?}"),
                ));
            }
            if let (true, Some(c)) = (self.cfg.certified, &self.cfg.file.certificate) {
                let (lo, hi) = c.stiffness;
                if k < lo * (1.0 - 1e-9) || k > hi * (1.0 + 1e-9) {
                    return Err(CdprError::invalid(
                        "options.stiffness",
                        format!("{k:?} N/m is outside [{lo:?}, {hi:?}] N/m, the range the certified table covers (make the env with certified=False to leave it)"),
                    ));
                }
            }
        }
        // Every draw in a fixed order whatever the options.
        let r = self.cfg.plant_ranges;
        let draws = [
            self.rng.range(r.mass.0, r.mass.1),
            self.rng.range(r.inertia_scale.0, r.inertia_scale.1),
            self.rng.range(r.drum_inertia.0, r.drum_inertia.1),
            self.rng.range(r.frame_scale.0, r.frame_scale.1),
            self.rng
                .log_range(r.stiffness.0, r.stiffness.1)
                .clamp(r.stiffness.0, r.stiffness.1),
        ];
        let noise: [f64; 6] = std::array::from_fn(|_| self.rng.range(-1.0, 1.0));
        let (mut truth, nominal) = self.cfg.file.spatial::<M>()?;
        let mut frame_scale = frame_ratio(&truth, &nominal);
        let mut k = self.cfg.stiffness;
        if self.cfg.randomize_plant {
            truth.m = draws[0];
            truth.inertia = nominal.inertia * draws[1];
            truth.im = SVector::repeat(draws[2]);
            for (t, n) in truth.anchors.iter_mut().zip(&nominal.anchors) {
                t.x = n.x * draws[3];
                t.y = n.y * draws[3];
            }
            frame_scale = draws[3];
            k = k.or(Some(draws[4]));
        }
        if let Some(ks) = opts.stiffness {
            k = Some(ks);
        }
        if let Some(k) = k {
            truth.stiffness = SVector::repeat(k);
            truth.axial = SVector::zeros();
        }
        if !opts.settings.is_empty() {
            // Settings by name go through the description (and its checks).
            let mut file = self.cfg.file.clone();
            let b = &mut file.truth;
            b.mass = truth.m;
            b.inertia = truth.inertia.transpose().as_slice().to_vec();
            b.drum_inertia = truth.im.as_slice().to_vec();
            for (d, a) in b.anchors.iter_mut().zip(&truth.anchors) {
                d.copy_from_slice(a.as_slice());
            }
            b.stiffness = truth.stiffness.as_slice().to_vec();
            b.axial = truth.axial.as_slice().to_vec();
            for (name, v) in &opts.settings {
                file.set_field(name, v)?;
            }
            truth = file.spatial::<M>()?.0;
        }
        let (t_min, t_max) = (self.cfg.file.t_min, self.cfg.file.t_max);
        let mut plant = SpatialPlant::new(truth)?;
        let s = self.cfg.reset_noise_scale;
        let p0 = truth.home + Vector3::new(noise[0], noise[1], noise[2]) * s;
        let rv = Vector3::new(noise[3], noise[4], noise[5]) * s;
        let q0 = nalgebra::UnitQuaternion::from_scaled_axis(rv);
        let q0 = Quat::new(q0.w, q0.i, q0.j, q0.k);
        let (state, _) = plant.equilibrium(&SpatialPose::new(p0, q0), t_min)?;
        let fixed =
            (self.cfg.dt > 0.0).then(|| ((CONTROL_DT / self.cfg.dt).round() as usize).max(1));
        let substeps = crate::open_loop::substeps(fixed, plant.stiffest_mode(&state), CONTROL_DT)?;
        let lo = truth
            .anchors
            .iter()
            .fold(Vector3::repeat(f64::INFINITY), |b, a| b.inf(a));
        let hi = truth
            .anchors
            .iter()
            .fold(Vector3::repeat(f64::NEG_INFINITY), |b, a| b.sup(a));
        let task = opts.task.unwrap_or(self.cfg.task);
        let m = self.cfg.workspace_margin;
        let horizon = self.cfg.max_steps as f64 * self.cfg.periods_per_step as f64 * CONTROL_DT;
        let trajectory = match (opts.trajectory, task) {
            (Some(t), _) => {
                t.validate()?;
                // A reference the platform may not follow is refused, not run.
                if let Some(i) = (0..=100).find(|&i| {
                    let p = t.eval(horizon * i as f64 / 100.0, &truth.home).pos;
                    (0..3).any(|j| p[j] < lo[j] + m || p[j] > hi[j] - m)
                }) {
                    return Err(CdprError::invalid(
                        "options.trajectory",
                        format!(
                            "the reference leaves the anchors' box (less workspace_margin) at t = {:.3} s",
                            horizon * i as f64 / 100.0
                        ),
                    ));
                }
                t
            }
            (None, SpatialTask::CaseS) => {
                // Keep the stream aligned with the random task's draws.
                self.draw_trajectory(&plant, t_min, t_max, (lo, hi));
                SpatialTrajectory::CaseS
            }
            (None, SpatialTask::Random) => self.draw_trajectory(&plant, t_min, t_max, (lo, hi)),
        };
        if self.cfg.disturbance > 0.0 {
            // Drawn last, and only with a disturbance: the undisturbed env's
            // stream is unchanged.
            let d = self.cfg.disturbance;
            let (z, az) = (
                self.rng.range(-1.0, 1.0),
                self.rng.range(0.0, 2.0 * std::f64::consts::PI),
            );
            let mo: [f64; 3] = std::array::from_fn(|_| self.rng.range(-1.0, 1.0) * 0.05 * d);
            let xy = (1.0 - z * z).max(0.0).sqrt() * d;
            plant.set_external(Vector6::new(
                xy * az.cos(),
                xy * az.sin(),
                z * d,
                mo[0],
                mo[1],
                mo[2],
            ));
        }
        self.home = truth.home;
        self.bounds = (lo + Vector3::repeat(m), hi - Vector3::repeat(m));
        let mut ctrl =
            SpatialComposite::new(nominal, self.cfg.gains, self.cfg.controller, t_min, t_max);
        ctrl.tension_method = self.cfg.tension_method;
        self.plant = plant;
        self.ctrl = ctrl;
        self.state = state;
        self.trajectory = trajectory;
        self.reference = trajectory.eval(0.0, &self.home);
        self.frame_scale = frame_scale;
        self.substeps = substeps;
        self.periods = 0;
        self.steps = 0;
        self.slack_time = 0.0;
        self.gain_action = [0.0; 5];
        self.prev_action = [0.0; 6];
        self.applied_action = [0.0; 5];
        self.last = SpatialStepInfo {
            gains: self.applied_gains(),
            ..Default::default()
        };
        Ok(())
    }

    /// Up to 20 tries of a random reference whose poses, sampled along the
    /// episode, are held by tensions in `[t_min, t_max / 2]` against gravity
    /// plus the reference's inertial force, with the centre of mass 0.5 m
    /// inside the anchors' box; a setpoint at home if none is found. Every
    /// try draws the same count of numbers.
    fn draw_trajectory(
        &mut self,
        plant: &SpatialPlant<M>,
        t_min: f64,
        t_max: f64,
        (lo, hi): (Vector3<f64>, Vector3<f64>),
    ) -> SpatialTrajectory {
        let fams = self.cfg.reference_families;
        let allowed = fams.iter().filter(|&&f| f).count();
        let horizon = self.cfg.max_steps as f64 * self.cfg.periods_per_step as f64 * CONTROL_DT;
        let robot = plant.robot();
        let home = robot.home;
        for _ in 0..20 {
            let u = self.rng.uniform();
            let slot = (0..allowed)
                .find(|&j| u < (j + 1) as f64 / allowed as f64)
                .unwrap_or(allowed - 1);
            let family = (0..3).filter(|&j| fams[j]).nth(slot).unwrap_or(2);
            let d: [f64; 14] = std::array::from_fn(|_| self.rng.uniform());
            let at = |i: usize, a: f64, b: f64| a + (b - a) * d[i];
            let tr = match family {
                0 => {
                    let radius = at(0, 0.1, 0.5);
                    let theta = at(1, 0.0, 2.0 * std::f64::consts::PI);
                    SpatialTrajectory::Circle {
                        centre: [-radius * theta.cos(), -radius * theta.sin(), 0.0],
                        radius,
                        period: at(2, 8.0, 20.0),
                        phase: theta,
                    }
                }
                1 => SpatialTrajectory::Lissajous {
                    centre: [0.0; 6],
                    amp: [
                        at(0, 0.1, 0.6),
                        at(1, 0.1, 0.6),
                        at(2, 0.0, 0.3),
                        at(3, 0.0, 0.15),
                        at(4, 0.0, 0.08),
                        at(5, 0.0, 0.08),
                    ],
                    freq: std::array::from_fn(|i| at(6 + i, 0.05, 0.2)),
                    phase: [0.0; 6],
                },
                _ => SpatialTrajectory::MinJerk {
                    start: [0.0; 6],
                    goal: [
                        at(0, -0.8, 0.8),
                        at(1, -0.8, 0.8),
                        at(2, -0.4, 0.4),
                        at(3, -0.15, 0.15),
                        at(4, -0.08, 0.08),
                        at(5, -0.08, 0.08),
                    ],
                    t0: at(6, 0.0, 1.0),
                    duration: at(7, 2.0, 5.0),
                },
            };
            let inside = (0..=100).all(|i| {
                let r = tr.eval(horizon * i as f64 / 100.0, &home);
                let in_box = (0..3).all(|j| {
                    r.pos[j] > lo[j] + REF_BOX_MARGIN && r.pos[j] < hi[j] - REF_BOX_MARGIN
                });
                if !in_box {
                    return false;
                }
                let k = robot.kinematics(&SpatialPose::new(r.pos, r.quat));
                let mut f = robot.gravity_wrench();
                for j in 0..3 {
                    f[j] += robot.m * r.acc[j];
                }
                // The law's floor at the reference's speed and the default gains.
                let g = &self.cfg.gains;
                let floor = t_min
                    + crate::spatial_control::speed_floor(
                        &g.floor_rate,
                        g.kv,
                        r.vel.norm(),
                        r.omega.norm(),
                    );
                let bounds = (
                    SVector::<f64, M>::repeat(floor),
                    SVector::<f64, M>::repeat(REF_TENSION_SHARE * t_max.min(1e9)),
                );
                tension::min_norm(&k.jac.transpose(), &f, &bounds.0, &bounds.1)
                    .is_ok_and(|d| d.feasible)
            });
            if inside {
                return tr;
            }
        }
        SpatialTrajectory::Setpoint { pose: [0.0; 6] }
    }

    /// The episode's simulated plant in the order of [`SPATIAL_PLANT_NAMES`].
    pub fn episode_plant(&self) -> [f64; 7] {
        let r = self.plant.robot();
        [
            r.m,
            r.inertia[(0, 0)],
            r.inertia[(1, 1)],
            r.inertia[(2, 2)],
            r.im[0],
            self.frame_scale,
            r.stiffness[0],
        ]
    }

    /// `Lambda_x, k_x, eps_x, Gamma_x, Kv` in force.
    pub fn applied_gains(&self) -> [f64; 5] {
        let g = &self.ctrl.gains;
        [g.lambda[0], g.k[0], g.eps[0], g.gamma[0], g.kv]
    }

    pub fn check_action(&self, a: &[f64]) -> Result<()> {
        let n = self.cfg.act_dim();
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

    fn apply_action(&mut self, a: &[f64]) -> f64 {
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
                let interval = self.certified_interval();
                // exp(0) is exactly 1: a zero action is the default gains, bit for bit.
                let m: [f64; 5] = std::array::from_fn(|i| {
                    (self.applied_action[i] * self.cfg.gain_range[i].ln()).exp()
                });
                let mut g = self.cfg.gains;
                g.lambda *= m[0];
                g.k *= m[1];
                g.eps *= m[2];
                g.gamma *= m[3];
                // The paper's condition Kv > Im (W of eq. 33 positive definite).
                g.kv = (g.kv * m[4]).max(1.05 * self.ctrl_model_im());
                if let Some(iv) = interval {
                    bound_to_certified(&mut g, &self.cfg.gains, iv);
                }
                self.ctrl.gains = g;
            }
            ActionMode::Residual => {
                let s = &self.cfg.residual_scale;
                self.ctrl.residual = Vector6::from_fn(|i, _| a[i] * s[i]);
                // Certified: the default gains' adaptation bounded as the zero
                // gain action bounds it.
                let cert = self.cfg.file.certificate.as_ref();
                if let (true, Some(iv)) =
                    (self.cfg.certified, cert.and_then(|c| c.interval(0.0, 0.0)))
                {
                    let mut g = self.cfg.gains;
                    bound_to_certified(&mut g, &self.cfg.gains, iv);
                    self.ctrl.gains = g;
                }
            }
        }
        chatter
    }

    /// With `certified`: the certified boundary-layer range at the gain
    /// action in force, `(a_Lambda, a_Kv)` first pulled along the segment to
    /// `(0, 0)` (certified, checked at construction) until it is in a
    /// certified cell (bisection; `applied_action` shows the result).
    fn certified_interval(&mut self) -> Option<(f64, f64)> {
        if !self.cfg.certified {
            return None;
        }
        let cert = self.cfg.file.certificate.as_ref()?;
        // The table bounds the linear gain (k + rho) / eps; the force the
        // robust term saturates at, k + rho, holds the plant only if eps is no
        // thinner than the default it was found at: eps is kept >= eps0.
        self.applied_action[2] = self.gain_action[2].max(0.0);
        let (al, ak) = (self.gain_action[0], self.gain_action[4]);
        if let Some(iv) = cert.interval(al, ak) {
            return Some(iv);
        }
        let ok = crate::certify::pull_fraction(|t| cert.interval(t * al, t * ak).is_some());
        self.applied_action[0] = ok * al;
        self.applied_action[4] = ok * ak;
        cert.interval(ok * al, ok * ak)
    }

    fn ctrl_model_im(&self) -> f64 {
        self.cfg
            .file
            .nominal
            .drum_inertia
            .iter()
            .cloned()
            .fold(0.0, f64::max)
    }

    /// Cable stretch rates `L1dot - L2dot` (m/s) as the controller estimates them.
    fn stretch_rate(&self) -> SVector<f64, M> {
        let s = &self.state;
        let k = self.ctrl.model().kinematics(&s.pose);
        k.jac * s.twist - s.qd * self.ctrl.model().r
    }

    pub fn step(&mut self, a: &[f64]) -> SpatialStepInfo {
        static NEVER: AtomicBool = AtomicBool::new(false);
        self.step_until(a, &NEVER).0
    }

    /// One agent step; the action must already be valid ([`Self::check_action`]).
    pub fn step_until(&mut self, a: &[f64], stop: &AtomicBool) -> (SpatialStepInfo, bool) {
        let chatter = self.apply_action(a);
        let t_min = self.cfg.file.t_min.max(1e-9);
        let t_max = self.cfg.t_max;
        let (w_over, w_vib) = (self.cfg.w_overload, self.cfg.w_vibration);
        let h = CONTROL_DT / self.substeps as f64;
        let mut tracking = 0.0;
        let mut sq = [0.0; 4];
        let (mut tension_cost, mut overload_cost, mut vibration) = (0.0, 0.0, 0.0);
        let mut min_tension = f64::INFINITY;
        let mut max_tension = f64::NEG_INFINITY;
        let mut reason = Termination::None;
        let mut n = 0;
        let mut finished = true;
        for _ in 0..self.cfg.periods_per_step {
            if n % STOP_CHECK_PERIODS == 0 && stop.load(Ordering::Relaxed) {
                finished = false;
                break;
            }
            let o = self.ctrl.update(&self.state, &self.reference, CONTROL_DT);
            let t0 = self.time();
            for j in 0..self.substeps {
                self.state =
                    spatial::rk4_step(&self.plant, t0 + j as f64 * h, &self.state, &o.u, h);
            }
            self.periods += 1;
            n += 1;
            self.reference = self.trajectory.eval(self.time(), &self.home);
            let s = &self.state;
            let ep = s.pose.p - self.reference.pos;
            let er = spatial::orientation_error(&s.pose.quat, &self.reference.quat);
            let (np, nr) = (ep.norm(), er.norm());
            tracking += np / 0.01 + nr / 0.1;
            sq[0] += ep[0] * ep[0];
            sq[1] += ep[1] * ep[1];
            sq[2] += ep[2] * ep[2];
            sq[3] += nr * nr;
            let t = self.plant.tensions(s);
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
                self.slack_time += CONTROL_DT;
            } else {
                self.slack_time = 0.0;
            }
            let s = &self.state;
            let (lo, hi) = &self.bounds;
            if self.plant.divergence(s).is_some() {
                reason = Termination::Diverged;
            } else if self.slack_time > self.cfg.slack_limit_s {
                reason = Termination::Slack;
            } else if (0..3).any(|j| s.pose.p[j] < lo[j] || s.pose.p[j] > hi[j]) {
                reason = Termination::LeftWorkspace;
            }
            if reason != Termination::None {
                break;
            }
        }
        self.steps += 1;
        let nf = n.max(1) as f64;
        let terminated = reason != Termination::None;
        let terms = [
            -(tracking / nf),
            -(self.cfg.w_tension * (tension_cost / nf)) - w_over * (overload_cost / nf),
            -(self.cfg.w_chatter * chatter),
            if terminated {
                -self.cfg.termination_penalty
            } else {
                0.0
            },
            -(w_vib * vibration / nf),
        ];
        self.last = SpatialStepInfo {
            reward: terms.iter().sum(),
            terminated,
            truncated: !terminated && self.steps >= self.cfg.max_steps,
            termination: reason,
            reward_tracking: terms[0],
            reward_tension: terms[1],
            reward_chatter: terms[2],
            reward_termination: terms[3],
            reward_vibration: terms[4],
            time: self.time(),
            min_tension,
            max_tension,
            mse: sq.map(|v| v / nf),
            gains: self.applied_gains(),
        };
        (self.last, finished)
    }

    /// Write the observation (see the env docstring's table) into `out`.
    pub fn observe(&mut self, out: &mut [f32]) {
        let s = self.state;
        let r = self.reference;
        let rot = spatial::rotation(&s.pose.quat);
        let mut ep = s.pose.p - r.pos;
        let mut er = spatial::orientation_error(&s.pose.quat, &r.quat);
        let mut ev = s.v() - r.vel;
        let mut ew = rot * s.w() - r.omega;
        if self.cfg.obs_noise > 0.0 {
            let sd = self.cfg.obs_noise;
            for i in 0..3 {
                ep[i] += sd * self.rng.normal();
                er[i] += sd * self.rng.normal();
                ev[i] += 10.0 * sd * self.rng.normal();
                ew[i] += 10.0 * sd * self.rng.normal();
            }
        }
        let g = &self.ctrl.gains;
        let tension = self.plant.tensions(&s);
        let stretch = self.stretch_rate();
        let agent_dt = self.cfg.periods_per_step as f64 * CONTROL_DT;
        let next = self.trajectory.eval(self.time() + agent_dt, &self.home);
        let next_rot = spatial::orientation_error(&next.quat, &Quat::new(1.0, 0.0, 0.0, 0.0));
        let k_file = {
            let k = &self.cfg.file.truth.stiffness;
            k.iter().sum::<f64>() / k.len() as f64
        };
        let k_now = self.plant.robot().stiffness.mean();
        let horizon = self.cfg.max_steps as f64 * agent_dt;
        let mut i = 0;
        let mut push = |x: f64| {
            if let Some(o) = out.get_mut(i) {
                // Smooth and one-to-one: nothing is lost at the bound.
                *o = (OBS_CLIP as f64 * (x / OBS_CLIP as f64).tanh()) as f32;
            }
            i += 1;
        };
        for j in 0..3 {
            push(ep[j] / POSE_SCALE);
        }
        for j in 0..3 {
            push(er[j] / POSE_SCALE);
        }
        for j in 0..3 {
            push(ev[j] / RATE_SCALE);
        }
        for j in 0..3 {
            push(ew[j] / RATE_SCALE);
        }
        for j in 0..3 {
            push((ev[j] + g.lambda[j] * ep[j]) / RATE_SCALE);
        }
        for j in 0..3 {
            push((ew[j] + g.lambda[3 + j] * er[j]) / RATE_SCALE);
        }
        for j in 0..6 {
            push(self.ctrl.rho[j].max(1e-30).ln() / 5.0);
        }
        for j in 0..M {
            push(tension[j] / TENSION_SCALE);
        }
        for j in 0..M {
            push(stretch[j] / STRETCH_SCALE);
        }
        for j in 0..3 {
            push(next.pos[j] - self.home[j]);
        }
        for j in 0..3 {
            push(next_rot[j]);
        }
        for j in 0..3 {
            push(next.vel[j]);
        }
        for j in 0..3 {
            push(next.omega[j]);
        }
        push((k_now / k_file).log10());
        push(self.time() / horizon);
        if self.cfg.action_mode == ActionMode::Gains {
            for j in 0..5 {
                push(self.applied_action[j]);
            }
        }
    }

    /// Anchors, attachment points in the world (both `M x 3`, flat) and tensions.
    pub fn frame(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let r = self.plant.robot();
        let k = r.kinematics(&self.state.pose);
        let anchors = r.anchors.iter().flat_map(|a| [a.x, a.y, a.z]).collect();
        let pts = (0..M)
            .flat_map(|i| {
                let b = self.state.pose.p + k.arms[i];
                [b.x, b.y, b.z]
            })
            .collect();
        (
            anchors,
            pts,
            self.plant.tensions(&self.state).as_slice().to_vec(),
        )
    }

    /// `[p (3), quat (4), v (3), omega_body (3), q (M), qd (M)]`.
    pub fn state_vec(&self) -> Vec<f64> {
        let s = &self.state;
        let mut v = Vec::with_capacity(13 + 2 * M);
        v.extend_from_slice(s.pose.p.as_slice());
        v.extend_from_slice(s.pose.quat.as_slice());
        v.extend_from_slice(s.v().as_slice());
        v.extend_from_slice(s.w().as_slice());
        v.extend_from_slice(s.q.as_slice());
        v.extend_from_slice(s.qd.as_slice());
        v
    }
}

/// Keep each axis's boundary-layer gain `(k + rho) / eps` of `g` inside
/// `[lo, hi]` times the defaults' (`d`): cap `k`, bound law (9) from below,
/// and cap the gain from above by widening the layer ([`SpatialGains::gain_cap`]).
fn bound_to_certified(g: &mut SpatialGains, d: &SpatialGains, range: (f64, f64)) {
    for i in 0..6 {
        let g0 = (d.k[i] + d.rho0[i]) / d.eps[i];
        // The planar mapping's k and lower edge; the upper edge as a cap on
        // the linear gain (the layer widens) rather than on rho, so that the
        // saturated force may still grow to k + rho_max.
        let (k, rho_min, _) =
            crate::certify::bound_axis(g.k[i], g.eps[i], g0, d.rho_min[i], d.rho_max[i], range);
        g.k[i] = k;
        g.rho_min[i] = rho_min;
        g.rho_max[i] = d.rho_max[i];
        g.gain_cap[i] = range.1 * g0;
    }
}

/// A spatial env with any supported cable count, dispatched once per call.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub enum AnySpatialEnv {
    M7(SpatialEnv<7>),
    M8(SpatialEnv<8>),
    M9(SpatialEnv<9>),
    M10(SpatialEnv<10>),
    M11(SpatialEnv<11>),
    M12(SpatialEnv<12>),
}

/// `$body` with `$e` bound to the concrete env.
#[macro_export]
macro_rules! on_spatial_env {
    ($env:expr, $e:ident => $body:expr) => {
        match $env {
            $crate::spatial_env::AnySpatialEnv::M7($e) => $body,
            $crate::spatial_env::AnySpatialEnv::M8($e) => $body,
            $crate::spatial_env::AnySpatialEnv::M9($e) => $body,
            $crate::spatial_env::AnySpatialEnv::M10($e) => $body,
            $crate::spatial_env::AnySpatialEnv::M11($e) => $body,
            $crate::spatial_env::AnySpatialEnv::M12($e) => $body,
        }
    };
}

impl AnySpatialEnv {
    pub fn new(cfg: SpatialEnvConfig, seed: u64) -> Result<Self> {
        Ok(match cfg.file.cables() {
            7 => AnySpatialEnv::M7(SpatialEnv::new(cfg, seed)?),
            8 => AnySpatialEnv::M8(SpatialEnv::new(cfg, seed)?),
            9 => AnySpatialEnv::M9(SpatialEnv::new(cfg, seed)?),
            10 => AnySpatialEnv::M10(SpatialEnv::new(cfg, seed)?),
            11 => AnySpatialEnv::M11(SpatialEnv::new(cfg, seed)?),
            12 => AnySpatialEnv::M12(SpatialEnv::new(cfg, seed)?),
            _ => return Err(crate::robot_file::unsupported_cables(&cfg.file)),
        })
    }

    pub fn cfg(&self) -> &SpatialEnvConfig {
        on_spatial_env!(self, e => &e.cfg)
    }

    pub fn check_restored(&mut self) -> Result<()> {
        on_spatial_env!(self, e => e.check_restored())
    }

    pub fn last_info(&self) -> &SpatialStepInfo {
        on_spatial_env!(self, e => e.last_info())
    }

    pub fn step(&mut self, a: &[f64]) -> SpatialStepInfo {
        on_spatial_env!(self, e => e.step(a))
    }

    pub fn episode_plant(&self) -> [f64; 7] {
        on_spatial_env!(self, e => e.episode_plant())
    }

    pub fn applied_gains(&self) -> [f64; 5] {
        on_spatial_env!(self, e => e.applied_gains())
    }

    pub fn steps(&self) -> u32 {
        on_spatial_env!(self, e => e.steps())
    }

    pub fn time(&self) -> f64 {
        on_spatial_env!(self, e => e.time())
    }

    pub fn frame(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        on_spatial_env!(self, e => e.frame())
    }

    pub fn state_vec(&self) -> Vec<f64> {
        on_spatial_env!(self, e => e.state_vec())
    }

    pub fn cables(&self) -> usize {
        self.cfg().file.cables()
    }

    /// `[c_v, c_w]` of the law's speed-dependent internal-force floor
    /// (zero without it).
    pub fn floor_rate(&self) -> [f64; 2] {
        on_spatial_env!(self, e => e.ctrl.gains.floor_rate)
    }

    /// Reference positions (world) at `times`, flat `n x 3`.
    pub fn reference_positions(&self, times: &[f64]) -> Vec<f64> {
        on_spatial_env!(self, e => times
            .iter()
            .flat_map(|&t| {
                let p = e.trajectory.eval(t, &e.home()).pos;
                [p.x, p.y, p.z]
            })
            .collect())
    }
}

/// Write one spatial step info into a row of [`SPATIAL_INFO_COLUMNS`].
pub fn spatial_info_row(info: &SpatialStepInfo, row: &mut [f64]) {
    crate::write_info_row!(info, row);
}

impl AgentEnv for AnySpatialEnv {
    type Options = SpatialResetOptions;
    const INFO_WIDTH: usize = SPATIAL_INFO_COLUMNS.len();
    fn obs_dim(&self) -> usize {
        self.cfg().obs_dim()
    }
    fn act_dim(&self) -> usize {
        self.cfg().act_dim()
    }
    fn periods_per_step(&self) -> u32 {
        self.cfg().periods_per_step
    }
    fn seed(&mut self, seed: u64) {
        on_spatial_env!(self, e => e.seed(seed))
    }
    fn reset(&mut self, opts: &SpatialResetOptions) -> Result<()> {
        on_spatial_env!(self, e => e.reset(opts))
    }
    fn check_action(&self, a: &[f64]) -> Result<()> {
        on_spatial_env!(self, e => e.check_action(a))
    }
    fn step_until(&mut self, a: &[f64], stop: &AtomicBool) -> ((f64, bool, bool), bool) {
        let (s, finished) = on_spatial_env!(self, e => e.step_until(a, stop));
        ((s.reward, s.terminated, s.truncated), finished)
    }
    fn observe(&mut self, out: &mut [f32]) {
        on_spatial_env!(self, e => e.observe(out))
    }
    fn info_row(&self, row: &mut [f64]) {
        spatial_info_row(self.last_info(), row)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(mode: ActionMode, task: SpatialTask) -> SpatialEnvConfig {
        SpatialEnvConfig::v1(RobotFile::shipped("ipanema2").unwrap(), mode, task).unwrap()
    }

    #[test]
    fn zero_gain_action_is_the_core_composite_run() {
        // The env's speed floor passed to the core run as its setting.
        let mut c = cfg(ActionMode::Gains, SpatialTask::CaseS);
        c.randomize_plant = false;
        let mut env = SpatialEnv::<8>::new(c, 3).unwrap();
        let f = RobotFile::shipped("ipanema2").unwrap();
        let rate = env.ctrl.gains.floor_rate;
        assert!(rate[0] > 0.0);
        let set = [("ctrl.floor_rate".to_string(), rate.to_vec())];
        let run =
            crate::spatial_control::run_case_s(&f, "composite", 2.0, None, 0.0, &set, "min_norm")
                .unwrap();
        for k in 0..99 {
            env.step(&[0.0; 5]);
            let row = 20 * (k + 1);
            assert_eq!(
                env.state.pose.p.as_slice(),
                &run.pose[7 * row..7 * row + 3],
                "step {k}"
            );
            assert_eq!(
                env.state.pose.quat.as_slice(),
                &run.pose[7 * row + 3..7 * row + 7]
            );
            assert_eq!(env.state.q.as_slice(), &run.q[8 * row..8 * row + 8]);
        }
    }

    #[test]
    fn random_references_start_at_home_and_episodes_are_seeded() {
        let c = cfg(ActionMode::Gains, SpatialTask::Random);
        let mut a = SpatialEnv::<8>::new(c.clone(), 7).unwrap();
        let mut b = SpatialEnv::<8>::new(c, 7).unwrap();
        let mut kinds = [0; 4];
        for _ in 0..12 {
            a.reset(&SpatialResetOptions::default()).unwrap();
            b.reset(&SpatialResetOptions::default()).unwrap();
            let r0 = a.trajectory.eval(0.0, &a.home());
            assert!((r0.pos - a.home()).norm() < 1e-12);
            assert_eq!(a.trajectory, b.trajectory);
            kinds[match a.trajectory {
                SpatialTrajectory::Circle { .. } => 0,
                SpatialTrajectory::Lissajous { .. } => 1,
                SpatialTrajectory::MinJerk { .. } => 2,
                _ => 3,
            }] += 1;
            let sa = a.step(&[0.3, -0.2, 0.1, 0.5, -0.4]);
            let sb = b.step(&[0.3, -0.2, 0.1, 0.5, -0.4]);
            assert_eq!(sa.reward.to_bits(), sb.reward.to_bits());
        }
        assert!(kinds[0] > 0 && kinds[1] > 0 && kinds[2] > 0, "{kinds:?}");
    }

    #[test]
    fn random_references_stay_in_the_reach_the_floor_covers() {
        let mut env = SpatialEnv::<8>::new(cfg(ActionMode::Gains, SpatialTask::Random), 3).unwrap();
        for _ in 0..60 {
            env.reset(&SpatialResetOptions::default()).unwrap();
            for i in 0..=400 {
                let t = 20.0 * i as f64 / 400.0;
                let (c, _, _) = env.trajectory.coords(t).unwrap();
                for j in 0..3 {
                    assert!(c[j].abs() <= REF_REACH[j] + 1e-12, "{:?}", env.trajectory);
                    assert!(
                        c[3 + j].abs() <= REF_TILT[j] + 1e-12,
                        "{:?}",
                        env.trajectory
                    );
                }
            }
        }
    }

    #[test]
    fn the_floor_rate_is_zero_without_frame_error_and_grows_with_it() {
        let file = crate::robot_file::RobotFile::shipped("ipanema2").unwrap();
        let (_, nominal) = file.spatial::<8>().unwrap();
        assert_eq!(fast_term_floor_rate(&nominal, (1.0, 1.0)), [0.0, 0.0]);
        let a = fast_term_floor_rate(&nominal, (1.0, 1.05));
        let b = fast_term_floor_rate(&nominal, (1.0, 1.1));
        assert!(
            a[0] > 0.0 && a[1] > 0.0 && b[0] > a[0] && b[1] > a[1],
            "{a:?} {b:?}"
        );
        // A scale below 1 counts as well as one above.
        assert!(fast_term_floor_rate(&nominal, (0.95, 1.0))[0] > 0.0);
        // The env puts it on the law's gains, or leaves the law alone.
        let env = SpatialEnv::<8>::new(cfg(ActionMode::Gains, SpatialTask::Random), 1).unwrap();
        assert_eq!(env.ctrl.gains.floor_rate, b);
        let mut c = cfg(ActionMode::Gains, SpatialTask::Random);
        c.set("env.fast_term_floor", &[0.0]).unwrap();
        assert_eq!(
            SpatialEnv::<8>::new(c, 1).unwrap().ctrl.gains.floor_rate,
            [0.0; 2]
        );
    }

    #[test]
    fn actions_outside_the_space_are_refused_and_sizes_follow_m() {
        let env = SpatialEnv::<8>::new(cfg(ActionMode::Residual, SpatialTask::CaseS), 1).unwrap();
        assert_eq!(env.cfg.obs_dim(), 54);
        assert!(env.check_action(&[0.0; 6]).is_ok());
        assert!(env.check_action(&[0.0; 5]).is_err());
        assert!(env.check_action(&[0.0, 0.0, 1.5, 0.0, 0.0, 0.0]).is_err());
        assert!(env
            .check_action(&[f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0])
            .is_err());
        let e = cfg(ActionMode::Gains, SpatialTask::CaseS);
        assert_eq!(e.obs_dim(), 59);
        let mut c = e.clone();
        c.set("env.certified", &[1.0]).unwrap();
        assert!(c.validate().is_ok());
        c.set("env.plant_range.mass", &[10.0, 14.0]).unwrap();
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("plant_ranges.mass"));
        c.set("env.certified", &[0.0]).unwrap();
        c.controller = SpatialLaw::Ctc;
        assert!(c.validate().unwrap_err().to_string().contains("controller"));
    }
}
