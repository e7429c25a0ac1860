//! Reference families for a spatial robot, in six coordinates about its home
//! pose: the position offset `(x, y, z)` (m, world) and ZYX Euler angles
//! `(yaw, pitch, roll)` (rad) of the orientation, `R = Rz(yaw) Ry(pitch)
//! Rx(roll)`. Each family gives the coordinates and their first two
//! derivatives analytically; [`from_coords`] turns them into a
//! [`SpatialReference`] (quaternion, world angular velocity and acceleration).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::error::{CdprError, Result};
use crate::spatial::Quat;
use crate::spatial_control::{case_s, SpatialReference};

/// Six reference coordinates: `x, y, z` offsets (m) and `yaw, pitch, roll` (rad).
pub type Coords = [f64; 6];

/// A spatial reference about the robot's home pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum SpatialTrajectory {
    /// Case S (docs/spatial_mode.md).
    CaseS,
    /// A constant pose.
    Setpoint { pose: Coords },
    /// A horizontal circle `centre + radius (cos, sin)(2 pi t / period + phase)`
    /// at height offset `centre[2]`, the orientation at home.
    Circle {
        centre: [f64; 3],
        radius: f64,
        period: f64,
        phase: f64,
    },
    /// `centre + amp sin(2 pi freq t + phase)` per coordinate (freq in Hz).
    Lissajous {
        centre: Coords,
        amp: Coords,
        freq: Coords,
        phase: Coords,
    },
    /// Minimum-jerk move from `start` to `goal` over `[t0, t0 + duration]`,
    /// at rest outside it.
    MinJerk {
        start: Coords,
        goal: Coords,
        t0: f64,
        duration: f64,
    },
}

/// Names of the random families, in order (as the planar env's).
pub const SPATIAL_FAMILIES: [&str; 3] = ["circle", "lissajous", "minjerk"];

impl SpatialTrajectory {
    /// Coordinates, rates and accelerations at time `t` (s); `None` for Case S,
    /// which is defined directly as a reference.
    pub fn coords(&self, t: f64) -> Option<(Coords, Coords, Coords)> {
        use std::f64::consts::PI;
        let mut c = [0.0; 6];
        let mut cd = [0.0; 6];
        let mut cdd = [0.0; 6];
        match *self {
            SpatialTrajectory::CaseS => return None,
            SpatialTrajectory::Setpoint { pose } => c = pose,
            SpatialTrajectory::Circle {
                centre,
                radius,
                period,
                phase,
            } => {
                let w = 2.0 * PI / period;
                let (s, co) = (w * t + phase).sin_cos();
                c[0] = centre[0] + radius * co;
                c[1] = centre[1] + radius * s;
                c[2] = centre[2];
                cd[0] = -radius * w * s;
                cd[1] = radius * w * co;
                cdd[0] = -radius * w * w * co;
                cdd[1] = -radius * w * w * s;
            }
            SpatialTrajectory::Lissajous {
                centre,
                amp,
                freq,
                phase,
            } => {
                for i in 0..6 {
                    let w = 2.0 * PI * freq[i];
                    let (s, co) = (w * t + phase[i]).sin_cos();
                    c[i] = centre[i] + amp[i] * s;
                    cd[i] = amp[i] * w * co;
                    cdd[i] = -amp[i] * w * w * s;
                }
            }
            SpatialTrajectory::MinJerk {
                start,
                goal,
                t0,
                duration,
            } => {
                let tau = ((t - t0) / duration).clamp(0.0, 1.0);
                let moving = t > t0 && t < t0 + duration;
                let s = tau.powi(3) * (10.0 - 15.0 * tau + 6.0 * tau * tau);
                let sd = 30.0 * tau * tau * (1.0 - tau).powi(2) / duration;
                let sdd = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (duration * duration);
                for i in 0..6 {
                    let d = goal[i] - start[i];
                    c[i] = start[i] + d * s;
                    if moving {
                        cd[i] = d * sd;
                        cdd[i] = d * sdd;
                    }
                }
            }
        }
        Some((c, cd, cdd))
    }

    /// The reference at time `t` about the home position `home`.
    pub fn eval(&self, t: f64, home: &Vector3<f64>) -> SpatialReference {
        match self.coords(t) {
            None => case_s(t, home),
            Some((c, cd, cdd)) => from_coords(&c, &cd, &cdd, home),
        }
    }

    /// Check every parameter: finite, positive periods and durations, small
    /// enough angles that the ZYX angles stay away from their singularity.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str, why: String| Err(CdprError::invalid(what, why));
        let finite = |what: &str, xs: &[f64]| -> Result<()> {
            match xs.iter().find(|x| !x.is_finite()) {
                Some(x) => bad(what, format!("must be finite, got {x:?}")),
                None => Ok(()),
            }
        };
        let time = |what: &str, x: f64| -> Result<()> {
            if (crate::trajectory::MIN_TIME_SCALE..=crate::trajectory::TIME_LIMIT).contains(&x) {
                Ok(())
            } else {
                bad(what, format!("must be in [1e-3, 1e6] s, got {x:?}"))
            }
        };
        match self {
            SpatialTrajectory::CaseS => Ok(()),
            SpatialTrajectory::Setpoint { pose } => finite("trajectory.pose", pose),
            SpatialTrajectory::Circle {
                centre,
                radius,
                period,
                phase,
            } => {
                finite("trajectory.centre", centre)?;
                finite("trajectory.radius", &[*radius, *phase])?;
                time("trajectory.period", *period)
            }
            SpatialTrajectory::Lissajous {
                centre,
                amp,
                freq,
                phase,
            } => {
                finite("trajectory.centre", centre)?;
                finite("trajectory.amp", amp)?;
                finite("trajectory.freq", freq)?;
                finite("trajectory.phase", phase)?;
                if let Some(f) = freq.iter().find(|f| f.abs() > 500.0) {
                    return bad(
                        "trajectory.freq",
                        format!("must be within 500 Hz, got {f:?}"),
                    );
                }
                Ok(())
            }
            SpatialTrajectory::MinJerk {
                start,
                goal,
                t0,
                duration,
            } => {
                finite("trajectory.start", start)?;
                finite("trajectory.goal", goal)?;
                finite("trajectory.t0", &[*t0])?;
                time("trajectory.duration", *duration)
            }
        }
    }
}

/// The reference at coordinates `c` with rates `cd` and accelerations `cdd`
/// about `home` (see the module docs for the coordinates).
pub fn from_coords(c: &Coords, cd: &Coords, cdd: &Coords, home: &Vector3<f64>) -> SpatialReference {
    let (yaw, pitch, roll) = (c[3], c[4], c[5]);
    let (yd, pd, rd) = (cd[3], cd[4], cd[5]);
    let (sy, cy) = yaw.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    // Quaternion of Rz(yaw) Ry(pitch) Rx(roll).
    let (s1, c1) = (0.5 * yaw).sin_cos();
    let (s2, c2) = (0.5 * pitch).sin_cos();
    let (s3, c3) = (0.5 * roll).sin_cos();
    let quat = Quat::new(
        c1 * c2 * c3 + s1 * s2 * s3,
        c1 * c2 * s3 - s1 * s2 * c3,
        c1 * s2 * c3 + s1 * c2 * s3,
        s1 * c2 * c3 - c1 * s2 * s3,
    );
    // World angular velocity: the three rotation axes, each after the
    // rotations that precede it.
    let a1 = Vector3::new(0.0, 0.0, 1.0);
    let a2 = Vector3::new(-sy, cy, 0.0);
    let a3 = Vector3::new(cy * cp, sy * cp, -sp);
    let a2d = Vector3::new(-cy, -sy, 0.0) * yd;
    let a3d =
        Vector3::new(-sy * cp, cy * cp, 0.0) * yd + Vector3::new(-cy * sp, -sy * sp, -cp) * pd;
    SpatialReference {
        pos: home + Vector3::new(c[0], c[1], c[2]),
        vel: Vector3::new(cd[0], cd[1], cd[2]),
        acc: Vector3::new(cdd[0], cdd[1], cdd[2]),
        quat,
        omega: a1 * yd + a2 * pd + a3 * rd,
        alpha: a1 * cdd[3] + a2 * cdd[4] + a3 * cdd[5] + a2d * pd + a3d * rd,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::{orientation_error, rotation};

    fn families() -> Vec<SpatialTrajectory> {
        vec![
            SpatialTrajectory::Circle {
                centre: [0.1, -0.2, 0.05],
                radius: 0.3,
                period: 7.0,
                phase: 0.4,
            },
            SpatialTrajectory::Lissajous {
                centre: [0.0; 6],
                amp: [0.3, 0.2, 0.1, 0.15, 0.08, 0.06],
                freq: [0.1, 0.15, 0.2, 0.12, 0.17, 0.09],
                phase: [0.0, 0.3, 0.0, 0.5, 0.2, 0.1],
            },
            SpatialTrajectory::MinJerk {
                start: [0.0; 6],
                goal: [0.5, -0.3, 0.2, 0.12, -0.07, 0.05],
                t0: 0.5,
                duration: 3.0,
            },
        ]
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let home = Vector3::new(0.0, 0.0, 3.5);
        for tr in families() {
            for &t in &[0.9, 1.7, 2.6, 11.0] {
                let h = 1e-6;
                let (a, b, c) = (
                    tr.eval(t - h, &home),
                    tr.eval(t, &home),
                    tr.eval(t + h, &home),
                );
                assert!(
                    ((c.pos - a.pos) / (2.0 * h) - b.vel).amax() < 1e-6,
                    "{tr:?}"
                );
                assert!(
                    ((c.vel - a.vel) / (2.0 * h) - b.acc).amax() < 1e-6,
                    "{tr:?}"
                );
                let w = orientation_error(&c.quat, &a.quat) / (2.0 * h);
                assert!((w - b.omega).amax() < 1e-6, "{tr:?} {w} {}", b.omega);
                let al = (c.omega - a.omega) / (2.0 * h);
                assert!((al - b.alpha).amax() < 1e-5, "{tr:?} {al} {}", b.alpha);
            }
        }
    }

    #[test]
    fn quaternion_is_the_zyx_rotation_and_families_start_at_rest_at_home() {
        let c = [0.0, 0.0, 0.0, 0.3, -0.2, 0.1];
        let r = from_coords(&c, &[0.0; 6], &[0.0; 6], &Vector3::zeros());
        let rz = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), 0.3);
        let ry = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), -0.2);
        let rx = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), 0.1);
        let want = (rz * ry * rx).into_inner();
        assert!((rotation(&r.quat) - want).amax() < 1e-14);
        assert!((r.quat.norm() - 1.0).abs() < 1e-15);
        let home = Vector3::new(0.1, 0.2, 3.0);
        let circle = SpatialTrajectory::Circle {
            centre: [-0.3, 0.0, 0.0],
            radius: 0.3,
            period: 8.0,
            phase: 0.0,
        };
        let liss = SpatialTrajectory::Lissajous {
            centre: [0.0; 6],
            amp: [0.3, 0.2, 0.1, 0.15, 0.08, 0.06],
            freq: [0.1, 0.15, 0.2, 0.12, 0.17, 0.09],
            phase: [0.0; 6],
        };
        for tr in [liss, families()[2], circle] {
            let r0 = tr.eval(0.0, &home);
            assert!((r0.pos - home).norm() < 1e-12, "{tr:?}");
            assert!(orientation_error(&r0.quat, &Quat::new(1.0, 0.0, 0.0, 0.0)).norm() < 1e-12);
        }
    }

    #[test]
    fn bad_parameters_are_refused_by_name() {
        let bad = SpatialTrajectory::MinJerk {
            start: [0.0; 6],
            goal: [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0],
            t0: 0.0,
            duration: 1.0,
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("trajectory.goal"));
        let bad = SpatialTrajectory::Circle {
            centre: [0.0; 3],
            radius: 0.1,
            period: 0.0,
            phase: 0.0,
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("trajectory.period"));
    }
}
