//! The paper's adaptive robust law (eqs. 4-9); with the fast term it is the
//! proposed composite controller, without it the baseline of ref. 20.

use super::{ControlOutput, Controller, Measurement, ModelTerms};
use crate::geometry::Pose;
use crate::params::{Gains, RobotParams};
use crate::trajectory::Reference;

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct AdaptiveRobust {
    model: RobotParams,
    gains: Gains,
    fast_term: bool,
    rho: Pose,
}

impl AdaptiveRobust {
    pub fn new(model: RobotParams, gains: Gains, fast_term: bool) -> Self {
        AdaptiveRobust {
            model,
            gains,
            fast_term,
            rho: gains.rho0,
        }
    }
}

impl Controller for AdaptiveRobust {
    #[inline]
    fn update(&mut self, m: &Measurement, r: &Reference, dt: f64) -> ControlOutput {
        let g = &self.gains;
        let terms = ModelTerms::new(&self.model, m);
        let xt = m.x - r.pos;
        let xtd = m.xd - r.vel;
        let s = xtd + g.lambda.component_mul(&xt);
        let xrd = r.vel - g.lambda.component_mul(&xt);
        let xrdd = r.acc - g.lambda.component_mul(&xtd);
        let kd = g.k + self.rho;
        let robust = Pose::from_fn(|i, _| kd[i] * (s[i] / g.eps[i]).tanh());
        let f = terms.meq_times(&xrdd) + terms.ceq_times(&xrd) + terms.neq - robust;
        let out = terms.torques(&f, &self.model, g, m, self.fast_term, s);
        for i in 0..3 {
            self.rho[i] = law9_step(
                self.rho[i],
                s[i],
                g.eps[i],
                g.gamma[i],
                (g.rho_min[i], g.rho_max[i]),
                dt,
            );
        }
        out
    }

    fn rho(&self) -> Option<Pose> {
        Some(self.rho)
    }
    fn set_gains(&mut self, gains: Gains) {
        self.gains = gains;
    }
    fn gains(&self) -> &Gains {
        &self.gains
    }
}

/// Law (9) for one axis, forward Euler over one period `dt` and projected
/// onto `bounds = (rho_min, rho_max)`: `rho` grows at `|S| rho / Gamma` while
/// `|S|` is outside the boundary layer `eps` and decays at that rate inside.
#[inline]
pub fn law9_step(rho: f64, s: f64, eps: f64, gamma: f64, bounds: (f64, f64), dt: f64) -> f64 {
    let a = s.abs();
    let sgn = if a > eps {
        1.0
    } else if a < eps {
        -1.0
    } else {
        0.0
    };
    let rate = a * sgn * rho / gamma;
    (rho + dt * rate).clamp(bounds.0, bounds.1)
}
