//! The rigid platforms a cable robot moves: [`Planar`] (3 DOF in the `x`-`y`
//! plane, gravity along `-y`) and [`Spatial`] (6 DOF, gravity along `-z`).
//!
//! A [`Platform`] says how a pose is represented, integrated and compared
//! with home, how a cable's length and Jacobian row follow from the pose, and
//! how the platform's rigid body answers a wrench. Everything above it (the
//! robot description, kinematics, state, plant and integrator in
//! [`crate::plant`]) is written once over `Platform<N>` and `M` cables, with
//! fixed sizes, so a step allocates nothing.
//!
//! Conventions shared by both: the twist is `[v (world), omega]` and a wrench
//! `[F (world, N), moment (N m)]` in the same coordinates, so that the power is
//! `wrench . twist`; the Jacobian maps the twist to the cable rates,
//! `dL1/dt = J twist`, and the cables' wrench on the platform is `-J^T t`.
//! The planar angular rate is `phi_dot` (world and body coincide); the
//! spatial one is the body-frame `omega`, and moments are body-frame too.

use std::fmt::Debug;

use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector2, Vector3, Vector4};
use serde::{de::DeserializeOwned, Serialize};

/// Orientation quaternion `(w, x, y, z)`, scalar first.
pub type Quat = Vector4<f64>;

/// A rigid platform with `N` degrees of freedom.
pub trait Platform<const N: usize>: Copy + Debug + PartialEq + Send + Sync + 'static {
    /// A point or free vector: anchors (world) and attachment points
    /// (platform frame), in metres.
    type Point: Copy
        + Debug
        + PartialEq
        + Send
        + Sync
        + Serialize
        + DeserializeOwned
        + std::ops::Index<usize, Output = f64>
        + std::ops::IndexMut<usize>;
    /// A pose (and, in a state derivative, the pose's rate).
    type Pose: Copy + Debug + PartialEq + Send + Sync + Serialize + DeserializeOwned;
    /// Platform inertia about the centre of mass, platform frame (kg m^2).
    type Inertia: Copy + Debug + PartialEq + Send + Sync + Serialize + DeserializeOwned;
    /// What the kinematics keep of the orientation at one pose.
    type Rotation: Copy + Debug;

    /// Coordinates of a point (2 or 3).
    const POINT_DIM: usize;
    /// Names of the pose's coordinates, as in CSV columns.
    const POSE_NAMES: &'static [&'static str];
    /// Names of the error axes (the twist's coordinates), as in `rho_*`
    /// CSV columns.
    const AXIS_NAMES: [&'static str; N];

    /// A point from its coordinates (at least [`Self::POINT_DIM`]).
    fn point(c: &[f64]) -> Self::Point;
    /// The inertia from a robot file's values: planar `[Iz]`, spatial the
    /// 3 x 3 matrix row by row.
    fn inertia(v: &[f64]) -> Self::Inertia;
    /// The pose at a position with an orientation: planar `[phi]`, spatial
    /// a quaternion `(qw, qx, qy, qz)`.
    fn pose(position: &[f64], orientation: &[f64]) -> Self::Pose;
    /// The pose at centre of mass `p` with the home orientation.
    fn pose_at(p: &Self::Point) -> Self::Pose;
    /// The centre of mass of a pose.
    fn position(pose: &Self::Pose) -> Self::Point;
    /// Append the pose's coordinates, in the order of [`Self::POSE_NAMES`].
    fn extend_coords(pose: &Self::Pose, out: &mut Vec<f64>);
    fn rotation(pose: &Self::Pose) -> Self::Rotation;
    /// Cable from `anchor` to the platform point `attach` at a pose: length
    /// (m), unit vector from the anchor, the rotated attachment vector and
    /// the cable's Jacobian row.
    fn cable(
        position: &Self::Point,
        rot: &Self::Rotation,
        anchor: &Self::Point,
        attach: &Self::Point,
    ) -> (f64, Self::Point, Self::Point, SVector<f64, N>);
    /// Time derivative of a cable's Jacobian row at `twist`.
    fn jac_dot_row(
        rot: &Self::Rotation,
        twist: &SVector<f64, N>,
        length: f64,
        unit: &Self::Point,
        arm: &Self::Point,
    ) -> SVector<f64, N>;
    /// The pose's rate at `twist`.
    fn pose_rate(pose: &Self::Pose, twist: &SVector<f64, N>) -> Self::Pose;
    /// The same pose with its orientation normalised.
    fn normalized(pose: &Self::Pose) -> Self::Pose;
    /// `pose + h rate`, the Runge-Kutta stage update.
    fn add_scaled(pose: &Self::Pose, rate: &Self::Pose, h: f64) -> Self::Pose;
    /// `pose + c (k1 + 2 k2 + 2 k3 + k4)`, the Runge-Kutta step, on the
    /// pose's manifold (the quaternion renormalised).
    fn rk4_combine(pose: &Self::Pose, k: [&Self::Pose; 4], c: f64) -> Self::Pose;
    /// Every coordinate finite (one sum carries any NaN or infinity).
    fn pose_sum(pose: &Self::Pose) -> f64;
    /// Angle of the platform from its home orientation (rad).
    fn tilt(pose: &Self::Pose) -> f64;
    /// Height of the centre of mass against gravity (m).
    fn height(pose: &Self::Pose) -> f64;
    /// The weight `m g` as a wrench (world force, zero moment).
    fn weight(m: f64, g: f64) -> SVector<f64, N>;
    /// A world-frame external wrench in the platform's wrench coordinates.
    fn external_wrench(rot: &Self::Rotation, world: &SVector<f64, N>) -> SVector<f64, N>;
    /// The platform's acceleration (the twist's rate) under `wrench`, from
    /// the inverse mass `inv_m`.
    fn acceleration(
        inv_m: f64,
        inertia: &Self::Inertia,
        inv_inertia: &Self::Inertia,
        twist: &SVector<f64, N>,
        wrench: &SVector<f64, N>,
    ) -> SVector<f64, N>;
    /// Kinetic energy (J).
    fn kinetic_energy(m: f64, inertia: &Self::Inertia, twist: &SVector<f64, N>) -> f64;
    /// The inverse of the mass matrix in twist coordinates.
    fn inverse_mass(m: f64, inv_inertia: &Self::Inertia) -> SMatrix<f64, N, N>;
    /// The inverse inertia, `None` where it is singular.
    fn invert(inertia: &Self::Inertia) -> Option<Self::Inertia>;
    /// Componentwise lower and upper corners of the points.
    fn bounds(points: &[Self::Point]) -> (Self::Point, Self::Point);
}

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

/// `1 / v` for a positive `v` whose inverse is finite (the dynamics divide
/// by masses and inertias: a positive one whose reciprocal overflows would
/// turn the first step into NaN).
pub fn positive_recip(v: f64) -> Option<f64> {
    (v > 0.0).then(|| v.recip()).filter(|r| r.is_finite())
}

/// Rotation vector (rad) of `R_a R_b^T`: the orientation error of `a` from `b`
/// in the world frame.
#[inline(always)]
pub fn orientation_error(a: &Quat, b: &Quat) -> Vector3<f64> {
    let qa = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(a[0], a[1], a[2], a[3]));
    let qb = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(b[0], b[1], b[2], b[3]));
    (qa * qb.inverse()).scaled_axis()
}

/// A planar platform: pose `[x (m), y (m), phi (rad)]`, twist
/// `[xd, yd, phi_dot]`, wrench `[Fx, Fy, Mz]`; gravity along `-y`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Planar;

impl Platform<3> for Planar {
    type Point = Vector2<f64>;
    type Pose = Vector3<f64>;
    /// `Iz` (kg m^2).
    type Inertia = f64;
    /// `(sin phi, cos phi)`.
    type Rotation = (f64, f64);

    const POINT_DIM: usize = 2;
    const POSE_NAMES: &'static [&'static str] = &["x", "y", "phi"];
    const AXIS_NAMES: [&'static str; 3] = ["x", "y", "phi"];

    fn point(c: &[f64]) -> Vector2<f64> {
        Vector2::new(c[0], c[1])
    }

    fn inertia(v: &[f64]) -> f64 {
        v[0]
    }

    fn pose(p: &[f64], o: &[f64]) -> Vector3<f64> {
        Vector3::new(p[0], p[1], o[0])
    }

    fn pose_at(p: &Vector2<f64>) -> Vector3<f64> {
        Vector3::new(p.x, p.y, 0.0)
    }

    fn position(pose: &Vector3<f64>) -> Vector2<f64> {
        Vector2::new(pose[0], pose[1])
    }

    fn extend_coords(pose: &Vector3<f64>, out: &mut Vec<f64>) {
        out.extend_from_slice(pose.as_slice());
    }

    #[inline]
    fn rotation(pose: &Vector3<f64>) -> (f64, f64) {
        pose[2].sin_cos()
    }

    #[inline(always)]
    fn cable(
        p: &Vector2<f64>,
        &(sn, cs): &(f64, f64),
        anchor: &Vector2<f64>,
        b: &Vector2<f64>,
    ) -> (f64, Vector2<f64>, Vector2<f64>, Vector3<f64>) {
        let e = Vector2::new(cs * b.x - sn * b.y, sn * b.x + cs * b.y);
        let d = p + e - anchor;
        let l = d.norm();
        let s = d * l.recip();
        (l, s, e, Vector3::new(s.x, s.y, e.x * s.y - e.y * s.x))
    }

    #[inline]
    fn jac_dot_row(
        _: &(f64, f64),
        xd: &Vector3<f64>,
        l: f64,
        s: &Vector2<f64>,
        e: &Vector2<f64>,
    ) -> Vector3<f64> {
        let w = xd[2];
        let edot = Vector2::new(-w * e.y, w * e.x);
        let bdot = Vector2::new(xd[0], xd[1]) + edot;
        // d/dt of a unit vector: the part of Bdot normal to it, over the length.
        let sdot = (bdot - s * s.dot(&bdot)) / l;
        Vector3::new(
            sdot.x,
            sdot.y,
            edot.x * s.y + e.x * sdot.y - edot.y * s.x - e.y * sdot.x,
        )
    }

    #[inline]
    fn pose_rate(_: &Vector3<f64>, twist: &Vector3<f64>) -> Vector3<f64> {
        *twist
    }

    fn normalized(pose: &Vector3<f64>) -> Vector3<f64> {
        *pose
    }

    #[inline]
    fn add_scaled(pose: &Vector3<f64>, rate: &Vector3<f64>, h: f64) -> Vector3<f64> {
        pose + rate * h
    }

    #[inline]
    fn rk4_combine(x: &Vector3<f64>, k: [&Vector3<f64>; 4], c: f64) -> Vector3<f64> {
        x + (k[0] + (k[1] + k[2]) * 2.0 + k[3]) * c
    }

    fn pose_sum(pose: &Vector3<f64>) -> f64 {
        pose.sum()
    }

    fn tilt(pose: &Vector3<f64>) -> f64 {
        pose[2].abs()
    }

    fn height(pose: &Vector3<f64>) -> f64 {
        pose[1]
    }

    fn weight(m: f64, g: f64) -> Vector3<f64> {
        Vector3::new(0.0, -m * g, 0.0)
    }

    fn external_wrench(_: &(f64, f64), world: &Vector3<f64>) -> Vector3<f64> {
        *world
    }

    #[inline]
    fn acceleration(
        inv_m: f64,
        _: &f64,
        inv_iz: &f64,
        _: &Vector3<f64>,
        w: &Vector3<f64>,
    ) -> Vector3<f64> {
        Vector3::new(w[0] * inv_m, w[1] * inv_m, w[2] * inv_iz)
    }

    fn kinetic_energy(m: f64, iz: &f64, xd: &Vector3<f64>) -> f64 {
        0.5 * m * (xd[0].powi(2) + xd[1].powi(2)) + 0.5 * iz * xd[2].powi(2)
    }

    fn inverse_mass(m: f64, inv_iz: &f64) -> SMatrix<f64, 3, 3> {
        Matrix3::from_diagonal(&Vector3::new(1.0 / m, 1.0 / m, *inv_iz))
    }

    fn invert(iz: &f64) -> Option<f64> {
        // A positive inertia whose inverse overflows (below 1 / f64::MAX) is
        // no more invertible than zero.
        iz.is_finite().then_some(*iz).and_then(positive_recip)
    }

    fn bounds(points: &[Vector2<f64>]) -> (Vector2<f64>, Vector2<f64>) {
        points.iter().fold(
            (
                Vector2::repeat(f64::INFINITY),
                Vector2::repeat(f64::NEG_INFINITY),
            ),
            |(lo, hi), a| (lo.inf(a), hi.sup(a)),
        )
    }
}

/// A spatial platform's pose: the centre of mass `p` (m, world) and the
/// orientation quaternion `(qw, qx, qy, qz)` (scalar first) taking
/// platform-frame vectors to the world frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SpatialPose {
    pub p: Vector3<f64>,
    pub quat: Quat,
}

impl SpatialPose {
    pub fn new(p: Vector3<f64>, quat: Quat) -> Self {
        SpatialPose { p, quat }
    }
}

/// A spatial platform: pose [`SpatialPose`], twist `[v (world), omega
/// (body)]`, wrench `[F (world, N), M (body, N m)]`; gravity along `-z`. The
/// Jacobian row of cable `i` is `[s_i, R^T (e_i x s_i)]` with `e_i = R b_i`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spatial;

impl Platform<6> for Spatial {
    type Point = Vector3<f64>;
    type Pose = SpatialPose;
    type Inertia = Matrix3<f64>;
    type Rotation = Matrix3<f64>;

    const POINT_DIM: usize = 3;
    const POSE_NAMES: &'static [&'static str] = &["x", "y", "z", "qw", "qx", "qy", "qz"];
    const AXIS_NAMES: [&'static str; 6] = ["x", "y", "z", "rx", "ry", "rz"];

    fn point(c: &[f64]) -> Vector3<f64> {
        Vector3::new(c[0], c[1], c[2])
    }

    fn inertia(v: &[f64]) -> Matrix3<f64> {
        Matrix3::from_row_slice(v)
    }

    fn pose(p: &[f64], o: &[f64]) -> SpatialPose {
        SpatialPose::new(Vector3::new(p[0], p[1], p[2]), Quat::from_column_slice(o))
    }

    fn pose_at(p: &Vector3<f64>) -> SpatialPose {
        SpatialPose::new(*p, Quat::new(1.0, 0.0, 0.0, 0.0))
    }

    fn position(pose: &SpatialPose) -> Vector3<f64> {
        pose.p
    }

    fn extend_coords(pose: &SpatialPose, out: &mut Vec<f64>) {
        out.extend_from_slice(pose.p.as_slice());
        out.extend_from_slice(pose.quat.as_slice());
    }

    #[inline]
    fn rotation(pose: &SpatialPose) -> Matrix3<f64> {
        rotation(&pose.quat)
    }

    #[inline(always)]
    fn cable(
        p: &Vector3<f64>,
        rot: &Matrix3<f64>,
        anchor: &Vector3<f64>,
        b: &Vector3<f64>,
    ) -> (f64, Vector3<f64>, Vector3<f64>, SVector<f64, 6>) {
        let e = rot * b;
        let d = p + e - anchor;
        let l = d.norm();
        let s = d / l;
        let m = rot.transpose() * e.cross(&s);
        (
            l,
            s,
            e,
            SVector::<f64, 6>::new(s[0], s[1], s[2], m[0], m[1], m[2]),
        )
    }

    #[inline(always)]
    fn jac_dot_row(
        rot: &Matrix3<f64>,
        twist: &SVector<f64, 6>,
        l: f64,
        s: &Vector3<f64>,
        e: &Vector3<f64>,
    ) -> SVector<f64, 6> {
        let v = Vector3::new(twist[0], twist[1], twist[2]);
        let w_body = Vector3::new(twist[3], twist[4], twist[5]);
        let w = rot * w_body;
        let ed = w.cross(e);
        let bd = v + ed;
        let sd = (bd - s * s.dot(&bd)) / l;
        let m = rot.transpose() * e.cross(s);
        let md = -w_body.cross(&m) + rot.transpose() * (ed.cross(s) + e.cross(&sd));
        SVector::<f64, 6>::new(sd[0], sd[1], sd[2], md[0], md[1], md[2])
    }

    #[inline]
    fn pose_rate(pose: &SpatialPose, twist: &SVector<f64, 6>) -> SpatialPose {
        SpatialPose::new(
            Vector3::new(twist[0], twist[1], twist[2]),
            quat_rate(&pose.quat, &Vector3::new(twist[3], twist[4], twist[5])),
        )
    }

    fn normalized(pose: &SpatialPose) -> SpatialPose {
        let q = pose.quat;
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
        SpatialPose::new(pose.p, Quat::new(q.w, q.i, q.j, q.k))
    }

    #[inline]
    fn add_scaled(pose: &SpatialPose, rate: &SpatialPose, h: f64) -> SpatialPose {
        SpatialPose::new(pose.p + rate.p * h, pose.quat + rate.quat * h)
    }

    #[inline]
    fn rk4_combine(x: &SpatialPose, k: [&SpatialPose; 4], c: f64) -> SpatialPose {
        let p = x.p + (k[0].p + (k[1].p + k[2].p) * 2.0 + k[3].p) * c;
        let mut quat = x.quat + (k[0].quat + (k[1].quat + k[2].quat) * 2.0 + k[3].quat) * c;
        quat /= quat.norm();
        SpatialPose::new(p, quat)
    }

    fn pose_sum(pose: &SpatialPose) -> f64 {
        pose.p.sum() + pose.quat.sum()
    }

    fn tilt(pose: &SpatialPose) -> f64 {
        // The rotation angle 2 atan2(|v|, |w|), the norm of the orientation
        // error from home, without normalising or forming the rotation
        // vector: the divergence check takes it every period.
        let q = &pose.quat;
        let v = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        2.0 * v.atan2(q[0].abs())
    }

    fn height(pose: &SpatialPose) -> f64 {
        pose.p[2]
    }

    fn weight(m: f64, g: f64) -> SVector<f64, 6> {
        SVector::<f64, 6>::new(0.0, 0.0, -m * g, 0.0, 0.0, 0.0)
    }

    fn external_wrench(rot: &Matrix3<f64>, world: &SVector<f64, 6>) -> SVector<f64, 6> {
        // The body frame's moment: R^T m.
        let m = rot.transpose() * Vector3::new(world[3], world[4], world[5]);
        SVector::<f64, 6>::new(world[0], world[1], world[2], m[0], m[1], m[2])
    }

    #[inline]
    fn acceleration(
        inv_m: f64,
        inertia: &Matrix3<f64>,
        inv_inertia: &Matrix3<f64>,
        twist: &SVector<f64, 6>,
        wrench: &SVector<f64, 6>,
    ) -> SVector<f64, 6> {
        let w = Vector3::new(twist[3], twist[4], twist[5]);
        let iw = inertia * w;
        let wd = inv_inertia * (Vector3::new(wrench[3], wrench[4], wrench[5]) - w.cross(&iw));
        SVector::<f64, 6>::new(
            wrench[0] * inv_m,
            wrench[1] * inv_m,
            wrench[2] * inv_m,
            wd[0],
            wd[1],
            wd[2],
        )
    }

    fn kinetic_energy(m: f64, inertia: &Matrix3<f64>, twist: &SVector<f64, 6>) -> f64 {
        let v = Vector3::new(twist[0], twist[1], twist[2]);
        let w = Vector3::new(twist[3], twist[4], twist[5]);
        0.5 * m * v.norm_squared() + 0.5 * w.dot(&(inertia * w))
    }

    fn inverse_mass(m: f64, inv_inertia: &Matrix3<f64>) -> SMatrix<f64, 6, 6> {
        let mut minv = SMatrix::<f64, 6, 6>::zeros();
        for i in 0..3 {
            minv[(i, i)] = 1.0 / m;
        }
        minv.fixed_view_mut::<3, 3>(3, 3).copy_from(inv_inertia);
        minv
    }

    fn invert(inertia: &Matrix3<f64>) -> Option<Matrix3<f64>> {
        inertia
            .try_inverse()
            .filter(|inv| inv.iter().all(|v| v.is_finite()))
    }

    fn bounds(points: &[Vector3<f64>]) -> (Vector3<f64>, Vector3<f64>) {
        points.iter().fold(
            (
                Vector3::repeat(f64::INFINITY),
                Vector3::repeat(f64::NEG_INFINITY),
            ),
            |(lo, hi), a| (lo.inf(a), hi.sup(a)),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spatial_tilt_is_the_orientation_errors_angle_from_home() {
        // Unit and scaled quaternions, either sign, up to and past a half turn.
        let home = Quat::new(1.0, 0.0, 0.0, 0.0);
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for k in 0..2000 {
            let q = Quat::new(next(), next(), next(), next()) * (0.5 + 2.0 * (k % 3) as f64);
            let pose = SpatialPose::new(Vector3::zeros(), q);
            let want = orientation_error(&q, &home).norm();
            let got = Spatial::tilt(&pose);
            assert!((got - want).abs() < 1e-12, "{q:?}: {got} against {want}");
        }
        let quarter = SpatialPose::new(Vector3::zeros(), Quat::new(1.0, 0.0, 1.0 + 1e-9, 0.0));
        assert!(Spatial::tilt(&quarter) > std::f64::consts::FRAC_PI_2);
    }
}
