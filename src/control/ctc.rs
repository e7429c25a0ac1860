//! Composite nonlinear controller of ref. 21: inverse dynamics on the nominal
//! model without adaptation,
//! `F = Mhat_eq (xdd_d - Kd xtdot - Kp xt) + Chat_eq xd + Nhat_eq`,
//! plus the fast term and the internal force.

use super::{ControlOutput, Controller, Measurement, ModelTerms};
use crate::params::{Gains, RobotParams};
use crate::trajectory::Reference;

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct CompositeCtc {
    model: RobotParams,
    gains: Gains,
    /// Internal force of the last period (its release is rate-limited).
    #[serde(default)]
    alpha: f64,
}

impl CompositeCtc {
    pub fn new(model: RobotParams, gains: Gains) -> Self {
        CompositeCtc {
            model,
            gains,
            alpha: 0.0,
        }
    }
}

impl Controller for CompositeCtc {
    #[inline]
    fn update(&mut self, m: &Measurement, r: &Reference, dt: f64) -> ControlOutput {
        let g = &self.gains;
        let terms = ModelTerms::new(&self.model, m);
        let xt = m.x - r.pos;
        let xtd = m.xd - r.vel;
        let v = r.acc - g.ctc_kd.component_mul(&xtd) - g.ctc_kp.component_mul(&xt);
        let f = terms.meq_times(&v) + terms.ceq_times(&m.xd) + terms.neq;
        let s = xtd + g.lambda.component_mul(&xt);
        terms.torques(&f, &self.model, g, m, true, s, &mut self.alpha, dt)
    }
    fn set_gains(&mut self, gains: Gains) {
        self.gains = gains;
    }
    fn gains(&self) -> &Gains {
        &self.gains
    }
}
