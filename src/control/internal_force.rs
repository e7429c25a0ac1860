//! Model terms shared by the controllers, and the internal-force step.

use super::{ControlOutput, Measurement};
use crate::geometry::{null_vector, Cables, Jacobian, Pose};
use crate::params::{Gains, RobotParams};
use nalgebra::Matrix4x3;

/// The nominal model evaluated at the measured pose (eq. 10). `Meq` and `Ceq`
/// are applied to vectors rather than formed: `Meq v = r M v + r^-1 J^T Im J v`,
/// `Ceq v = r C v + r^-1 J^T Im Jdot v` (`C = 0` for the planar robot).
pub struct ModelTerms {
    /// Nominal Jacobian `Jhat`.
    pub jac: Jacobian,
    /// Its time derivative at the measured rate.
    pub jdot: Jacobian,
    /// `Jhat_dagger = Jhat (Jhat^T Jhat)^-1`, the pseudo-inverse of `Jhat^T`.
    pub jdag: Matrix4x3<f64>,
    /// `Neq = r (G + Fd xd)`.
    pub neq: Pose,
    /// Unit positive null vector of `Jhat^T` (zero when none exists).
    pub null: Cables,
    mass: Pose,
    im: Cables,
    r: f64,
}

impl ModelTerms {
    #[inline]
    pub fn new(model: &RobotParams, m: &Measurement) -> Self {
        let k = model.geometry.kinematics(&m.x);
        let jac = k.jac;
        // Outside wrench closure the Gram matrix can still be invertible; if it is
        // not, the pose is singular and no Cartesian force can be realised: use
        // zero rather than NaN so the divergence check, not a NaN, ends the run.
        let jdag = (jac.transpose() * jac)
            .try_inverse()
            .map(|inv| jac * inv)
            .unwrap_or_else(Matrix4x3::zeros);
        ModelTerms {
            jac,
            jdot: k.jac_dot(&m.xd),
            jdag,
            neq: (model.gravity() + model.fd.component_mul(&m.xd)) * model.r,
            null: null_vector(&jac).unwrap_or_else(Cables::zeros),
            mass: Pose::new(model.m, model.m, model.iz),
            im: model.im,
            r: model.r,
        }
    }

    /// `Meq v`.
    #[inline]
    pub fn meq_times(&self, v: &Pose) -> Pose {
        self.mass.component_mul(v) * self.r
            + self.jac.tr_mul(&self.im.component_mul(&(self.jac * v))) / self.r
    }

    /// `Ceq v`.
    #[inline]
    pub fn ceq_times(&self, v: &Pose) -> Pose {
        self.jac.tr_mul(&self.im.component_mul(&(self.jdot * v))) / self.r
    }

    /// `u = Jhat_dagger F + r Q (+ Kv (L1dot - L2dot))`, the common tail of every
    /// composite law. `alpha` is the internal force of the last period (N,
    /// along the unit null vector), updated here; `dt` the period (s).
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub fn torques(
        &self,
        f: &Pose,
        model: &RobotParams,
        gains: &Gains,
        m: &Measurement,
        fast_term: bool,
        s: Pose,
        alpha: &mut f64,
        dt: f64,
    ) -> ControlOutput {
        let r = model.r;
        let u_f = self.jdag * (f + gains.residual);
        let t_min = if gains.floor_rate == [0.0; 2] {
            gains.t_min
        } else {
            let v = (m.xd[0] * m.xd[0] + m.xd[1] * m.xd[1]).sqrt();
            gains.t_min + super::speed_floor(&gains.floor_rate, gains.kv.max(), v, m.xd[2].abs())
        };
        // The internal force may not fall faster than `release_rate` (an
        // infinite rate, the paper's, gives -inf: no limit).
        let alpha_min = *alpha - gains.release_rate * dt;
        let (u_r, commanded, a) = internal_force(&u_f, &self.null, r, t_min, alpha_min);
        *alpha = a;
        let mut u = u_r;
        if fast_term {
            let stretch_rate = self.jac * m.xd - m.qd * r;
            u += gains.kv.component_mul(&stretch_rate);
        }
        ControlOutput {
            u,
            commanded_tension: commanded,
            s,
        }
    }
}

/// Internal-force step: given the torques `u_f = Jhat_dagger F`, add
/// `r Q = -r alpha n` with the smallest `alpha >= 0` that makes every commanded
/// tension `tc = -u / r` at least `t_min`. Entries of `n` that are not positive
/// (outside wrench closure) cannot raise their cable and are skipped; `alpha`
/// is at least `alpha_min` (the release limit; `-inf` for none). Returns
/// `(u_r, commanded tensions, alpha)`.
#[inline]
pub fn internal_force(
    u_f: &Cables,
    null: &Cables,
    r: f64,
    t_min: f64,
    alpha_min: f64,
) -> (Cables, Cables, f64) {
    let tc = -u_f / r;
    let mut alpha: f64 = alpha_min.max(0.0);
    for i in 0..4 {
        if null[i] > 1e-12 {
            alpha = alpha.max((t_min - tc[i]) / null[i]);
        }
    }
    let tension = tc + null * alpha;
    (-tension * r, tension, alpha)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Pose;

    #[test]
    fn internal_force_lifts_the_lowest_tension_to_t_min() {
        let g = crate::geometry::Geometry::rectangle(2.0, 2.0, 0.15);
        let k = g.kinematics(&Pose::new(0.3, -0.2, 0.1));
        let n = null_vector(&k.jac).unwrap();
        let u_f = Cables::new(-0.5, 0.7, -0.1, 0.2);
        let (u, t, _) = internal_force(&u_f, &n, 0.035, 5.0, f64::NEG_INFINITY);
        assert!((t.min() - 5.0).abs() < 1e-9, "{t}");
        // The added torques lie in the null space: the wrench is unchanged.
        assert!((k.jac.transpose() * (u - u_f)).norm() < 1e-12);
        // Already high tensions are left alone.
        let (u2, _, _) = internal_force(
            &(-Cables::repeat(50.0) * 0.035),
            &n,
            0.035,
            5.0,
            f64::NEG_INFINITY,
        );
        assert!((u2 + Cables::repeat(50.0 * 0.035)).norm() < 1e-12);
    }

    #[test]
    fn the_release_limit_lets_the_internal_force_fall_at_its_rate_only() {
        let cfg = crate::params::SimConfig::paper(1e4);
        let mut gains = cfg.gains;
        gains.t_min = 20.0;
        let m = Measurement {
            x: Pose::new(0.1, 0.05, 0.02),
            xd: Pose::zeros(),
            q: Cables::zeros(),
            qd: Cables::zeros(),
        };
        let terms = ModelTerms::new(&cfg.model, &m);
        // A force that needs a large internal force, then one that needs little.
        let (big, small) = (Pose::new(-40.0, 5.0, 0.2), Pose::new(0.0, 1.0, 0.0));
        let dt = 1e-3;
        let run = |rate: f64| {
            let mut g = gains;
            g.release_rate = rate;
            let mut alpha = 0.0;
            [&big, &small, &small].map(|f| {
                let o = terms.torques(f, &cfg.model, &g, &m, false, Pose::zeros(), &mut alpha, dt);
                // The internal force is the commanded tensions' null coordinate.
                (o, o.commanded_tension.dot(&terms.null))
            })
        };
        let free = run(f64::INFINITY);
        let limited = run(500.0);
        assert!(free[0].1 > 100.0, "{}", free[0].1);
        // Rising is never limited; falling is, by 500 N/s x 1 ms per period.
        assert_eq!(free[0].1, limited[0].1);
        assert!((limited[1].1 - (free[0].1 - 0.5)).abs() < 1e-9);
        assert!((limited[2].1 - (free[0].1 - 1.0)).abs() < 1e-9);
        assert!(free[1].1 < free[0].1 - 50.0 && free[1].0.commanded_tension.min() >= 20.0 - 1e-9);
        // The platform's wrench is the same either way: only the null space differs.
        let d = terms.jac.transpose() * (limited[1].0.u - free[1].0.u);
        assert!(d.norm() < 1e-9, "{d}");
    }

    /// Commanded tensions of one period from a fresh internal force, no fast term.
    fn commanded(
        terms: &ModelTerms,
        model: &RobotParams,
        f: &Pose,
        gains: &Gains,
        m: &Measurement,
    ) -> Cables {
        terms
            .torques(f, model, gains, m, false, Pose::zeros(), &mut 0.0, 1e-3)
            .commanded_tension
    }

    #[test]
    fn the_speed_floor_lifts_the_commanded_tensions_while_moving() {
        let cfg = crate::params::SimConfig::paper(1e4);
        let mut gains = cfg.gains;
        gains.t_min = 20.0;
        let m = Measurement {
            x: Pose::new(0.2, 0.1, 0.05),
            xd: Pose::new(0.3, -0.4, 0.2),
            q: Cables::zeros(),
            qd: Cables::zeros(),
        };
        let terms = ModelTerms::new(&cfg.model, &m);
        let f = Pose::new(1.0, -2.0, 0.1);
        let plain = commanded(&terms, &cfg.model, &f, &gains, &m);
        assert!((plain.min() - 20.0).abs() < 1e-9);
        gains.floor_rate = [2.0, 0.5];
        let lifted = commanded(&terms, &cfg.model, &f, &gains, &m);
        let floor = 20.0 + crate::control::speed_floor(&gains.floor_rate, 600.0, 0.5, 0.2);
        assert!((lifted.min() - floor).abs() < 1e-9 && floor > 500.0);
        // At rest the floor is t_min.
        let rest = Measurement {
            xd: Pose::zeros(),
            ..m
        };
        let t = commanded(
            &ModelTerms::new(&cfg.model, &rest),
            &cfg.model,
            &f,
            &gains,
            &rest,
        );
        assert!((t.min() - 20.0).abs() < 1e-9);
    }
}
