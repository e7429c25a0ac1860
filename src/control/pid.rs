//! Composite robust PID of ref. 26: `F = Nhat_eq - Kp xt - Ki int(xt) - Kd xtdot`,
//! plus the fast term and the internal force.

use super::{ControlOutput, Controller, Measurement, ModelTerms};
use crate::geometry::Pose;
use crate::params::{Gains, RobotParams};
use crate::trajectory::Reference;

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct CompositePid {
    model: RobotParams,
    gains: Gains,
    /// Internal force of the last period (its release is rate-limited).
    #[serde(default)]
    alpha: f64,
    integral: Pose,
}

impl CompositePid {
    pub fn new(model: RobotParams, gains: Gains) -> Self {
        CompositePid {
            model,
            gains,
            integral: Pose::zeros(),
            alpha: 0.0,
        }
    }
}

impl Controller for CompositePid {
    #[inline]
    fn update(&mut self, m: &Measurement, r: &Reference, dt: f64) -> ControlOutput {
        let g = &self.gains;
        let terms = ModelTerms::new(&self.model, m);
        let xt = m.x - r.pos;
        let xtd = m.xd - r.vel;
        let f = terms.neq
            - g.pid_kp.component_mul(&xt)
            - g.pid_ki.component_mul(&self.integral)
            - g.pid_kd.component_mul(&xtd);
        let s = xtd + g.lambda.component_mul(&xt);
        let out = terms.torques(&f, &self.model, g, m, true, s, &mut self.alpha, dt);
        self.integral += xt * dt;
        out
    }
    fn set_gains(&mut self, gains: Gains) {
        self.gains = gains;
    }
    fn gains(&self) -> &Gains {
        &self.gains
    }
}
