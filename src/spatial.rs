//! Spatial 6-DOF platform on `M` elastic cables wound on motor drums (the
//! IPAnema 2 reference robot has `M = 8`; docs/spatial_mode.md): the
//! [`crate::plant`] model on the [`Spatial`] platform.
//!
//! Frames and units: world frame with `z` up (gravity along `-z`), metres,
//! seconds, newtons. The pose is the platform's centre of mass `p` (world) and
//! its orientation, a unit quaternion `(qw, qx, qy, qz)` (scalar first) taking
//! platform-frame vectors to the world frame. The twist is the linear velocity
//! `v` (world) and the angular velocity `omega` in the platform (body) frame.
//! Cable `i` runs from the anchor `A_i` (world) to `B_i = p + R b_i`.

use nalgebra::{SVector, Vector3, Vector6};

pub use crate::plant::rk4_step;
use crate::plant::{Kinematics, Plant, Robot, State};
pub use crate::platform::{orientation_error, quat_rate, rotation, Quat, Spatial, SpatialPose};

/// Twist `[v (world, m/s), omega (body, rad/s)]` or a wrench `[F (world, N), M (body, N m)]`.
pub type Twist = Vector6<f64>;
/// A spatial robot: geometry, rigid body, drums and cables.
pub type SpatialRobot<const M: usize> = Robot<Spatial, 6, M>;
/// Mechanical state of a spatial robot.
pub type SpatialState<const M: usize> = State<Spatial, 6, M>;
/// Kinematic quantities of a spatial robot at one pose; Jacobian row `i` is
/// `[s_i, R^T (e_i x s_i)]`.
pub type SpatialKinematics<const M: usize> = Kinematics<Spatial, 6, M>;
/// The simulated spatial plant.
pub type SpatialPlant<const M: usize> = Plant<Spatial, 6, M>;

/// The home orientation.
pub const IDENTITY: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

impl<const M: usize> State<Spatial, 6, M> {
    /// A state from its parts: centre of mass, orientation, linear velocity
    /// (world), angular velocity (body), drum angles and rates.
    pub fn new(
        p: Vector3<f64>,
        quat: Quat,
        v: Vector3<f64>,
        w: Vector3<f64>,
        q: SVector<f64, M>,
        qd: SVector<f64, M>,
    ) -> Self {
        State {
            pose: SpatialPose::new(p, quat),
            twist: Twist::new(v[0], v[1], v[2], w[0], w[1], w[2]),
            q,
            qd,
        }
    }

    /// Linear velocity (m/s, world).
    pub fn v(&self) -> Vector3<f64> {
        self.twist.fixed_rows::<3>(0).into()
    }

    /// Angular velocity (rad/s, body frame).
    pub fn w(&self) -> Vector3<f64> {
        self.twist.fixed_rows::<3>(3).into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platform::Platform;
    use crate::robot_file::ipanema2;
    use nalgebra::{SMatrix, UnitQuaternion};

    /// A small perturbation of `s`: about a millimetre, a milliradian and
    /// their rates, so that a pretensioned plant keeps every cable taut.
    fn perturbed<const M: usize>(s: &SpatialState<M>, scale: f64) -> SpatialState<M> {
        let mut s = SpatialState::new(
            s.pose.p + Vector3::new(0.002, -0.004, 0.003) * scale,
            Quat::new(1.0, 0.002 * scale, -0.004 * scale, 0.003 * scale).normalize(),
            Vector3::new(0.01, 0.004, -0.006) * scale,
            Vector3::new(0.02, -0.01, 0.016) * scale,
            s.q,
            s.qd,
        );
        s.qd += SVector::from_fn(|i, _| 0.002 * scale * (i as f64 - 3.5));
        s
    }

    #[test]
    fn jacobian_matches_finite_differences_of_the_lengths() {
        let (truth, _) = ipanema2();
        let p = Vector3::new(0.3, -0.2, 3.2);
        let quat = Quat::new(0.98, 0.1, -0.05, 0.15).normalize();
        let k = truth.kinematics(&SpatialPose::new(p, quat));
        let twist = Twist::new(0.3, -0.2, 0.1, 0.4, -0.3, 0.2);
        let h = 1e-6;
        let step = |sign: f64| {
            let pp = p + twist.fixed_rows::<3>(0) * (sign * h);
            let wq = quat_rate(&quat, &Vector3::new(twist[3], twist[4], twist[5]));
            truth
                .kinematics(&SpatialPose::new(pp, quat + wq * (sign * h)))
                .lengths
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
        let twist = Twist::new(v[0], v[1], v[2], w[0], w[1], w[2]);
        let jd = truth.kinematics(&SpatialPose::new(p, quat)).jac_dot(&twist);
        let h = 1e-6;
        let at = |sign: f64| {
            truth
                .kinematics(&SpatialPose::new(
                    p + v * (sign * h),
                    quat + quat_rate(&quat, &w) * (sign * h),
                ))
                .jac
        };
        let err = ((at(1.0) - at(-1.0)) / (2.0 * h) - jd).amax();
        assert!(err < 1e-7, "{err}");
    }

    #[test]
    fn jdot_times_a_vector_is_the_formed_jdot_times_it() {
        // The law's shorter way against the rows formed, at random poses,
        // twists and vectors of several scales.
        let (truth, _) = ipanema2();
        let mut rng = crate::rng::Rng::new(17);
        let mut r = |a: f64| rng.range(-a, a);
        for k in 0..500 {
            let scale = 10f64.powi(k % 5 - 2);
            let p = Vector3::new(r(1.0), r(1.0), 3.0 + r(1.0));
            let quat = Quat::new(1.0, r(0.3), r(0.3), r(0.3)).normalize();
            let twist = Twist::new(r(1.0), r(1.0), r(1.0), r(2.0), r(2.0), r(2.0)) * scale;
            let v = Twist::new(r(1.0), r(1.0), r(1.0), r(2.0), r(2.0), r(2.0));
            let kin = truth.kinematics(&SpatialPose::new(p, quat));
            let want = kin.jac_dot(&twist) * v;
            let got = kin.jac_dot_times(&twist, &v);
            let err = (got - want).amax();
            let size = want.amax().max(scale * v.amax());
            assert!(err <= 1e-14 * size, "{k}: {err} of {size}");
        }
    }

    #[test]
    fn home_is_an_exact_equilibrium_with_the_documented_tensions() {
        let (truth, nominal) = ipanema2();
        for (robot, upper) in [(truth, 112.97), (nominal, 95.5)] {
            let plant = SpatialPlant::new(robot).unwrap();
            let (s, u) = plant
                .equilibrium(&Spatial::pose_at(&robot.home), 20.0)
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
            let d = plant.derivative(0.0, &s, &u);
            assert!(d.twist.amax() < 1e-9 && d.qd.amax() < 1e-9);
        }
    }

    #[test]
    fn axial_stiffness_gives_ea_over_the_unstretched_length() {
        let (mut truth, _) = ipanema2();
        truth.axial = SVector::from_fn(|i, _| 2e5 + 1e4 * i as f64);
        let plant = SpatialPlant::new(truth).unwrap();
        let (s, u) = plant
            .equilibrium(&Spatial::pose_at(&truth.home), 20.0)
            .unwrap();
        // Still an exact equilibrium, with the same minimum-norm tensions.
        let d = plant.derivative(0.0, &s, &u);
        assert!(d.twist.amax() < 1e-9 && d.qd.amax() < 1e-9);
        let t = plant.tensions(&s);
        assert!((t[0] - 112.965).abs() < 0.01 && (t[4] - 20.0).abs() < 1e-9);
        // t = EA (L1 - L2) / L2 per cable, L2 from the drum angle.
        let k = truth.kinematics(&s.pose);
        for i in 0..8 {
            let l2 = truth.r * s.q[i] + plant.rest_lengths()[i];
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
                .equilibrium(&Spatial::pose_at(&truth.home), 200.0)
                .unwrap();
            let mut s = perturbed(&s0, 0.25 * 5e4 / k);
            let e0 = plant.energy(&s, &u);
            // 20 us: the stiffest mode at K = 1e6 (about 1300 rad/s) takes 240 steps a period.
            let h = 2e-5;
            let mut worst = 0.0f64;
            let mut lowest = f64::INFINITY;
            for _ in 0..50_000 {
                s = rk4_step(&plant, 0.0, &s, &u, h);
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
            .equilibrium(&Spatial::pose_at(&truth.home), 200.0)
            .unwrap();
        let f = Vector3::new(12.0, -7.0, 5.0);
        plant.set_external(Twist::new(f[0], f[1], f[2], 0.0, 0.0, 0.0));
        let d = plant.derivative(0.0, &s0, &u);
        assert!((d.v() - f / truth.m).norm() < 1e-9, "{}", d.v());
        let e = |s: &SpatialState<8>| plant.energy(s, &u) - f.dot(&s.pose.p);
        let (mut s, e0) = (s0, e(&s0));
        let mut worst = 0.0f64;
        for _ in 0..20_000 {
            s = rk4_step(&plant, 0.0, &s, &u, 5e-5);
            worst = worst.max((e(&s) - e0).abs());
        }
        let moved = (s.pose.p - s0.pose.p).norm();
        assert!(
            moved > 1e-3 && worst < 1e-6 * f.norm() * moved,
            "{worst} J, moved {moved} m"
        );
        let m = Vector3::new(0.0, 0.0, 3.0);
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7);
        let mut s1 = s0;
        s1.pose.quat = Quat::new(q.w, q.i, q.j, q.k);
        plant.set_external(Twist::new(0.0, 0.0, 0.0, m[0], m[1], m[2]));
        let with = plant.derivative(0.0, &s1, &u);
        plant.set_external(Twist::zeros());
        let without = plant.derivative(0.0, &s1, &u);
        let expect = plant.inv_inertia() * (rotation(&s1.pose.quat).transpose() * m);
        assert!((with.w() - without.w() - expect).norm() < 1e-9);
    }

    #[test]
    fn stiffest_mode_matches_the_full_eigenproblem() {
        let (truth, _) = ipanema2();
        let plant = SpatialPlant::new(truth).unwrap();
        let (s, _) = plant
            .equilibrium(&Spatial::pose_at(&truth.home), 20.0)
            .unwrap();
        let k = truth.kinematics(&s.pose);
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
            .equilibrium(&Spatial::pose_at(&truth.home), 20.0)
            .unwrap();
        s.q[0] += 0.01 / truth.r; // 1 cm more cable paid out than the 2 mm stretch
        let t = plant.tensions(&s);
        assert_eq!(t[0], 0.0);
        assert!(t[1] > 0.0);
    }

    #[test]
    fn orientation_error_is_the_rotation_vector() {
        let a = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.1));
        let e = orientation_error(&Quat::new(a.w, a.i, a.j, a.k), &Quat::from(IDENTITY));
        assert!((e - Vector3::new(0.0, 0.0, 0.1)).norm() < 1e-12);
    }
}
