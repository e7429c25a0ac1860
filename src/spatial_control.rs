//! The spatial robot's Case S reference and its closed-loop run
//! (docs/spatial_mode.md); the laws themselves are [`crate::law`]'s, written
//! once for every platform.

use nalgebra::Vector3;

use crate::error::Result;
pub use crate::law::{speed_floor, FLOOR_SMOOTHING};
use crate::law::{Composite, LawGains, LawOutput, LawRun};
use crate::robot_file::RobotFile;
use crate::spatial::{Quat, Spatial};

/// Gains of the laws on a spatial robot; six-vectors are `[x, y, z, rx, ry, rz]`.
pub type SpatialGains = LawGains<6>;

/// The laws on a spatial robot, by name.
pub use crate::law::Law as SpatialLaw;

/// Names accepted by [`SpatialLaw::from_name`].
pub use crate::law::LAW_NAMES as SPATIAL_CONTROLLER_NAMES;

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
    let (s2, c2) = crate::elementary::sin_cos(w2 * t);
    // w1 t is 2 w2 t exactly (0.2 is 2 x 0.1 in binary): the double angle
    // rather than a second call, and the half yaw (at most 0.05 rad) by its
    // polynomials (crate::elementary).
    let (s1, c1) = (2.0 * s2 * c2, (c2 - s2) * (c2 + s2));
    let psi = 0.1 * s1;
    let (sp, cp) = crate::elementary::sin_cos_small(0.5 * psi);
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
pub type SpatialOutput<const M: usize> = LawOutput<M>;

/// One of the laws of [`SpatialLaw`] on a spatial robot.
pub type SpatialComposite<const M: usize> = Composite<Spatial, 6, M>;

/// A closed-loop spatial run (the run of any robot, [`crate::law::LawRun`]).
pub type SpatialRun = LawRun;

/// A reference for [`run_spatial`] other than Case S.
pub use crate::law::Path as SpatialPath;

/// Run `controller` (one of [`SPATIAL_CONTROLLER_NAMES`]) on Case S for
/// `duration` s, the plant's cables at `stiffness` (N/m; `None`: the file's),
/// its tensions distributed by `tension_method` (one of
/// [`crate::tension::TENSION_METHOD_NAMES`]).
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

/// As [`run_case_s`], on `trajectory` instead of Case S when one is given:
/// the closed-loop run of any robot.
pub use crate::law::run as run_spatial;

#[cfg(test)]
mod tests {
    use crate::spatial;
    use nalgebra::Vector6;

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
                    .map(|i| (run.pose()[7 * k + i] - run.pose_ref()[7 * k + i]).abs())
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        assert!(worst < 0.02, "{worst}");
        // The reference really moved: x spans most of its amplitude.
        let xs: Vec<f64> = (0..10_000).map(|k| run.pose_ref()[7 * k]).collect();
        let span = xs.iter().cloned().fold(f64::MIN, f64::max)
            - xs.iter().cloned().fold(f64::MAX, f64::min);
        assert!(span > 0.4, "{span}");
    }

    #[test]
    fn composite_tracks_case_s_with_every_cable_in_tension() {
        let f = RobotFile::shipped("ipanema2").unwrap();
        let run = run_case_s(&f, "composite", 20.0, None, 0.0, &[], "min_norm").unwrap();
        assert!(run.diverged.is_none(), "{:?}", run.diverged);
        assert_eq!(run.rows(), 20_000);
        assert!(run.tension().iter().all(|&t| t > 0.0));
        // After the transient the position error stays within a centimetre.
        let worst = (5000..20_000)
            .map(|k| {
                (0..3)
                    .map(|i| (run.pose()[7 * k + i] - run.pose_ref()[7 * k + i]).abs())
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
        let mean = |r: &SpatialRun| r.tension().iter().sum::<f64>() / r.tension().len() as f64;
        assert!(mean(&cf) > mean(&qp) + 1.0, "{} {}", mean(&cf), mean(&qp));
        let gap = (0..qp.pose().len())
            .map(|i| (qp.pose()[i] - cf.pose()[i]).abs())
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
        assert_ne!(base.pose(), other.pose());
        // Kv = 0 is the adaptive_robust law.
        let bare = run_case_s(&f, "adaptive_robust", 1.0, None, 0.0, &[], "min_norm").unwrap();
        let s = [("ctrl.Kv".to_string(), vec![0.0])];
        let kv0 = run_case_s(&f, "composite", 1.0, None, 0.0, &s, "min_norm").unwrap();
        assert_eq!(bare.pose(), kv0.pose());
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
