//! Spatial 6-DOF platform on `M` elastic cables wound on motor drums (the
//! IPAnema 2 reference robot has `M = 8`; docs/spatial_mode.md).
//!
//! Frames and units: world frame with `z` up (gravity along `-z`), metres,
//! seconds, newtons. The pose is the platform's centre of mass `p` (world) and
//! its orientation, a unit quaternion `(qw, qx, qy, qz)` (scalar first) taking
//! platform-frame vectors to the world frame. The twist is the linear velocity
//! `v` (world) and the angular velocity `omega` in the platform (body) frame.
//! Cable `i` runs from the anchor `A_i` (world) to `B_i = p + R b_i`.
//!
//! The planar robot (`geometry`, `dynamics`) is this model restricted to the
//! plane; both share the cable law `t = K max(L1 - L2, 0)` with
//! `L2 = r q + L0`, the drum equation `Im qdd = u + r t` and the Jacobian
//! convention `dL1/dt = J twist` (rows `[s_i, (e_i x s_i)]` with `s_i` the unit
//! vector from the anchor to `B_i` and `e_i = R b_i`).

use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector3, Vector4, Vector6};

use crate::error::{CdprError, Result};
use crate::tension;

/// Orientation quaternion `(w, x, y, z)`, scalar first.
pub type Quat = Vector4<f64>;
/// Twist `[v (world, m/s), omega (body, rad/s)]` or a wrench `[F (world, N), M (body, N m)]`.
pub type Twist = Vector6<f64>;

/// Rotation matrix of a (not necessarily normalised) quaternion.
#[inline]
pub fn rotation(q: &Quat) -> Matrix3<f64> {
    let n = q.norm();
    let (w, x, y, z) = (q[0] / n, q[1] / n, q[2] / n, q[3] / n);
    Matrix3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}

/// `dq/dt = q (x) (0, omega) / 2` for a body-frame angular velocity.
#[inline]
pub fn quat_rate(q: &Quat, w: &Vector3<f64>) -> Quat {
    0.5 * Quat::new(
        -q[1] * w[0] - q[2] * w[1] - q[3] * w[2],
        q[0] * w[0] + q[2] * w[2] - q[3] * w[1],
        q[0] * w[1] + q[3] * w[0] - q[1] * w[2],
        q[0] * w[2] + q[1] * w[1] - q[2] * w[0],
    )
}

/// A spatial robot: geometry, rigid body, drums and cables (one plant, true or
/// nominal).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SpatialRobot<const M: usize> {
    /// Anchors `A_i`, world frame (m).
    #[serde(with = "serde_big_array::BigArray")]
    pub anchors: [Vector3<f64>; M],
    /// Attachment points `b_i`, platform frame about the centre of mass (m).
    #[serde(with = "serde_big_array::BigArray")]
    pub attach: [Vector3<f64>; M],
    /// Platform mass (kg).
    pub m: f64,
    /// Platform inertia about the centre of mass, platform frame (kg m^2).
    pub inertia: Matrix3<f64>,
    /// Drum radius (m).
    pub r: f64,
    /// Drum-side inertia per cable (kg m^2).
    pub im: SVector<f64, M>,
    /// Cable stiffness `K_i` (N/m), where `axial` is zero.
    pub stiffness: SVector<f64, M>,
    /// Axial stiffness `EA_i` (N), or 0: where positive the cable's stiffness
    /// is `EA_i / L2_i`, its unstretched length `L2_i` changing as the drum
    /// turns, and `stiffness` is not used.
    pub axial: SVector<f64, M>,
    /// Viscous damping of the stretch rate (N s/m).
    pub damping: SVector<f64, M>,
    /// Gravity (m/s^2), along `-z`.
    pub g: f64,
    /// Home position of the centre of mass (m); the home orientation is the
    /// identity. The drum angles are zero where the cables have their
    /// geometric length at home.
    pub home: Vector3<f64>,
}

/// Mechanical state.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SpatialState<const M: usize> {
    /// Centre of mass (m, world).
    pub p: Vector3<f64>,
    /// Orientation quaternion `(w, x, y, z)`.
    pub quat: Quat,
    /// Linear velocity (m/s, world).
    pub v: Vector3<f64>,
    /// Angular velocity (rad/s, body frame).
    pub w: Vector3<f64>,
    /// Drum angles (rad).
    pub q: SVector<f64, M>,
    /// Drum rates (rad/s).
    pub qd: SVector<f64, M>,
}

impl<const M: usize> SpatialState<M> {
    #[inline]
    pub fn add_scaled(&self, d: &Self, h: f64) -> Self {
        SpatialState {
            p: self.p + d.p * h,
            quat: self.quat + d.quat * h,
            v: self.v + d.v * h,
            w: self.w + d.w * h,
            q: self.q + d.q * h,
            qd: self.qd + d.qd * h,
        }
    }

    pub fn is_finite(&self) -> bool {
        (self.p.sum()
            + self.quat.sum()
            + self.v.sum()
            + self.w.sum()
            + self.q.sum()
            + self.qd.sum())
        .is_finite()
    }

    /// The twist `[v, omega]`.
    pub fn twist(&self) -> Twist {
        Twist::new(
            self.v[0], self.v[1], self.v[2], self.w[0], self.w[1], self.w[2],
        )
    }
}

/// Kinematic quantities at one pose.
#[derive(Debug, Clone, Copy)]
pub struct SpatialKinematics<const M: usize> {
    /// Geometric lengths `L1_i = |B_i - A_i|` (m).
    pub lengths: SVector<f64, M>,
    /// Unit vectors `s_i = (B_i - A_i) / L1_i`, world frame.
    pub units: [Vector3<f64>; M],
    /// Rotated attachment vectors `e_i = R b_i`, world frame (m).
    pub arms: [Vector3<f64>; M],
    /// `dL1/dt = J [v, omega_body]`; row `i` is `[s_i, R^T (e_i x s_i)]`.
    pub jac: SMatrix<f64, M, 6>,
    /// Rotation matrix of the pose.
    pub rot: Matrix3<f64>,
}

impl<const M: usize> SpatialKinematics<M> {
    /// Time derivative of the Jacobian at the twist `[v, omega_body]`.
    pub fn jac_dot(&self, v: &Vector3<f64>, w_body: &Vector3<f64>) -> SMatrix<f64, M, 6> {
        let w = self.rot * w_body;
        let mut jd = SMatrix::<f64, M, 6>::zeros();
        for i in 0..M {
            let (s, e, l) = (self.units[i], self.arms[i], self.lengths[i]);
            let ed = w.cross(&e);
            let bd = v + ed;
            let sd = (bd - s * s.dot(&bd)) / l;
            let m = self.rot.transpose() * e.cross(&s);
            let md = -w_body.cross(&m) + self.rot.transpose() * (ed.cross(&s) + e.cross(&sd));
            for c in 0..3 {
                jd[(i, c)] = sd[c];
                jd[(i, c + 3)] = md[c];
            }
        }
        jd
    }
}

impl<const M: usize> SpatialRobot<M> {
    /// Lengths, unit vectors and Jacobian at position `p`, orientation `quat`.
    pub fn kinematics(&self, p: &Vector3<f64>, quat: &Quat) -> SpatialKinematics<M> {
        let rot = rotation(quat);
        let mut lengths = SVector::<f64, M>::zeros();
        let mut units = [Vector3::zeros(); M];
        let mut arms = [Vector3::zeros(); M];
        let mut jac = SMatrix::<f64, M, 6>::zeros();
        for i in 0..M {
            let e = rot * self.attach[i];
            let d = p + e - self.anchors[i];
            let l = d.norm();
            let s = d / l;
            let m = rot.transpose() * e.cross(&s);
            lengths[i] = l;
            units[i] = s;
            arms[i] = e;
            for c in 0..3 {
                jac[(i, c)] = s[c];
                jac[(i, c + 3)] = m[c];
            }
        }
        SpatialKinematics {
            lengths,
            units,
            arms,
            jac,
            rot,
        }
    }

    /// The structure-matrix form of statics: tensions `t` hold the platform at
    /// rest at pose `(p, quat)` when `J^T t = [m g_vec, 0]` (the gravity wrench
    /// the cables must cancel, world force and body moment).
    pub fn gravity_wrench(&self) -> Twist {
        Twist::new(0.0, 0.0, -self.m * self.g, 0.0, 0.0, 0.0)
    }

    /// Minimum 2-norm tensions with every tension in `[t_min, t_max]` that hold
    /// the platform at rest at `(p, quat)`; an error when the pose is singular
    /// or no such tensions exist (not in wrench-feasible equilibrium).
    pub fn static_tensions(
        &self,
        p: &Vector3<f64>,
        quat: &Quat,
        t_min: f64,
        t_max: f64,
    ) -> Result<SVector<f64, M>> {
        let k = self.kinematics(p, quat);
        let w = k.jac.transpose();
        let d = tension::min_norm(
            &w,
            &self.gravity_wrench(),
            &SVector::repeat(t_min),
            &SVector::repeat(t_max),
        )
        .map_err(|e| match e {
            tension::TensionError::Singular => CdprError::SingularGeometry {
                name: "pose".into(),
                detail: format!(
                    "the cables do not span every wrench direction at p = {:?}",
                    p.as_slice()
                ),
            },
            tension::TensionError::Unbounded => {
                CdprError::invalid("t_max", "the tension distribution needs finite limits")
            }
            tension::TensionError::Redundancy => CdprError::invalid(
                "cables",
                format!(
                    "{M} cables for 6 DOF: redundancy must be 1 to {}",
                    tension::MAX_REDUNDANCY
                ),
            ),
        })?;
        if !d.feasible {
            return Err(CdprError::SingularGeometry {
                name: "pose".into(),
                detail: format!(
                    "no tensions in [{t_min}, {t_max}] N hold the platform at p = {:?}",
                    p.as_slice()
                ),
            });
        }
        Ok(d.tensions)
    }
}

/// The simulated plant: a robot plus the cable lengths at home (the zero of the
/// drum angles).
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct SpatialPlant<const M: usize> {
    robot: SpatialRobot<M>,
    l0: SVector<f64, M>,
    inv_inertia: Matrix3<f64>,
    damped: bool,
    /// The anchors' bounding box `(lo, hi)`: where the centre of mass must stay.
    anchor_box: (Vector3<f64>, Vector3<f64>),
    /// A constant external wrench on the platform: world force (N) and world
    /// moment (N m) about the centre of mass; zero unless set.
    #[serde(default)]
    external: Twist,
}

impl<const M: usize> SpatialPlant<M> {
    pub fn new(robot: SpatialRobot<M>) -> Result<Self> {
        let inv_inertia = robot.inertia.try_inverse().ok_or_else(|| {
            CdprError::invalid("inertia", "the platform inertia must be invertible")
        })?;
        let l0 = robot
            .kinematics(&robot.home, &Quat::new(1.0, 0.0, 0.0, 0.0))
            .lengths;
        let lo = robot
            .anchors
            .iter()
            .fold(Vector3::repeat(f64::INFINITY), |b, a| b.inf(a));
        let hi = robot
            .anchors
            .iter()
            .fold(Vector3::repeat(f64::NEG_INFINITY), |b, a| b.sup(a));
        Ok(SpatialPlant {
            robot,
            l0,
            inv_inertia,
            damped: robot.damping.iter().any(|&c| c != 0.0),
            anchor_box: (lo, hi),
            external: Twist::zeros(),
        })
    }

    /// Apply a constant external wrench `[f (N), m (N m)]`, both in the world
    /// frame (the moment about the centre of mass).
    pub fn set_external(&mut self, w: Twist) {
        self.external = w;
    }

    /// Why state `s` counts as diverged (docs/spatial_mode.md), if it does:
    /// `non_finite`, `left_workspace` (the centre of mass outside the
    /// anchors' bounding box) or `rotation_beyond_pi_over_2` (from home).
    pub fn divergence(&self, s: &SpatialState<M>) -> Option<&'static str> {
        let (lo, hi) = &self.anchor_box;
        if !s.is_finite() {
            Some("non_finite")
        } else if (0..3).any(|i| s.p[i] < lo[i] || s.p[i] > hi[i]) {
            Some("left_workspace")
        } else if orientation_error(&s.quat, &Quat::new(1.0, 0.0, 0.0, 0.0)).norm()
            > std::f64::consts::FRAC_PI_2
        {
            Some("rotation_beyond_pi_over_2")
        } else {
            None
        }
    }

    pub fn robot(&self) -> &SpatialRobot<M> {
        &self.robot
    }

    /// Cable lengths at the home pose (m).
    pub fn rest_lengths(&self) -> &SVector<f64, M> {
        &self.l0
    }

    /// Stretch `L1 - L2` (m) and its rate (m/s).
    #[inline]
    pub fn stretch(
        &self,
        k: &SpatialKinematics<M>,
        s: &SpatialState<M>,
    ) -> (SVector<f64, M>, SVector<f64, M>) {
        let r = self.robot.r;
        (
            k.lengths - (s.q * r + self.l0),
            k.jac * s.twist() - s.qd * r,
        )
    }

    /// Each cable's stiffness (N/m) at drum angles `q`: `K_i`, or
    /// `EA_i / L2_i` for a cable given by its axial stiffness.
    #[inline]
    pub fn stiffness_at(&self, q: &SVector<f64, M>) -> SVector<f64, M> {
        let p = &self.robot;
        SVector::from_fn(|i, _| {
            if p.axial[i] > 0.0 {
                // A cable paid out to (almost) nothing: the divergence check
                // ends such runs; here only a finite number matters.
                p.axial[i] / (p.r * q[i] + self.l0[i]).max(1e-6)
            } else {
                p.stiffness[i]
            }
        })
    }

    /// Tensions (N): `K e + c ed` for a taut cable (never pushing), 0 when
    /// slack; `kq` from [`Self::stiffness_at`].
    #[inline]
    pub fn tensions_from(
        &self,
        e: &SVector<f64, M>,
        ed: &SVector<f64, M>,
        kq: &SVector<f64, M>,
    ) -> SVector<f64, M> {
        SVector::from_fn(|i, _| {
            if e[i] > 0.0 {
                (kq[i] * e[i] + self.robot.damping[i] * ed[i]).max(0.0)
            } else {
                0.0
            }
        })
    }

    pub fn tensions(&self, s: &SpatialState<M>) -> SVector<f64, M> {
        let k = self.robot.kinematics(&s.p, &s.quat);
        let (e, ed) = self.stretch(&k, s);
        self.tensions_from(&e, &ed, &self.stiffness_at(&s.q))
    }

    /// Time derivative of the state under drum torques `u` (N m).
    pub fn derivative(&self, s: &SpatialState<M>, u: &SVector<f64, M>) -> SpatialState<M> {
        let p = &self.robot;
        let k = p.kinematics(&s.p, &s.quat);
        let r = p.r;
        let e = k.lengths - (s.q * r + self.l0);
        let kq = self.stiffness_at(&s.q);
        let t = if self.damped {
            self.tensions_from(&e, &(k.jac * s.twist() - s.qd * r), &kq)
        } else {
            self.tensions_from(&e, &SVector::zeros(), &kq)
        };
        // Cable forces pull B_i towards A_i: -J^T t (world force, body moment).
        let wrench = -(k.jac.transpose() * t);
        let mut force = Vector3::new(wrench[0], wrench[1], wrench[2] - p.m * p.g);
        let mut moment = Vector3::new(wrench[3], wrench[4], wrench[5]);
        if self.external != Twist::zeros() {
            let e = &self.external;
            force += Vector3::new(e[0], e[1], e[2]);
            // The body frame's moment: R^T m.
            moment += rotation(&s.quat).transpose() * Vector3::new(e[3], e[4], e[5]);
        }
        let iw = p.inertia * s.w;
        SpatialState {
            p: s.v,
            quat: quat_rate(&s.quat, &s.w),
            v: force / p.m,
            w: self.inv_inertia * (moment - s.w.cross(&iw)),
            q: s.qd,
            qd: (u + t * r).component_div(&p.im),
        }
    }

    /// Largest natural frequency (rad/s) of the plant linearised at `s` with
    /// every cable taut (platform and drums on the cable springs, the
    /// tensions' geometric stiffness left out): the square root of the largest
    /// eigenvalue of `K^1/2 (J Mp^-1 J^T + r^2 Im^-1) K^1/2`, which has the
    /// nonzero eigenvalues of the full `(6 + M)`-dimensional problem; by power
    /// iteration (60 steps, started from all ones).
    pub fn stiffest_mode(&self, s: &SpatialState<M>) -> f64 {
        let p = &self.robot;
        let k = p.kinematics(&s.p, &s.quat);
        let mut minv = nalgebra::Matrix6::<f64>::zeros();
        for i in 0..3 {
            minv[(i, i)] = 1.0 / p.m;
        }
        minv.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&self.inv_inertia);
        let sk = self.stiffness_at(&s.q).map(f64::sqrt);
        let mut a = k.jac * minv * k.jac.transpose();
        for i in 0..M {
            a[(i, i)] += p.r * p.r / p.im[i];
        }
        let a = SMatrix::<f64, M, M>::from_fn(|i, j| sk[i] * a[(i, j)] * sk[j]);
        let mut v = SVector::<f64, M>::repeat(1.0);
        let mut lam = 0.0;
        for _ in 0..60 {
            let w = a * v;
            lam = w.norm();
            if lam == 0.0 {
                break;
            }
            v = w / lam;
        }
        lam.sqrt()
    }

    /// Mechanical energy minus the work potential of constant torques `u` (J);
    /// conserved for an undamped plant under constant `u` with constant
    /// cable stiffness. (With an axial stiffness, `EA / (2 L2) e^2` is the
    /// spring's energy but the drum feels the tension `t`, not `-dV/dL2 = t +
    /// t^2 / (2 EA)`, as in the usual cable-robot model: conserved to the
    /// order of the strain only.)
    pub fn energy(&self, s: &SpatialState<M>, u: &SVector<f64, M>) -> f64 {
        let p = &self.robot;
        let k = p.kinematics(&s.p, &s.quat);
        let (e, _) = self.stretch(&k, s);
        let kq = self.stiffness_at(&s.q);
        let spring: f64 = (0..M).map(|i| 0.5 * kq[i] * e[i].max(0.0).powi(2)).sum();
        0.5 * p.m * s.v.norm_squared()
            + 0.5 * s.w.dot(&(p.inertia * s.w))
            + p.m * p.g * s.p[2]
            + 0.5 * p.im.component_mul(&s.qd).dot(&s.qd)
            + spring
            - u.dot(&s.q)
    }

    /// At rest at `(p, quat)`, drums at the angles that hold it there with the
    /// minimum-norm tensions of at least `t_min`, and the torques that keep
    /// the drums still: an exact equilibrium of [`Self::derivative`].
    pub fn equilibrium(
        &self,
        p: &Vector3<f64>,
        quat: &Quat,
        t_min: f64,
    ) -> Result<(SpatialState<M>, SVector<f64, M>)> {
        let rb = &self.robot;
        let quat = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            quat[0], quat[1], quat[2], quat[3],
        ));
        let quat = Quat::new(quat.w, quat.i, quat.j, quat.k);
        let t = rb.static_tensions(p, &quat, t_min, f64::INFINITY)?;
        let k = rb.kinematics(p, &quat);
        // t = K (L1 - L2), L2 = r q + L0  =>  L2 = L1 - t / K; with an axial
        // stiffness t = EA (L1 - L2) / L2  =>  L2 = L1 EA / (EA + t).
        let l2 = SVector::<f64, M>::from_fn(|i, _| {
            if rb.axial[i] > 0.0 {
                k.lengths[i] * rb.axial[i] / (rb.axial[i] + t[i])
            } else {
                k.lengths[i] - t[i] / rb.stiffness[i]
            }
        });
        let q = (l2 - self.l0) / rb.r;
        let s = SpatialState {
            p: *p,
            quat,
            v: Vector3::zeros(),
            w: Vector3::zeros(),
            q,
            qd: SVector::zeros(),
        };
        Ok((s, -t * rb.r))
    }
}

/// One RK4 step of length `h` under torques `u`, the quaternion renormalised
/// after the step.
pub fn rk4_step<const M: usize>(
    plant: &SpatialPlant<M>,
    s: &SpatialState<M>,
    u: &SVector<f64, M>,
    h: f64,
) -> SpatialState<M> {
    let k1 = plant.derivative(s, u);
    let k2 = plant.derivative(&s.add_scaled(&k1, 0.5 * h), u);
    let k3 = plant.derivative(&s.add_scaled(&k2, 0.5 * h), u);
    let k4 = plant.derivative(&s.add_scaled(&k3, h), u);
    let c = h / 6.0;
    let mut out = SpatialState {
        p: s.p + (k1.p + (k2.p + k3.p) * 2.0 + k4.p) * c,
        quat: s.quat + (k1.quat + (k2.quat + k3.quat) * 2.0 + k4.quat) * c,
        v: s.v + (k1.v + (k2.v + k3.v) * 2.0 + k4.v) * c,
        w: s.w + (k1.w + (k2.w + k3.w) * 2.0 + k4.w) * c,
        q: s.q + (k1.q + (k2.q + k3.q) * 2.0 + k4.q) * c,
        qd: s.qd + (k1.qd + (k2.qd + k3.qd) * 2.0 + k4.qd) * c,
    };
    out.quat /= out.quat.norm();
    out
}

/// Rotation vector (rad) of `R_a R_b^T`: the orientation error of `a` from `b`
/// in the world frame.
pub fn orientation_error(a: &Quat, b: &Quat) -> Vector3<f64> {
    let qa = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(a[0], a[1], a[2], a[3]));
    let qb = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(b[0], b[1], b[2], b[3]));
    (qa * qb.inverse()).scaled_axis()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot_file::ipanema2;

    const ID: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

    /// A small perturbation of `s`: about a millimetre, a milliradian and
    /// their rates, so that a pretensioned plant keeps every cable taut.
    fn perturbed<const M: usize>(s: &SpatialState<M>, scale: f64) -> SpatialState<M> {
        let mut s = *s;
        s.p += Vector3::new(0.002, -0.004, 0.003) * scale;
        s.quat = Quat::new(1.0, 0.002 * scale, -0.004 * scale, 0.003 * scale).normalize();
        s.v = Vector3::new(0.01, 0.004, -0.006) * scale;
        s.w = Vector3::new(0.02, -0.01, 0.016) * scale;
        s.qd += SVector::from_fn(|i, _| 0.002 * scale * (i as f64 - 3.5));
        s
    }

    #[test]
    fn jacobian_matches_finite_differences_of_the_lengths() {
        let (truth, _) = ipanema2();
        let p = Vector3::new(0.3, -0.2, 3.2);
        let quat = Quat::new(0.98, 0.1, -0.05, 0.15).normalize();
        let k = truth.kinematics(&p, &quat);
        let twist = Twist::new(0.3, -0.2, 0.1, 0.4, -0.3, 0.2);
        let h = 1e-6;
        let step = |sign: f64| {
            let pp = p + twist.fixed_rows::<3>(0) * (sign * h);
            let wq = quat_rate(&quat, &Vector3::new(twist[3], twist[4], twist[5]));
            truth.kinematics(&pp, &(quat + wq * (sign * h))).lengths
        };
        let fd = (step(1.0) - step(-1.0)) / (2.0 * h);
        let err = (fd - k.jac * twist).amax();
        assert!(err < 1e-8, "{err}");
    }

    #[test]
    fn jacobian_derivative_matches_finite_differences() {
        let (truth, _) = ipanema2();
        let p = Vector3::new(0.3, -0.2, 3.2);
        let quat = Quat::new(0.98, 0.1, -0.05, 0.15).normalize();
        let (v, w) = (Vector3::new(0.3, -0.2, 0.1), Vector3::new(0.4, -0.3, 0.2));
        let jd = truth.kinematics(&p, &quat).jac_dot(&v, &w);
        let h = 1e-6;
        let at = |sign: f64| {
            truth
                .kinematics(
                    &(p + v * (sign * h)),
                    &(quat + quat_rate(&quat, &w) * (sign * h)),
                )
                .jac
        };
        let err = ((at(1.0) - at(-1.0)) / (2.0 * h) - jd).amax();
        assert!(err < 1e-7, "{err}");
    }

    #[test]
    fn home_is_an_exact_equilibrium_with_the_documented_tensions() {
        let (truth, nominal) = ipanema2();
        for (robot, upper) in [(truth, 112.97), (nominal, 95.5)] {
            let plant = SpatialPlant::new(robot).unwrap();
            let (s, u) = plant
                .equilibrium(&robot.home, &Quat::from(ID), 20.0)
                .unwrap();
            let t = plant.tensions(&s);
            for i in 0..4 {
                // The documented values are rounded to 0.01 N and 0.1 N.
                assert!((t[i] - upper).abs() < 0.05, "upper cable {i}: {}", t[i]);
                assert!(
                    (t[i + 4] - 20.0).abs() < 1e-9,
                    "lower cable {i}: {}",
                    t[i + 4]
                );
            }
            let d = plant.derivative(&s, &u);
            assert!(d.v.amax() < 1e-9 && d.w.amax() < 1e-9 && d.qd.amax() < 1e-9);
        }
    }

    #[test]
    fn axial_stiffness_gives_ea_over_the_unstretched_length() {
        let (mut truth, _) = ipanema2();
        truth.axial = SVector::from_fn(|i, _| 2e5 + 1e4 * i as f64);
        let plant = SpatialPlant::new(truth).unwrap();
        let (s, u) = plant
            .equilibrium(&truth.home, &Quat::from(ID), 20.0)
            .unwrap();
        // Still an exact equilibrium, with the same minimum-norm tensions.
        let d = plant.derivative(&s, &u);
        assert!(d.v.amax() < 1e-9 && d.w.amax() < 1e-9 && d.qd.amax() < 1e-9);
        let t = plant.tensions(&s);
        assert!((t[0] - 112.965).abs() < 0.01 && (t[4] - 20.0).abs() < 1e-9);
        // t = EA (L1 - L2) / L2 per cable, L2 from the drum angle.
        let k = truth.kinematics(&s.p, &s.quat);
        for i in 0..8 {
            let l2 = truth.r * s.q[i] + plant.l0[i];
            let expect = truth.axial[i] * (k.lengths[i] - l2) / l2;
            assert!(
                (t[i] - expect).abs() < 1e-9 * expect,
                "{i}: {} {expect}",
                t[i]
            );
        }
        // Paying out cable lowers the stiffness.
        let mut longer = s;
        longer.q[0] += 2.0;
        assert!(plant.stiffness_at(&longer.q)[0] < plant.stiffness_at(&s.q)[0]);
    }

    #[test]
    fn energy_is_conserved_under_constant_torques() {
        let (mut truth, _) = ipanema2();
        for k in [5e4, 1e6] {
            truth.stiffness = SVector::repeat(k);
            truth.axial = SVector::zeros();
            let plant = SpatialPlant::new(truth).unwrap();
            // Pretensioned to 200 N, so that the perturbation keeps every cable taut.
            let (s0, u) = plant
                .equilibrium(&truth.home, &Quat::from(ID), 200.0)
                .unwrap();
            let mut s = perturbed(&s0, 0.25 * 5e4 / k);
            let e0 = plant.energy(&s, &u);
            // 20 us: the stiffest mode at K = 1e6 (about 1300 rad/s) takes 240 steps a period.
            let h = 2e-5;
            let mut worst = 0.0f64;
            let mut lowest = f64::INFINITY;
            for _ in 0..50_000 {
                s = rk4_step(&plant, &s, &u, h);
                worst = worst.max((plant.energy(&s, &u) - e0).abs());
                lowest = lowest.min(plant.tensions(&s).min());
            }
            // Relative to the energy that moves: the perturbation's kinetic and
            // spring energy above the equilibrium's (the total, with gravity's
            // potential, is a thousand times larger).
            let moving = (e0 - plant.energy(&s0, &u)).abs();
            eprintln!("K = {k}: drift {worst:e} J of {moving:e} J, total {e0:e} J, lowest tension {lowest} N");
            assert!(worst < 1e-6 * moving, "K = {k}: {worst} of {moving}");
            assert!(
                plant.tensions(&s).min() > 0.0,
                "a cable went slack: not the test meant"
            );
        }
    }

    #[test]
    fn a_constant_external_force_does_the_work_its_potential_says() {
        // E - f.p is conserved under constant torques and a constant world
        // force f; a world moment turns the platform as R^T m in the body.
        let (truth, _) = ipanema2();
        let mut plant = SpatialPlant::new(truth).unwrap();
        let (s0, u) = plant
            .equilibrium(&truth.home, &Quat::from(ID), 200.0)
            .unwrap();
        let f = Vector3::new(12.0, -7.0, 5.0);
        plant.set_external(Twist::new(f[0], f[1], f[2], 0.0, 0.0, 0.0));
        let d = plant.derivative(&s0, &u);
        assert!((d.v - f / truth.m).norm() < 1e-9, "{}", d.v);
        let e = |s: &SpatialState<8>| plant.energy(s, &u) - f.dot(&s.p);
        let (mut s, e0) = (s0, e(&s0));
        let mut worst = 0.0f64;
        for _ in 0..20_000 {
            s = rk4_step(&plant, &s, &u, 5e-5);
            worst = worst.max((e(&s) - e0).abs());
        }
        let moved = (s.p - s0.p).norm();
        assert!(
            moved > 1e-3 && worst < 1e-6 * f.norm() * moved,
            "{worst} J, moved {moved} m"
        );
        let m = Vector3::new(0.0, 0.0, 3.0);
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7);
        let mut s1 = s0;
        s1.quat = Quat::new(q.w, q.i, q.j, q.k);
        plant.set_external(Twist::new(0.0, 0.0, 0.0, m[0], m[1], m[2]));
        let with = plant.derivative(&s1, &u);
        plant.set_external(Twist::zeros());
        let without = plant.derivative(&s1, &u);
        let expect = plant.inv_inertia * (rotation(&s1.quat).transpose() * m);
        assert!((with.w - without.w - expect).norm() < 1e-9);
    }

    #[test]
    fn stiffest_mode_matches_the_full_eigenproblem() {
        let (truth, _) = ipanema2();
        let plant = SpatialPlant::new(truth).unwrap();
        let (s, _) = plant
            .equilibrium(&truth.home, &Quat::from(ID), 20.0)
            .unwrap();
        let k = truth.kinematics(&s.p, &s.quat);
        // The (6 + 8)-dimensional problem written out: Mm^-1/2 G^T K G Mm^-1/2.
        let mut mm = SMatrix::<f64, 14, 14>::zeros();
        for i in 0..3 {
            mm[(i, i)] = truth.m;
        }
        mm.fixed_view_mut::<3, 3>(3, 3).copy_from(&truth.inertia);
        for i in 0..8 {
            mm[(6 + i, 6 + i)] = truth.im[i];
        }
        let g = SMatrix::<f64, 8, 14>::from_fn(|i, j| {
            if j < 6 {
                k.jac[(i, j)]
            } else if j - 6 == i {
                -truth.r
            } else {
                0.0
            }
        });
        let kk = SMatrix::<f64, 8, 8>::from_diagonal(&truth.stiffness);
        let l = mm.cholesky().unwrap().l();
        let li = l.try_inverse().unwrap();
        let h = li * g.transpose() * kk * g * li.transpose();
        let top = h.symmetric_eigenvalues().max().sqrt();
        let w = plant.stiffest_mode(&s);
        assert!((w - top).abs() < 1e-6 * top, "{w} vs {top}");
    }

    #[test]
    fn slack_cables_carry_nothing() {
        let (truth, _) = ipanema2();
        let plant = SpatialPlant::new(truth).unwrap();
        let (mut s, _) = plant
            .equilibrium(&truth.home, &Quat::from(ID), 20.0)
            .unwrap();
        s.q[0] += 0.01 / truth.r; // 1 cm more cable paid out than the 2 mm stretch
        let t = plant.tensions(&s);
        assert_eq!(t[0], 0.0);
        assert!(t[1] > 0.0);
    }

    #[test]
    fn orientation_error_is_the_rotation_vector() {
        let a = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.1));
        let e = orientation_error(&Quat::new(a.w, a.i, a.j, a.k), &Quat::from(ID));
        assert!((e - Vector3::new(0.0, 0.0, 0.1)).norm() < 1e-12);
    }
}
