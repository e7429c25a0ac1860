//! Controllers of the paper's section 5, behind one trait.
//!
//! All of them compute a Cartesian drum-side force `F` (N m: the units of
//! `r * force`), map it to motor torques through `Jhat_dagger`, add the internal
//! force that keeps every commanded tension at or above `t_min`, and (all but
//! `adaptive_robust`) add the fast term `Kv (L1dot - L2dot)`.

mod adaptive_robust;
mod ctc;
mod internal_force;
mod pid;

pub use adaptive_robust::{law9_step, law9_update, robust_term, AdaptiveRobust};
pub use ctc::CompositeCtc;
pub use internal_force::{internal_force, ModelTerms};
pub use pid::CompositePid;

use crate::error::{CdprError, Result};
use crate::geometry::{Cables, Pose};
use crate::params::{Gains, RobotParams};
use crate::trajectory::Reference;

/// Smoothing speeds `v0` (m/s) and `w0` (rad/s) of the speed-dependent floor:
/// `s(x, x0) = sqrt(x^2 + x0^2) - x0` is `x - x0` or more, and flat at rest.
pub const FLOOR_SMOOTHING: [f64; 2] = [0.05, 0.05];

/// The speed-dependent part (N) of the internal-force floor, `Kv (c_v s(|v|,
/// v0) + c_w s(|w|, w0))`, under a fast-term gain `kv` at platform speed `v`
/// (m/s) and angular rate `w` (rad/s); `floor_rate = [c_v, c_w]` (1/s, m/s).
/// It covers the fast term's stretch-rate error under an anchor error
/// (docs/spatial_env.md). Its gradient is zero at rest, so a hold's
/// linearisation (and a certificate) does not see it.
pub fn speed_floor(floor_rate: &[f64; 2], kv: f64, v: f64, w: f64) -> f64 {
    // sqrt(x^2 + x0^2) - x0, without the cancellation near rest.
    let s = |x: f64, x0: f64| x * x / ((x * x + x0 * x0).sqrt() + x0);
    kv * (floor_rate[0] * s(v, FLOOR_SMOOTHING[0]) + floor_rate[1] * s(w, FLOOR_SMOOTHING[1]))
}

/// Fastest fall (N/s) of the internal force that keeps the cables' common
/// mode out of slack: all drums turning along the null vector with the
/// platform still, `Im q'' + Kv r q' + K r^2 q = r t`, natural frequency `w =
/// r sqrt(K / Im)`, damping ratio `zeta = Kv / (2 sqrt(Im K))`. With `zeta >=
/// 1` a drop of any speed gives no undershoot: `inf`. Below, `t_min w / 4`: a
/// release at rate `R` that stops leaves the mode an energy `z^2 + z'^2 /
/// w^2` of at most `(R / w)^2 (1 + 4 zeta^2)`, which only decays, so the
/// tension undershoots by at most `(R / w) sqrt(1 + 4 zeta^2) < 0.56 t_min`.
/// `k` the cable stiffness (N/m), `kv` the smallest fast-term gain, `im =
/// (lo, hi)` the range of drum inertias (kg m^2): `w` at `lo`, `zeta` at `hi`,
/// the worst of each; `t_min` counts as at least 1 N.
pub fn release_rate(t_min: f64, r: f64, k: f64, kv: f64, im: (f64, f64)) -> f64 {
    if kv >= 2.0 * (im.1 * k).sqrt() {
        return f64::INFINITY;
    }
    t_min.max(1.0) * r * (k / im.0).sqrt() / 4.0
}

/// What the controller measures each control period: the exact pose, its rate
/// and the drum angles and rates (encoders).
#[derive(Debug, Clone, Copy)]
pub struct Measurement {
    pub x: Pose,
    pub xd: Pose,
    pub q: Cables,
    pub qd: Cables,
}

/// One control update.
#[derive(Debug, Clone, Copy)]
pub struct ControlOutput {
    /// Motor torques to hold over the next period (N m).
    pub u: Cables,
    /// Commanded tensions `-u_r / r`, after the internal-force step (N).
    pub commanded_tension: Cables,
    /// Sliding surface `S` (adaptive law) or `xtdot + Lambda xt` (others).
    pub s: Pose,
}

/// A sampled-data controller running once per control period.
pub trait Controller {
    /// Compute the torques for measurement `m` against reference `r`, then
    /// advance the controller's own state by one period `dt` (s).
    fn update(&mut self, m: &Measurement, r: &Reference, dt: f64) -> ControlOutput;
    /// The adaptive gains `rho` in force, for controllers that have them.
    fn rho(&self) -> Option<Pose> {
        None
    }
    /// Replace the gains (takes effect at the next update; internal state kept).
    fn set_gains(&mut self, gains: Gains);
    fn gains(&self) -> &Gains;
}

/// The four controllers by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ControllerKind {
    Composite,
    AdaptiveRobust,
    CompositePid,
    CompositeCtc,
}

pub const CONTROLLER_NAMES: &str = "composite, adaptive_robust, composite_pid, composite_ctc";

impl ControllerKind {
    /// Every law but `adaptive_robust` has the fast term.
    pub fn fast_term(self) -> bool {
        self != ControllerKind::AdaptiveRobust
    }

    pub fn from_name(name: &str) -> Result<Self> {
        Ok(match name {
            "composite" => ControllerKind::Composite,
            "adaptive_robust" => ControllerKind::AdaptiveRobust,
            "composite_pid" => ControllerKind::CompositePid,
            "composite_ctc" => ControllerKind::CompositeCtc,
            _ => {
                return Err(CdprError::UnknownChoice {
                    what: "controller".into(),
                    name: name.into(),
                    expected: CONTROLLER_NAMES.into(),
                })
            }
        })
    }

    pub fn name(&self) -> &'static str {
        match self {
            ControllerKind::Composite => "composite",
            ControllerKind::AdaptiveRobust => "adaptive_robust",
            ControllerKind::CompositePid => "composite_pid",
            ControllerKind::CompositeCtc => "composite_ctc",
        }
    }

    pub fn is_adaptive(&self) -> bool {
        matches!(
            self,
            ControllerKind::Composite | ControllerKind::AdaptiveRobust
        )
    }
}

/// Enum dispatch over the concrete controllers (cheap to clone and copy into
/// batched environments).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub enum AnyController {
    Adaptive(AdaptiveRobust),
    Pid(CompositePid),
    Ctc(CompositeCtc),
}

impl AnyController {
    pub fn new(kind: ControllerKind, model: RobotParams, gains: Gains) -> Self {
        match kind {
            ControllerKind::Composite => {
                AnyController::Adaptive(AdaptiveRobust::new(model, gains, true))
            }
            ControllerKind::AdaptiveRobust => {
                AnyController::Adaptive(AdaptiveRobust::new(model, gains, false))
            }
            ControllerKind::CompositePid => AnyController::Pid(CompositePid::new(model, gains)),
            ControllerKind::CompositeCtc => AnyController::Ctc(CompositeCtc::new(model, gains)),
        }
    }

    fn inner(&self) -> &dyn Controller {
        match self {
            AnyController::Adaptive(c) => c,
            AnyController::Pid(c) => c,
            AnyController::Ctc(c) => c,
        }
    }
}

impl Controller for AnyController {
    #[inline]
    fn update(&mut self, m: &Measurement, r: &Reference, dt: f64) -> ControlOutput {
        match self {
            AnyController::Adaptive(c) => c.update(m, r, dt),
            AnyController::Pid(c) => c.update(m, r, dt),
            AnyController::Ctc(c) => c.update(m, r, dt),
        }
    }
    fn rho(&self) -> Option<Pose> {
        self.inner().rho()
    }
    fn set_gains(&mut self, gains: Gains) {
        match self {
            AnyController::Adaptive(c) => c.set_gains(gains),
            AnyController::Pid(c) => c.set_gains(gains),
            AnyController::Ctc(c) => c.set_gains(gains),
        }
    }
    fn gains(&self) -> &Gains {
        self.inner().gains()
    }
}
