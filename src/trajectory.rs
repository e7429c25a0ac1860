//! Reference trajectories with analytic first and second derivatives.

use crate::error::{CdprError, Result};
use crate::geometry::Pose;
use std::f64::consts::PI;

/// Desired pose, rate and acceleration at one instant.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Reference {
    pub pos: Pose,
    pub vel: Pose,
    pub acc: Pose,
}

/// A reference family. Angles in rad, lengths in m, times in s.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Trajectory {
    /// Paper Case A: `x_d = y_d = 0.4 + 2 e^-t - 2.4 e^(-t/1.2)`,
    /// `phi_d = 0.2 sin(0.2 pi t)`.
    CaseA,
    /// Paper Case B: `x_d = 0.2 cos(0.2 pi t) u_s(t - 2.5)`,
    /// `y_d = 0.2 sin(0.2 pi t)`, `phi_d = 0`.
    CaseB,
    /// Constant pose.
    Setpoint { pose: Pose },
    /// `centre + radius (cos, sin)(2 pi t / period + phase)` in the plane, `phi`
    /// fixed at `centre[2]`.
    Circle {
        centre: Pose,
        radius: f64,
        period: f64,
        phase: f64,
    },
    /// `centre + amp sin(2 pi freq t + phase)` per axis (freq in Hz).
    Lissajous {
        centre: Pose,
        amp: Pose,
        freq: Pose,
        phase: Pose,
    },
    /// Minimum-jerk point-to-point from `start` to `goal`, moving over
    /// `[t0, t0 + duration]` and at rest outside it.
    MinJerk {
        start: Pose,
        goal: Pose,
        t0: f64,
        duration: f64,
    },
}

/// Largest pose coordinate, amplitude or radius of a reference (m, rad).
pub const LENGTH_LIMIT: f64 = 100.0;
/// Shortest period or move duration (s): one 1 kHz control period.
pub const MIN_TIME_SCALE: f64 = 1e-3;
/// Longest period, duration or start time (s).
pub const TIME_LIMIT: f64 = 1e6;
/// Highest Lissajous frequency (Hz): the Nyquist rate of the 1 kHz control loop.
pub const MAX_FREQ: f64 = 500.0;
/// Largest phase (rad).
pub const PHASE_LIMIT: f64 = 1e3;

/// Names accepted by [`Trajectory::from_name`].
pub const TRAJECTORY_NAMES: &str = "case_a, case_b, setpoint, circle, lissajous, minjerk";

fn check3(key: &str, p: &Pose, limit: f64) -> Result<()> {
    match p.iter().find(|x| !(x.is_finite() && x.abs() <= limit)) {
        Some(x) => Err(CdprError::invalid(
            &format!("trajectory.{key}"),
            format!("must be finite with |value| <= {limit:?}, got {x:?}"),
        )),
        None => Ok(()),
    }
}

fn check1(key: &str, v: f64, (lo, hi): (f64, f64)) -> Result<()> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(CdprError::invalid(
            &format!("trajectory.{key}"),
            format!("must be in [{lo:?}, {hi:?}], got {v:?}"),
        ))
    }
}

impl Trajectory {
    /// Every parameter within the bounds [`Self::from_name`] enforces: for a
    /// trajectory that did not come from it (restored from bytes).
    pub fn validate(&self) -> Result<()> {
        // Bounds keep every reference smooth and finite at the 1 kHz control
        // rate: nothing faster than one control period or above the Nyquist
        // rate, no pose farther than LENGTH_LIMIT from the origin.
        let (length, time) = (LENGTH_LIMIT, (MIN_TIME_SCALE, TIME_LIMIT));
        match self {
            Trajectory::CaseA | Trajectory::CaseB => Ok(()),
            Trajectory::Setpoint { pose } => check3("pose", pose, length),
            Trajectory::Circle {
                centre,
                radius,
                period,
                phase,
            } => {
                check3("centre", centre, length)?;
                check1("radius", *radius, (f64::MIN_POSITIVE, length))?;
                check1("period", *period, time)?;
                check1("phase", *phase, (-PHASE_LIMIT, PHASE_LIMIT))
            }
            Trajectory::Lissajous {
                centre,
                amp,
                freq,
                phase,
            } => {
                check3("centre", centre, length)?;
                check3("amp", amp, length)?;
                check3("freq", freq, MAX_FREQ)?;
                check3("phase", phase, PHASE_LIMIT)
            }
            Trajectory::MinJerk {
                start,
                goal,
                t0,
                duration,
            } => {
                check3("start", start, length)?;
                check3("goal", goal, length)?;
                check1("t0", *t0, (-TIME_LIMIT, TIME_LIMIT))?;
                check1("duration", *duration, time)
            }
        }
    }

    /// Build from a name and a lookup of named parameters (missing ones take
    /// defaults: origin, radius 0.2 m, period 10 s, ...).
    pub fn from_name(name: &str, get: &dyn Fn(&str) -> Option<Vec<f64>>) -> Result<Self> {
        let bad = |key: &str, why: String| CdprError::invalid(&format!("trajectory.{key}"), why);
        // Values are parsed here and range-checked by `validate`, so that
        // restored trajectories meet the same bounds.
        let p3 = |key: &str, default: Pose| -> Result<Pose> {
            match get(key) {
                None => Ok(default),
                Some(v) if v.len() == 3 => Ok(Pose::new(v[0], v[1], v[2])),
                Some(v) if v.len() == 1 => Ok(Pose::repeat(v[0])),
                Some(_) => Err(bad(key, "needs 1 or 3 finite values".into())),
            }
        };
        let p1 = |key: &str, default: f64| -> Result<f64> {
            match get(key) {
                None => Ok(default),
                Some(v) if v.len() == 1 => Ok(v[0]),
                Some(_) => Err(bad(key, "needs 1 value".into())),
            }
        };
        let t = match name {
            "case_a" | "A" => Trajectory::CaseA,
            "case_b" | "B" => Trajectory::CaseB,
            "setpoint" => Trajectory::Setpoint {
                pose: p3("pose", Pose::zeros())?,
            },
            "circle" => Trajectory::Circle {
                centre: p3("centre", Pose::zeros())?,
                radius: p1("radius", 0.2)?,
                period: p1("period", 10.0)?,
                phase: p1("phase", 0.0)?,
            },
            "lissajous" => Trajectory::Lissajous {
                centre: p3("centre", Pose::zeros())?,
                amp: p3("amp", Pose::new(0.2, 0.2, 0.0))?,
                freq: p3("freq", Pose::new(0.1, 0.2, 0.0))?,
                phase: p3("phase", Pose::zeros())?,
            },
            "minjerk" => Trajectory::MinJerk {
                start: p3("start", Pose::zeros())?,
                goal: p3("goal", Pose::new(0.2, 0.2, 0.0))?,
                t0: p1("t0", 0.0)?,
                duration: p1("duration", 2.0)?,
            },
            _ => {
                return Err(CdprError::UnknownChoice {
                    what: "trajectory".into(),
                    name: name.into(),
                    expected: TRAJECTORY_NAMES.into(),
                })
            }
        };
        t.validate()?;
        Ok(t)
    }

    /// Parameter names [`Self::from_name`] reads for family `name` (`None` for
    /// an unknown family): any other name is a typo, refused by the bindings.
    pub fn param_names(name: &str) -> Option<&'static [&'static str]> {
        Some(match name {
            "case_a" | "A" | "case_b" | "B" => &[],
            "setpoint" => &["pose"],
            "circle" => &["centre", "radius", "period", "phase"],
            "lissajous" => &["centre", "amp", "freq", "phase"],
            "minjerk" => &["start", "goal", "t0", "duration"],
            _ => return None,
        })
    }

    /// Evaluate at time `t` (s).
    pub fn eval(&self, t: f64) -> Reference {
        match *self {
            Trajectory::CaseA => {
                let (a, b) = ((-t).exp(), (-t / 1.2).exp());
                let p = 0.4 + 2.0 * a - 2.4 * b;
                let v = -2.0 * a + 2.0 * b;
                let acc = 2.0 * a - (2.0 / 1.2) * b;
                let w = 0.2 * PI;
                let (s, c) = (w * t).sin_cos();
                Reference {
                    pos: Pose::new(p, p, 0.2 * s),
                    vel: Pose::new(v, v, 0.2 * w * c),
                    acc: Pose::new(acc, acc, -0.2 * w * w * s),
                }
            }
            Trajectory::CaseB => {
                let w = 0.2 * PI;
                let (s, c) = (w * t).sin_cos();
                let on = if t >= 2.5 { 1.0 } else { 0.0 };
                Reference {
                    pos: Pose::new(0.2 * c * on, 0.2 * s, 0.0),
                    vel: Pose::new(-0.2 * w * s * on, 0.2 * w * c, 0.0),
                    acc: Pose::new(-0.2 * w * w * c * on, -0.2 * w * w * s, 0.0),
                }
            }
            Trajectory::Setpoint { pose } => Reference {
                pos: pose,
                vel: Pose::zeros(),
                acc: Pose::zeros(),
            },
            Trajectory::Circle {
                centre,
                radius,
                period,
                phase,
            } => {
                let w = 2.0 * PI / period;
                let (s, c) = (w * t + phase).sin_cos();
                Reference {
                    pos: centre + Pose::new(radius * c, radius * s, 0.0),
                    vel: Pose::new(-radius * w * s, radius * w * c, 0.0),
                    acc: Pose::new(-radius * w * w * c, -radius * w * w * s, 0.0),
                }
            }
            Trajectory::Lissajous {
                centre,
                amp,
                freq,
                phase,
            } => {
                let mut r = Reference {
                    pos: centre,
                    vel: Pose::zeros(),
                    acc: Pose::zeros(),
                };
                for i in 0..3 {
                    let w = 2.0 * PI * freq[i];
                    let (s, c) = (w * t + phase[i]).sin_cos();
                    r.pos[i] += amp[i] * s;
                    r.vel[i] = amp[i] * w * c;
                    r.acc[i] = -amp[i] * w * w * s;
                }
                r
            }
            Trajectory::MinJerk {
                start,
                goal,
                t0,
                duration,
            } => {
                let tau = ((t - t0) / duration).clamp(0.0, 1.0);
                let moving = t > t0 && t < t0 + duration;
                let (s, sd, sdd) = if moving {
                    let (t2, t3) = (tau * tau, tau * tau * tau);
                    (
                        10.0 * t3 - 15.0 * t3 * tau + 6.0 * t3 * t2,
                        (30.0 * t2 - 60.0 * t3 + 30.0 * t2 * t2) / duration,
                        (60.0 * tau - 180.0 * t2 + 120.0 * t3) / (duration * duration),
                    )
                } else {
                    (tau, 0.0, 0.0)
                };
                let d = goal - start;
                Reference {
                    pos: start + d * s,
                    vel: d * sd,
                    acc: d * sdd,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all() -> Vec<Trajectory> {
        vec![
            Trajectory::CaseA,
            Trajectory::CaseB,
            Trajectory::Circle {
                centre: Pose::new(0.1, -0.1, 0.05),
                radius: 0.3,
                period: 4.0,
                phase: 0.7,
            },
            Trajectory::Lissajous {
                centre: Pose::zeros(),
                amp: Pose::new(0.2, 0.1, 0.1),
                freq: Pose::new(0.3, 0.5, 0.7),
                phase: Pose::new(0.0, 1.0, 2.0),
            },
            Trajectory::MinJerk {
                start: Pose::zeros(),
                goal: Pose::new(0.3, -0.2, 0.1),
                t0: 1.0,
                duration: 3.0,
            },
        ]
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let h = 1e-5;
        for tr in all() {
            for &t in &[0.3, 1.7, 3.1, 6.2] {
                let r = tr.eval(t);
                let (p, m) = (tr.eval(t + h), tr.eval(t - h));
                let v = (p.pos - m.pos) / (2.0 * h);
                let a = (p.vel - m.vel) / (2.0 * h);
                assert!((v - r.vel).abs().max() < 1e-6, "{tr:?} vel at {t}");
                assert!((a - r.acc).abs().max() < 1e-5, "{tr:?} acc at {t}");
            }
        }
    }

    #[test]
    fn paper_cases_start_at_rest_at_origin() {
        let a = Trajectory::CaseA.eval(0.0);
        assert!(a.pos.norm() < 1e-15 && a.vel[0].abs() < 1e-15);
        let b = Trajectory::CaseB.eval(0.0);
        assert!(b.pos.norm() < 1e-15);
        // x_d is continuous where the step switches on.
        let before = Trajectory::CaseB.eval(2.5 - 1e-9).pos[0];
        let after = Trajectory::CaseB.eval(2.5 + 1e-9).pos[0];
        assert!((before - after).abs() < 1e-9);
    }

    #[test]
    fn minimum_jerk_reaches_goal_at_rest() {
        let tr = Trajectory::MinJerk {
            start: Pose::zeros(),
            goal: Pose::new(0.3, -0.2, 0.1),
            t0: 1.0,
            duration: 3.0,
        };
        let r = tr.eval(4.0);
        assert!((r.pos - Pose::new(0.3, -0.2, 0.1)).norm() < 1e-12);
        assert!(r.vel.norm() < 1e-12);
        assert!(tr.eval(0.5).pos.norm() < 1e-15);
    }
}
