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

/// The most coordinates a pose has: a spatial position and quaternion.
pub const MAX_COORDS: usize = 7;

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
    /// Write the pose's coordinates, in the order of [`Self::POSE_NAMES`],
    /// to `out` (exactly that many).
    fn write_coords(pose: &Self::Pose, out: &mut [f64]);
    /// The pose's coordinates in a buffer wide enough for any platform, the
    /// first `POSE_NAMES.len()` of it: rows recorded without a heap vector,
    /// their width a constant, so the copies unroll.
    #[inline(always)]
    fn coords(pose: &Self::Pose) -> [f64; MAX_COORDS] {
        const { assert!(Self::POSE_NAMES.len() <= MAX_COORDS) };
        let mut c = [0.0; MAX_COORDS];
        Self::write_coords(pose, &mut c[..Self::POSE_NAMES.len()]);
        c
    }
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
    /// `Jdot v`: the Jacobian's rate at `twist` ([`Self::jac_dot_row`] of
    /// every cable of `k`) applied to `v`, without forming it where a
    /// platform knows a shorter way.
    #[inline(always)]
    fn jac_dot_times<const M: usize>(
        k: &crate::plant::Kinematics<Self, N, M>,
        twist: &SVector<f64, N>,
        v: &SVector<f64, N>,
    ) -> SVector<f64, M>
    where
        Self: Sized,
    {
        crate::small::mul_mv(&k.jac_dot(twist), v)
    }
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
    /// The platform turned more than a right angle from home ([`Self::tilt`]
    /// beyond pi/2), the divergence check's test of every period.
    #[inline]
    fn overturned(pose: &Self::Pose) -> bool {
        Self::tilt(pose) > std::f64::consts::FRAC_PI_2
    }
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

/// Rotation matrix of a (not necessarily normalised) quaternion: the unit
/// quaternion's formula with `2` replaced by `s = 2 / |q|^2`, which
/// normalises it without a square root (one division where there were a
/// root and four, at the head of every plant derivative).
#[inline]
pub fn rotation(q: &Quat) -> Matrix3<f64> {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    let s = 2.0 / (w * w + x * x + y * y + z * z);
    Matrix3::new(
        1.0 - s * (y * y + z * z),
        s * (x * y - w * z),
        s * (x * z + w * y),
        s * (x * y + w * z),
        1.0 - s * (x * x + z * z),
        s * (y * z - w * x),
        s * (x * z - w * y),
        s * (y * z + w * x),
        1.0 - s * (x * x + y * y),
    )
}

/// The rates of a cable's rotated attachment vector `e` and unit vector
/// `s` (length `l`) at platform velocity `v` and world angular velocity
/// `w`: `ed = w x e`, and `sd` the part of the attachment point's velocity
/// `v + ed` normal to `s`, over the length.
#[inline(always)]
fn arm_and_unit_rates(
    v: &Vector3<f64>,
    w: &Vector3<f64>,
    l: f64,
    s: &Vector3<f64>,
    e: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let ed = w.cross(e);
    let bd = v + ed;
    (ed, (bd - s * s.dot(&bd)) / l)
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
/// in the world frame (neither need be normalised).
///
/// `q = a b*` has the direction of `a b^-1`, and the rotation vector, `2
/// atan2(|v|, |w|) / |v|` times `v` signed as `w` (the shorter way round),
/// does not depend on `q`'s length, so nothing is normalised. Below 0.2 rad
/// (`|v| <= |w| / 10`) the factor is `2 / |w|` times the series of `atan(x)
/// / x` in `x^2 = |v|^2 / w^2`, to `x^14` (remainder below 6e-18): no arc
/// tangent and no square root in the law's every period.
#[inline(always)]
pub fn orientation_error(a: &Quat, b: &Quat) -> Vector3<f64> {
    let (aw, ax, ay, az) = (a[0], a[1], a[2], a[3]);
    let (bw, bx, by, bz) = (b[0], b[1], b[2], b[3]);
    let w = aw * bw + ax * bx + ay * by + az * bz;
    let v = Vector3::new(
        -aw * bx + ax * bw - ay * bz + az * by,
        -aw * by + ax * bz + ay * bw - az * bx,
        -aw * bz - ax * by + ay * bx + az * bw,
    );
    let v2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    let w2 = w * w;
    let factor = if v2 <= 0.01 * w2 && w2 > 0.0 {
        let x2 = v2 / w2;
        let mut p = 1.0 / 15.0;
        for k in (0..7).rev() {
            p = 1.0 / (2 * k + 1) as f64 - x2 * p;
        }
        2.0 / w * p
    } else {
        let n = v2.sqrt();
        if n == 0.0 {
            return Vector3::zeros();
        }
        2.0 * n.atan2(w.abs()) / n * if w < 0.0 { -1.0 } else { 1.0 }
    };
    v * factor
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

    #[inline]
    fn write_coords(pose: &Vector3<f64>, out: &mut [f64]) {
        out.copy_from_slice(pose.as_slice());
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

    #[inline]
    fn write_coords(pose: &SpatialPose, out: &mut [f64]) {
        out[..3].copy_from_slice(pose.p.as_slice());
        out[3..].copy_from_slice(pose.quat.as_slice());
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
        let (ed, sd) = arm_and_unit_rates(&v, &(rot * w_body), l, s, e);
        let m = rot.transpose() * e.cross(s);
        let md = -w_body.cross(&m) + rot.transpose() * (ed.cross(s) + e.cross(&sd));
        SVector::<f64, 6>::new(sd[0], sd[1], sd[2], md[0], md[1], md[2])
    }

    /// Row `i` of `Jdot` dotted with `v = [v_p, v_o]` is `sd . v_p + md .
    /// v_o`, with [`Self::jac_dot_row`]'s `sd` and `md = -w_b x m + R^T (ed
    /// x s + e x sd)`. With the triple products turned it is `sd . (v_p + c x
    /// e) + ed . (s x c) - m . g`, where `c = R v_o` and `g = v_o x w_b` are
    /// the same for every cable and `m` is the Jacobian row's moment: about
    /// half the operations of forming the rows.
    #[inline(always)]
    fn jac_dot_times<const M: usize>(
        k: &crate::plant::Kinematics<Self, 6, M>,
        twist: &SVector<f64, 6>,
        v: &SVector<f64, 6>,
    ) -> SVector<f64, M> {
        let rot = &k.rot;
        let lin = Vector3::new(twist[0], twist[1], twist[2]);
        let w_body = Vector3::new(twist[3], twist[4], twist[5]);
        let w = rot * w_body;
        let v_p = Vector3::new(v[0], v[1], v[2]);
        let v_o = Vector3::new(v[3], v[4], v[5]);
        let c = rot * v_o;
        let g = v_o.cross(&w_body);
        crate::small::vector_of(|i| {
            let (s, e) = (&k.units[i], &k.arms[i]);
            let (ed, sd) = arm_and_unit_rates(&lin, &w, k.lengths[i], s, e);
            let m = Vector3::new(k.jac[(i, 3)], k.jac[(i, 4)], k.jac[(i, 5)]);
            sd.dot(&(v_p + c.cross(e))) + ed.dot(&s.cross(&c)) - m.dot(&g)
        })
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
        // vector; the divergence check uses `overturned`, tested against it.
        let q = &pose.quat;
        let v = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        2.0 * v.atan2(q[0].abs())
    }

    #[inline]
    fn overturned(pose: &SpatialPose) -> bool {
        // 2 atan2(|v|, |w|) > pi/2 where |v| > |w|: no arc tangent, no root.
        let q = &pose.quat;
        q[1] * q[1] + q[2] * q[2] + q[3] * q[3] > q[0] * q[0]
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
        assert!(Spatial::overturned(&quarter));
        let short = SpatialPose::new(Vector3::zeros(), Quat::new(1.0, 0.0, 1.0 - 1e-9, 0.0));
        assert!(!Spatial::overturned(&short));
    }

    #[test]
    fn the_orientation_error_is_nalgebras_rotation_vector() {
        // Small and large angles, either sign of w, scaled quaternions.
        let mut rng = crate::rng::Rng::new(29);
        let unit = |q: &Quat| {
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
        };
        for k in 0..20000 {
            let a = Quat::from_fn(|_, _| rng.range(-1.0, 1.0)) * 10f64.powi(k % 5 - 2);
            let spread = [1e-9, 1e-4, 0.05, 0.1, 0.2, 1.0, 3.0][k as usize % 7];
            let d = Quat::new(
                1.0,
                spread * rng.range(-1.0, 1.0),
                spread * rng.range(-1.0, 1.0),
                spread * rng.range(-1.0, 1.0),
            );
            // b: a turned by d, so that the error spans small to large.
            let ua = unit(&a);
            let ub = unit(&d) * ua;
            // Scaled, and on odd k negated: the same rotation, its product
            // with a then has w < 0 (the sign the shorter way round flips).
            let sign = if k % 2 == 1 { -1.0 } else { 1.0 };
            let b = Quat::new(ub.w, ub.i, ub.j, ub.k) * (sign * rng.range(0.5, 2.0));
            let want = (ua * unit(&b).inverse()).scaled_axis();
            let got = orientation_error(&a, &b);
            let w = a.dot(&b);
            assert!(k % 2 == 0 || w < 0.0, "{k}: w = {w}");
            // Both take v from a product whose terms cancel: round-off of
            // the unit quaternions' size, whatever the angle.
            let err = (got - want).norm();
            assert!(
                err <= 2e-15 + 2e-15 * want.norm(),
                "{k}: {got:?} against {want:?}"
            );
        }
        let home = Quat::new(1.0, 0.0, 0.0, 0.0);
        assert_eq!(orientation_error(&(home * 2.0), &home), Vector3::zeros());
        let nan = Quat::new(f64::NAN, 0.0, 0.0, 0.0);
        assert!(orientation_error(&nan, &home).iter().all(|v| v.is_nan()));
    }

    #[test]
    fn the_rotation_of_a_scaled_quaternion_is_nalgebras_of_the_unit_one() {
        let mut rng = crate::rng::Rng::new(23);
        for k in 0..2000 {
            let q = Quat::from_fn(|_, _| rng.range(-1.0, 1.0)) * 10f64.powi(k % 7 - 3);
            let unit =
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
            let err = (rotation(&q) - unit.to_rotation_matrix().into_inner()).amax();
            assert!(err < 1e-15, "{q:?}: {err}");
        }
    }

    #[test]
    fn overturned_is_a_tilt_beyond_a_right_angle() {
        // Either sign of w, scaled quaternions, near and far from the edge.
        let mut rng = crate::rng::Rng::new(11);
        let mut next = || rng.range(-1.0, 1.0);
        for k in 0..20000 {
            let mut q = Quat::new(next(), next(), next(), next()) * (0.5 + 2.0 * (k % 3) as f64);
            if k % 2 == 0 {
                // |v| within a few parts in 1e6 of |w|: the edge itself.
                let v = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
                let scale = q[0].abs() / v * (1.0 + 1e-6 * next());
                for i in 1..4 {
                    q[i] *= scale;
                }
            }
            let pose = SpatialPose::new(Vector3::zeros(), q);
            let by_angle = Spatial::tilt(&pose) > std::f64::consts::FRAC_PI_2;
            assert_eq!(Spatial::overturned(&pose), by_angle, "{q:?}");
        }
    }
}
