//! Planar kinematics of a fully constrained 3-DOF robot driven by 4 cables.
//!
//! Frames: world frame with `y` up (gravity along `-y`); the pose
//! `x = [x, y, phi]` is the platform's centre of mass in metres and its angle in
//! radians. Cable `i` runs from the fixed anchor `A_i` to the platform point
//! `B_i = p + R(phi) b_i`. The planar core's settings (the anchor rectangle)
//! and its env's workspace checks use it; [`crate::plant`] is the same model
//! written over any [`crate::platform::Platform`] and cable count, which the
//! simulation and the controllers run on, and a test there checks its planar
//! instance against this one.

use nalgebra::{Matrix4x3, Vector2, Vector3, Vector4};

/// Pose or pose-rate `[x (m), y (m), phi (rad)]`, or a wrench `[Fx, Fy, Mz]`.
pub type Pose = Vector3<f64>;
/// One value per cable (lengths in m, tensions in N, torques in N m, ...).
pub type Cables = Vector4<f64>;
/// Cable Jacobian `J` with `dL1/dt = J xdot`; row `i` belongs to cable `i`.
pub type Jacobian = Matrix4x3<f64>;

/// Anchor and attachment points, the robot's kinematic description.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Geometry {
    /// Fixed anchors `A_i` in the world frame (m).
    pub anchors: [Vector2<f64>; 4],
    /// Attachment points `b_i` in the platform frame (m).
    pub attach: [Vector2<f64>; 4],
}

/// Kinematic quantities at one pose.
#[derive(Debug, Clone, Copy)]
pub struct Kinematics {
    /// Geometric (tensioned) lengths `L1_i = |B_i - A_i|` (m).
    pub lengths: Cables,
    /// Unit vectors `s_i = (B_i - A_i) / L1_i`, world frame.
    pub units: [Vector2<f64>; 4],
    /// Rotated attachment vectors `E_i = R(phi) b_i`, world frame (m).
    pub arms: [Vector2<f64>; 4],
    /// Jacobian rows `[s_x, s_y, E_x s_y - E_y s_x]`.
    pub jac: Jacobian,
}

impl Geometry {
    /// The paper's layout: anchors on the corners of an `xa` by `ya` rectangle
    /// centred at the origin, counter-clockwise from bottom-left, and the KNTU
    /// attachment points `b1 = b4 = (-rb, 0)`, `b2 = b3 = (rb, 0)`.
    pub fn rectangle(xa: f64, ya: f64, rb: f64) -> Self {
        let (hx, hy) = (xa / 2.0, ya / 2.0);
        Geometry {
            anchors: [
                Vector2::new(-hx, -hy),
                Vector2::new(hx, -hy),
                Vector2::new(hx, hy),
                Vector2::new(-hx, hy),
            ],
            attach: [
                Vector2::new(-rb, 0.0),
                Vector2::new(rb, 0.0),
                Vector2::new(rb, 0.0),
                Vector2::new(-rb, 0.0),
            ],
        }
    }

    /// Axis-aligned bounding box of the anchors `(xmin, xmax, ymin, ymax)`, the
    /// region the platform centre must stay in.
    pub fn anchor_box(&self) -> (f64, f64, f64, f64) {
        let mut b = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for a in &self.anchors {
            b.0 = b.0.min(a.x);
            b.1 = b.1.max(a.x);
            b.2 = b.2.min(a.y);
            b.3 = b.3.max(a.y);
        }
        b
    }

    /// Lengths, unit vectors and Jacobian at pose `x`.
    #[inline(always)]
    pub fn kinematics(&self, x: &Pose) -> Kinematics {
        let (sn, cs) = x[2].sin_cos();
        let p = Vector2::new(x[0], x[1]);
        let mut lengths = Cables::zeros();
        let mut units = [Vector2::zeros(); 4];
        let mut arms = [Vector2::zeros(); 4];
        let mut jac = Jacobian::zeros();
        for i in 0..4 {
            let b = self.attach[i];
            let e = Vector2::new(cs * b.x - sn * b.y, sn * b.x + cs * b.y);
            let d = p + e - self.anchors[i];
            let l = d.norm();
            let s = d * l.recip();
            lengths[i] = l;
            units[i] = s;
            arms[i] = e;
            jac[(i, 0)] = s.x;
            jac[(i, 1)] = s.y;
            jac[(i, 2)] = e.x * s.y - e.y * s.x;
        }
        Kinematics {
            lengths,
            units,
            arms,
            jac,
        }
    }
}

impl Kinematics {
    /// Analytic time derivative of the Jacobian at pose rate `xd`.
    #[inline]
    pub fn jac_dot(&self, xd: &Pose) -> Jacobian {
        let mut jd = Jacobian::zeros();
        let w = xd[2];
        for i in 0..4 {
            let s = self.units[i];
            let e = self.arms[i];
            let edot = Vector2::new(-w * e.y, w * e.x);
            let bdot = Vector2::new(xd[0], xd[1]) + edot;
            // d/dt of a unit vector: the part of Bdot normal to it, over the length.
            let sdot = (bdot - s * s.dot(&bdot)) / self.lengths[i];
            jd[(i, 0)] = sdot.x;
            jd[(i, 1)] = sdot.y;
            jd[(i, 2)] = edot.x * s.y + e.x * sdot.y - edot.y * s.x - e.y * sdot.x;
        }
        jd
    }
}

/// Unit vector spanning the null space of `J^T` (so `J^T n = 0`), signed so that
/// its entries sum to a non-negative value. `None` when `J` is rank-deficient.
///
/// Computed as the generalised cross product of the three columns of `J`: entry
/// `i` is `(-1)^i det(J without row i)`.
pub fn null_vector(jac: &Jacobian) -> Option<Cables> {
    crate::tension::null_vector(jac)
}

/// Wrench closure of a 3-DOF/4-cable robot at one pose: `J` has full rank and a
/// strictly positive internal force exists (every entry of `n` above `tol`).
pub fn wrench_closure(jac: &Jacobian, tol: f64) -> bool {
    match null_vector(jac) {
        Some(n) => n.iter().all(|&v| v > tol),
        None => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Geometry {
        Geometry::rectangle(2.0, 2.0, 0.15)
    }

    #[test]
    fn jacobian_matches_finite_differences_of_lengths() {
        let g = paper();
        let x = Pose::new(0.13, -0.21, 0.3);
        let k = g.kinematics(&x);
        let h = 1e-6;
        for j in 0..3 {
            let mut xp = x;
            let mut xm = x;
            xp[j] += h;
            xm[j] -= h;
            let d = (g.kinematics(&xp).lengths - g.kinematics(&xm).lengths) / (2.0 * h);
            for i in 0..4 {
                assert!((d[i] - k.jac[(i, j)]).abs() < 1e-8, "J[{i},{j}]");
            }
        }
    }

    #[test]
    fn jac_dot_matches_finite_differences_along_a_path() {
        let g = paper();
        let x = Pose::new(0.1, 0.2, -0.4);
        let xd = Pose::new(0.7, -0.3, 1.1);
        let h = 1e-6;
        let jp = g.kinematics(&(x + xd * h)).jac;
        let jm = g.kinematics(&(x - xd * h)).jac;
        let fd = (jp - jm) / (2.0 * h);
        let an = g.kinematics(&x).jac_dot(&xd);
        assert!((fd - an).abs().max() < 1e-7, "{fd} vs {an}");
    }

    #[test]
    fn null_vector_is_positive_and_annihilated_at_centre() {
        let g = paper();
        let k = g.kinematics(&Pose::zeros());
        let n = null_vector(&k.jac).unwrap();
        assert!((k.jac.transpose() * n).norm() < 1e-12);
        assert!(n.iter().all(|&v| v > 0.1));
        assert!((n.norm() - 1.0).abs() < 1e-12);
        assert!(wrench_closure(&k.jac, 1e-9));
    }

    #[test]
    fn collinear_anchors_are_singular() {
        let mut g = paper();
        for (i, a) in g.anchors.iter_mut().enumerate() {
            *a = Vector2::new(i as f64 - 1.5, 0.0);
        }
        g.attach = [Vector2::zeros(); 4];
        let k = g.kinematics(&Pose::new(0.0, 0.5, 0.0));
        assert!(!wrench_closure(&k.jac, 1e-9));
    }
}
