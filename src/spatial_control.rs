//! The composite law (paper eqs 4-9) and its adaptive-robust baseline on a
//! spatial robot, the Case S reference, and the closed-loop run
//! (docs/spatial_mode.md).
//!
//! Coordinates: the generalised velocity is the twist `xi = [v (world),
//! omega (body)]` and the generalised force `[F (world), M (body)]`, in which
//! the cables act as `-J^T t`. The rigid-cable reduction of the plant (as eq.
//! 10 for the planar robot) is `Meq xi' + Ceq xi + Neq = J^T u` with
//! `Meq = r Mp + J^T Im J / r`, `Ceq xi_r = r C(omega) xi_r + J^T Im Jdot xi_r / r`,
//! `Neq = r [0, 0, m g, 0, 0, 0]`, `Mp = diag(m I3, I)` and the gyroscopic term
//! `C(omega) xi_r = [0, omega_r x I omega]` (the factorisation with
//! `Mp' - 2C` skew-symmetric, `C(omega) omega = omega x I omega`).
//!
//! Errors: position `p - p_d`; orientation, the rotation vector `e_R` of
//! `R R_d^T` (world frame); angular velocity `R omega - omega_d` (world). The
//! sliding surface is `S = xi_err + Lambda [p_err, e_R]`, its angular half
//! rotated into the body frame so that it lives in the generalised
//! coordinates; the robust term and law (9) act on its six entries.

use nalgebra::{SVector, Vector3, Vector6};

use crate::error::{CdprError, Result};
use crate::platform::Platform;
use crate::robot_file::RobotFile;
use crate::spatial::{self, Quat, Spatial, SpatialPlant, SpatialRobot, SpatialState};
use crate::tension;

/// Gains of the spatial composite law; six-vectors are `[x, y, z, rx, ry, rz]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SpatialGains {
    /// Fast-term gain `Kv` (N m s/m), one per drum.
    pub kv: f64,
    pub lambda: Vector6<f64>,
    pub k: Vector6<f64>,
    pub gamma: Vector6<f64>,
    pub eps: Vector6<f64>,
    pub rho0: Vector6<f64>,
    pub rho_min: Vector6<f64>,
    pub rho_max: Vector6<f64>,
    /// `composite_ctc`: outer-loop stiffness and damping (1/s^2, 1/s).
    pub ctc_kp: Vector6<f64>,
    pub ctc_kd: Vector6<f64>,
    /// `composite_pid`: drum-side gains (N m per m or rad, per m s, per m/s).
    pub pid_kp: Vector6<f64>,
    pub pid_ki: Vector6<f64>,
    pub pid_kd: Vector6<f64>,
    /// Speed-dependent internal-force floor `[c_v, c_w]` (1/s, m/s): the
    /// distribution's lower bound is `t_min + Kv (c_v s(|v|, v0) + c_w s(|w|,
    /// w0))`, `s(x, x0) = sqrt(x^2 + x0^2) - x0`; zero (the default) leaves
    /// the law as the paper's. See [`speed_floor`].
    pub floor_rate: [f64; 2],
    /// Cap on the boundary-layer gain `(k + rho) / eps` per axis: the layer
    /// widens to `max(eps, (k + rho) / cap)` as `rho` grows past it, so the
    /// saturated force `k + rho` may rise while the linear gain near the
    /// surface stays capped (the certified env's mapping). Infinite (the
    /// default): the paper's fixed `eps`.
    pub gain_cap: Vector6<f64>,
}

pub use crate::control::{speed_floor, FLOOR_SMOOTHING};

impl SpatialGains {
    /// The IPAnema 2 defaults (docs/spatial_mode.md, "Controller"): Table 1's
    /// `Lambda`, `k`, `Gamma`, `eps` and `rho0` per axis type (translations
    /// like the paper's `x`, `y`; rotations like its `phi`), bounded
    /// adaptation as in `CableRobot-v1`, and `Kv` for critical damping of the
    /// drum-cable mode at the nominal stiffness:
    /// `Kv = 2 sqrt(r^2 K / Im) Im / r` (70 at `K = 5e4`, `Im = 0.024`).
    pub fn ipanema2() -> Self {
        let tr = |a: f64, b: f64| Vector6::new(a, a, a, b, b, b);
        SpatialGains {
            kv: 70.0,
            lambda: Vector6::repeat(10.0),
            k: tr(2.0, 1.0),
            gamma: tr(0.25, 0.05),
            eps: tr(0.05, 0.1),
            rho0: tr(0.1, 0.01),
            rho_min: Vector6::repeat(1e-3),
            rho_max: Vector6::repeat(5.0),
            // As the planar robot's: critically damped at 10 rad/s, the
            // bandwidth of Lambda.
            ctc_kp: Vector6::repeat(100.0),
            ctc_kd: Vector6::repeat(20.0),
            // The planar PID's poles (near 8 rad/s, Ki / Kp = 0.5 1/s) on this
            // robot's drum-side equivalent mass and inertia (about 1.5 kg m
            // and 0.5 kg m^2 m against the planar robot's 35 and 0.8).
            pid_kp: tr(86.0, 32.0),
            pid_ki: tr(43.0, 16.0),
            pid_kd: tr(21.0, 8.0),
            floor_rate: [0.0; 2],
            gain_cap: Vector6::repeat(f64::INFINITY),
        }
    }
}

impl SpatialGains {
    /// Set one gain by name (`ctrl.Kv`, `ctrl.Lambda`, `ctrl.k`, `ctrl.Gamma`,
    /// `ctrl.eps`, `ctrl.rho0`, `ctrl.rho_min`, `ctrl.rho_max`, `ctc.Kp`,
    /// `ctc.Kd`, `pid.Kp`, `pid.Ki`, `pid.Kd`); six-vectors take 1 or 6 values.
    pub fn set(&mut self, name: &str, v: &[f64]) -> Result<()> {
        if let Some(x) = v.iter().find(|x| !x.is_finite() || **x < 0.0) {
            if !((name == "ctrl.rho_max" || name == "ctrl.gain_cap") && *x == f64::INFINITY) {
                return Err(CdprError::invalid(
                    name,
                    format!("must be finite and >= 0, got {x:?}"),
                ));
            }
        }
        let six = || -> Result<Vector6<f64>> {
            match v.len() {
                1 => Ok(Vector6::repeat(v[0])),
                6 => Ok(Vector6::from_column_slice(v)),
                n => Err(CdprError::WrongLength {
                    name: name.into(),
                    expected: "1 or 6".into(),
                    got: n,
                }),
            }
        };
        let positive = |x: &Vector6<f64>| -> Result<()> {
            if x.iter().all(|&a| a > 0.0) {
                Ok(())
            } else {
                Err(CdprError::invalid(name, "must be > 0"))
            }
        };
        match name {
            "ctrl.Kv" => self.kv = crate::params::scalar(name, v)?,
            "ctrl.Lambda" => self.lambda = six()?,
            "ctrl.k" => self.k = six()?,
            "ctrl.Gamma" => {
                self.gamma = six()?;
                positive(&self.gamma)?;
            }
            "ctrl.eps" => {
                self.eps = six()?;
                positive(&self.eps)?;
            }
            "ctrl.rho0" => self.rho0 = six()?,
            "ctrl.rho_min" => self.rho_min = six()?,
            "ctrl.rho_max" => self.rho_max = six()?,
            "ctc.Kp" => self.ctc_kp = six()?,
            "ctc.Kd" => self.ctc_kd = six()?,
            "pid.Kp" => self.pid_kp = six()?,
            "pid.Ki" => self.pid_ki = six()?,
            "pid.Kd" => self.pid_kd = six()?,
            "ctrl.floor_rate" => self.floor_rate = crate::params::floor_rate(name, v)?,
            "ctrl.gain_cap" => {
                // +inf (no cap) is allowed here, as for rho_max.
                let c = match v.len() {
                    1 => Vector6::repeat(v[0]),
                    6 => Vector6::from_column_slice(v),
                    n => {
                        return Err(CdprError::WrongLength {
                            name: name.into(),
                            expected: "1 or 6".into(),
                            got: n,
                        })
                    }
                };
                if c.iter().any(|&x| x.is_nan() || x <= 0.0) {
                    return Err(CdprError::invalid(name, "must be > 0 (inf: no cap)"));
                }
                self.gain_cap = c;
            }
            _ => return Err(crate::robot_file::unknown_spatial(name)),
        }
        if (0..6).any(|i| self.rho_min[i] > self.rho_max[i]) {
            return Err(CdprError::invalid(name, "rho_min must not exceed rho_max"));
        }
        Ok(())
    }
}

/// The laws on a spatial robot, by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum SpatialLaw {
    /// The paper's adaptive robust law with the fast term (`composite`) or
    /// without it (`adaptive_robust`).
    Adaptive { fast_term: bool },
    /// Inverse dynamics on the nominal model plus the fast term.
    Ctc,
    /// Gravity compensation and PID plus the fast term.
    Pid,
}

/// Names accepted by [`SpatialLaw::from_name`].
pub const SPATIAL_CONTROLLER_NAMES: &str =
    "composite, adaptive_robust, composite_pid, composite_ctc";

impl SpatialLaw {
    pub fn from_name(name: &str) -> Result<Self> {
        Ok(match name {
            "composite" => SpatialLaw::Adaptive { fast_term: true },
            "adaptive_robust" => SpatialLaw::Adaptive { fast_term: false },
            "composite_ctc" => SpatialLaw::Ctc,
            "composite_pid" => SpatialLaw::Pid,
            other => {
                return Err(CdprError::UnknownChoice {
                    what: "controller".into(),
                    name: other.into(),
                    expected: SPATIAL_CONTROLLER_NAMES.into(),
                })
            }
        })
    }

    pub(crate) fn fast_term(self) -> bool {
        !matches!(self, SpatialLaw::Adaptive { fast_term: false })
    }
}

/// A spatial reference: position, velocity, acceleration (world), and
/// orientation, angular velocity and acceleration (world).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SpatialReference {
    pub pos: Vector3<f64>,
    pub vel: Vector3<f64>,
    pub acc: Vector3<f64>,
    pub quat: Quat,
    pub omega: Vector3<f64>,
    pub alpha: Vector3<f64>,
}

/// Case S (docs/spatial_mode.md): `x_d = 0.5 cos(0.2 pi t) u_s(t - 2.5)`,
/// `y_d = 0.5 sin(0.2 pi t)`, `z_d = home_z + 0.2 sin(0.1 pi t)`, a rotation
/// `psi_d = 0.1 sin(0.2 pi t)` about `z`; derivatives analytic.
pub fn case_s(t: f64, home: &Vector3<f64>) -> SpatialReference {
    use std::f64::consts::PI;
    let w1 = 0.2 * PI;
    let w2 = 0.1 * PI;
    let on = if t >= 2.5 { 1.0 } else { 0.0 };
    let (s1, c1) = (w1 * t).sin_cos();
    let (s2, c2) = (w2 * t).sin_cos();
    let psi = 0.1 * s1;
    let (sp, cp) = (0.5 * psi).sin_cos();
    SpatialReference {
        pos: Vector3::new(home.x + 0.5 * c1 * on, home.y + 0.5 * s1, home.z + 0.2 * s2),
        vel: Vector3::new(-0.5 * w1 * s1 * on, 0.5 * w1 * c1, 0.2 * w2 * c2),
        acc: Vector3::new(
            -0.5 * w1 * w1 * c1 * on,
            -0.5 * w1 * w1 * s1,
            -0.2 * w2 * w2 * s2,
        ),
        quat: Quat::new(cp, 0.0, 0.0, sp),
        omega: Vector3::new(0.0, 0.0, 0.1 * w1 * c1),
        alpha: Vector3::new(0.0, 0.0, -0.1 * w1 * w1 * s1),
    }
}

/// A planar reference family (`crate::trajectory`) as a spatial reference:
/// its `x`, `y` about the home position's, at the home height, and its third
/// coordinate as a yaw about `z` (the home orientation turned by it).
pub fn lift(r: &crate::trajectory::Reference, home: &Vector3<f64>) -> SpatialReference {
    let (s, c) = (0.5 * r.pos[2]).sin_cos();
    SpatialReference {
        pos: Vector3::new(home.x + r.pos[0], home.y + r.pos[1], home.z),
        vel: Vector3::new(r.vel[0], r.vel[1], 0.0),
        acc: Vector3::new(r.acc[0], r.acc[1], 0.0),
        quat: Quat::new(c, 0.0, 0.0, s),
        omega: Vector3::new(0.0, 0.0, r.vel[2]),
        alpha: Vector3::new(0.0, 0.0, r.acc[2]),
    }
}

/// The controller's output for one period.
#[derive(Debug, Clone, Copy)]
pub struct SpatialOutput<const M: usize> {
    pub u: SVector<f64, M>,
    pub commanded_tension: SVector<f64, M>,
    /// `false` when no tensions in `[t_min, t_max]` realise `F`.
    pub feasible: bool,
}

/// One of the laws of [`SpatialLaw`] on a spatial robot.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct SpatialComposite<const M: usize> {
    model: SpatialRobot<M>,
    pub gains: SpatialGains,
    law: SpatialLaw,
    pub rho: Vector6<f64>,
    /// `composite_pid`'s integral of the generalised pose error.
    integral: Vector6<f64>,
    t_min: f64,
    t_max: f64,
    /// The tension distribution's active bounds last period (a warm start).
    active: tension::ActiveSet,
    /// How commanded tensions are distributed over the cables.
    pub tension_method: tension::TensionMethod,
    /// A generalised force added to `F` before the tension distribution
    /// (drum-side units, as `F`): the env's residual action.
    pub residual: Vector6<f64>,
}

impl<const M: usize> SpatialComposite<M> {
    /// The boundary layer in force: `eps`, widened to `(k + rho) / gain_cap`
    /// where that is wider (exactly `eps` without a cap).
    fn layer(&self) -> Vector6<f64> {
        let g = &self.gains;
        Vector6::from_fn(|i, _| g.eps[i].max((g.k[i] + self.rho[i]) / g.gain_cap[i]))
    }

    pub fn new(
        model: SpatialRobot<M>,
        gains: SpatialGains,
        law: SpatialLaw,
        t_min: f64,
        t_max: f64,
    ) -> Self {
        SpatialComposite {
            model,
            gains,
            law,
            rho: gains.rho0,
            integral: Vector6::zeros(),
            t_min,
            t_max,
            active: tension::ActiveSet::default(),
            tension_method: tension::TensionMethod::MinNorm,
            residual: Vector6::zeros(),
        }
    }

    /// The controller's model of the robot.
    pub fn model(&self) -> &SpatialRobot<M> {
        &self.model
    }

    /// Torques for the measured state `m` (exact pose and rates, drum
    /// encoders) against `r`; then law (9) over one period `dt`.
    pub fn update(
        &mut self,
        m: &SpatialState<M>,
        r: &SpatialReference,
        dt: f64,
    ) -> SpatialOutput<M> {
        let g = &self.gains;
        let md = &self.model;
        let k = md.kinematics(&m.pose);
        let rot = k.rot;
        let ww = rot * m.w();
        let p_err = m.pose.p - r.pos;
        let v_err = m.v() - r.vel;
        let e_r = spatial::orientation_error(&m.pose.quat, &r.quat);
        let w_err = ww - r.omega;
        let lam_p = Vector3::new(g.lambda[0], g.lambda[1], g.lambda[2]);
        let lam_o = Vector3::new(g.lambda[3], g.lambda[4], g.lambda[5]);
        let s_ang_w = w_err + lam_o.component_mul(&e_r);
        let s_lin = v_err + lam_p.component_mul(&p_err);
        let s_ang = rot.transpose() * s_ang_w;
        let s = Vector6::new(s_lin[0], s_lin[1], s_lin[2], s_ang[0], s_ang[1], s_ang[2]);
        // Reference twist and its rate, world, then in the generalised frame.
        let vr = r.vel - lam_p.component_mul(&p_err);
        let ar = r.acc - lam_p.component_mul(&v_err);
        let wr_w = r.omega - lam_o.component_mul(&e_r);
        let alr_w = r.alpha - lam_o.component_mul(&w_err);
        let wr = rot.transpose() * wr_w;
        let alr = rot.transpose() * alr_w - m.w().cross(&wr);
        let xr = Vector6::new(vr[0], vr[1], vr[2], wr[0], wr[1], wr[2]);
        let xrd = Vector6::new(ar[0], ar[1], ar[2], alr[0], alr[1], alr[2]);
        let jd = k.jac_dot(&m.twist);
        let rr = md.r;
        let mp = |x: &Vector6<f64>| -> Vector6<f64> {
            let a = md.inertia * Vector3::new(x[3], x[4], x[5]);
            Vector6::new(md.m * x[0], md.m * x[1], md.m * x[2], a[0], a[1], a[2])
        };
        // Meq v and Ceq v (gyroscopic term in the angular part), applied to
        // vectors rather than formed, as the planar ModelTerms does.
        let meq_times =
            |v: &Vector6<f64>| mp(v) * rr + k.jac.tr_mul(&md.im.component_mul(&(k.jac * v))) / rr;
        let iw = md.inertia * m.w();
        let ceq_times = |v: &Vector6<f64>| {
            let gyro = Vector3::new(v[3], v[4], v[5]).cross(&iw);
            Vector6::new(0.0, 0.0, 0.0, gyro[0], gyro[1], gyro[2]) * rr
                + k.jac.tr_mul(&md.im.component_mul(&(jd * v))) / rr
        };
        let neq = Vector6::new(0.0, 0.0, md.m * md.g * rr, 0.0, 0.0, 0.0);
        // Pose error and its rate in the generalised frame (angular parts in
        // the body frame), for the laws without a sliding surface.
        let ea = rot.transpose() * e_r;
        let wa = rot.transpose() * w_err;
        let err = Vector6::new(p_err[0], p_err[1], p_err[2], ea[0], ea[1], ea[2]);
        let derr = Vector6::new(v_err[0], v_err[1], v_err[2], wa[0], wa[1], wa[2]);
        // The layer in force this period, for the robust term and law (9) alike.
        let layer = self.layer();
        let mut f = match self.law {
            SpatialLaw::Adaptive { .. } => {
                let robust = crate::control::robust_term(&g.k, &self.rho, &s, &layer);
                meq_times(&xrd) + ceq_times(&xr) + neq - robust
            }
            SpatialLaw::Ctc => {
                // Commanded acceleration, world, then body for the rotation
                // (the body rate's derivative is R^T times the world one's).
                let a = r.acc
                    - g.ctc_kd.fixed_rows::<3>(0).component_mul(&v_err)
                    - g.ctc_kp.fixed_rows::<3>(0).component_mul(&p_err);
                let al = rot.transpose()
                    * (r.alpha
                        - g.ctc_kd.fixed_rows::<3>(3).component_mul(&w_err)
                        - g.ctc_kp.fixed_rows::<3>(3).component_mul(&e_r));
                let v = Vector6::new(a[0], a[1], a[2], al[0], al[1], al[2]);
                meq_times(&v) + ceq_times(&m.twist) + neq
            }
            SpatialLaw::Pid => {
                neq - g.pid_kp.component_mul(&err)
                    - g.pid_ki.component_mul(&self.integral)
                    - g.pid_kd.component_mul(&derr)
            }
        };
        if self.residual != Vector6::zeros() {
            f += self.residual;
        }
        // J^T u = F with u = -r t: tensions with J^T t = -F / r, in bounds.
        let w = k.jac.transpose();
        let floor = if g.floor_rate == [0.0; 2] {
            self.t_min
        } else {
            self.t_min + speed_floor(&g.floor_rate, g.kv, m.v().norm(), m.w().norm())
        };
        let lo = SVector::<f64, M>::repeat(floor);
        let hi = SVector::<f64, M>::repeat(self.t_max.max(floor));
        let wrench = -f / rr;
        let dist = match self.tension_method {
            tension::TensionMethod::MinNorm => {
                tension::min_norm_warm(&w, &wrench, &lo, &hi, &mut self.active)
            }
            tension::TensionMethod::ClosedForm => tension::closed_form(&w, &wrench, &lo, &hi),
        };
        let (t, feasible) = match dist {
            Ok(d) => (d.tensions, d.feasible),
            // A singular pose: hold the floor rather than produce NaN; the
            // divergence check ends such runs.
            Err(_) => (lo, false),
        };
        let mut u = -t * rr;
        if self.law.fast_term() {
            let stretch_rate = k.jac * m.twist - m.qd * rr;
            u += stretch_rate * g.kv;
        }
        if self.law == SpatialLaw::Pid {
            self.integral += err * dt;
        }
        if matches!(self.law, SpatialLaw::Adaptive { .. }) {
            let (g, rho) = (&self.gains, &mut self.rho);
            crate::control::law9_update(rho, &s, &layer, &g.gamma, &g.rho_min, &g.rho_max, dt);
        }
        SpatialOutput {
            u,
            commanded_tension: t,
            feasible,
        }
    }
}

/// A closed-loop spatial run, one row per control period from `t = 0`.
#[derive(Debug, Clone, Default)]
pub struct SpatialRun {
    pub cables: usize,
    pub t: Vec<f64>,
    /// `x, y, z, qw, qx, qy, qz` per row.
    pub pose: Vec<f64>,
    pub pose_ref: Vec<f64>,
    pub q: Vec<f64>,
    pub tension: Vec<f64>,
    pub u: Vec<f64>,
    pub rho: Vec<f64>,
    /// Per row: the tension distribution was feasible.
    pub feasible: Vec<bool>,
    pub substeps: usize,
    pub diverged: Option<&'static str>,
}

/// Run `controller` (one of [`SPATIAL_CONTROLLER_NAMES`]) on Case S for
/// `duration` s, the plant's cables at `stiffness` (N/m; `None`: the file's),
/// its tensions distributed by `tension_method` (one of
/// [`tension::TENSION_METHOD_NAMES`]).
pub fn run_case_s(
    file: &RobotFile,
    controller: &str,
    duration: f64,
    stiffness: Option<f64>,
    dt: f64,
    settings: &[(String, Vec<f64>)],
    tension_method: &str,
) -> Result<SpatialRun> {
    run_spatial(
        file,
        controller,
        duration,
        stiffness,
        dt,
        settings,
        tension_method,
        None,
    )
}

/// A reference for [`run_spatial`] other than Case S.
#[derive(Debug, Clone, Copy)]
pub enum SpatialPath {
    /// A planar reference [`lift`]ed to the robot's home: `x`, `y`, and the
    /// third coordinate as a yaw.
    Lifted(crate::trajectory::Trajectory),
    /// One of the six-coordinate families (position and ZYX angles).
    Six(crate::spatial_trajectory::SpatialTrajectory),
}

/// As [`run_case_s`], on `trajectory` instead of Case S when one is given.
#[allow(clippy::too_many_arguments)]
pub fn run_spatial(
    file: &RobotFile,
    controller: &str,
    duration: f64,
    stiffness: Option<f64>,
    dt: f64,
    settings: &[(String, Vec<f64>)],
    tension_method: &str,
    trajectory: Option<SpatialPath>,
) -> Result<SpatialRun> {
    let law = SpatialLaw::from_name(controller)?;
    if let Some(SpatialPath::Six(t)) = &trajectory {
        t.validate()?;
    }
    let method = tension::TensionMethod::from_name(tension_method).ok_or_else(|| {
        CdprError::UnknownChoice {
            what: "tension_method".into(),
            name: tension_method.into(),
            expected: tension::TENSION_METHOD_NAMES.into(),
        }
    })?;
    // Settings in order: robot fields on a copy of the file, gains on the
    // defaults; `sim.dt` as the `dt` argument.
    let mut file = file.clone();
    let mut gains = SpatialGains::ipanema2();
    let mut dt = dt;
    for (name, v) in settings {
        if name.starts_with("plant.")
            || name.starts_with("model.")
            || name == "ctrl.t_min"
            || name == "ctrl.t_max"
        {
            file.set_spatial(name, v)?;
        } else if name == "sim.dt" {
            dt = crate::params::scalar(name, v)?;
        } else {
            gains.set(name, v)?;
        }
    }
    let file = &file;
    if method == tension::TensionMethod::ClosedForm && !file.t_max.is_finite() {
        return Err(CdprError::invalid(
            "tension_method",
            format!(
                "closed_form starts from the mid-range tensions and needs a finite t_max, got {:?}",
                file.t_max
            ),
        ));
    }
    if !(duration > 0.0 && duration <= 3600.0) {
        return Err(CdprError::invalid(
            "duration",
            format!("must be in (0, 3600] s, got {duration:?}"),
        ));
    }
    if !(dt >= 0.0 && dt.is_finite()) {
        return Err(CdprError::invalid(
            "dt",
            format!("must be >= 0, got {dt:?}"),
        ));
    }
    crate::with_spatial_cables!(
        file,
        run_m(file, law, gains, method, duration, stiffness, dt, trajectory)
    )
}

#[allow(clippy::too_many_arguments)]
fn run_m<const M: usize>(
    file: &RobotFile,
    law: SpatialLaw,
    gains: SpatialGains,
    method: tension::TensionMethod,
    duration: f64,
    stiffness: Option<f64>,
    dt: f64,
    trajectory: Option<SpatialPath>,
) -> Result<SpatialRun> {
    let (mut truth, nominal) = file.spatial::<M>()?;
    if let Some(k) = stiffness {
        if !(k > 0.0 && k.is_finite()) {
            return Err(CdprError::invalid(
                "stiffness",
                format!("must be > 0, got {k:?}"),
            ));
        }
        truth.stiffness = SVector::repeat(k);
        truth.axial = SVector::zeros();
    }
    let plant = SpatialPlant::new(truth)?;
    let (mut s, _) = plant.equilibrium(&Spatial::pose_at(&truth.home), file.pretension())?;
    let control_dt = 1e-3;
    let fixed = (dt > 0.0).then(|| ((control_dt / dt).round() as usize).max(1));
    let n = crate::open_loop::substeps(fixed, plant.stiffest_mode(&s), control_dt)?;
    let h = control_dt / n as f64;
    let mut ctrl = SpatialComposite::new(nominal, gains, law, file.t_min, file.t_max);
    ctrl.tension_method = method;
    let periods = (duration / control_dt).round() as usize;
    let mut out = SpatialRun {
        cables: M,
        substeps: n,
        ..Default::default()
    };
    for k in 0..periods {
        let t = k as f64 * control_dt;
        let r = match &trajectory {
            None => case_s(t, &truth.home),
            Some(SpatialPath::Lifted(tr)) => lift(&tr.eval(t), &truth.home),
            Some(SpatialPath::Six(tr)) => tr.eval(t, &truth.home),
        };
        let rho_now = if matches!(law, SpatialLaw::Adaptive { .. }) {
            ctrl.rho
        } else {
            Vector6::repeat(f64::NAN)
        };
        let o = ctrl.update(&s, &r, control_dt);
        out.t.push(t);
        out.pose.extend_from_slice(s.pose.p.as_slice());
        out.pose.extend_from_slice(s.pose.quat.as_slice());
        out.pose_ref.extend_from_slice(r.pos.as_slice());
        out.pose_ref.extend_from_slice(r.quat.as_slice());
        out.q.extend_from_slice(s.q.as_slice());
        out.tension.extend_from_slice(plant.tensions(&s).as_slice());
        out.u.extend_from_slice(o.u.as_slice());
        out.rho.extend_from_slice(rho_now.as_slice());
        out.feasible.push(o.feasible);
        for j in 0..n {
            s = spatial::rk4_step(&plant, t + j as f64 * h, &s, &o.u, h);
        }
        let reason = plant.divergence(&s);
        if reason.is_some() {
            out.diverged = reason;
            break;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {

    #[test]
    fn the_speed_floor_is_flat_at_rest_and_covers_the_bound() {
        let c = [1.6, 0.8];
        assert_eq!(speed_floor(&c, 70.0, 0.0, 0.0), 0.0);
        // Second order at rest: a central difference there sees nothing.
        let h = 1e-6;
        assert!(speed_floor(&c, 70.0, h, h) < 1e-8);
        for &(v, w) in &[(0.1, 0.0), (0.5, 0.2), (1.2, 0.3)] {
            let f = speed_floor(&c, 70.0, v, w);
            let bound = 70.0 * (c[0] * v + c[1] * w);
            let slack = 70.0 * (c[0] * FLOOR_SMOOTHING[0] + c[1] * FLOOR_SMOOTHING[1]);
            assert!(f <= bound && f >= bound - slack, "{f} {bound}");
        }
        let mut g = SpatialGains::ipanema2();
        assert!(g.set("ctrl.floor_rate", &[1.0]).is_err());
        assert!(g.set("ctrl.floor_rate", &[1.0, f64::NAN]).is_err());
        g.set("ctrl.floor_rate", &[1.0, 2.0]).unwrap();
        assert_eq!(g.floor_rate, [1.0, 2.0]);
    }

    use super::*;

    #[test]
    fn the_gain_cap_widens_the_layer_and_keeps_the_slope() {
        let f = crate::robot_file::RobotFile::shipped("ipanema2").unwrap();
        let (_, nominal) = f.spatial::<8>().unwrap();
        let mut g = SpatialGains::ipanema2();
        let mut c = SpatialComposite::new(
            nominal,
            g,
            SpatialLaw::Adaptive { fast_term: true },
            20.0,
            2000.0,
        );
        // No cap: the paper's eps exactly.
        c.rho = Vector6::repeat(3.0);
        assert_eq!(c.layer(), g.eps);
        g.gain_cap = Vector6::repeat(60.0);
        c.gains = g;
        let layer = c.layer();
        for i in 0..6 {
            let want = g.eps[i].max((g.k[i] + 3.0) / 60.0);
            assert_eq!(layer[i], want);
            // The slope at the surface is the capped gain; the saturated force is k + rho.
            let h = 1e-7;
            let slope = (g.k[i] + 3.0) * (h / layer[i]).tanh() / h;
            assert!(
                (slope - ((g.k[i] + 3.0) / g.eps[i]).min(60.0)).abs() < 1e-6,
                "{i}"
            );
        }
        c.rho = Vector6::repeat(0.01);
        assert_eq!(c.layer(), g.eps);
    }

    #[test]
    fn case_s_derivatives_are_consistent() {
        let home = Vector3::new(0.0, 0.0, 3.5);
        for &t in &[0.7, 3.3, 11.0] {
            let h = 1e-6;
            let (a, b, c) = (case_s(t - h, &home), case_s(t, &home), case_s(t + h, &home));
            assert!(((c.pos - a.pos) / (2.0 * h) - b.vel).amax() < 1e-6);
            assert!(((c.vel - a.vel) / (2.0 * h) - b.acc).amax() < 1e-6);
            let e = spatial::orientation_error(&c.quat, &a.quat) / (2.0 * h);
            assert!((e - b.omega).amax() < 1e-6);
            assert!(((c.omega - a.omega) / (2.0 * h) - b.alpha).amax() < 1e-6);
        }
        let r0 = case_s(0.0, &home);
        assert_eq!(r0.pos, home);
    }

    #[test]
    fn lifted_references_are_consistent_and_tracked() {
        use crate::trajectory::Trajectory;
        let home = Vector3::new(0.2, -0.1, 3.5);
        let circle = Trajectory::Circle {
            centre: crate::geometry::Pose::new(0.1, 0.0, 0.05),
            radius: 0.3,
            period: 8.0,
            phase: 0.0,
        };
        let liss = Trajectory::Lissajous {
            centre: crate::geometry::Pose::zeros(),
            amp: crate::geometry::Pose::new(0.3, 0.2, 0.1),
            freq: crate::geometry::Pose::new(0.1, 0.15, 0.2),
            phase: crate::geometry::Pose::zeros(),
        };
        for tr in [circle, liss] {
            for &t in &[0.7, 3.3, 11.0] {
                let h = 1e-6;
                let at = |t: f64| lift(&tr.eval(t), &home);
                let (a, b, c) = (at(t - h), at(t), at(t + h));
                assert!(((c.pos - a.pos) / (2.0 * h) - b.vel).amax() < 1e-6);
                assert!(((c.vel - a.vel) / (2.0 * h) - b.acc).amax() < 1e-6);
                let e = spatial::orientation_error(&c.quat, &a.quat) / (2.0 * h);
                assert!((e - b.omega).amax() < 1e-6);
                assert!(((c.omega - a.omega) / (2.0 * h) - b.alpha).amax() < 1e-6);
                assert_eq!(b.pos.z, home.z);
            }
        }
        let f = RobotFile::shipped("ipanema2").unwrap();
        let run = run_spatial(
            &f,
            "composite",
            10.0,
            None,
            0.0,
            &[],
            "min_norm",
            Some(SpatialPath::Lifted(liss)),
        )
        .unwrap();
        assert!(run.diverged.is_none(), "{:?}", run.diverged);
        let worst = (5000..10_000)
            .map(|k| {
                (0..3)
                    .map(|i| (run.pose[7 * k + i] - run.pose_ref[7 * k + i]).abs())
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        assert!(worst < 0.02, "{worst}");
        // The reference really moved: x spans most of its amplitude.
        let xs: Vec<f64> = (0..10_000).map(|k| run.pose_ref[7 * k]).collect();
        let span = xs.iter().cloned().fold(f64::MIN, f64::max)
            - xs.iter().cloned().fold(f64::MAX, f64::min);
        assert!(span > 0.4, "{span}");
    }

    #[test]
    fn composite_tracks_case_s_with_every_cable_in_tension() {
        let f = RobotFile::shipped("ipanema2").unwrap();
        let run = run_case_s(&f, "composite", 20.0, None, 0.0, &[], "min_norm").unwrap();
        assert!(run.diverged.is_none(), "{:?}", run.diverged);
        assert_eq!(run.t.len(), 20_000);
        assert!(run.tension.iter().all(|&t| t > 0.0));
        // After the transient the position error stays within a centimetre.
        let worst = (5000..20_000)
            .map(|k| {
                (0..3)
                    .map(|i| (run.pose[7 * k + i] - run.pose_ref[7 * k + i]).abs())
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        assert!(worst < 0.01, "{worst}");
    }

    #[test]
    fn closed_form_distribution_tracks_case_s_and_is_selectable() {
        let f = RobotFile::shipped("ipanema2").unwrap();
        let qp = run_case_s(&f, "composite", 5.0, None, 0.0, &[], "min_norm").unwrap();
        let cf = run_case_s(&f, "composite", 5.0, None, 0.0, &[], "closed_form").unwrap();
        assert!(cf.diverged.is_none() && cf.feasible.iter().all(|&b| b));
        // A different distribution (mid-range tensions, higher than the
        // minimum-norm ones), the same wrench: the poses agree closely.
        let mean = |r: &SpatialRun| r.tension.iter().sum::<f64>() / r.tension.len() as f64;
        assert!(mean(&cf) > mean(&qp) + 1.0, "{} {}", mean(&cf), mean(&qp));
        let gap = (0..qp.pose.len())
            .map(|i| (qp.pose[i] - cf.pose[i]).abs())
            .fold(0.0, f64::max);
        assert!(gap < 5e-3, "{gap}");
        let e = run_case_s(&f, "composite", 1.0, None, 0.0, &[], "pott").unwrap_err();
        assert!(e.to_string().contains("closed_form"), "{e}");
        let open = [("ctrl.t_max".to_string(), vec![f64::INFINITY])];
        let e = run_case_s(&f, "composite", 1.0, None, 0.0, &open, "closed_form").unwrap_err();
        assert!(e.to_string().contains("finite t_max"), "{e}");
        assert!(run_case_s(&f, "composite", 1.0, None, 0.0, &open, "min_norm").is_ok());
    }
}

#[cfg(test)]
mod settings_tests {
    use super::*;

    #[test]
    fn settings_reach_the_plant_the_model_and_the_gains() {
        let f = RobotFile::shipped("ipanema2").unwrap();
        let base = run_case_s(&f, "composite", 1.0, None, 0.0, &[], "min_norm").unwrap();
        // The nominal model set to the true plant's mass: a different run.
        let s = [("model.m".to_string(), vec![12.0])];
        let other = run_case_s(&f, "composite", 1.0, None, 0.0, &s, "min_norm").unwrap();
        assert_ne!(base.pose, other.pose);
        // Kv = 0 is the adaptive_robust law.
        let bare = run_case_s(&f, "adaptive_robust", 1.0, None, 0.0, &[], "min_norm").unwrap();
        let s = [("ctrl.Kv".to_string(), vec![0.0])];
        let kv0 = run_case_s(&f, "composite", 1.0, None, 0.0, &s, "min_norm").unwrap();
        assert_eq!(bare.pose, kv0.pose);
        for (name, v, what) in [
            ("plant.mass", vec![1.0], "did you mean 'plant.m'"),
            ("plant.K", vec![1.0, 2.0], "1 or 8"),
            ("plant.anchors", vec![0.0; 9], "24"),
            ("ctrl.Lambda", vec![1.0; 4], "1 or 6"),
            ("ctrl.eps", vec![0.0], "> 0"),
            ("plant.m", vec![f64::NAN], "plant.m"),
        ] {
            let e = run_case_s(
                &f,
                "composite",
                1.0,
                None,
                0.0,
                &[(name.into(), v)],
                "min_norm",
            )
            .unwrap_err();
            assert!(e.to_string().contains(what), "{name}: {e}");
        }
    }
}
