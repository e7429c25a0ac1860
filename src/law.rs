//! The composite law (paper eqs 4-9) and its three baselines on any platform
//! ([`Platform`]: planar or spatial) with any cable count: one code path for
//! every robot a robot file describes (docs/spatial_mode.md,
//! docs/robot_files.md).
//!
//! Coordinates: the generalised velocity is the platform's twist and the
//! generalised force a wrench in the same coordinates (planar `[Fx, Fy, Mz]`;
//! spatial `[F (world), M (body)]`), in which the cables act as `-J^T t`. The
//! rigid-cable reduction of the plant (eq. 10) is
//! `Meq xi' + Ceq xi + Neq = J^T u` with `Meq = r Mp + J^T Im J / r`,
//! `Ceq xi_r = r C(omega) xi_r + J^T Im Jdot xi_r / r`, `Neq = -r W` (`W` the
//! weight wrench) and `Mp` the rigid body's mass matrix. `C(omega)` is the
//! gyroscopic term, `C(omega) xi_r = [0, omega_r x I omega]` for a spatial
//! platform (the factorisation with `Mp' - 2C` skew-symmetric) and zero for a
//! planar one.
//!
//! Errors ([`Tracking::errors`]): a planar platform's pose minus the
//! reference, coordinate by coordinate (the paper's); a spatial platform's
//! position error, its orientation error as the rotation vector `e_R` of
//! `R R_d^T` (world) and its angular-velocity error `R omega - omega_d`
//! (world). The sliding surface is `S = xi_err + Lambda [p_err, e_R]`, its
//! angular part in the generalised coordinates (rotated into the body frame
//! for a spatial platform); the robust term and law (9) act on its entries.
//!
//! The internal-force step distributes `J^T t = -F / r` over the cables with
//! every tension in `[t_min, t_max]` ([`tension`]); with one degree of
//! redundancy and a positive null vector its minimum-norm solution is the
//! paper's smallest shift along the null vector ([`tension::null_shift`],
//! paper mode's step) wherever `t_max` is not reached.

use std::fmt::Debug;

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use serde::{de::DeserializeOwned, Serialize};

use crate::error::{CdprError, Result};
use crate::params::Gains;
use crate::plant::Robot;
use crate::platform::{orientation_error, Planar, Platform, Spatial, SpatialPose};
use crate::record::{Record, Recorder};
use crate::small;
use crate::spatial_control::SpatialReference;
use crate::tension;
use crate::trajectory::Reference;

pub use crate::control::{speed_floor, FLOOR_SMOOTHING};

/// The robust term `(k + rho) tanh(S / eps)`, per axis of any robot, its
/// `tanh` the platform's ([`Tracking::tanh_each`]).
#[inline(always)]
pub fn robust_term<P: Tracking<N>, const N: usize>(
    k: &SVector<f64, N>,
    rho: &SVector<f64, N>,
    s: &SVector<f64, N>,
    eps: &SVector<f64, N>,
) -> SVector<f64, N> {
    let th = P::tanh_each(&s.component_div(eps));
    SVector::from_fn(|i, _| (k[i] + rho[i]) * th[i])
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
#[inline(always)]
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

/// The tracking errors of one period, in the generalised coordinates unless
/// named world.
#[derive(Debug, Clone, Copy)]
pub struct Errors<const N: usize> {
    /// The sliding surface `S`.
    pub s: SVector<f64, N>,
    /// The reference twist `xi_r` and its rate.
    pub xr: SVector<f64, N>,
    pub xrd: SVector<f64, N>,
    /// The pose error (angular part: the rotation vector) and its rate.
    pub err: SVector<f64, N>,
    pub derr: SVector<f64, N>,
    /// The same two with their angular parts in the world frame (planar: the
    /// same as `err`, `derr`).
    pub err_world: SVector<f64, N>,
    pub derr_world: SVector<f64, N>,
}

/// What the laws need of a platform beyond its dynamics: the reference it
/// tracks, the tracking errors, and the rigid body's mass matrix and
/// gyroscopic term.
pub trait Tracking<const N: usize>: Platform<N> {
    /// A reference pose with its rate and acceleration.
    type Reference: Copy + Debug + PartialEq + Send + Sync + Serialize + DeserializeOwned;

    /// The tracking errors at a measured pose and twist, under slopes `lambda`.
    fn errors(
        pose: &Self::Pose,
        twist: &SVector<f64, N>,
        rot: &Self::Rotation,
        r: &Self::Reference,
        lambda: &SVector<f64, N>,
    ) -> Errors<N>;
    /// `composite_ctc`'s commanded acceleration (the twist's rate) under
    /// outer-loop gains `kp`, `kd` acting on the world-frame errors.
    fn ctc_acceleration(
        rot: &Self::Rotation,
        r: &Self::Reference,
        e: &Errors<N>,
        kp: &SVector<f64, N>,
        kd: &SVector<f64, N>,
    ) -> SVector<f64, N>;
    /// `Mp v`: the rigid body's mass matrix times `v`.
    fn mass_times(m: f64, inertia: &Self::Inertia, v: &SVector<f64, N>) -> SVector<f64, N>;
    /// Whether [`Self::gyroscopic`] can be nonzero (a planar platform's is
    /// zero, and its law skips it).
    const GYROSCOPIC: bool;
    /// `C(omega) v`, the gyroscopic term at the measured `twist`.
    fn gyroscopic(
        inertia: &Self::Inertia,
        twist: &SVector<f64, N>,
        v: &SVector<f64, N>,
    ) -> SVector<f64, N>;
    /// Speed (m/s) and angular rate (rad/s) of a twist.
    fn speeds(twist: &SVector<f64, N>) -> (f64, f64);
    /// `tanh` of every entry, as the robust term takes it: the C library's
    /// (the planar platform's, so that paper mode's numbers stay as they
    /// have always been) unless a platform says otherwise.
    #[inline(always)]
    fn tanh_each(x: &SVector<f64, N>) -> SVector<f64, N> {
        SVector::from_fn(|i, _| x[i].tanh())
    }
    /// The reference's pose.
    fn ref_pose(r: &Self::Reference) -> Self::Pose;
}

impl Tracking<3> for Planar {
    /// Pose `[x, y, phi]`, its rate and acceleration.
    type Reference = Reference;
    const GYROSCOPIC: bool = false;

    #[inline]
    fn errors(
        pose: &Vector3<f64>,
        twist: &Vector3<f64>,
        _: &(f64, f64),
        r: &Reference,
        lambda: &Vector3<f64>,
    ) -> Errors<3> {
        let err = pose - r.pos;
        let derr = twist - r.vel;
        Errors {
            s: derr + lambda.component_mul(&err),
            xr: r.vel - lambda.component_mul(&err),
            xrd: r.acc - lambda.component_mul(&derr),
            err,
            derr,
            err_world: err,
            derr_world: derr,
        }
    }

    #[inline]
    fn ctc_acceleration(
        _: &(f64, f64),
        r: &Reference,
        e: &Errors<3>,
        kp: &Vector3<f64>,
        kd: &Vector3<f64>,
    ) -> Vector3<f64> {
        r.acc - kd.component_mul(&e.derr) - kp.component_mul(&e.err)
    }

    #[inline]
    fn mass_times(m: f64, iz: &f64, v: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(m * v[0], m * v[1], iz * v[2])
    }

    #[inline]
    fn gyroscopic(_: &f64, _: &Vector3<f64>, _: &Vector3<f64>) -> Vector3<f64> {
        Vector3::zeros()
    }

    #[inline]
    fn speeds(twist: &Vector3<f64>) -> (f64, f64) {
        (
            (twist[0] * twist[0] + twist[1] * twist[1]).sqrt(),
            twist[2].abs(),
        )
    }

    #[inline]
    fn ref_pose(r: &Reference) -> Vector3<f64> {
        r.pos
    }
}

fn split(x: &SVector<f64, 6>) -> (Vector3<f64>, Vector3<f64>) {
    (
        Vector3::new(x[0], x[1], x[2]),
        Vector3::new(x[3], x[4], x[5]),
    )
}

fn join(a: &Vector3<f64>, b: &Vector3<f64>) -> SVector<f64, 6> {
    SVector::<f64, 6>::new(a[0], a[1], a[2], b[0], b[1], b[2])
}

impl Tracking<6> for Spatial {
    type Reference = SpatialReference;
    const GYROSCOPIC: bool = true;

    // Always inlined, as what the AVX2 copy of the law calls must be
    // (`crate::small`): a call of its own runs as baseline code.
    #[inline(always)]
    fn errors(
        pose: &SpatialPose,
        twist: &SVector<f64, 6>,
        rot: &Matrix3<f64>,
        r: &SpatialReference,
        lambda: &SVector<f64, 6>,
    ) -> Errors<6> {
        let (v, w) = split(twist);
        let (lam_p, lam_o) = split(lambda);
        let p_err = pose.p - r.pos;
        let v_err = v - r.vel;
        let e_r = orientation_error(&pose.quat, &r.quat);
        let w_err = rot * w - r.omega;
        let s_lin = v_err + lam_p.component_mul(&p_err);
        let s_ang = rot.transpose() * (w_err + lam_o.component_mul(&e_r));
        // Reference twist and its rate, world, then in the generalised frame.
        let vr = r.vel - lam_p.component_mul(&p_err);
        let ar = r.acc - lam_p.component_mul(&v_err);
        let wr = rot.transpose() * (r.omega - lam_o.component_mul(&e_r));
        let alr = rot.transpose() * (r.alpha - lam_o.component_mul(&w_err)) - w.cross(&wr);
        Errors {
            s: join(&s_lin, &s_ang),
            xr: join(&vr, &wr),
            xrd: join(&ar, &alr),
            err: join(&p_err, &(rot.transpose() * e_r)),
            derr: join(&v_err, &(rot.transpose() * w_err)),
            err_world: join(&p_err, &e_r),
            derr_world: join(&v_err, &w_err),
        }
    }

    #[inline]
    fn ctc_acceleration(
        rot: &Matrix3<f64>,
        r: &SpatialReference,
        e: &Errors<6>,
        kp: &SVector<f64, 6>,
        kd: &SVector<f64, 6>,
    ) -> SVector<f64, 6> {
        let a = r.acc
            - kd.fixed_rows::<3>(0)
                .component_mul(&e.derr_world.fixed_rows::<3>(0))
            - kp.fixed_rows::<3>(0)
                .component_mul(&e.err_world.fixed_rows::<3>(0));
        // The body rate's derivative is R^T times the world one's.
        let al = rot.transpose()
            * (r.alpha
                - kd.fixed_rows::<3>(3)
                    .component_mul(&e.derr_world.fixed_rows::<3>(3))
                - kp.fixed_rows::<3>(3)
                    .component_mul(&e.err_world.fixed_rows::<3>(3)));
        join(&a, &al)
    }

    #[inline]
    fn mass_times(m: f64, inertia: &Matrix3<f64>, v: &SVector<f64, 6>) -> SVector<f64, 6> {
        let a = inertia * Vector3::new(v[3], v[4], v[5]);
        SVector::<f64, 6>::new(m * v[0], m * v[1], m * v[2], a[0], a[1], a[2])
    }

    #[inline]
    fn gyroscopic(
        inertia: &Matrix3<f64>,
        twist: &SVector<f64, 6>,
        v: &SVector<f64, 6>,
    ) -> SVector<f64, 6> {
        let iw = inertia * Vector3::new(twist[3], twist[4], twist[5]);
        let gyro = Vector3::new(v[3], v[4], v[5]).cross(&iw);
        SVector::<f64, 6>::new(0.0, 0.0, 0.0, gyro[0], gyro[1], gyro[2])
    }

    #[inline]
    fn speeds(twist: &SVector<f64, 6>) -> (f64, f64) {
        let (v, w) = split(twist);
        (v.norm(), w.norm())
    }

    /// [`crate::elementary::tanh_each`]: vectorised in the AVX2 copy, the
    /// same bits on every machine.
    #[inline(always)]
    fn tanh_each(x: &SVector<f64, 6>) -> SVector<f64, 6> {
        crate::elementary::tanh_each(x)
    }

    #[inline]
    fn ref_pose(r: &SpatialReference) -> SpatialPose {
        SpatialPose::new(r.pos, r.quat)
    }
}

/// Gains of the laws on an `N`-DOF platform; `N`-vectors are per error axis
/// (planar `[x, y, phi]`, spatial `[x, y, z, rx, ry, rz]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LawGains<const N: usize> {
    /// Fast-term gain `Kv` (N m s/m), one for every drum.
    pub kv: f64,
    pub lambda: SVector<f64, N>,
    pub k: SVector<f64, N>,
    pub gamma: SVector<f64, N>,
    pub eps: SVector<f64, N>,
    pub rho0: SVector<f64, N>,
    pub rho_min: SVector<f64, N>,
    pub rho_max: SVector<f64, N>,
    /// `composite_ctc`: outer-loop stiffness and damping (1/s^2, 1/s).
    pub ctc_kp: SVector<f64, N>,
    pub ctc_kd: SVector<f64, N>,
    /// `composite_pid`: drum-side gains (N m per m or rad, per m s, per m/s).
    pub pid_kp: SVector<f64, N>,
    pub pid_ki: SVector<f64, N>,
    pub pid_kd: SVector<f64, N>,
    /// Speed-dependent internal-force floor `[c_v, c_w]` (1/s, m/s): the
    /// distribution's lower bound is `t_min + Kv (c_v s(|v|, v0) + c_w s(|w|,
    /// w0))`, `s(x, x0) = sqrt(x^2 + x0^2) - x0`; zero (the default) leaves
    /// the law as the paper's. See [`speed_floor`].
    pub floor_rate: [f64; 2],
    /// Fastest fall of the tension distribution's lower bound (N/s): after a
    /// fast move the speed floor comes down at this rate instead of with the
    /// speed (or a lower `Kv`) within one period. Infinite (the default):
    /// the floor follows at once, as in the plain law.
    pub floor_release: f64,
    /// Cap on the boundary-layer gain `(k + rho) / eps` per axis: the layer
    /// widens to `max(eps, (k + rho) / cap)` as `rho` grows past it, so the
    /// saturated force `k + rho` may rise while the linear gain near the
    /// surface stays capped (the certified env's mapping). Infinite (the
    /// default): the paper's fixed `eps`.
    pub gain_cap: SVector<f64, N>,
}

impl LawGains<6> {
    /// The IPAnema 2 defaults (docs/spatial_mode.md, "Controller"): Table 1's
    /// `Lambda`, `k`, `Gamma`, `eps` and `rho0` per axis type (translations
    /// like the paper's `x`, `y`; rotations like its `phi`), bounded
    /// adaptation as in `CableRobot-v1`, and `Kv` for critical damping of the
    /// drum-cable mode at the nominal stiffness:
    /// `Kv = 2 sqrt(r^2 K / Im) Im / r` (70 at `K = 5e4`, `Im = 0.024`).
    pub fn ipanema2() -> Self {
        let tr = |a: f64, b: f64| SVector::<f64, 6>::new(a, a, a, b, b, b);
        LawGains {
            kv: 70.0,
            lambda: SVector::repeat(10.0),
            k: tr(2.0, 1.0),
            gamma: tr(0.25, 0.05),
            eps: tr(0.05, 0.1),
            rho0: tr(0.1, 0.01),
            rho_min: SVector::repeat(1e-3),
            rho_max: SVector::repeat(5.0),
            // As the planar robot's: critically damped at 10 rad/s, the
            // bandwidth of Lambda.
            ctc_kp: SVector::repeat(100.0),
            ctc_kd: SVector::repeat(20.0),
            // The planar PID's poles (near 8 rad/s, Ki / Kp = 0.5 1/s) on this
            // robot's drum-side equivalent mass and inertia (about 1.5 kg m
            // and 0.5 kg m^2 m against the planar robot's 35 and 0.8).
            pid_kp: tr(86.0, 32.0),
            pid_ki: tr(43.0, 16.0),
            pid_kd: tr(21.0, 8.0),
            floor_rate: [0.0; 2],
            floor_release: f64::INFINITY,
            gain_cap: SVector::repeat(f64::INFINITY),
        }
    }
}

impl LawGains<3> {
    /// The planar core's gains as this law's: `Kv` the first drum's (one
    /// for all), the rest as they are. `t_min`, the release limit and the
    /// residual are not gains here (the robot file's limits and the env set
    /// them).
    pub fn from_planar(g: &Gains) -> Self {
        LawGains {
            kv: g.kv[0],
            lambda: g.lambda,
            k: g.k,
            gamma: g.gamma,
            eps: g.eps,
            rho0: g.rho0,
            rho_min: g.rho_min,
            rho_max: g.rho_max,
            ctc_kp: g.ctc_kp,
            ctc_kd: g.ctc_kd,
            pid_kp: g.pid_kp,
            pid_ki: g.pid_ki,
            pid_kd: g.pid_kd,
            floor_rate: g.floor_rate,
            floor_release: f64::INFINITY,
            gain_cap: g.slope_cap,
        }
    }

    /// The paper's Table 1 gains (the planar core's defaults), for any planar
    /// robot file.
    pub fn paper() -> Self {
        Self::from_planar(&Gains::default())
    }

    /// `CableRobot-v1`'s base on a planar robot file: [`Self::paper`] with
    /// law (9)'s `rho` kept in `[1e-3, 5]`, as in the planar v1.
    pub fn planar_v1() -> Self {
        LawGains {
            rho_min: SVector::repeat(1e-3),
            rho_max: SVector::repeat(5.0),
            ..Self::paper()
        }
    }
}

impl<const N: usize> LawGains<N> {
    /// Set one gain by name (`ctrl.Kv`, `ctrl.Lambda`, `ctrl.k`, `ctrl.Gamma`,
    /// `ctrl.eps`, `ctrl.rho0`, `ctrl.rho_min`, `ctrl.rho_max`,
    /// `ctrl.floor_rate`, `ctrl.floor_release`, `ctrl.gain_cap`, `ctc.Kp`, `ctc.Kd`, `pid.Kp`,
    /// `pid.Ki`, `pid.Kd`); `N`-vectors take 1 or `N` values.
    pub fn set(&mut self, name: &str, v: &[f64]) -> Result<()> {
        self.set_value(name, v)?;
        self.check_rho_bounds(name)
    }

    /// `rho_min <= rho_max` on every axis (`name` the setting to blame).
    pub fn check_rho_bounds(&self, name: &str) -> Result<()> {
        if (0..N).any(|i| self.rho_min[i] > self.rho_max[i]) {
            return Err(CdprError::invalid(name, "rho_min must not exceed rho_max"));
        }
        Ok(())
    }

    /// Where gain `name` ([`crate::robot_file::GAIN_NAMES`]) is kept, by its
    /// value's shape: the one map from names to fields, which [`Self::get`]
    /// and [`Self::set_value`] share; `None` for another name.
    fn slot(&mut self, name: &str) -> Option<GainSlot<'_, N>> {
        Some(match name {
            "ctrl.Kv" => GainSlot::One(&mut self.kv),
            "ctrl.floor_release" => GainSlot::One(&mut self.floor_release),
            "ctrl.floor_rate" => GainSlot::Two(&mut self.floor_rate),
            "ctrl.Lambda" => GainSlot::Axes(&mut self.lambda),
            "ctrl.k" => GainSlot::Axes(&mut self.k),
            "ctrl.Gamma" => GainSlot::Axes(&mut self.gamma),
            "ctrl.eps" => GainSlot::Axes(&mut self.eps),
            "ctrl.rho0" => GainSlot::Axes(&mut self.rho0),
            "ctrl.rho_min" => GainSlot::Axes(&mut self.rho_min),
            "ctrl.rho_max" => GainSlot::Axes(&mut self.rho_max),
            "ctrl.gain_cap" => GainSlot::Axes(&mut self.gain_cap),
            "ctc.Kp" => GainSlot::Axes(&mut self.ctc_kp),
            "ctc.Kd" => GainSlot::Axes(&mut self.ctc_kd),
            "pid.Kp" => GainSlot::Axes(&mut self.pid_kp),
            "pid.Ki" => GainSlot::Axes(&mut self.pid_ki),
            "pid.Kd" => GainSlot::Axes(&mut self.pid_kd),
            _ => return None,
        })
    }

    /// The value of gain `name` ([`crate::robot_file::GAIN_NAMES`]) as
    /// [`Self::set`] takes it; `None` for another name.
    pub fn get(&self, name: &str) -> Option<Vec<f64>> {
        let mut g = *self;
        Some(match g.slot(name)? {
            GainSlot::One(x) => vec![*x],
            GainSlot::Two(x) => x.to_vec(),
            GainSlot::Axes(x) => x.as_slice().to_vec(),
        })
    }

    /// [`Self::set`] without the check across the two `rho` bounds, for a
    /// set of gains given at once.
    pub fn set_value(&mut self, name: &str, v: &[f64]) -> Result<()> {
        if name == "ctrl.floor_release" {
            let r = crate::params::scalar(name, v)?;
            if r.is_nan() || r <= 0.0 {
                return Err(CdprError::invalid(
                    name,
                    format!("must be > 0 (inf: no limit), got {r:?}"),
                ));
            }
            self.floor_release = r;
            return Ok(());
        }
        // +inf (no bound, no cap) is allowed for rho_max and gain_cap.
        let open = matches!(name, "ctrl.rho_max" | "ctrl.gain_cap");
        if let Some(x) = v.iter().find(|x| !x.is_finite() || **x < 0.0) {
            if !(open && *x == f64::INFINITY) {
                return Err(CdprError::invalid(
                    name,
                    format!("must be finite and >= 0, got {x:?}"),
                ));
            }
        }
        let axes = || -> Result<SVector<f64, N>> {
            match v.len() {
                1 => Ok(SVector::repeat(v[0])),
                n if n == N => Ok(SVector::from_column_slice(v)),
                n => Err(CdprError::WrongLength {
                    name: name.into(),
                    expected: format!("1 or {N}"),
                    got: n,
                }),
            }
        };
        // The gains the law divides by, or whose cap is a gain.
        let positive = match name {
            "ctrl.Gamma" | "ctrl.eps" => Some("must be > 0"),
            "ctrl.gain_cap" => Some("must be > 0 (inf: no cap)"),
            _ => None,
        };
        match self.slot(name) {
            Some(GainSlot::One(x)) => *x = crate::params::scalar(name, v)?,
            Some(GainSlot::Two(x)) => *x = crate::params::floor_rate(name, v)?,
            Some(GainSlot::Axes(x)) => {
                let a = axes()?;
                if let Some(what) = positive.filter(|_| a.iter().any(|&g| g <= 0.0)) {
                    return Err(CdprError::invalid(name, what));
                }
                *x = a;
            }
            None => return Err(crate::robot_file::unknown_spatial(name)),
        }
        Ok(())
    }
}

/// A gain's field in [`LawGains`], by the shape of its value: one number,
/// two (`floor_rate`), or one per error axis.
enum GainSlot<'a, const N: usize> {
    One(&'a mut f64),
    Two(&'a mut [f64; 2]),
    Axes(&'a mut SVector<f64, N>),
}

/// The laws by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Law {
    /// The paper's adaptive robust law with the fast term (`composite`) or
    /// without it (`adaptive_robust`).
    Adaptive { fast_term: bool },
    /// Inverse dynamics on the nominal model plus the fast term.
    Ctc,
    /// Gravity compensation and PID plus the fast term.
    Pid,
}

/// Names accepted by [`Law::from_name`].
pub const LAW_NAMES: &str = "composite, adaptive_robust, composite_pid, composite_ctc";

impl Law {
    pub fn from_name(name: &str) -> Result<Self> {
        Ok(match name {
            "composite" => Law::Adaptive { fast_term: true },
            "adaptive_robust" => Law::Adaptive { fast_term: false },
            "composite_ctc" => Law::Ctc,
            "composite_pid" => Law::Pid,
            other => {
                return Err(CdprError::UnknownChoice {
                    what: "controller".into(),
                    name: other.into(),
                    expected: LAW_NAMES.into(),
                })
            }
        })
    }

    pub(crate) fn fast_term(self) -> bool {
        !matches!(self, Law::Adaptive { fast_term: false })
    }
}

/// The controller's output for one period.
#[derive(Debug, Clone, Copy)]
pub struct LawOutput<const M: usize> {
    pub u: SVector<f64, M>,
    pub commanded_tension: SVector<f64, M>,
    /// `false` when no tensions in `[t_min, t_max]` realise `F`.
    pub feasible: bool,
}

/// One of the laws of [`Law`] on a robot with platform `P` and `M` cables.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
#[serde(bound = "")]
pub struct Composite<P: Tracking<N>, const N: usize, const M: usize> {
    model: Robot<P, N, M>,
    pub gains: LawGains<N>,
    law: Law,
    pub rho: SVector<f64, N>,
    /// `composite_pid`'s integral of the generalised pose error.
    integral: SVector<f64, N>,
    t_min: f64,
    t_max: f64,
    /// The tension distribution's active bounds last period (a warm start).
    active: tension::ActiveSet,
    /// How commanded tensions are distributed over the cables.
    pub tension_method: tension::TensionMethod,
    /// The distribution's lower bound last period (N), where
    /// `floor_release` keeps it from falling faster.
    floor_prev: f64,
    /// The planar core's settings that robot files do not have (see
    /// [`PlanarCore`]); `None`: the law of a robot file.
    planar: Option<PlanarCore<N, M>>,
}

/// What the planar core's gains add to the law: one `Kv` per drum, the
/// nominal viscous friction in `Neq`, and a limit on how fast
/// [`tension::null_shift`]'s internal force may fall, with that internal
/// force's last value.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(bound = "")]
pub struct PlanarCore<const N: usize, const M: usize> {
    /// Fast-term gains per drum (N m s/m), in place of `LawGains::kv`; the
    /// speed floor takes the largest.
    pub kv: SVector<f64, M>,
    /// Nominal viscous friction `Fd` on each generalised coordinate: `Neq =
    /// r (-W + Fd xi)`.
    pub fd: SVector<f64, N>,
    /// Fastest fall of the internal force (N/s); `inf`: none.
    pub release_rate: f64,
    /// The internal force of the last period (N, along the unit null vector).
    pub alpha: f64,
}

impl<P: Tracking<N>, const N: usize, const M: usize> Composite<P, N, M> {
    /// The boundary layer in force: `eps`, widened to `(k + rho) / gain_cap`
    /// where that is wider (exactly `eps` without a cap).
    pub(crate) fn layer(&self) -> SVector<f64, N> {
        let g = &self.gains;
        widened_layer(&g.eps, &g.k, &self.rho, &g.gain_cap)
    }

    pub fn new(
        model: Robot<P, N, M>,
        gains: LawGains<N>,
        law: Law,
        t_min: f64,
        t_max: f64,
    ) -> Self {
        Composite {
            model,
            gains,
            law,
            rho: gains.rho0,
            integral: SVector::zeros(),
            t_min,
            t_max,
            active: tension::ActiveSet::default(),
            tension_method: tension::TensionMethod::MinNorm,
            floor_prev: f64::NEG_INFINITY,
            planar: None,
        }
    }

    /// The planar core's additions ([`PlanarCore`]); its internal force is
    /// kept across calls.
    pub(crate) fn set_planar_core(
        &mut self,
        kv: SVector<f64, M>,
        fd: SVector<f64, N>,
        release_rate: f64,
    ) {
        let alpha = self.planar.map_or(0.0, |p| p.alpha);
        self.planar = Some(PlanarCore {
            kv,
            fd,
            release_rate,
            alpha,
        });
    }

    /// The planar core's additions, if set.
    pub fn planar_core(&self) -> Option<&PlanarCore<N, M>> {
        self.planar.as_ref()
    }

    /// The lower bound of the tension distribution (N).
    pub(crate) fn set_t_min(&mut self, t_min: f64) {
        self.t_min = t_min;
    }

    /// This controller with the state of `from` (the adaptive gains, the
    /// PID integral, the held floor, the distribution's warm start and the
    /// internal force): everything else stays as constructed. A restored
    /// controller is built afresh from its checked configuration and
    /// takes only its state from the bytes.
    pub(crate) fn with_state_of(mut self, from: &Self) -> Self {
        self.rho = from.rho;
        self.integral = from.integral;
        self.floor_prev = from.floor_prev;
        self.active = from.active;
        if let (Some(p), Some(q)) = (&mut self.planar, &from.planar) {
            p.alpha = q.alpha;
        }
        self
    }

    /// The state [`Self::with_state_of`] carries is finite (the floor held
    /// may be `-inf`, none) and `rho` non-negative.
    pub(crate) fn state_is_valid(&self) -> bool {
        self.rho.iter().all(|v| v.is_finite() && *v >= 0.0)
            && self.integral.iter().all(|v| v.is_finite())
            && !self.floor_prev.is_nan()
            && self.floor_prev != f64::INFINITY
            && self.planar.is_none_or(|p| p.alpha.is_finite())
    }

    /// The controller's model of the robot.
    pub fn model(&self) -> &Robot<P, N, M> {
        &self.model
    }

    /// The law.
    pub fn law(&self) -> Law {
        self.law
    }

    /// The distribution's lower bound last period (N; `-inf` before the
    /// first, and while `floor_release` is infinite).
    pub fn floor_prev(&self) -> f64 {
        self.floor_prev
    }

    /// A tampered state, for the restore check's tests.
    #[cfg(test)]
    pub(crate) fn set_floor_prev(&mut self, v: f64) {
        self.floor_prev = v;
    }

    /// The planar core's additions to tamper with, for the restore check's
    /// tests.
    #[cfg(test)]
    pub(crate) fn planar_core_mut(&mut self) -> Option<&mut PlanarCore<N, M>> {
        self.planar.as_mut()
    }

    /// Torques for the measured state `m` (exact pose and rates, drum
    /// encoders) against `r`; then law (9) over one period `dt`.
    #[inline]
    pub fn update(
        &mut self,
        m: &crate::plant::State<P, N, M>,
        r: &P::Reference,
        dt: f64,
    ) -> LawOutput<M> {
        self.update_with(m, r, &SVector::zeros(), dt)
    }

    /// As [`Self::update`], with `residual` (drum-side units, as `F`; the
    /// env's residual action) added to the law's generalised force `F`
    /// before the tension distribution. An input, not a state of the law:
    /// the caller holds it.
    #[inline]
    pub fn update_with(
        &mut self,
        m: &crate::plant::State<P, N, M>,
        r: &P::Reference,
        residual: &SVector<f64, N>,
        dt: f64,
    ) -> LawOutput<M> {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::wide::<N>() {
            // SAFETY: the CPU has AVX2 and FMA (detected at run time).
            return unsafe { self.update_avx2(m, r, residual, dt) };
        }
        self.update_of(m, r, residual, dt)
    }

    /// [`Self::update_with`] compiled for AVX2 ([`crate::simd`]).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn update_avx2(
        &mut self,
        m: &crate::plant::State<P, N, M>,
        r: &P::Reference,
        residual: &SVector<f64, N>,
        dt: f64,
    ) -> LawOutput<M> {
        self.update_of(m, r, residual, dt)
    }

    #[inline(always)]
    fn update_of(
        &mut self,
        m: &crate::plant::State<P, N, M>,
        r: &P::Reference,
        residual: &SVector<f64, N>,
        dt: f64,
    ) -> LawOutput<M> {
        let g = &self.gains;
        let md = &self.model;
        let k = md.kinematics(&m.pose);
        let e = P::errors(&m.pose, &m.twist, &k.rot, r, &g.lambda);
        let rr = md.r;
        let neq = match &self.planar {
            Some(p) if p.fd != SVector::<f64, N>::zeros() => {
                (-P::weight(md.m, md.g) + p.fd.component_mul(&m.twist)) * rr
            }
            _ => -P::weight(md.m, md.g) * rr,
        };
        let kv = self.planar.map_or_else(|| SVector::repeat(g.kv), |p| p.kv);
        // The layer in force this period, for the robust term and law (9) alike.
        let layer = self.layer();
        let mut f = match self.law {
            Law::Adaptive { .. } => {
                let robust = robust_term::<P, N>(&g.k, &self.rho, &e.s, &layer);
                let jdv = k.jac_dot_times(&m.twist, &e.xr);
                meq_times(md, &k.jac, &e.xrd) + ceq_times(md, &k.jac, &jdv, &m.twist, &e.xr) + neq
                    - robust
            }
            Law::Ctc => {
                let a = P::ctc_acceleration(&k.rot, r, &e, &g.ctc_kp, &g.ctc_kd);
                let jdv = k.jac_dot_times(&m.twist, &m.twist);
                meq_times(md, &k.jac, &a) + ceq_times(md, &k.jac, &jdv, &m.twist, &m.twist) + neq
            }
            Law::Pid => {
                neq - g.pid_kp.component_mul(&e.err)
                    - g.pid_ki.component_mul(&self.integral)
                    - g.pid_kd.component_mul(&e.derr)
            }
        };
        if *residual != SVector::<f64, N>::zeros() {
            f += residual;
        }
        let floor = if g.floor_rate == [0.0; 2] {
            self.t_min
        } else {
            let (v, om) = P::speeds(&m.twist);
            self.t_min + speed_floor(&g.floor_rate, kv.max(), v, om)
        };
        let floor = if g.floor_release.is_finite() {
            let held = floor.max(self.floor_prev - g.floor_release * dt);
            self.floor_prev = held;
            held
        } else {
            floor
        };
        let lo = SVector::<f64, M>::repeat(floor);
        let hi = SVector::<f64, M>::repeat(self.t_max.max(floor));
        // J^T u = F with u = -r t: tensions with J^T t = -F / r, in bounds.
        let dist = match self.tension_method {
            tension::TensionMethod::MinNorm => {
                let (w, wrench) = (k.jac.transpose(), -f / rr);
                tension::min_norm_warm(&w, &wrench, &lo, &hi, &mut self.active)
            }
            tension::TensionMethod::ClosedForm => {
                tension::closed_form(&k.jac.transpose(), &(-f / rr), &lo, &hi)
            }
            // From F itself, not the wrench: the paper's order of operations.
            tension::TensionMethod::NullShift => {
                let alpha_min = self
                    .planar
                    .map_or(f64::NEG_INFINITY, |p| p.alpha - p.release_rate * dt);
                match tension::null_shift(&k.jac, &f, rr, lo[0], hi[0], alpha_min) {
                    Some((d, alpha)) => {
                        if let Some(p) = &mut self.planar {
                            p.alpha = alpha;
                        }
                        Ok(d)
                    }
                    None => Err(tension::TensionError::Redundancy),
                }
            }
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
            u += kv.component_mul(&stretch_rate);
        }
        if self.law == Law::Pid {
            self.integral += e.err * dt;
        }
        if matches!(self.law, Law::Adaptive { .. }) {
            let (g, rho) = (&self.gains, &mut self.rho);
            law9_update(rho, &e.s, &layer, &g.gamma, &g.rho_min, &g.rho_max, dt);
        }
        LawOutput {
            u,
            commanded_tension: t,
            feasible,
        }
    }
}

// Meq v and Ceq v, applied to vectors rather than formed (in the order paper
// mode's numbers have always been computed in). Functions, not closures in
// `update_of`: a closure is compiled with the features of the function it is
// written in, so one there would run as baseline code under the AVX2 copy.

/// `Meq v = (Mp v) r + J^T Im J v / r` of the nominal model `md`.
#[inline(always)]
fn meq_times<P: Tracking<N>, const N: usize, const M: usize>(
    md: &Robot<P, N, M>,
    jac: &SMatrix<f64, M, N>,
    v: &SVector<f64, N>,
) -> SVector<f64, N> {
    P::mass_times(md.m, &md.inertia, v) * md.r
        + small::tr_mul_v(jac, &md.im.component_mul(&small::mul_mv(jac, v))) / md.r
}

/// `Ceq v = (w x Ip v) r + J^T Im Jdot v / r` at the platform's angular
/// rate in `twist` (the gyroscopic term on a spatial platform only), given
/// `jdv = Jdot v`.
#[inline(always)]
fn ceq_times<P: Tracking<N>, const N: usize, const M: usize>(
    md: &Robot<P, N, M>,
    jac: &SMatrix<f64, M, N>,
    jdv: &SVector<f64, M>,
    twist: &SVector<f64, N>,
    v: &SVector<f64, N>,
) -> SVector<f64, N> {
    let drums = small::tr_mul_v(jac, &md.im.component_mul(jdv)) / md.r;
    if P::GYROSCOPIC {
        P::gyroscopic(&md.inertia, twist, v) * md.r + drums
    } else {
        drums
    }
}

/// A reference for [`run`]: a planar family of [`crate::trajectory`] (on a
/// planar robot about its home pose; on a spatial one [`lift`]ed: `x`, `y`
/// about home and the third coordinate as a yaw), or one of the spatial
/// six-coordinate families.
///
/// [`lift`]: crate::spatial_control::lift
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Path {
    Lifted(crate::trajectory::Trajectory),
    Six(crate::spatial_trajectory::SpatialTrajectory),
}

impl Path {
    /// The reference's own checks (finite, in range).
    pub fn validate(&self) -> Result<()> {
        match self {
            Path::Lifted(t) => t.validate(),
            Path::Six(t) => t.validate(),
        }
    }
}

/// The reference a platform follows at time `t` along a [`Path`] (`None`:
/// its own default case).
pub trait Follow<const N: usize>: Tracking<N> {
    /// The gains of this platform's reference robot.
    fn default_gains() -> LawGains<N>;
    /// The reference at `t` (s), the robot's home at centre of mass `home`.
    fn reference(path: Option<&Path>, t: f64, home: &Self::Point) -> Self::Reference;
    /// Why `path` does not apply to this platform, if it does not.
    fn refuse(path: Option<&Path>) -> Option<&'static str>;
}

impl Follow<3> for Planar {
    fn default_gains() -> LawGains<3> {
        LawGains::paper()
    }

    fn reference(path: Option<&Path>, t: f64, home: &nalgebra::Vector2<f64>) -> Reference {
        match path {
            Some(Path::Lifted(tr)) => {
                let r = tr.eval(t);
                Reference {
                    pos: r.pos + Planar::pose_at(home),
                    ..r
                }
            }
            // Refused before a run starts ([`Follow::refuse`]): hold home.
            _ => Reference {
                pos: Planar::pose_at(home),
                vel: Vector3::zeros(),
                acc: Vector3::zeros(),
            },
        }
    }

    fn refuse(path: Option<&Path>) -> Option<&'static str> {
        match path {
            Some(Path::Lifted(_)) => None,
            None => Some("a planar robot needs a planar reference (Case S is spatial)"),
            Some(Path::Six(_)) => {
                Some("a six-coordinate reference needs a spatial robot; give a planar one")
            }
        }
    }
}

impl Follow<6> for Spatial {
    fn default_gains() -> LawGains<6> {
        LawGains::ipanema2()
    }

    fn reference(path: Option<&Path>, t: f64, home: &Vector3<f64>) -> SpatialReference {
        use crate::spatial_control::{case_s, lift};
        match path {
            None => case_s(t, home),
            Some(Path::Lifted(tr)) => lift(&tr.eval(t), home),
            Some(Path::Six(tr)) => tr.eval(t, home),
        }
    }

    fn refuse(_: Option<&Path>) -> Option<&'static str> {
        None
    }
}

/// A closed-loop run, one row per control period from `t = 0`.
#[derive(Debug, Clone)]
pub struct LawRun {
    pub cables: usize,
    /// The error axes: the columns of `rho` (planar `x, y, phi`, spatial
    /// `x, y, z, rx, ry, rz`).
    pub axes: &'static [&'static str],
    /// The pose's coordinates (the width of `pose` and `pose_ref`): planar
    /// `x, y, phi`, spatial `x, y, z, qw, qx, qy, qz`.
    pub pose_names: &'static [&'static str],
    /// The recorded columns, blocks in the order of [`LawRun::BLOCKS`].
    pub record: Record<7>,
    /// Per row: the tension distribution was feasible.
    pub feasible: Vec<bool>,
    pub substeps: usize,
    pub diverged: Option<&'static str>,
}

impl LawRun {
    crate::record::record_blocks! {
        /// Time (s), `rows()`.
        t,
        /// `rows() x pose_names.len()`.
        pose,
        /// The reference pose, as `pose`.
        pose_ref,
        /// Drum angles, `rows() x cables` (rad).
        q,
        /// Tensions, `rows() x cables` (N).
        tension,
        /// Drum torques, `rows() x cables` (N m).
        u,
        /// The adaptive gains in force, `rows() x axes.len()` (NaN for the
        /// laws without).
        rho,
    }
}

/// Run `controller` (one of [`LAW_NAMES`]) on any robot file for `duration`
/// s along `trajectory` (`None`: a spatial robot's Case S), the plant's cables
/// at `stiffness` (N/m; `None`: the file's), its tensions distributed by
/// `tension_method` (one of [`tension::TENSION_METHOD_NAMES`]). `settings`
/// apply in order: robot fields ([`RobotFile::set_field`]) on a copy of the
/// file, gains ([`LawGains::set`]) on the file's gains (its `[gains]` over
/// the platform's defaults: planar the paper's Table 1, [`LawGains::paper`];
/// spatial [`LawGains::ipanema2`]), and `sim.dt` as `dt` (s; 0 picks the
/// step from the stiffest mode).
///
/// [`RobotFile::set_field`]: crate::robot_file::RobotFile::set_field
#[allow(clippy::too_many_arguments)]
pub fn run(
    file: &crate::robot_file::RobotFile,
    controller: &str,
    duration: f64,
    stiffness: Option<f64>,
    dt: f64,
    settings: &[(String, Vec<f64>)],
    tension_method: &str,
    trajectory: Option<Path>,
) -> Result<LawRun> {
    let law = Law::from_name(controller)?;
    if let Some(Path::Six(t)) = &trajectory {
        t.validate()?;
    }
    let method = tension::TensionMethod::parse(tension_method)?;
    let mut file = file.clone();
    let mut gain_settings = Vec::new();
    let (mut dt, mut dt_name) = (dt, "dt");
    for (name, v) in settings {
        if name.starts_with("plant.")
            || name.starts_with("model.")
            || name == "ctrl.t_min"
            || name == "ctrl.t_max"
        {
            file.set_field(name, v)?;
        } else if name == "sim.dt" {
            dt = crate::params::scalar(name, v)?;
            dt_name = "sim.dt";
        } else {
            gain_settings.push((name.as_str(), v.as_slice()));
        }
    }
    let file = &file;
    if let Some(why) = method.refuse(file.kind.dof(), file.cables()) {
        return Err(CdprError::invalid("tension_method", why));
    }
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
            dt_name,
            format!("must be >= 0, got {dt:?}"),
        ));
    }
    if let Some(k) = stiffness {
        if !(k > 0.0 && k.is_finite()) {
            return Err(CdprError::invalid(
                "stiffness",
                format!("must be > 0, got {k:?}"),
            ));
        }
    }
    let run = RunSpec {
        law,
        gain_settings: &gain_settings,
        method,
        duration,
        stiffness,
        dt,
        trajectory: trajectory.as_ref(),
    };
    crate::with_robot!(file, run_m(file, &run))
}

/// A run's choices, past their checks.
struct RunSpec<'a> {
    law: Law,
    gain_settings: &'a [(&'a str, &'a [f64])],
    method: tension::TensionMethod,
    duration: f64,
    stiffness: Option<f64>,
    dt: f64,
    trajectory: Option<&'a Path>,
}

fn run_m<P: Follow<N>, const N: usize, const M: usize>(
    file: &crate::robot_file::RobotFile,
    spec: &RunSpec,
) -> Result<LawRun> {
    if let Some(why) = P::refuse(spec.trajectory) {
        return Err(CdprError::invalid("trajectory", why));
    }
    let mut gains = file.law_gains(P::default_gains())?;
    for (name, v) in spec.gain_settings {
        gains.set(name, v)?;
    }
    let (mut truth, nominal) = file.robots::<P, N, M>()?;
    if let Some(k) = spec.stiffness {
        truth.stiffness = SVector::repeat(k);
        truth.axial = SVector::zeros();
    }
    let plant = crate::plant::Plant::new(truth)?;
    let (mut s, _) = plant.equilibrium(&P::pose_at(&truth.home), file.pretension())?;
    let control_dt = 1e-3;
    let fixed = (spec.dt > 0.0).then(|| ((control_dt / spec.dt).round() as usize).max(1));
    let n = crate::open_loop::substeps(fixed, plant.stiffest_mode(&s), control_dt)?;
    let h = control_dt / n as f64;
    let mut ctrl = Composite::new(nominal, gains, spec.law, file.t_min, file.t_max);
    ctrl.tension_method = spec.method;
    let periods = (spec.duration / control_dt).round() as usize;
    let coords = P::POSE_NAMES.len();
    // One reservation for every column (crate::record); growing columns by
    // doubling copied every recorded number about once more.
    let no_room = || crate::record::no_room("duration", format!("{periods} control periods"));
    let mut rec = Recorder::new(periods, [1, coords, coords, M, M, M, N]).ok_or_else(no_room)?;
    let mut feasible = Vec::new();
    feasible.try_reserve_exact(periods).map_err(|_| no_room())?;
    let mut diverged = None;
    let adaptive = matches!(spec.law, Law::Adaptive { .. });
    for k in 0..periods {
        let t = k as f64 * control_dt;
        let r = P::reference(spec.trajectory, t, &truth.home);
        let rho_now = if adaptive {
            ctrl.rho
        } else {
            SVector::repeat(f64::NAN)
        };
        let o = ctrl.update(&s, &r, control_dt);
        feasible.push(o.feasible);
        // The row's tensions are the first stage's, `plant.tensions(&s)`.
        let (next, tension) = crate::plant::rk4_step_and_tensions(&plant, t, &s, &o.u, h);
        rec.push([
            &[t],
            &P::coords(&s.pose)[..coords],
            &P::coords(&P::ref_pose(&r))[..coords],
            s.q.as_slice(),
            tension.as_slice(),
            o.u.as_slice(),
            rho_now.as_slice(),
        ]);
        s = next;
        for j in 1..n {
            s = crate::plant::rk4_step(&plant, t + j as f64 * h, &s, &o.u, h);
        }
        diverged = plant.divergence(&s);
        if diverged.is_some() {
            // A run that ended early gives back the rest of its reservation.
            feasible.shrink_to_fit();
            break;
        }
    }
    let out = LawRun {
        cables: M,
        axes: &P::AXIS_NAMES,
        pose_names: P::POSE_NAMES,
        record: rec.finish(),
        feasible,
        substeps: n,
        diverged,
    };
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ControllerKind;
    use crate::robot_file::RobotFile;
    use crate::sim::Simulation;
    use crate::trajectory::Trajectory;

    /// The paper's robot through this law and through the planar core
    /// (`control/`, its internal-force step the 1-D null-space shift).
    fn both(law: &str, traj: Trajectory, k: f64, seconds: f64) -> (LawRun, crate::sim::Recording) {
        let f = RobotFile::shipped("kntu_planar").unwrap();
        let config = f.planar_config(k).unwrap();
        let kind = ControllerKind::from_name(law).unwrap();
        let rec = Simulation::new(config, kind, traj)
            .unwrap()
            .run(seconds)
            .unwrap();
        let run = run(
            &f,
            law,
            seconds,
            Some(k),
            0.0,
            &[],
            "min_norm",
            Some(Path::Lifted(traj)),
        )
        .unwrap();
        (run, rec)
    }

    #[test]
    fn a_run_that_ends_early_keeps_only_the_rows_it_recorded() {
        // Paper mode's Case A at K = 1e4 without the fast term diverges near
        // 1.2 s: the reservation for 20 s is given back.
        let f = RobotFile::shipped("kntu_planar").unwrap();
        let traj = Some(Path::Lifted(Trajectory::CaseA));
        let run = run(
            &f,
            "adaptive_robust",
            20.0,
            Some(1e4),
            0.0,
            &[],
            "null_shift",
            traj,
        );
        let run = run.unwrap();
        assert!(
            run.diverged.is_some() && run.rows() < 2000,
            "{}",
            run.rows()
        );
        // 22 numbers a row: t, pose and reference (3 each), q, tension and
        // u (4 each), rho (3).
        assert_eq!(run.record.capacity(), 22 * run.rows());
        assert_eq!(run.tension().len(), 4 * run.rows());
        assert_eq!(run.feasible.capacity(), run.feasible.len());
        // A complete run fills what it reserved.
        let full = super::run(&f, "composite", 0.5, None, 0.0, &[], "null_shift", traj).unwrap();
        assert!(full.diverged.is_none());
        assert_eq!((full.rows(), full.record.capacity()), (500, 22 * 500));
    }

    #[test]
    fn an_infinite_slope_cap_leaves_the_layer_as_it_is() {
        let eps = nalgebra::Vector3::new(0.05, 0.05, 0.1);
        let k = nalgebra::Vector3::new(2.0, 8.0, 1.0);
        let rho = nalgebra::Vector3::new(0.3, 5.0, 1e-3);
        let inf = nalgebra::Vector3::repeat(f64::INFINITY);
        // Bit for bit: v1-v3 and paper mode run through this path too.
        assert_eq!(widened_layer(&eps, &k, &rho, &inf), eps);
    }

    #[test]
    fn a_widened_layer_keeps_the_slope_under_the_cap_and_the_force() {
        let eps = nalgebra::Vector3::new(0.0125, 0.05, 0.025);
        let k = nalgebra::Vector3::new(8.0, 0.5, 0.25);
        let rho = nalgebra::Vector3::new(0.1, 0.1, 5.0);
        let cap = nalgebra::Vector3::new(100.0, 100.0, 20.0);
        let w = widened_layer(&eps, &k, &rho, &cap);
        for i in 0..3 {
            assert!(w[i] >= eps[i]);
            // The robust term's slope at S = 0, by central differences.
            let h = 1e-7 * w[i];
            let f = |s: f64| {
                let mut v = nalgebra::Vector3::zeros();
                v[i] = s;
                robust_term::<Planar, 3>(&k, &rho, &v, &w)[i]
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

    #[test]
    fn every_listed_setting_is_known_to_the_run_of_either_platform() {
        // The names list is kept by hand beside the setters it names: each
        // listed name is known (a wrong value count is refused for its
        // count, not as an unknown name) on a planar and a spatial robot,
        // and an unlisted one is refused as unknown with the list.
        let planar = RobotFile::parse(
            include_str!("../tests/robots/planar_six.toml"),
            "planar_six.toml",
        )
        .unwrap();
        let spatial = RobotFile::shipped("ipanema2").unwrap();
        let case_a = Some(Path::Lifted(Trajectory::CaseA));
        for file in [&planar, &spatial] {
            for name in crate::robot_file::SPATIAL_SETTING_NAMES {
                let bad = [(name.to_string(), vec![1.0; 99])];
                let e =
                    run(file, "composite", 0.01, None, 0.0, &bad, "min_norm", case_a).unwrap_err();
                assert!(
                    !matches!(e, CdprError::UnknownParameter { .. }),
                    "{}: {name}: {e}",
                    file.name
                );
            }
            let e = run(
                file,
                "composite",
                0.01,
                None,
                0.0,
                &[("ctrl.Kvv".into(), vec![1.0])],
                "min_norm",
                case_a,
            )
            .unwrap_err();
            assert!(
                matches!(e, CdprError::UnknownParameter { .. })
                    && e.to_string().contains("ctrl.Kv"),
                "{e}"
            );
        }
    }

    #[test]
    fn a_planar_robot_refuses_the_spatial_references_by_name() {
        let f = RobotFile::shipped("kntu_planar").unwrap();
        let six = crate::spatial_trajectory::SpatialTrajectory::Setpoint {
            pose: [0.1, 0.0, 0.0, 0.0, 0.0, 0.0],
        };
        for (path, what) in [
            (None, "Case S is spatial"),
            (Some(Path::Six(six)), "needs a spatial robot"),
        ] {
            let e = run(&f, "composite", 0.1, None, 0.0, &[], "min_norm", path).unwrap_err();
            assert!(
                e.to_string().contains("'trajectory'") && e.to_string().contains(what),
                "{e}"
            );
        }
    }

    #[test]
    fn the_floor_release_slows_the_floors_fall_and_nothing_else() {
        // One period at 1 m/s, then one at rest: without a limit the lower
        // bound falls from the speed floor to t_min at once; with one it
        // falls by `floor_release * dt`, and the first period is the same.
        use crate::platform::{Platform, Spatial};
        let f = RobotFile::shipped("ipanema2").unwrap();
        let (truth, nominal) = f.robots::<Spatial, 6, 8>().unwrap();
        let plant = crate::plant::Plant::new(truth).unwrap();
        let (rest, _) = plant
            .equilibrium(&Spatial::pose_at(&truth.home), f.pretension())
            .unwrap();
        let mut fast = rest;
        fast.twist[0] = 1.0;
        let r = Spatial::reference(None, 0.0, &truth.home);
        let mut g = LawGains::ipanema2();
        g.floor_rate = [1.59, 0.83];
        let floor = f.t_min + speed_floor(&g.floor_rate, g.kv, 1.0, 0.0);
        assert!(floor > f.t_min + 50.0, "{floor}");
        let lowest = |release: f64| {
            let mut g = g;
            g.floor_release = release;
            let law = Law::Adaptive { fast_term: true };
            let mut c = Composite::new(nominal, g, law, f.t_min, f.t_max);
            let a = c.update(&fast, &r, 1e-3).commanded_tension;
            let b = c.update(&rest, &r, 1e-3).commanded_tension;
            (a, b.min())
        };
        let (a, at_once) = lowest(f64::INFINITY);
        assert!(a.min() >= floor - 1e-9 && a.min() < floor + 1e-6, "{a}");
        assert!(at_once < f.t_min + 1.0, "{at_once}");
        let (a2, held) = lowest(1000.0);
        assert_eq!(a, a2);
        assert!(held >= floor - 1.0 - 1e-9 && held < floor, "{held} {floor}");
        let mut g = LawGains::<6>::ipanema2();
        for bad in [&[0.0][..], &[-1.0], &[f64::NAN], &[1.0, 2.0]] {
            let e = g.set("ctrl.floor_release", bad).unwrap_err().to_string();
            assert!(e.contains("'ctrl.floor_release'"), "{e}");
            if bad.len() == 1 {
                assert!(e.contains("must be > 0 (inf: no limit)"), "{e}");
            }
        }
        g.set("ctrl.floor_release", &[f64::INFINITY]).unwrap();
    }

    #[test]
    fn the_paper_robot_file_under_null_shift_is_paper_mode_to_the_bit() {
        // Two paths to the same runs: paper mode (`Simulation` over
        // `SimConfig`) and the robot file through the law of any robot. With
        // the paper's internal-force step and no ceiling they agree in every
        // recorded number, diverging runs included, up to where paper mode
        // stops.
        let f = RobotFile::shipped("kntu_planar").unwrap();
        let no_ceiling = [("ctrl.t_max".to_string(), vec![f64::INFINITY])];
        for k in [1e3, 1e4] {
            for traj in [Trajectory::CaseA, Trajectory::CaseB] {
                for law in [
                    "composite",
                    "adaptive_robust",
                    "composite_pid",
                    "composite_ctc",
                ] {
                    let kind = ControllerKind::from_name(law).unwrap();
                    let rec = Simulation::new(f.planar_config(k).unwrap(), kind, traj)
                        .unwrap()
                        .run(20.0)
                        .unwrap();
                    let run = run(
                        &f,
                        law,
                        20.0,
                        Some(k),
                        0.0,
                        &no_ceiling,
                        "null_shift",
                        Some(Path::Lifted(traj)),
                    )
                    .unwrap();
                    let what = format!("{law} {traj:?} K = {k}");
                    assert_eq!(run.diverged.is_some(), rec.diverged.is_some(), "{what}");
                    // Paper mode records the end state of a whole run as a last row.
                    let last = usize::from(rec.diverged.is_none());
                    assert_eq!(run.rows() + last, rec.samples.len(), "{what}");
                    for (i, smp) in rec.samples[..run.rows()].iter().enumerate() {
                        assert_eq!(run.t()[i], smp.t, "{what}");
                        assert_eq!(
                            &run.pose()[3 * i..3 * i + 3],
                            smp.state.pose.as_slice(),
                            "{what}: {i}"
                        );
                        assert_eq!(
                            &run.q()[4 * i..4 * i + 4],
                            smp.state.q.as_slice(),
                            "{what}: {i}"
                        );
                        assert_eq!(
                            &run.tension()[4 * i..4 * i + 4],
                            smp.tension.as_slice(),
                            "{what}: {i}"
                        );
                        assert_eq!(&run.u()[4 * i..4 * i + 4], smp.u.as_slice(), "{what}: {i}");
                        if kind.is_adaptive() {
                            assert_eq!(
                                &run.rho()[3 * i..3 * i + 3],
                                smp.rho.as_slice(),
                                "{what}: {i}"
                            );
                        }
                        assert!(run.feasible[i], "{what}: {i}");
                    }
                    if kind == ControllerKind::AdaptiveRobust {
                        assert!(run.rows() < 2000, "{what}: the paper's instability");
                    }
                }
            }
        }
    }

    #[test]
    fn the_paper_robot_runs_as_in_the_planar_core() {
        for (law, traj, k) in [
            ("composite", Trajectory::CaseA, 1e3),
            ("composite_pid", Trajectory::CaseA, 1e3),
            ("composite_ctc", Trajectory::CaseA, 1e3),
            ("composite", Trajectory::CaseB, 1e4),
            ("adaptive_robust", Trajectory::CaseA, 1e3),
        ] {
            let (run, rec) = both(law, traj, k, 4.0);
            assert_eq!(run.pose_names, ["x", "y", "phi"]);
            // The planar core takes no t_max: where this law's distribution
            // meets it (feasible false) the two part.
            let same = run.feasible.iter().position(|&f| !f).unwrap_or(run.rows());
            let (mut pose, mut tension, mut u) = (0.0f64, 0.0f64, 0.0f64);
            let (mut t_big, mut u_big) = (0.0f64, 0.0f64);
            for (i, smp) in rec.samples[..same].iter().enumerate() {
                assert_eq!(run.t()[i], smp.t);
                for j in 0..3 {
                    assert_eq!(run.pose_ref()[3 * i + j], smp.reference[j], "{law} ref");
                    pose = pose.max((run.pose()[3 * i + j] - smp.state.pose[j]).abs());
                }
                for j in 0..4 {
                    tension = tension.max((run.tension()[4 * i + j] - smp.tension[j]).abs());
                    u = u.max((run.u()[4 * i + j] - smp.u[j]).abs());
                    t_big = t_big.max(smp.tension[j].abs());
                    u_big = u_big.max(smp.u[j].abs());
                }
            }
            // Equal up to rounding: the two internal-force steps solve the
            // same minimum-norm problem in different orders.
            eprintln!("{law} {traj:?}: {same} periods, pose {pose:e} m, tension {tension:e} N, torque {u:e} N m");
            assert!(pose < 1e-12, "{law} {traj:?}: pose {pose:e}");
            assert!(tension < 1e-12 * t_big, "{law}: tension {tension:e}");
            assert!(u < 1e-10 * u_big, "{law}: torque {u:e} of {u_big:e}");
            if law == "adaptive_robust" {
                // The paper's instability: the planar core overturns; this
                // law meets t_max first and holds it, bounded but infeasible.
                assert!(rec.diverged.is_some() && same < 1200, "{same}");
                let cap = 1e6 * 0.035;
                assert!(
                    run.u().iter().all(|&x| x >= -cap - 1e-6),
                    "torques past t_max"
                );
            } else {
                assert!(run.diverged.is_none() && rec.diverged.is_none(), "{law}");
                assert_eq!(same, 4000, "{law}");
                // The planar core's recording ends with the state at 4 s.
                assert_eq!(rec.samples.len(), 4001);
            }
        }
    }
}
