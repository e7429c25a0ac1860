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
        let eps = widened_layer(&g.eps, &g.k, &self.rho, &g.slope_cap);
        let robust = robust_term(&g.k, &self.rho, &s, &eps);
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
            &eps,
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

/// The boundary layer in force: `eps`, widened on each axis where the gain
/// `(k + rho) / eps` would exceed `slope_cap`, to `(k + rho) / slope_cap`.
/// The certificate bounds only that gain (the robust term's slope inside the
/// layer), so widening keeps it while the force `k + rho` outside the layer
/// may still grow to meet a disturbance; capping `k + rho` instead (v1-v3)
/// leaves a narrow layer with a weak force. An infinite cap gives `eps`.
#[inline]
pub fn widened_layer<const N: usize>(
    eps: &SVector<f64, N>,
    k: &SVector<f64, N>,
    rho: &SVector<f64, N>,
    slope_cap: &SVector<f64, N>,
) -> SVector<f64, N> {
    SVector::from_fn(|i, _| eps[i].max((k[i] + rho[i]) / slope_cap[i]))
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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn an_infinite_slope_cap_leaves_the_layer_as_it_is() {
        let eps = Vector3::new(0.05, 0.05, 0.1);
        let k = Vector3::new(2.0, 8.0, 1.0);
        let rho = Vector3::new(0.3, 5.0, 1e-3);
        let inf = Vector3::repeat(f64::INFINITY);
        // Bit for bit: v1-v3 and paper mode run through this path too.
        assert_eq!(widened_layer(&eps, &k, &rho, &inf), eps);
    }

    #[test]
    fn a_widened_layer_keeps_the_slope_under_the_cap_and_the_force() {
        let eps = Vector3::new(0.0125, 0.05, 0.025);
        let k = Vector3::new(8.0, 0.5, 0.25);
        let rho = Vector3::new(0.1, 0.1, 5.0);
        let cap = Vector3::new(100.0, 100.0, 20.0);
        let w = widened_layer(&eps, &k, &rho, &cap);
        for i in 0..3 {
            assert!(w[i] >= eps[i]);
            // The robust term's slope at S = 0, by central differences.
            let h = 1e-7 * w[i];
            let f = |s: f64| {
                let mut v = Vector3::zeros();
                v[i] = s;
                robust_term(&k, &rho, &v, &w)[i]
            };
            let slope = (f(h) - f(-h)) / (2.0 * h);
            assert!(slope <= cap[i] * (1.0 + 1e-6), "axis {i}: {slope}");
            // Far outside the layer the force is k + rho, as without a cap.
            assert!((f(1e3) - (k[i] + rho[i])).abs() < 1e-9);
        }
        // Axis 1 was under its cap: untouched.
        assert_eq!(w[1], eps[1]);
        // Axes 0 and 2 were over: the slope is exactly the cap.
        assert!(((k[0] + rho[0]) / w[0] - cap[0]).abs() < 1e-9);
        assert!(((k[2] + rho[2]) / w[2] - cap[2]).abs() < 1e-9);
    }
}
