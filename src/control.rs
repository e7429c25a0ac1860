//! The planar core's controller: the law of every robot ([`Composite`], paper
//! eqs 4-9 and the three baselines) on the planar 3-DOF, 4-cable instance,
//! driven by the planar core's [`Gains`]. Its internal force is the paper's
//! shift along the one null vector ([`crate::tension::null_shift`]), which is
//! what paper mode's numbers have always been to the bit. Also the release
//! limits' bounds and the speed floor, which the envs of either core use.

use crate::dynamics::planar_robot;
use crate::error::{CdprError, Result};
use crate::geometry::Pose;
use crate::law::{Composite, Law, LawGains, LawOutput};
use crate::params::{Gains, RobotParams};
use crate::plant::State;
use crate::platform::Planar;
use crate::tension::TensionMethod;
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
/// mode out of slack, by v2's energy bound: all drums turning along the null
/// vector with the platform still, `Im q'' + Kv r q' + K r^2 q = r t`, natural
/// frequency `w = r sqrt(K / Im)`, damping ratio `zeta = Kv / (2 sqrt(Im K))`.
/// With `zeta >= 1` a drop of any speed gives no undershoot: `inf`. Below,
/// `t_min w / 4`, from the energy `z^2 + z'^2 / w^2` a release at rate `R`
/// leaves once it has settled on the ramp. `k` the cable stiffness (N/m),
/// `kv` the smallest fast-term gain, `im = (lo, hi)` the range of drum
/// inertias (kg m^2), `w` at `lo`, `zeta` at `hi`; `t_min` counts as at least
/// 1 N. The rule of `CableRobot-v2` and `-v3`, kept for their results;
/// [`release_rate_peak`] is the exact bound (this one assumes the ramp has
/// settled, and takes `w` at the wrong end).
pub fn release_rate(t_min: f64, r: f64, k: f64, kv: f64, im: (f64, f64)) -> f64 {
    if kv >= 2.0 * (im.1 * k).sqrt() {
        return f64::INFINITY;
    }
    t_min.max(1.0) * r * (k / im.0).sqrt() / 4.0
}

/// Largest tension undershoot of the common mode under any release whose
/// speed stays in `[0, R]`, in units of `R / w` (dimensionless), as a function
/// of its damping ratio `zeta`. The tension's lead over the falling command
/// is `e = G(s) v` with `v` the release speed and `G(s) = (s + 2 zeta w) /
/// (s^2 + 2 zeta w s + w^2)`, so the worst `v` is `R` exactly where `G`'s
/// impulse response is negative and the undershoot is `R` times the integral
/// of its negative part: with `w = 1`, the first negative lobe over one minus
/// the lobes' decay `exp(-2 pi zeta / w_d)`. Zero for `zeta >= 1` (the
/// response is positive), infinite for `zeta <= 0`.
pub fn release_undershoot(zeta: f64) -> f64 {
    if zeta >= 1.0 {
        return 0.0;
    }
    if zeta <= 0.0 || zeta.is_nan() {
        return f64::INFINITY;
    }
    let wd = (1.0 - zeta * zeta).sqrt();
    // The step response of G: the integral of the impulse response from 0.
    let y = |t: f64| {
        let (s, c) = (wd * t).sin_cos();
        2.0 * zeta - (-zeta * t).exp() * (2.0 * zeta * c + (2.0 * zeta * zeta - 1.0) / wd * s)
    };
    // The impulse response's zeros: tan(w_d t) = -w_d / zeta.
    let t0 = (std::f64::consts::PI - (wd / zeta).atan()) / wd;
    let t1 = t0 + std::f64::consts::PI / wd;
    (y(t0) - y(t1)) / (1.0 - (-2.0 * std::f64::consts::PI * zeta / wd).exp())
}

/// Fastest fall (N/s) of the internal force under which no release history
/// takes the tension more than `t_min / 2` below its command, on the
/// common mode of [`release_rate`]: `R = (t_min / 2) w / f(zeta)` with `f`
/// [`release_undershoot`], an exact peak bound over every release speed in
/// `[0, R]`. `w` and `zeta` both fall as the drum inertia grows, and `R` with
/// them, so both are taken at `im_hi`, the largest drum inertia (kg m^2).
/// `inf` where `zeta >= 1`; `t_min` counts as at least 1 N.
pub fn release_rate_peak(t_min: f64, r: f64, k: f64, kv: f64, im_hi: f64) -> f64 {
    let w = r * (k / im_hi).sqrt();
    let f = release_undershoot(kv / (2.0 * (im_hi * k).sqrt()));
    0.5 * t_min.max(1.0) * w / f
}

/// The four controllers by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ControllerKind {
    Composite,
    AdaptiveRobust,
    CompositePid,
    CompositeCtc,
}

pub const CONTROLLER_NAMES: &str = crate::law::LAW_NAMES;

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

    /// The law it names.
    pub fn law(self) -> Law {
        match self {
            ControllerKind::Composite => Law::Adaptive { fast_term: true },
            ControllerKind::AdaptiveRobust => Law::Adaptive { fast_term: false },
            ControllerKind::CompositePid => Law::Pid,
            ControllerKind::CompositeCtc => Law::Ctc,
        }
    }

    pub fn is_adaptive(&self) -> bool {
        matches!(
            self,
            ControllerKind::Composite | ControllerKind::AdaptiveRobust
        )
    }
}

/// The planar core's controller (see the module's docs).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct PlanarController {
    law: Composite<Planar, 3, 4>,
    gains: Gains,
    kind: ControllerKind,
}

impl PlanarController {
    pub fn new(kind: ControllerKind, model: &RobotParams, gains: Gains) -> Self {
        let mut law = Composite::new(
            planar_robot(model),
            LawGains::from_planar(&gains),
            kind.law(),
            gains.t_min,
            f64::INFINITY,
        );
        law.tension_method = TensionMethod::NullShift;
        law.set_planar_core(gains.kv, model.fd, gains.release_rate);
        PlanarController { law, gains, kind }
    }

    /// A controller for `kind` on `model` under `gains` (checked by the
    /// caller), with the state of `from`: how a restored simulation takes
    /// nothing but the controller's state from the bytes. `None` when that
    /// state is not finite (or `rho` negative).
    pub fn restored(
        kind: ControllerKind,
        model: &RobotParams,
        gains: Gains,
        from: &PlanarController,
    ) -> Option<Self> {
        from.law.state_is_valid().then(|| {
            let mut c = Self::new(kind, model, gains);
            c.law = c.law.with_state_of(&from.law);
            c
        })
    }

    /// Torques for the measured state (exact pose and rates, drum encoders)
    /// against reference `r`; then the controller's own state advances by
    /// one period `dt` (s).
    #[inline]
    pub fn update(&mut self, m: &State<Planar, 3, 4>, r: &Reference, dt: f64) -> LawOutput<4> {
        self.law.update_with(m, r, &self.gains.residual, dt)
    }

    /// The adaptive gains `rho` in force, for the adaptive laws.
    pub fn rho(&self) -> Option<Pose> {
        self.kind.is_adaptive().then_some(self.law.rho)
    }

    /// Replace the gains (from the next update; the controller's state kept).
    pub fn set_gains(&mut self, gains: Gains) {
        self.gains = gains;
        self.law.gains = LawGains::from_planar(&gains);
        self.law.set_t_min(gains.t_min);
        let fd = self.law.planar_core().map_or(Pose::zeros(), |p| p.fd);
        self.law.set_planar_core(gains.kv, fd, gains.release_rate);
    }

    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    /// The internal force along the null vector last period (N).
    pub fn internal_force(&self) -> f64 {
        self.law.planar_core().map_or(0.0, |p| p.alpha)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(pose: Pose, twist: Pose) -> State<Planar, 3, 4> {
        State {
            pose,
            twist,
            q: nalgebra::SVector::zeros(),
            qd: nalgebra::SVector::zeros(),
        }
    }

    fn hold(pos: Pose) -> Reference {
        Reference {
            pos,
            vel: Pose::zeros(),
            acc: Pose::zeros(),
        }
    }

    #[test]
    fn the_release_limit_lets_the_internal_force_fall_at_its_rate_only() {
        let cfg = crate::params::SimConfig::paper(1e4);
        let mut gains = cfg.gains;
        gains.t_min = 20.0;
        let s = at(Pose::new(0.1, 0.05, 0.02), Pose::zeros());
        let null =
            crate::tension::null_vector(&planar_robot(&cfg.model).kinematics(&s.pose).jac).unwrap();
        // A reference far off (a large force and internal force), then the pose itself.
        let (far, near) = (hold(Pose::new(0.4, -0.3, 0.3)), hold(s.pose));
        let dt = 1e-3;
        let run = |rate: f64| {
            let mut g = gains;
            g.release_rate = rate;
            let mut c = PlanarController::new(ControllerKind::CompositePid, &cfg.model, g);
            [&far, &near, &near].map(|r| {
                let o = c.update(&s, r, dt);
                // New gains (the same) keep the internal force held.
                c.set_gains(g);
                // The internal force is the commanded tensions' null coordinate.
                (o, o.commanded_tension.dot(&null), c.internal_force())
            })
        };
        let free = run(f64::INFINITY);
        let limited = run(500.0);
        assert!(free[0].1 > 100.0, "{}", free[0].1);
        assert!((free[0].1 - free[0].2).abs() < 1e-9);
        // Rising is never limited; falling is, by 500 N/s x 1 ms per period.
        assert_eq!(free[0].1, limited[0].1);
        assert!((limited[1].1 - (free[0].1 - 0.5)).abs() < 1e-9);
        assert!((limited[2].1 - (free[0].1 - 1.0)).abs() < 1e-9);
        assert!(free[1].1 < free[0].1 - 50.0 && free[1].0.commanded_tension.min() >= 20.0 - 1e-9);
        // The platform's wrench is the same either way: only the null space differs.
        let k = planar_robot(&cfg.model).kinematics(&s.pose);
        let d = k.jac.transpose() * (limited[1].0.u - free[1].0.u);
        assert!(d.norm() < 1e-9, "{d}");
        // A new t_min takes effect at the next update.
        let mut c = PlanarController::new(ControllerKind::CompositePid, &cfg.model, gains);
        assert!((c.update(&s, &near, dt).commanded_tension.min() - 20.0).abs() < 1e-9);
        let mut g = gains;
        g.t_min = 35.0;
        c.set_gains(g);
        assert!((c.update(&s, &near, dt).commanded_tension.min() - 35.0).abs() < 1e-9);
    }

    #[test]
    fn a_restored_controller_takes_its_state_from_the_bytes_and_nothing_else() {
        let cfg = crate::params::SimConfig::paper(1e4);
        let mut gains = cfg.gains;
        gains.release_rate = 500.0;
        let s = State {
            qd: nalgebra::SVector::<f64, 4>::new(0.1, -0.2, 0.3, 0.05),
            ..at(Pose::new(0.1, 0.05, 0.02), Pose::new(0.2, 0.1, 0.0))
        };
        let r = hold(Pose::new(0.3, -0.2, 0.2));
        let kind = ControllerKind::Composite;
        let mut c = PlanarController::new(kind, &cfg.model, gains);
        for _ in 0..5 {
            c.update(&s, &r, 1e-3);
        }
        let restored =
            |c: &PlanarController| PlanarController::restored(kind, &cfg.model, gains, c);
        let mut a = restored(&c).unwrap();
        let mut b = c.clone();
        assert_eq!(a.update(&s, &r, 1e-3).u, b.update(&s, &r, 1e-3).u);
        // Tampered gains are replaced by the checked ones; the state is kept.
        let mut t = c.clone();
        t.law.gains.gamma[0] = 0.0;
        t.law.planar_core_mut().unwrap().kv[1] = -1e6;
        t.law.planar_core_mut().unwrap().release_rate = f64::INFINITY;
        let mut a = restored(&t).unwrap();
        let mut b = c.clone();
        let want = b.update(&s, &r, 1e-3).u;
        assert_ne!(t.update(&s, &r, 1e-3).u, want, "the tampering would show");
        assert_eq!(a.update(&s, &r, 1e-3).u, want);
        // A state that is not finite is refused.
        for bad in [f64::NAN, f64::INFINITY] {
            let mut t = c.clone();
            t.law.planar_core_mut().unwrap().alpha = bad;
            assert!(restored(&t).is_none());
            let mut t = c.clone();
            t.law.rho[2] = bad;
            assert!(restored(&t).is_none());
        }
        let mut t = c.clone();
        t.law.rho[0] = -1.0;
        assert!(restored(&t).is_none());
    }

    #[test]
    fn the_speed_floor_lifts_the_commanded_tensions_while_moving() {
        let cfg = crate::params::SimConfig::paper(1e4);
        let mut gains = cfg.gains;
        gains.t_min = 20.0;
        let moving = at(Pose::new(0.2, 0.1, 0.05), Pose::new(0.3, -0.4, 0.2));
        let r = hold(Pose::new(0.2, 0.1, 0.05));
        let lowest = |g: Gains, s: &State<Planar, 3, 4>| {
            let mut c = PlanarController::new(ControllerKind::Composite, &cfg.model, g);
            c.update(s, &r, 1e-3).commanded_tension.min()
        };
        assert!((lowest(gains, &moving) - 20.0).abs() < 1e-9);
        gains.floor_rate = [2.0, 0.5];
        let floor = 20.0 + speed_floor(&gains.floor_rate, 600.0, 0.5, 0.2);
        assert!(floor > 500.0);
        assert!((lowest(gains, &moving) - floor).abs() < 1e-9);
        // One drum's larger Kv sets the floor (the largest counts).
        let mut g = gains;
        g.kv[2] = 900.0;
        let floor900 = 20.0 + speed_floor(&gains.floor_rate, 900.0, 0.5, 0.2);
        assert!((lowest(g, &moving) - floor900).abs() < 1e-9);
        // At rest the floor is t_min.
        let rest = at(moving.pose, Pose::zeros());
        assert!((lowest(gains, &rest) - 20.0).abs() < 1e-9);
    }

    #[test]
    fn the_fast_term_acts_per_drum_and_the_nominal_friction_enters_neq() {
        let cfg = crate::params::SimConfig::paper(1e4);
        let s = State {
            qd: nalgebra::SVector::<f64, 4>::new(0.1, -0.2, 0.3, 0.05),
            ..at(Pose::new(0.1, 0.0, 0.0), Pose::new(0.2, 0.1, 0.0))
        };
        let r = hold(Pose::new(0.1, 0.0, 0.0));
        let u = |g: Gains, model: &RobotParams| {
            PlanarController::new(ControllerKind::CompositePid, model, g)
                .update(&s, &r, 1e-3)
                .u
        };
        let base = u(cfg.gains, &cfg.model);
        let mut g = cfg.gains;
        g.kv[1] += 100.0;
        let k = planar_robot(&cfg.model).kinematics(&s.pose);
        let stretch_rate = k.jac * s.twist - s.qd * cfg.model.r;
        let d = u(g, &cfg.model) - base;
        assert!((d[1] - 100.0 * stretch_rate[1]).abs() < 1e-9, "{d}");
        assert!(d[0] == 0.0 && d[2] == 0.0 && d[3] == 0.0, "{d}");
        // Fd xd adds r Fd xd to F: the platform feels J^T du = r Fd xd.
        let mut model = cfg.model;
        model.fd = Pose::new(3.0, 2.0, 0.5);
        let du = u(cfg.gains, &model) - base;
        let want = model.fd.component_mul(&s.twist) * model.r;
        assert!((k.jac.transpose() * du - want).norm() < 1e-9, "{du}");
    }

    /// The impulse response of `G`, integrated numerically.
    fn undershoot_by_quadrature(zeta: f64) -> f64 {
        let wd = (1.0 - zeta * zeta).sqrt();
        let dt = 1e-4;
        (0..2_000_000)
            .map(|i| {
                let t = (i as f64 + 0.5) * dt;
                let g = (-zeta * t).exp() * ((wd * t).cos() + zeta / wd * (wd * t).sin());
                (-g).max(0.0) * dt
            })
            .sum()
    }

    #[test]
    fn the_closed_form_undershoot_is_the_integral_of_the_negative_lobes() {
        for zeta in [0.1, 0.38, 0.5, 0.77, 0.95] {
            let (f, q) = (release_undershoot(zeta), undershoot_by_quadrature(zeta));
            assert!(
                (f - q).abs() < 1e-6 * q.max(1e-3),
                "zeta {zeta}: {f} vs {q}"
            );
        }
        assert_eq!(release_undershoot(1.0), 0.0);
        assert_eq!(release_undershoot(0.0), f64::INFINITY);
    }

    /// Simulate the common mode under a release speed and return the
    /// tension's largest fall below its command.
    fn simulated_undershoot(
        rate: f64,
        k: f64,
        kv: f64,
        im: f64,
        speed: impl Fn(f64) -> f64,
    ) -> f64 {
        let r = 0.035;
        // Im q'' + Kv r q' + K r^2 q = r alpha: the tension K r q follows alpha.
        let (mut q, mut qd, mut alpha) = (100.0 / (k * r), 0.0, 100.0);
        let dt = 1e-5;
        let mut worst = 0.0f64;
        for i in 0..400_000 {
            let t = i as f64 * dt;
            alpha -= rate * speed(t) * dt;
            let qdd = (r * alpha - kv * r * qd - k * r * r * q) / im;
            qd += qdd * dt;
            q += qd * dt;
            worst = worst.max(alpha - k * r * q);
        }
        worst
    }

    #[test]
    fn no_release_history_undershoots_more_than_half_the_floor() {
        let (k, kv, im) = (1e5, 200.0, 0.7);
        let rate = release_rate_peak(20.0, 0.035, k, kv, im);
        assert!(rate.is_finite() && rate > 100.0, "{rate}");
        let w = 0.035 * (k / im).sqrt();
        let period = 2.0 * std::f64::consts::PI
            / (w * (1.0 - (kv / (2.0 * (im * k).sqrt())).powi(2)).sqrt());
        // Full speed only where the impulse response is negative (the worst
        // history), a plain ramp that stops, and a square wave.
        let g_negative = |t: f64| {
            let zeta = kv / (2.0 * (im * k).sqrt());
            let wd = w * (1.0 - zeta * zeta).sqrt();
            let s = 2.0; // the worst case ends here
            let tau = s - t;
            let g = (-zeta * w * tau).exp() * ((wd * tau).cos() + zeta * w / wd * (wd * tau).sin());
            if tau > 0.0 && g < 0.0 {
                1.0
            } else {
                0.0
            }
        };
        let worst = simulated_undershoot(rate, k, kv, im, g_negative);
        assert!(worst <= 10.0 + 1e-2 && worst > 9.0, "{worst}");
        for speed in [
            Box::new(|t: f64| if t < 1.0 { 1.0 } else { 0.0 }) as Box<dyn Fn(f64) -> f64>,
            Box::new(move |t: f64| {
                if (t / (0.5 * period)) as i64 % 2 == 0 {
                    1.0
                } else {
                    0.0
                }
            }),
        ] {
            let u = simulated_undershoot(rate, k, kv, im, speed);
            assert!(u <= 10.0 + 1e-2, "{u}");
        }
        // Twice the rate breaks the bound on the worst history.
        assert!(simulated_undershoot(2.0 * rate, k, kv, im, g_negative) > 18.0);
        // Critically damped or more: no limit.
        assert_eq!(
            release_rate_peak(20.0, 0.035, 1e4, 200.0, 0.7),
            f64::INFINITY
        );
    }
}
