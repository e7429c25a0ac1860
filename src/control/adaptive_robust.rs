//! The paper's adaptive robust law (eqs. 4-9); with the fast term it is the
//! proposed composite controller, without it the baseline of ref. 20.

use super::{ControlOutput, Controller, Measurement, ModelTerms};
use crate::geometry::Pose;
use crate::params::{Gains, RobotParams};
use crate::trajectory::Reference;
use nalgebra::SVector;

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct AdaptiveRobust {
    model: RobotParams,
    gains: Gains,
    /// Internal force of the last period (its release is rate-limited).
    #[serde(default)]
    alpha: f64,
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
            alpha: 0.0,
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
        let robust = robust_term(&g.k, &self.rho, &s, &g.eps);
        let f = terms.meq_times(&xrdd) + terms.ceq_times(&xrd) + terms.neq - robust;
        let out = terms.torques(
            &f,
            &self.model,
            g,
            m,
            self.fast_term,
            s,
            &mut self.alpha,
            dt,
        );
        law9_update(
            &mut self.rho,
            &s,
            &g.eps,
            &g.gamma,
            &g.rho_min,
            &g.rho_max,
            dt,
        );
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

/// The robust term `(k + rho) tanh(S / eps)`, per axis of any robot.
#[inline]
pub fn robust_term<const N: usize>(
    k: &SVector<f64, N>,
    rho: &SVector<f64, N>,
    s: &SVector<f64, N>,
    eps: &SVector<f64, N>,
) -> SVector<f64, N> {
    SVector::from_fn(|i, _| (k[i] + rho[i]) * (s[i] / eps[i]).tanh())
}

/// [`law9_step`] on every axis of `rho`.
#[inline]
pub fn law9_update<const N: usize>(
    rho: &mut SVector<f64, N>,
    s: &SVector<f64, N>,
    eps: &SVector<f64, N>,
    gamma: &SVector<f64, N>,
    rho_min: &SVector<f64, N>,
    rho_max: &SVector<f64, N>,
    dt: f64,
) {
    for i in 0..N {
        rho[i] = law9_step(rho[i], s[i], eps[i], gamma[i], (rho_min[i], rho_max[i]), dt);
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
