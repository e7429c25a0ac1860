//! `CableRobot-v1` on a robot file: the same task as [`crate::env`] (one
//! agent step runs several 1 kHz periods of the composite law, whose gains
//! the agent schedules or to whose generalised force it adds a bounded
//! residual), with the pose, rates and cables of any robot file's platform:
//! a spatial 6-DOF robot, or a planar 3-DOF one that the planar core of
//! [`crate::env`] does not take (more than 4 cables, a home off the origin,
//! EA cables). The stability-backed law ([`crate::law`]), its fast term and
//! its tension distribution stay in the loop whatever the action.
//!
//! The env is written once over the platform ([`EnvPlatform`]): what differs
//! between a planar and a spatial platform is the pose error, the random
//! references and the plant's randomised inertia, each a method there.

use nalgebra::{SVector, Vector2, Vector3, Vector6};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};

use crate::batch::AgentEnv;
use crate::env::{
    ActionMode, Termination, MAX_PENALTY, MAX_PERIODS_PER_STEP, MAX_WEIGHT, OBS_CLIP,
    OBS_NOISE_LIMIT,
};
use crate::error::{CdprError, Result};
use crate::geometry::Pose as PlanarPose;
use crate::law::{Composite, Follow, Law, LawGains, Path};
use crate::plant::{Plant, Robot, State};
use crate::platform::{Planar, Platform, Spatial};
use crate::rng::Rng;
use crate::robot_file::{Kind, Randomize, RobotFile};
use crate::spatial::{self, Quat, SpatialPose};
use crate::spatial_control::SpatialReference;
use crate::spatial_trajectory::SpatialTrajectory;
use crate::tension::{self, TensionMethod};
use crate::trajectory::{Reference as PlanarReference, Trajectory};

/// Which references an episode tracks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RobotTask {
    /// Case S (docs/spatial_mode.md), spatial robots.
    CaseS,
    /// Random references drawn inside the wrench-feasible workspace:
    /// circles, Lissajous curves and minimum-jerk moves (in position and
    /// orientation).
    Random,
    /// The paper's Case A about the file's home, planar robots.
    CaseA,
    /// The paper's Case B about the file's home, planar robots.
    CaseB,
}

impl RobotTask {
    pub fn from_name(name: &str) -> Result<Self> {
        match name {
            "case_s" => Ok(RobotTask::CaseS),
            "random" => Ok(RobotTask::Random),
            "case_a" => Ok(RobotTask::CaseA),
            "case_b" => Ok(RobotTask::CaseB),
            _ => Err(CdprError::UnknownChoice {
                what: "task".into(),
                name: name.into(),
                expected: "random, case_s (spatial robots), case_a, case_b (planar robots)".into(),
            }),
        }
    }

    /// The task's reference on a robot of `kind` (`None`: random ones);
    /// an error names `what` where the task is the other platform's.
    fn path(self, kind: Kind, what: &str) -> Result<Option<Path>> {
        match (self, kind) {
            (RobotTask::Random, _) => Ok(None),
            (RobotTask::CaseS, Kind::Spatial) => Ok(Some(Path::Six(SpatialTrajectory::CaseS))),
            (RobotTask::CaseA, Kind::Planar) => Ok(Some(Path::Lifted(Trajectory::CaseA))),
            (RobotTask::CaseB, Kind::Planar) => Ok(Some(Path::Lifted(Trajectory::CaseB))),
            (RobotTask::CaseS, Kind::Planar) => Err(CdprError::invalid(
                what,
                "case_s is a spatial reference; a planar robot takes case_a, case_b or random",
            )),
            (_, Kind::Spatial) => Err(CdprError::invalid(
                what,
                "case_a and case_b are planar references; a spatial robot takes case_s or random",
            )),
        }
    }
}

/// Observation scales (see the Python env's docstring for the table).
const POSE_SCALE: f64 = 0.01;
const RATE_SCALE: f64 = 0.1;
const TENSION_SCALE: f64 = 300.0;
const STRETCH_SCALE: f64 = 0.1;
/// A reference is kept only if the tensions that hold its pose against
/// gravity plus its inertial force fit in `[t_min, REF_TENSION_SHARE t_max]`
/// and its centre of mass stays [`EnvPlatform::REF_BOX_MARGIN`] inside the
/// anchors' box.
const REF_TENSION_SHARE: f64 = 0.5;
/// Control periods between looks at a step's stop flag.
const STOP_CHECK_PERIODS: usize = 1024;

/// Reach of the spatial random references about home: position offsets (m)
/// and ZYX angles (yaw, pitch, roll, rad); the circles reach 1 m (twice
/// their largest radius), the others less.
pub const REF_REACH: [f64; 3] = [1.0, 1.0, 0.4];
pub const REF_TILT: [f64; 3] = [0.15, 0.08, 0.08];
/// Reach of the planar random references about home (the planar env's
/// families, drawn for the paper's robot): `x, y` offsets (m) and `phi` (rad).
pub const PLANAR_REF_REACH: [f64; 2] = [0.5, 0.5];
pub const PLANAR_REF_TILT: f64 = 0.15;

/// The law's gains of an env, for the robot file's platform.
// Made once per env, never in a loop: the planar variant's unused bytes cost nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum EnvGains {
    Planar(LawGains<3>),
    Spatial(LawGains<6>),
}

impl EnvGains {
    /// `CableRobot-v1`'s gains on `file`: its platform's reference robot's
    /// (planar: the paper's Table 1; spatial: the IPAnema 2's), with law
    /// (9)'s `rho` kept in `[1e-3, 5]` as in the planar v1 (the IPAnema 2's
    /// gains have those bounds already), and the file's `[gains]` over them.
    /// Without the bounds, on the six-cable test robot `rho_phi` grows
    /// without bound on a setpoint in 5 of 20 random episodes and throws the
    /// platform 0.1 to 0.3 m off its reference.
    fn v1(file: &RobotFile) -> Result<Self> {
        Ok(match file.kind {
            Kind::Planar => EnvGains::Planar(file.law_gains(LawGains::planar_v1())?),
            Kind::Spatial => EnvGains::Spatial(file.law_gains(Spatial::default_gains())?),
        })
    }

    /// The platform the gains are for.
    fn kind(&self) -> Kind {
        match self {
            EnvGains::Planar(_) => Kind::Planar,
            EnvGains::Spatial(_) => Kind::Spatial,
        }
    }

    pub fn set(&mut self, name: &str, v: &[f64]) -> Result<()> {
        match self {
            EnvGains::Planar(g) => g.set(name, v),
            EnvGains::Spatial(g) => g.set(name, v),
        }
    }
}

/// What the env needs of a platform beyond the law's [`Follow`]: its pose
/// errors, random references and randomised plant.
pub trait EnvPlatform<const N: usize>: Follow<N> {
    /// Leading twist coordinates that are translational (the rest rotate).
    const TRANSLATION: usize;
    /// Names of [`RobotEnv::episode_plant`]'s entries.
    const PLANT_NAMES: &'static [&'static str];
    /// How far inside the anchors' box a random reference's centre of mass
    /// stays (m).
    const REF_BOX_MARGIN: f64;
    /// The residual at action +-1 per generalised axis, by default.
    const RESIDUAL_SCALE: [f64; N];

    /// The env's gains, where they are this platform's.
    fn gains(g: &EnvGains) -> Option<LawGains<N>>;
    /// A random reference of `family` (0 circle, 1 Lissajous, 2 minimum
    /// jerk) from 14 uniform draws in `[0, 1)`, starting at home.
    fn draw_path(family: usize, d: &[f64; 14]) -> Path;
    /// Holding home.
    fn hold() -> Path;
    /// Calls `visit` at a grid of poses over the random references' reach
    /// about `home` (where [`fast_term_floor_rate`] looks).
    fn reach_grid(home: &Self::Point, visit: impl FnMut(&Self::Pose));
    /// The inertia scaled by `s`.
    fn scale_inertia(i: &Self::Inertia, s: f64) -> Self::Inertia;
    /// The robot file's values of an inertia (as [`Platform::inertia`] reads them).
    fn inertia_values(i: &Self::Inertia) -> Vec<f64>;
    /// The inertia's entries in [`Self::PLANT_NAMES`] (the diagonal).
    fn inertia_entries(i: &Self::Inertia, out: &mut Vec<f64>);
    /// A reset pose: home moved by `noise[0..3] s` in position and
    /// `noise[3..6] s` (a rotation vector) in orientation, as far as the
    /// platform has those coordinates (planar: `x, y` and the rotation about `z`).
    fn perturbed_home(home: &Self::Point, noise: &[f64; 6], s: f64) -> Self::Pose;
    /// A constant world wrench of force `d` (N) in a direction from the
    /// draws `z` (in `[-1, 1]`) and azimuth `az` (rad), with moments `mo`
    /// (N m; planar: about `z` only).
    fn disturbance(d: f64, z: f64, az: f64, mo: &[f64; 3]) -> SVector<f64, N>;
    /// `f` plus the reference's translational inertial force `m a_d`.
    fn add_inertial(f: &mut SVector<f64, N>, m: f64, r: &Self::Reference);
    /// The reference's linear and angular speed.
    fn ref_speeds(r: &Self::Reference) -> (f64, f64);
    /// The position error `p - p_d` as `(x, y, z)` (planar: `z = 0`), its
    /// norm and the orientation error angle (rad).
    fn tracking_error(pose: &Self::Pose, r: &Self::Reference) -> ([f64; 3], f64, f64);
    /// The observed pose error (position, then orientation) and its rate
    /// (world), with Gaussian noise of `sd` (m, rad; ten times that on the
    /// rates) from `rng` where `sd > 0`.
    fn observed_errors(
        pose: &Self::Pose,
        twist: &SVector<f64, N>,
        r: &Self::Reference,
        sd: f64,
        rng: &mut Rng,
    ) -> (SVector<f64, N>, SVector<f64, N>);
    /// The reference's features in the observation: its pose offset from
    /// home (position, rotation vector), then its velocity.
    fn push_reference(r: &Self::Reference, home: &Self::Point, push: &mut impl FnMut(f64));
    /// Tangent coordinates of a pose: the position and the orientation's
    /// rotation vector about the home orientation (planar: `x, y, phi`).
    fn to_tangent(pose: &Self::Pose) -> SVector<f64, N>;
    /// The pose at tangent coordinates ([`Self::to_tangent`]'s inverse).
    fn from_tangent(v: &SVector<f64, N>) -> Self::Pose;
}

impl EnvPlatform<6> for Spatial {
    const TRANSLATION: usize = 3;
    const PLANT_NAMES: &'static [&'static str] = &[
        "plant.m",
        "plant.Ixx",
        "plant.Iyy",
        "plant.Izz",
        "plant.Im",
        "frame_scale",
        "plant.K",
    ];
    const REF_BOX_MARGIN: f64 = 0.5;
    const RESIDUAL_SCALE: [f64; 6] = [1.0, 1.0, 1.0, 0.1, 0.1, 0.1];

    fn gains(g: &EnvGains) -> Option<LawGains<6>> {
        match g {
            EnvGains::Spatial(g) => Some(*g),
            EnvGains::Planar(_) => None,
        }
    }

    fn draw_path(family: usize, d: &[f64; 14]) -> Path {
        let at = |i: usize, a: f64, b: f64| a + (b - a) * d[i];
        Path::Six(match family {
            0 => {
                let radius = at(0, 0.1, 0.5);
                let theta = at(1, 0.0, 2.0 * std::f64::consts::PI);
                SpatialTrajectory::Circle {
                    centre: [-radius * theta.cos(), -radius * theta.sin(), 0.0],
                    radius,
                    period: at(2, 8.0, 20.0),
                    phase: theta,
                }
            }
            1 => SpatialTrajectory::Lissajous {
                centre: [0.0; 6],
                amp: [
                    at(0, 0.1, 0.6),
                    at(1, 0.1, 0.6),
                    at(2, 0.0, 0.3),
                    at(3, 0.0, 0.15),
                    at(4, 0.0, 0.08),
                    at(5, 0.0, 0.08),
                ],
                freq: std::array::from_fn(|i| at(6 + i, 0.05, 0.2)),
                phase: [0.0; 6],
            },
            _ => SpatialTrajectory::MinJerk {
                start: [0.0; 6],
                goal: [
                    at(0, -0.8, 0.8),
                    at(1, -0.8, 0.8),
                    at(2, -0.4, 0.4),
                    at(3, -0.15, 0.15),
                    at(4, -0.08, 0.08),
                    at(5, -0.08, 0.08),
                ],
                t0: at(6, 0.0, 1.0),
                duration: at(7, 2.0, 5.0),
            },
        })
    }

    fn hold() -> Path {
        Path::Six(SpatialTrajectory::Setpoint { pose: [0.0; 6] })
    }

    fn reach_grid(home: &Vector3<f64>, mut visit: impl FnMut(&SpatialPose)) {
        for x in axis(5, REF_REACH[0]) {
            for y in axis(5, REF_REACH[1]) {
                for z in axis(3, REF_REACH[2]) {
                    for (yaw, pitch, roll) in [
                        (0.0, 0.0, 0.0),
                        (REF_TILT[0], 0.0, 0.0),
                        (-REF_TILT[0], 0.0, 0.0),
                        (0.0, REF_TILT[1], 0.0),
                        (0.0, -REF_TILT[1], 0.0),
                        (0.0, 0.0, REF_TILT[2]),
                        (0.0, 0.0, -REF_TILT[2]),
                    ] {
                        let p = home + Vector3::new(x, y, z);
                        let u = nalgebra::UnitQuaternion::from_euler_angles(roll, pitch, yaw);
                        let q = Quat::new(u.w, u.i, u.j, u.k);
                        visit(&SpatialPose::new(p, q));
                    }
                }
            }
        }
    }

    fn scale_inertia(i: &nalgebra::Matrix3<f64>, s: f64) -> nalgebra::Matrix3<f64> {
        i * s
    }

    fn inertia_values(i: &nalgebra::Matrix3<f64>) -> Vec<f64> {
        i.transpose().as_slice().to_vec()
    }

    fn inertia_entries(i: &nalgebra::Matrix3<f64>, out: &mut Vec<f64>) {
        out.extend([i[(0, 0)], i[(1, 1)], i[(2, 2)]]);
    }

    fn perturbed_home(home: &Vector3<f64>, noise: &[f64; 6], s: f64) -> SpatialPose {
        let p0 = home + Vector3::new(noise[0], noise[1], noise[2]) * s;
        let rv = Vector3::new(noise[3], noise[4], noise[5]) * s;
        let q0 = nalgebra::UnitQuaternion::from_scaled_axis(rv);
        SpatialPose::new(p0, Quat::new(q0.w, q0.i, q0.j, q0.k))
    }

    fn disturbance(d: f64, z: f64, az: f64, mo: &[f64; 3]) -> Vector6<f64> {
        let xy = (1.0 - z * z).max(0.0).sqrt() * d;
        Vector6::new(xy * az.cos(), xy * az.sin(), z * d, mo[0], mo[1], mo[2])
    }

    fn add_inertial(f: &mut Vector6<f64>, m: f64, r: &SpatialReference) {
        for j in 0..3 {
            f[j] += m * r.acc[j];
        }
    }

    fn ref_speeds(r: &SpatialReference) -> (f64, f64) {
        (r.vel.norm(), r.omega.norm())
    }

    fn tracking_error(pose: &SpatialPose, r: &SpatialReference) -> ([f64; 3], f64, f64) {
        let ep = pose.p - r.pos;
        let er = spatial::orientation_error(&pose.quat, &r.quat);
        ([ep[0], ep[1], ep[2]], ep.norm(), er.norm())
    }

    fn observed_errors(
        pose: &SpatialPose,
        twist: &Vector6<f64>,
        r: &SpatialReference,
        sd: f64,
        rng: &mut Rng,
    ) -> (Vector6<f64>, Vector6<f64>) {
        let rot = spatial::rotation(&pose.quat);
        let v: Vector3<f64> = twist.fixed_rows::<3>(0).into();
        let w: Vector3<f64> = twist.fixed_rows::<3>(3).into();
        let mut ep = pose.p - r.pos;
        let mut er = spatial::orientation_error(&pose.quat, &r.quat);
        let mut ev = v - r.vel;
        let mut ew = rot * w - r.omega;
        if sd > 0.0 {
            for i in 0..3 {
                ep[i] += sd * rng.normal();
                er[i] += sd * rng.normal();
                ev[i] += 10.0 * sd * rng.normal();
                ew[i] += 10.0 * sd * rng.normal();
            }
        }
        (
            Vector6::new(ep[0], ep[1], ep[2], er[0], er[1], er[2]),
            Vector6::new(ev[0], ev[1], ev[2], ew[0], ew[1], ew[2]),
        )
    }

    fn to_tangent(pose: &SpatialPose) -> Vector6<f64> {
        let q = &pose.quat;
        let u = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q[0], q[1], q[2], q[3],
        ));
        let d = u.scaled_axis();
        Vector6::new(pose.p[0], pose.p[1], pose.p[2], d[0], d[1], d[2])
    }

    fn from_tangent(v: &Vector6<f64>) -> SpatialPose {
        let q = nalgebra::UnitQuaternion::from_scaled_axis(Vector3::new(v[3], v[4], v[5]));
        SpatialPose::new(
            Vector3::new(v[0], v[1], v[2]),
            Quat::new(q.w, q.i, q.j, q.k),
        )
    }

    fn push_reference(r: &SpatialReference, home: &Vector3<f64>, push: &mut impl FnMut(f64)) {
        let rot = spatial::orientation_error(&r.quat, &Quat::new(1.0, 0.0, 0.0, 0.0));
        for j in 0..3 {
            push(r.pos[j] - home[j]);
        }
        for j in 0..3 {
            push(rot[j]);
        }
        for j in 0..3 {
            push(r.vel[j]);
        }
        for j in 0..3 {
            push(r.omega[j]);
        }
    }
}

impl EnvPlatform<3> for Planar {
    const TRANSLATION: usize = 2;
    const PLANT_NAMES: &'static [&'static str] =
        &["plant.m", "plant.Iz", "plant.Im", "frame_scale", "plant.K"];
    /// Less than the spatial robot's 0.5 m: the planar frames are smaller
    /// (2.4 m by 2 m for the six-cable test robot).
    const REF_BOX_MARGIN: f64 = 0.25;
    /// The planar env's.
    const RESIDUAL_SCALE: [f64; 3] = [1.0, 1.0, 0.1];

    fn gains(g: &EnvGains) -> Option<LawGains<3>> {
        match g {
            EnvGains::Planar(g) => Some(*g),
            EnvGains::Spatial(_) => None,
        }
    }

    /// The planar env's families and ranges ([`crate::env`]).
    fn draw_path(family: usize, d: &[f64; 14]) -> Path {
        let at = |i: usize, a: f64, b: f64| a + (b - a) * d[i];
        Path::Lifted(match family {
            0 => {
                let radius = at(0, 0.05, 0.25);
                let theta = at(1, 0.0, 2.0 * std::f64::consts::PI);
                Trajectory::Circle {
                    centre: PlanarPose::new(-radius * theta.cos(), -radius * theta.sin(), 0.0),
                    radius,
                    period: at(2, 5.0, 15.0),
                    phase: theta,
                }
            }
            1 => Trajectory::Lissajous {
                centre: PlanarPose::zeros(),
                amp: PlanarPose::new(at(0, 0.05, 0.25), at(1, 0.05, 0.25), at(2, 0.0, 0.15)),
                freq: PlanarPose::from_fn(|i, _| at(6 + i, 0.05, 0.25)),
                phase: PlanarPose::zeros(),
            },
            _ => Trajectory::MinJerk {
                start: PlanarPose::zeros(),
                goal: PlanarPose::new(at(0, -0.35, 0.35), at(1, -0.35, 0.35), at(2, -0.15, 0.15)),
                t0: at(6, 0.0, 1.0),
                duration: at(7, 1.5, 4.0),
            },
        })
    }

    fn hold() -> Path {
        Path::Lifted(Trajectory::Setpoint {
            pose: PlanarPose::zeros(),
        })
    }

    fn reach_grid(home: &Vector2<f64>, mut visit: impl FnMut(&PlanarPose)) {
        for x in axis(5, PLANAR_REF_REACH[0]) {
            for y in axis(5, PLANAR_REF_REACH[1]) {
                for phi in [0.0, PLANAR_REF_TILT, -PLANAR_REF_TILT] {
                    visit(&PlanarPose::new(home.x + x, home.y + y, phi));
                }
            }
        }
    }

    fn scale_inertia(i: &f64, s: f64) -> f64 {
        i * s
    }

    fn inertia_values(i: &f64) -> Vec<f64> {
        vec![*i]
    }

    fn inertia_entries(i: &f64, out: &mut Vec<f64>) {
        out.push(*i);
    }

    fn perturbed_home(home: &Vector2<f64>, noise: &[f64; 6], s: f64) -> PlanarPose {
        PlanarPose::new(home.x + noise[0] * s, home.y + noise[1] * s, noise[5] * s)
    }

    fn disturbance(d: f64, _z: f64, az: f64, mo: &[f64; 3]) -> nalgebra::Vector3<f64> {
        nalgebra::Vector3::new(d * az.cos(), d * az.sin(), mo[2])
    }

    fn add_inertial(f: &mut nalgebra::Vector3<f64>, m: f64, r: &PlanarReference) {
        for j in 0..2 {
            f[j] += m * r.acc[j];
        }
    }

    fn ref_speeds(r: &PlanarReference) -> (f64, f64) {
        (r.vel.fixed_rows::<2>(0).norm(), r.vel[2].abs())
    }

    fn tracking_error(pose: &PlanarPose, r: &PlanarReference) -> ([f64; 3], f64, f64) {
        let ep: Vector2<f64> = pose.fixed_rows::<2>(0) - r.pos.fixed_rows::<2>(0);
        ([ep[0], ep[1], 0.0], ep.norm(), (pose[2] - r.pos[2]).abs())
    }

    fn observed_errors(
        pose: &PlanarPose,
        twist: &nalgebra::Vector3<f64>,
        r: &PlanarReference,
        sd: f64,
        rng: &mut Rng,
    ) -> (nalgebra::Vector3<f64>, nalgebra::Vector3<f64>) {
        let mut e = pose - r.pos;
        let mut ed = twist - r.vel;
        if sd > 0.0 {
            for i in 0..3 {
                e[i] += sd * rng.normal();
                ed[i] += 10.0 * sd * rng.normal();
            }
        }
        (e, ed)
    }

    fn to_tangent(pose: &PlanarPose) -> PlanarPose {
        *pose
    }

    fn from_tangent(v: &PlanarPose) -> PlanarPose {
        *v
    }

    fn push_reference(r: &PlanarReference, home: &Vector2<f64>, push: &mut impl FnMut(f64)) {
        push(r.pos[0] - home.x);
        push(r.pos[1] - home.y);
        push(r.pos[2]);
        for j in 0..3 {
            push(r.vel[j]);
        }
    }
}

/// `n` points evenly over `[-half, half]`.
fn axis(n: usize, half: f64) -> impl Iterator<Item = f64> {
    (0..n).map(move |i| half * (2.0 * i as f64 / (n - 1) as f64 - 1.0))
}

/// Rates `[c_v, c_w]` (1/s, m/s) of the speed-dependent internal-force floor
/// ([`crate::law::speed_floor`]) that covers the fast term's error on a plant
/// whose anchors are the nominal ones with `x, y` scaled by a factor in
/// `frames`.
///
/// The fast term estimates the stretch rate with the controller's Jacobian,
/// `J_nom V - r qd`; on the plant it is `J V - r qd`, so the term adds
/// `Kv (J - J_nom)_i V / r` (N) of either sign to cable `i`'s commanded
/// tension, however well the cables are damped. That is at most
/// `Kv (b_v |v| + b_w |w|) / r`, with `b_v`, `b_w` the largest translational
/// and rotational row differences over the references' reach (a grid of
/// poses, [`EnvPlatform::reach_grid`]) at both ends of `frames`: `c_v = b_v /
/// r`, `c_w = b_w / r`. Raising the floor by that keeps every commanded
/// tension, fast term included, at `t_min` or above; without it a frame 10 %
/// off slackens cables during fast moves under the default gains
/// (docs/spatial_env.md).
pub fn fast_term_floor_rate<P: EnvPlatform<N>, const N: usize, const M: usize>(
    nominal: &Robot<P, N, M>,
    frames: (f64, f64),
) -> [f64; 2] {
    let (mut bv, mut bw) = (0.0f64, 0.0f64);
    let t = P::TRANSLATION;
    for s in [frames.0, frames.1] {
        let mut truth = *nominal;
        for a in truth.anchors.iter_mut() {
            a[0] *= s;
            a[1] *= s;
        }
        P::reach_grid(&nominal.home, |pose| {
            let d = nominal.kinematics(pose).jac - truth.kinematics(pose).jac;
            for i in 0..M {
                let r = d.row(i);
                bv = bv.max(r.columns(0, t).norm());
                bw = bw.max(r.columns(t, N - t).norm());
            }
        });
    }
    [bv / nominal.r, bw / nominal.r]
}

/// Every setting of the task on a robot file.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RobotEnvConfig {
    /// The robot, with the constructor's `plant.*`/`model.*` settings applied.
    pub file: RobotFile,
    /// The law's gains, for the file's platform.
    pub gains: EnvGains,
    pub controller: Law,
    pub tension_method: TensionMethod,
    pub action_mode: ActionMode,
    pub task: RobotTask,
    pub randomize_plant: bool,
    /// A stiffness (N/m) that fixes K, randomised plant or not.
    pub stiffness: Option<f64>,
    /// Ranges of a randomised plant (the file's `[randomize]` section).
    pub plant_ranges: Randomize,
    pub periods_per_step: u32,
    pub max_steps: u32,
    /// RK4 step (s); 0 picks it from the stiffest mode at reset.
    pub dt: f64,
    pub obs_noise: f64,
    /// Magnitude (N) of a constant external force of random direction per
    /// episode (uniform on the sphere; planar: on the circle), with a world
    /// moment of up to `0.05` m times it per axis (planar: about `z`); 0:
    /// none (and no draws for it).
    pub disturbance: f64,
    pub gain_range: [f64; 5],
    pub gain_rate: f64,
    /// Residual at action +-1 per generalised axis (drum-side units of `F`),
    /// one per axis of the platform.
    pub residual_scale: Vec<f64>,
    pub w_tension: f64,
    pub w_chatter: f64,
    pub w_overload: f64,
    pub t_max: f64,
    pub w_vibration: f64,
    pub termination_penalty: f64,
    pub slack_limit_s: f64,
    pub workspace_margin: f64,
    pub reset_noise_scale: f64,
    pub reference_families: [bool; 3],
    /// Map gain actions onto the robot file's certified set.
    pub certified: bool,
    /// The speed-dependent internal-force floor ([`fast_term_floor_rate`]
    /// over the plants the env draws) on the law's gains.
    pub fast_term_floor: bool,
    /// The constructor's settings changed the robot or the law's gains (which
    /// a certified table does not cover).
    pub changed: Option<String>,
}

/// The 1 kHz control period (s).
pub const CONTROL_DT: f64 = 1e-3;

/// The true anchors' `x` scale over the nominal ones (1 when undefined).
fn frame_ratio<P: Platform<N>, const N: usize, const M: usize>(
    truth: &Robot<P, N, M>,
    nominal: &Robot<P, N, M>,
) -> f64 {
    if nominal.anchors[0][0] != 0.0 {
        truth.anchors[0][0] / nominal.anchors[0][0]
    } else {
        1.0
    }
}

impl RobotEnvConfig {
    /// `CableRobot-v1`'s defaults on `file`.
    pub fn v1(file: RobotFile, action_mode: ActionMode, task: RobotTask) -> Result<Self> {
        Ok(RobotEnvConfig {
            gains: EnvGains::v1(&file)?,
            controller: Law::Adaptive { fast_term: true },
            tension_method: TensionMethod::MinNorm,
            action_mode,
            task,
            randomize_plant: true,
            stiffness: None,
            plant_ranges: file.randomize,
            periods_per_step: 20,
            max_steps: 1000,
            dt: 0.0,
            obs_noise: 0.0,
            disturbance: 0.0,
            gain_range: [3.0, 4.0, 4.0, 10.0, 3.0],
            gain_rate: 0.2,
            residual_scale: match file.kind {
                Kind::Planar => Planar::RESIDUAL_SCALE.to_vec(),
                Kind::Spatial => Spatial::RESIDUAL_SCALE.to_vec(),
            },
            w_tension: 1.0,
            w_chatter: 0.1,
            w_overload: 1.0,
            t_max: file.t_max,
            w_vibration: 0.05,
            termination_penalty: 200.0,
            slack_limit_s: 0.05,
            workspace_margin: 0.15,
            reset_noise_scale: 0.0,
            reference_families: [true; 3],
            certified: false,
            fast_term_floor: true,
            changed: None,
            file,
        })
    }

    /// Frame scales the floor covers: a certified table's box, else the
    /// randomised range (if any) and the file's own true plant (`ratio`).
    fn floor_frames(&self, ratio: f64) -> (f64, f64) {
        match (&self.file.certificate, self.certified) {
            (Some(c), true) => c.box_[3],
            _ if self.randomize_plant => {
                let (lo, hi) = self.plant_ranges.frame_scale;
                (lo.min(ratio), hi.max(ratio))
            }
            _ => (ratio, ratio),
        }
    }

    /// The platform's generalised axes: 3 planar, 6 spatial.
    pub fn axes(&self) -> usize {
        match self.file.kind {
            Kind::Planar => 3,
            Kind::Spatial => 6,
        }
    }

    /// Residual actions have one entry per generalised axis.
    pub fn act_dim(&self) -> usize {
        match self.action_mode {
            ActionMode::Gains => 5,
            ActionMode::Residual => self.axes(),
        }
    }

    /// `n (error) + n (rate) + n (surface) + n (ln rho) + m (tensions) + m
    /// (stretch rates) + 2 n (next reference) + 2 (stiffness, phase)` for
    /// `n` axes, plus 5 applied gain actions in gains mode: `38 + 2 m (+ 5)`
    /// spatial, `20 + 2 m (+ 5)` planar.
    pub fn obs_dim(&self) -> usize {
        6 * self.axes()
            + 2
            + 2 * self.file.cables()
            + if self.action_mode == ActionMode::Gains {
                5
            } else {
                0
            }
    }

    /// A constructor setting by name: robot fields (`plant.*`, `model.*`,
    /// `ctrl.t_min`, `ctrl.t_max`), the law's gains (`ctrl.*`, ...), `sim.dt`.
    pub fn set_robot(&mut self, name: &str, v: &[f64]) -> Result<()> {
        if name != "sim.dt" {
            self.changed = Some(name.to_string());
        }
        if name.starts_with("plant.")
            || name.starts_with("model.")
            || name == "ctrl.t_min"
            || name == "ctrl.t_max"
        {
            self.file.set_field(name, v)
        } else if name == "sim.dt" {
            self.dt = crate::params::scalar(name, v)?;
            Ok(())
        } else {
            self.gains.set(name, v)
        }
    }

    /// An `env.*` setting, by the planar env's names ([`crate::env::ENV_SETTING_NAMES`]);
    /// `env.plant_ranges` takes `(lo, hi)` for each of
    /// [`crate::robot_file::RANDOMIZE_NAMES`].
    pub fn set(&mut self, name: &str, v: &[f64]) -> Result<()> {
        let one = || crate::params::scalar(name, v);
        let flag = |x: f64| -> Result<bool> {
            if x == 0.0 || x == 1.0 {
                Ok(x == 1.0)
            } else {
                Err(CdprError::invalid(
                    name,
                    format!("must be 0 or 1, got {x:?}"),
                ))
            }
        };
        let wrong = |expected: &str| CdprError::WrongLength {
            name: name.into(),
            expected: expected.into(),
            got: v.len(),
        };
        match name {
            "env.certified" => self.certified = flag(one()?)?,
            "env.fast_term_floor" => self.fast_term_floor = flag(one()?)?,
            // v1's layout and penalty are the only ones on robot files.
            "env.obs_version" => {
                if one()? != 1.0 {
                    return Err(CdprError::invalid(
                        name,
                        "this robot has v1's observation only (later versions are the planar core's)",
                    ));
                }
            }
            "env.penalty_per_step_left" => {
                if flag(one()?)? {
                    return Err(CdprError::invalid(
                        name,
                        "this robot has v1's fixed penalty only (later versions are the planar core's)",
                    ));
                }
            }
            "env.stiffness_range" => match v {
                [lo, hi] => self.plant_ranges.stiffness = (*lo, *hi),
                _ => return Err(wrong("2")),
            },
            "env.w_tension" => self.w_tension = one()?,
            "env.w_chatter" => self.w_chatter = one()?,
            "env.w_overload" => self.w_overload = one()?,
            "env.t_max" => self.t_max = one()?,
            "env.w_vibration" => self.w_vibration = one()?,
            "env.termination_penalty" => self.termination_penalty = one()?,
            "env.gain_rate" => self.gain_rate = one()?,
            "env.slack_limit_s" => self.slack_limit_s = one()?,
            "env.workspace_margin" => self.workspace_margin = one()?,
            "env.reset_noise_scale" => self.reset_noise_scale = one()?,
            "env.plant_ranges" => {
                if v.len() != 10 {
                    return Err(wrong(
                        "10 (lo, hi for mass, inertia_scale, drum_inertia, frame_scale, stiffness)",
                    ));
                }
                let mut a = [(0.0, 0.0); 5];
                for (r, pair) in a.iter_mut().zip(v.chunks_exact(2)) {
                    *r = (pair[0], pair[1]);
                }
                self.plant_ranges = Randomize::from_array(a);
            }
            _ if name.starts_with("env.plant_range.") => {
                let key = &name["env.plant_range.".len()..];
                let j = crate::robot_file::RANDOMIZE_NAMES
                    .iter()
                    .position(|n| *n == key)
                    .ok_or_else(|| CdprError::UnknownParameter {
                        name: format!("plant_ranges['{key}']"),
                        known: crate::robot_file::RANDOMIZE_NAMES.join(", "),
                    })?;
                let mut a = self.plant_ranges.as_array();
                match v {
                    [lo, hi] => a[j] = (*lo, *hi),
                    _ => return Err(wrong("2 (lo, hi)")),
                }
                self.plant_ranges = Randomize::from_array(a);
            }
            "env.reference_families" => {
                if v.len() != 3 {
                    return Err(wrong("3 (circle, lissajous, minjerk flags)"));
                }
                for (f, &x) in self.reference_families.iter_mut().zip(v) {
                    *f = flag(x)?;
                }
            }
            "env.residual_scale" => {
                if v.len() != self.axes() {
                    return Err(wrong(&self.axes().to_string()));
                }
                self.residual_scale = v.to_vec();
            }
            _ => {
                return Err(CdprError::UnknownParameter {
                    name: name.into(),
                    known: crate::env::ENV_SETTING_NAMES.join(", "),
                })
            }
        }
        Ok(())
    }

    /// The certified table applies: it exists, covers the plant box and the
    /// stiffnesses, and the robot and the gains are the ones it was computed for.
    fn check_certified(&self) -> Result<()> {
        let f = &self.file;
        let cert = f.certificate.as_ref().ok_or_else(|| {
            CdprError::invalid(
                "certified",
                format!(
                    "'{}' has no certified gain table: compute one with `python -m cdpr_env.certify --robot FILE --write`, or pass certified=False",
                    f.source
                ),
            )
        })?;
        if let Some(name) = &self.changed {
            return Err(CdprError::invalid(
                "settings",
                format!("'{name}' changes the robot or the gains that the certified table covers (pass certified=False to change them)"),
            ));
        }
        if cert.digest.as_ref().is_some_and(|d| *d != f.model_digest()) {
            return Err(CdprError::invalid(
                "certified",
                format!(
                    "the certified table of '{}' was computed for other gains, bodies or limits than the file has now: write it again with `python -m cdpr_env.certify --robot FILE --write`, or pass certified=False",
                    f.source
                ),
            ));
        }
        if self.action_mode == ActionMode::Gains
            && (self.gain_range[0] > 3.0 || self.gain_range[4] > 3.0)
        {
            return Err(CdprError::invalid(
                "gain_range",
                "the certified table covers Lambda and Kv multipliers up to 3",
            ));
        }
        let inside = |(lo, hi): (f64, f64), (a, b): (f64, f64)| {
            lo >= a * (1.0 - 1e-9) && hi <= b * (1.0 + 1e-9)
        };
        let ranges = self.plant_ranges.as_array();
        let covered = [
            cert.box_[0],
            cert.box_[1],
            cert.box_[2],
            cert.box_[3],
            cert.stiffness,
        ];
        for ((name, r), c) in crate::robot_file::RANDOMIZE_NAMES
            .iter()
            .zip(ranges)
            .zip(covered)
        {
            let r = if *name == "stiffness" {
                self.stiffness.map(|k| (k, k)).unwrap_or(r)
            } else {
                r
            };
            if (self.randomize_plant || *name == "stiffness") && !inside(r, c) {
                return Err(CdprError::invalid(
                    &format!("plant_ranges.{name}"),
                    format!(
                        "[{:?}, {:?}] is outside [{:?}, {:?}], the box the certified table covers (pass certified=False to leave it)",
                        r.0, r.1, c.0, c.1
                    ),
                ));
            }
        }
        if cert.interval(0.0, 0.0).is_none() {
            return Err(CdprError::invalid(
                "certified",
                format!(
                    "the certified table of '{}' does not contain the file's gains (its [gains] over the platform's defaults)",
                    f.source
                ),
            ));
        }
        Ok(())
    }

    pub fn validate(&self) -> Result<()> {
        let pos = |name: &str, v: f64| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(CdprError::invalid(name, format!("must be > 0, got {v:?}")))
            }
        };
        let nonneg = |name: &str, v: f64| {
            if v >= 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(CdprError::invalid(name, format!("must be >= 0, got {v:?}")))
            }
        };
        if let Some(k) = self.stiffness {
            pos("stiffness", k)?;
        }
        if self.periods_per_step == 0 || self.periods_per_step > MAX_PERIODS_PER_STEP {
            return Err(CdprError::invalid(
                "agent_dt",
                format!(
                    "must be between 1 and {MAX_PERIODS_PER_STEP} control periods, got {}",
                    self.periods_per_step
                ),
            ));
        }
        if self.max_steps == 0 {
            return Err(CdprError::invalid(
                "episode_seconds",
                "must be at least one agent step",
            ));
        }
        if !(self.dt >= 0.0 && self.dt <= CONTROL_DT) {
            return Err(CdprError::invalid(
                "sim.dt",
                format!("must be in [0, 1e-3] s (0: automatic), got {:?}", self.dt),
            ));
        }
        nonneg("obs_noise", self.obs_noise)?;
        nonneg("disturbance", self.disturbance)?;
        if self.obs_noise > OBS_NOISE_LIMIT {
            return Err(CdprError::invalid(
                "obs_noise",
                format!(
                    "must be <= {OBS_NOISE_LIMIT} (m, rad), got {:?}",
                    self.obs_noise
                ),
            ));
        }
        for g in self.gain_range {
            if !(g >= 1.0 && g.is_finite()) {
                return Err(CdprError::invalid("gain_range", "entries must be >= 1"));
            }
        }
        pos("gain_rate", self.gain_rate)?;
        if self.residual_scale.len() != self.axes() {
            return Err(CdprError::WrongLength {
                name: "residual_scale".into(),
                expected: self.axes().to_string(),
                got: self.residual_scale.len(),
            });
        }
        for &v in &self.residual_scale {
            nonneg("residual_scale", v)?;
        }
        for (name, v) in [
            ("w_tension", self.w_tension),
            ("w_chatter", self.w_chatter),
            ("w_overload", self.w_overload),
            ("w_vibration", self.w_vibration),
        ] {
            nonneg(name, v)?;
            if v > MAX_WEIGHT {
                return Err(CdprError::invalid(
                    name,
                    format!("must be <= {MAX_WEIGHT}, got {v:?}"),
                ));
            }
        }
        nonneg("termination_penalty", self.termination_penalty)?;
        if self.termination_penalty > MAX_PENALTY {
            return Err(CdprError::invalid(
                "termination_penalty",
                format!(
                    "must be <= {MAX_PENALTY}, got {:?}",
                    self.termination_penalty
                ),
            ));
        }
        if !(1.0..=1e6).contains(&self.t_max) {
            return Err(CdprError::invalid(
                "t_max",
                format!("must be in [1, 1e6] N, got {:?}", self.t_max),
            ));
        }
        pos("slack_limit_s", self.slack_limit_s)?;
        nonneg("workspace_margin", self.workspace_margin)?;
        if !(0.0..=0.2).contains(&self.reset_noise_scale) {
            return Err(CdprError::invalid(
                "reset_noise_scale",
                format!("must be in [0, 0.2], got {:?}", self.reset_noise_scale),
            ));
        }
        self.plant_ranges.check("plant_ranges")?;
        let (flo, fhi) = self.plant_ranges.frame_scale;
        if flo < 0.5 || fhi > 2.0 {
            return Err(CdprError::invalid(
                "plant_ranges.frame_scale",
                "must be in [0.5, 2]: the anchors scale about the frame's centre",
            ));
        }
        let (klo, khi) = self.plant_ranges.stiffness;
        if klo < 1.0 || khi > 1e9 {
            return Err(CdprError::invalid(
                "stiffness_range",
                format!("must lie in [1, 1e9] N/m, got [{klo:?}, {khi:?}]"),
            ));
        }
        if !self.reference_families.iter().any(|&f| f) {
            return Err(CdprError::invalid(
                "reference_families",
                "name at least one of [\"circle\", \"lissajous\", \"minjerk\"]",
            ));
        }
        if self.action_mode == ActionMode::Gains
            && self.controller != (Law::Adaptive { fast_term: true })
        {
            return Err(CdprError::invalid(
                "controller",
                "gain actions scale the composite law; the baselines run with action_mode='residual'",
            ));
        }
        self.task.path(self.file.kind, "task")?;
        if self.gains.kind() != self.file.kind {
            return Err(CdprError::invalid(
                "gains",
                "the gains are for the other platform than the robot's",
            ));
        }
        if self.certified {
            self.check_certified()?;
        }
        if let Some(why) = self
            .tension_method
            .refuse(self.file.kind.dof(), self.file.cables())
        {
            return Err(CdprError::invalid("tension_method", why));
        }
        if self.tension_method == TensionMethod::ClosedForm && !self.file.t_max.is_finite() {
            return Err(CdprError::invalid(
                "tension_method",
                "closed_form needs a finite t_max",
            ));
        }
        Ok(())
    }
}

/// Per-reset choices (`reset(options=...)`).
#[derive(Debug, Clone, Default)]
pub struct RobotResetOptions {
    pub task: Option<RobotTask>,
    /// A reference for the robot's platform: [`Path::Six`] on a spatial
    /// robot, [`Path::Lifted`] (a planar reference about home) on either.
    pub trajectory: Option<Path>,
    pub stiffness: Option<f64>,
    /// `plant.*` settings applied after randomisation.
    pub settings: Vec<(String, Vec<f64>)>,
}

/// What one agent step reports besides the observation (terms as the
/// planar env's; the tracking term is `-mean(|e_p| / 1 cm + |e_R| / 0.1 rad)`).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct RobotStepInfo {
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub termination: Termination,
    pub reward_tracking: f64,
    pub reward_tension: f64,
    pub reward_chatter: f64,
    pub reward_termination: f64,
    pub reward_vibration: f64,
    pub time: f64,
    pub min_tension: f64,
    pub max_tension: f64,
    /// Mean squared error over the step's periods: `x, y, z` (m^2; `z` is 0
    /// on a planar robot) and the orientation error angle (rad^2).
    pub mse: [f64; 4],
    /// `Lambda_x, k_x, eps_x, Gamma_x, Kv` in force.
    pub gains: [f64; 5],
}

/// Columns of an info row, in order.
pub const ROBOT_INFO_COLUMNS: [&str; 18] = [
    "reward_tracking",
    "reward_tension",
    "reward_chatter",
    "reward_termination",
    "reward_vibration",
    "termination",
    "time",
    "min_tension",
    "max_tension",
    "mse_x",
    "mse_y",
    "mse_z",
    "mse_rot",
    "gain_Lambda",
    "gain_k",
    "gain_eps",
    "gain_Gamma",
    "gain_Kv",
];

/// Names of a spatial [`RobotEnv::episode_plant`]'s entries.
pub const SPATIAL_PLANT_NAMES: &[&str] = <Spatial as EnvPlatform<6>>::PLANT_NAMES;
/// Names of a planar [`RobotEnv::episode_plant`]'s entries.
pub const PLANAR_PLANT_NAMES: &[&str] = <Planar as EnvPlatform<3>>::PLANT_NAMES;

/// The point's coordinates as `(x, y, z)` (planar: `z = 0`).
fn point3<P: Platform<N>, const N: usize>(p: &P::Point) -> [f64; 3] {
    std::array::from_fn(|j| if j < P::POINT_DIM { p[j] } else { 0.0 })
}

/// One environment on a robot with platform `P` (`N` axes) and `M` cables.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(bound = "")]
pub struct RobotEnv<P: EnvPlatform<N>, const N: usize, const M: usize> {
    pub cfg: RobotEnvConfig,
    /// The configuration's gains with the env's speed floor: what a zero
    /// gain action applies.
    gains: LawGains<N>,
    pub plant: Plant<P, N, M>,
    pub ctrl: Composite<P, N, M>,
    pub state: State<P, N, M>,
    pub trajectory: Path,
    /// The reference at the current time.
    reference: P::Reference,
    home: P::Point,
    /// The anchors' box shrunk by `workspace_margin`, `(x, y, z)`: where the
    /// centre of mass must stay.
    bounds: ([f64; 3], [f64; 3]),
    frame_scale: f64,
    substeps: usize,
    /// Control periods since the reset.
    periods: u64,
    rng: Rng,
    steps: u32,
    slack_time: f64,
    gain_action: [f64; 5],
    /// The last action (5 or `N` entries used), for the chatter cost.
    prev_action: [f64; 6],
    applied_action: [f64; 5],
    /// The residual action's generalised force (drum-side units, as `F`),
    /// the law's input every period until the next action; zero in gain mode.
    residual: SVector<f64, N>,
    last: RobotStepInfo,
}

/// A spatial env with `M` cables.
pub type SpatialEnv<const M: usize> = RobotEnv<Spatial, 6, M>;
/// A planar env on a robot file with `M` cables.
pub type PlanarFileEnv<const M: usize> = RobotEnv<Planar, 3, M>;

impl<P: EnvPlatform<N>, const N: usize, const M: usize> RobotEnv<P, N, M> {
    /// The configuration's gains with the speed floor over the plants the
    /// env draws (what a zero gain action applies), for the file's robots.
    fn law_gains(
        cfg: &RobotEnvConfig,
        truth: &Robot<P, N, M>,
        nominal: &Robot<P, N, M>,
    ) -> Result<LawGains<N>> {
        let mut gains = P::gains(&cfg.gains)
            .ok_or_else(|| CdprError::invalid("gains", "not the robot's platform's"))?;
        if cfg.fast_term_floor && cfg.controller.fast_term() {
            let frames = cfg.floor_frames(frame_ratio(truth, nominal));
            gains.floor_rate = fast_term_floor_rate(nominal, frames);
        }
        Ok(gains)
    }

    pub fn new(cfg: RobotEnvConfig, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let (truth, nominal) = cfg.file.robots::<P, N, M>()?;
        let gains = Self::law_gains(&cfg, &truth, &nominal)?;
        let plant = Plant::new(truth)?;
        let (state, _) = plant.equilibrium(&P::pose_at(&truth.home), cfg.file.t_min)?;
        let ctrl = Composite::new(
            nominal,
            gains,
            cfg.controller,
            cfg.file.t_min,
            cfg.file.t_max,
        );
        let trajectory = P::hold();
        let mut env = RobotEnv {
            reference: P::reference(Some(&trajectory), 0.0, &truth.home),
            home: truth.home,
            bounds: ([0.0; 3], [0.0; 3]),
            frame_scale: 1.0,
            cfg,
            gains,
            plant,
            ctrl,
            state,
            trajectory,
            substeps: 1,
            periods: 0,
            rng: Rng::new(seed),
            steps: 0,
            slack_time: 0.0,
            gain_action: [0.0; 5],
            prev_action: [0.0; 6],
            applied_action: [0.0; 5],
            residual: SVector::zeros(),
            last: RobotStepInfo::default(),
        };
        env.reset(&RobotResetOptions::default())?;
        Ok(env)
    }

    /// Checks a deserialised env (`pickle`) as construction checks a new one.
    pub fn check_restored(&mut self) -> Result<()> {
        self.cfg.validate()?;
        let (truth, nominal) = self.cfg.file.robots::<P, N, M>()?;
        self.trajectory.validate()?;
        let bad = |what: &str| CdprError::invalid("pickle", format!("restored {what} is invalid"));
        // The gains follow from the configuration.
        if Self::law_gains(&self.cfg, &truth, &nominal)? != self.gains {
            return Err(bad("gains"));
        }
        if P::refuse(Some(&self.trajectory)).is_some() {
            return Err(bad("reference"));
        }
        // The controller is the configuration's: its method, and none of
        // the planar core's additions.
        if self.ctrl.tension_method != self.cfg.tension_method || self.ctrl.planar_core().is_some()
        {
            return Err(bad("controller"));
        }
        let in_box = |a: &[f64]| a.iter().all(|v| v.is_finite() && v.abs() <= 1.0);
        if !(in_box(&self.gain_action) && in_box(&self.prev_action) && in_box(&self.applied_action))
        {
            return Err(bad("gain action"));
        }
        let (mode, scale) = (self.cfg.action_mode, &self.cfg.residual_scale);
        if !mode.holds_residual(self.residual.as_slice(), scale) {
            return Err(bad("residual action"));
        }
        // A held floor of +inf (or NaN) would make every bound infinite.
        if !(self.state.is_finite() && self.slack_time.is_finite() && self.slack_time >= 0.0)
            || self.ctrl.floor_prev().is_nan()
            || self.ctrl.floor_prev() == f64::INFINITY
            || self.steps > self.cfg.max_steps
            || !(1..=crate::sim::MAX_SUBSTEPS).contains(&self.substeps)
        {
            return Err(bad("episode state"));
        }
        // The cached reference follows from the trajectory and the time.
        self.reference = P::reference(Some(&self.trajectory), self.time(), &self.home);
        Ok(())
    }

    pub fn seed(&mut self, seed: u64) {
        self.rng = Rng::new(seed);
    }

    pub fn steps(&self) -> u32 {
        self.steps
    }

    pub fn time(&self) -> f64 {
        self.periods as f64 * CONTROL_DT
    }

    pub fn home(&self) -> P::Point {
        self.home
    }

    pub fn substeps(&self) -> usize {
        self.substeps
    }

    pub fn last_info(&self) -> &RobotStepInfo {
        &self.last
    }

    /// The reference at `t` (s) along the episode's trajectory.
    pub fn reference_at(&self, t: f64) -> P::Reference {
        P::reference(Some(&self.trajectory), t, &self.home)
    }

    /// Start an episode; a refused reset leaves the env as it was.
    ///
    /// `Self::try_reset` changes nothing but the random stream before its
    /// last check, so restoring the stream restores the env; without
    /// `plant.*` options a reset allocates nothing.
    pub fn reset(&mut self, opts: &RobotResetOptions) -> Result<()> {
        let saved = self.rng.clone();
        let result = self.try_reset(opts);
        if result.is_err() {
            self.rng = saved;
        }
        result
    }

    fn try_reset(&mut self, opts: &RobotResetOptions) -> Result<()> {
        if let Some((name, _)) = opts.settings.iter().find(|(n, _)| !n.starts_with("plant.")) {
            return Err(CdprError::invalid(
                "options.plant",
                format!("'{name}' is not a plant setting (plant.*)"),
            ));
        }
        if let Some(k) = opts.stiffness {
            if !(k > 0.0 && k.is_finite()) {
                return Err(CdprError::invalid(
                    "stiffness",
                    format!("must be > 0, got {k:?}"),
                ));
            }
            if let (true, Some(c)) = (self.cfg.certified, &self.cfg.file.certificate) {
                let (lo, hi) = c.stiffness;
                if k < lo * (1.0 - 1e-9) || k > hi * (1.0 + 1e-9) {
                    return Err(CdprError::invalid(
                        "options.stiffness",
                        format!("{k:?} N/m is outside [{lo:?}, {hi:?}] N/m, the range the certified table covers (make the env with certified=False to leave it)"),
                    ));
                }
            }
        }
        let task = opts.task.unwrap_or(self.cfg.task);
        let case = task.path(self.cfg.file.kind, "options.task")?;
        if let Some(why) = opts.trajectory.as_ref().and_then(|t| P::refuse(Some(t))) {
            return Err(CdprError::invalid("options.trajectory", why));
        }
        // Every draw in a fixed order whatever the options.
        let r = self.cfg.plant_ranges;
        let draws = [
            self.rng.range(r.mass.0, r.mass.1),
            self.rng.range(r.inertia_scale.0, r.inertia_scale.1),
            self.rng.range(r.drum_inertia.0, r.drum_inertia.1),
            self.rng.range(r.frame_scale.0, r.frame_scale.1),
            self.rng
                .log_range(r.stiffness.0, r.stiffness.1)
                .clamp(r.stiffness.0, r.stiffness.1),
        ];
        let noise: [f64; 6] = std::array::from_fn(|_| self.rng.range(-1.0, 1.0));
        let (mut truth, nominal) = self.cfg.file.robots::<P, N, M>()?;
        let mut frame_scale = frame_ratio(&truth, &nominal);
        let mut k = self.cfg.stiffness;
        if self.cfg.randomize_plant {
            truth.m = draws[0];
            truth.inertia = P::scale_inertia(&nominal.inertia, draws[1]);
            truth.im = SVector::repeat(draws[2]);
            for (t, n) in truth.anchors.iter_mut().zip(&nominal.anchors) {
                t[0] = n[0] * draws[3];
                t[1] = n[1] * draws[3];
            }
            frame_scale = draws[3];
            k = k.or(Some(draws[4]));
        }
        if let Some(ks) = opts.stiffness {
            k = Some(ks);
        }
        if let Some(k) = k {
            truth.stiffness = SVector::repeat(k);
            truth.axial = SVector::zeros();
        }
        if !opts.settings.is_empty() {
            // Settings by name go through the description (and its checks).
            let mut file = self.cfg.file.clone();
            let b = &mut file.truth;
            b.mass = truth.m;
            b.inertia = P::inertia_values(&truth.inertia);
            b.drum_inertia = truth.im.as_slice().to_vec();
            for (d, a) in b.anchors.iter_mut().zip(&truth.anchors) {
                for (j, dj) in d.iter_mut().enumerate().take(P::POINT_DIM) {
                    *dj = a[j];
                }
            }
            b.stiffness = truth.stiffness.as_slice().to_vec();
            b.axial = truth.axial.as_slice().to_vec();
            for (name, v) in &opts.settings {
                file.set_field(name, v)?;
            }
            truth = file.robots::<P, N, M>()?.0;
        }
        let (t_min, t_max) = (self.cfg.file.t_min, self.cfg.file.t_max);
        let mut plant = Plant::new(truth)?;
        let s = self.cfg.reset_noise_scale;
        let pose0 = P::perturbed_home(&truth.home, &noise, s);
        let (state, _) = plant.equilibrium(&pose0, t_min)?;
        let fixed =
            (self.cfg.dt > 0.0).then(|| ((CONTROL_DT / self.cfg.dt).round() as usize).max(1));
        let substeps = crate::open_loop::substeps(fixed, plant.stiffest_mode(&state), CONTROL_DT)?;
        let (lo, hi) = P::bounds(&truth.anchors);
        let (lo, hi) = (point3::<P, N>(&lo), point3::<P, N>(&hi));
        let m = self.cfg.workspace_margin;
        let horizon = self.cfg.max_steps as f64 * self.cfg.periods_per_step as f64 * CONTROL_DT;
        let trajectory = match (opts.trajectory, case) {
            (Some(t), _) => {
                t.validate()?;
                // A reference the platform may not follow is refused, not run.
                if let Some(i) = (0..=100).find(|&i| {
                    let r = P::reference(Some(&t), horizon * i as f64 / 100.0, &truth.home);
                    let p = P::position(&P::ref_pose(&r));
                    (0..P::POINT_DIM).any(|j| p[j] < lo[j] + m || p[j] > hi[j] - m)
                }) {
                    return Err(CdprError::invalid(
                        "options.trajectory",
                        format!(
                            "the reference leaves the anchors' box (less workspace_margin) at t = {:.3} s",
                            horizon * i as f64 / 100.0
                        ),
                    ));
                }
                t
            }
            (None, Some(path)) => {
                // Keep the stream aligned with the random task's draws.
                self.draw_trajectory(&plant, t_min, t_max, (&lo, &hi));
                path
            }
            (None, None) => self.draw_trajectory(&plant, t_min, t_max, (&lo, &hi)),
        };
        if self.cfg.disturbance > 0.0 {
            // Drawn last, and only with a disturbance: the undisturbed env's
            // stream is unchanged.
            let d = self.cfg.disturbance;
            let (z, az) = (
                self.rng.range(-1.0, 1.0),
                self.rng.range(0.0, 2.0 * std::f64::consts::PI),
            );
            let mo: [f64; 3] = std::array::from_fn(|_| self.rng.range(-1.0, 1.0) * 0.05 * d);
            plant.set_external(P::disturbance(d, z, az, &mo));
        }
        self.home = truth.home;
        self.bounds = (lo.map(|v| v + m), hi.map(|v| v - m));
        let mut ctrl = Composite::new(nominal, self.gains, self.cfg.controller, t_min, t_max);
        ctrl.tension_method = self.cfg.tension_method;
        self.plant = plant;
        self.ctrl = ctrl;
        self.state = state;
        self.trajectory = trajectory;
        self.reference = P::reference(Some(&trajectory), 0.0, &self.home);
        self.frame_scale = frame_scale;
        self.substeps = substeps;
        self.periods = 0;
        self.steps = 0;
        self.slack_time = 0.0;
        self.gain_action = [0.0; 5];
        self.prev_action = [0.0; 6];
        self.applied_action = [0.0; 5];
        self.residual = SVector::zeros();
        self.last = RobotStepInfo {
            gains: self.applied_gains(),
            ..Default::default()
        };
        Ok(())
    }

    /// Up to 20 tries of a random reference whose poses, sampled along the
    /// episode, are held by tensions in `[t_min, t_max / 2]` against gravity
    /// plus the reference's inertial force, with the centre of mass
    /// [`EnvPlatform::REF_BOX_MARGIN`] inside the anchors' box; a setpoint
    /// at home if none is found. Every try draws the same count of numbers.
    fn draw_trajectory(
        &mut self,
        plant: &Plant<P, N, M>,
        t_min: f64,
        t_max: f64,
        (lo, hi): (&[f64; 3], &[f64; 3]),
    ) -> Path {
        let fams = self.cfg.reference_families;
        let allowed = fams.iter().filter(|&&f| f).count();
        let horizon = self.cfg.max_steps as f64 * self.cfg.periods_per_step as f64 * CONTROL_DT;
        let robot = plant.robot();
        let home = robot.home;
        let margin = P::REF_BOX_MARGIN;
        for _ in 0..20 {
            let u = self.rng.uniform();
            let slot = (0..allowed)
                .find(|&j| u < (j + 1) as f64 / allowed as f64)
                .unwrap_or(allowed - 1);
            let family = (0..3).filter(|&j| fams[j]).nth(slot).unwrap_or(2);
            let d: [f64; 14] = std::array::from_fn(|_| self.rng.uniform());
            let tr = P::draw_path(family, &d);
            let inside = (0..=100).all(|i| {
                let r = P::reference(Some(&tr), horizon * i as f64 / 100.0, &home);
                let pose = P::ref_pose(&r);
                let p = P::position(&pose);
                let in_box =
                    (0..P::POINT_DIM).all(|j| p[j] > lo[j] + margin && p[j] < hi[j] - margin);
                if !in_box {
                    return false;
                }
                let k = robot.kinematics(&pose);
                let mut f = robot.gravity_wrench();
                P::add_inertial(&mut f, robot.m, &r);
                // The law's floor at the reference's speed and the default gains.
                let g = &self.gains;
                let (v, w) = P::ref_speeds(&r);
                let floor = t_min + crate::law::speed_floor(&g.floor_rate, g.kv, v, w);
                let bounds = (
                    SVector::<f64, M>::repeat(floor),
                    SVector::<f64, M>::repeat(REF_TENSION_SHARE * t_max.min(1e9)),
                );
                tension::min_norm(&k.jac.transpose(), &f, &bounds.0, &bounds.1)
                    .is_ok_and(|d| d.feasible)
            });
            if inside {
                return tr;
            }
        }
        P::hold()
    }

    /// The episode's simulated plant in the order of [`EnvPlatform::PLANT_NAMES`].
    pub fn episode_plant(&self) -> Vec<f64> {
        let r = self.plant.robot();
        let mut out = vec![r.m];
        P::inertia_entries(&r.inertia, &mut out);
        out.extend([r.im[0], self.frame_scale, r.stiffness[0]]);
        out
    }

    /// `Lambda_x, k_x, eps_x, Gamma_x, Kv` in force.
    pub fn applied_gains(&self) -> [f64; 5] {
        let g = &self.ctrl.gains;
        [g.lambda[0], g.k[0], g.eps[0], g.gamma[0], g.kv]
    }

    pub fn check_action(&self, a: &[f64]) -> Result<()> {
        let n = self.cfg.act_dim();
        if a.len() != n {
            return Err(CdprError::WrongLength {
                name: "action".into(),
                expected: n.to_string(),
                got: a.len(),
            });
        }
        for (i, &v) in a.iter().enumerate() {
            if !v.is_finite() || !(-1.0..=1.0).contains(&v) {
                return Err(CdprError::invalid(
                    &format!("action[{i}]"),
                    format!("{v} is outside the action space [-1, 1]"),
                ));
            }
        }
        Ok(())
    }

    fn apply_action(&mut self, a: &[f64]) -> f64 {
        let mut chatter = 0.0;
        for (i, &v) in a.iter().enumerate() {
            chatter += (v - self.prev_action[i]).powi(2);
            self.prev_action[i] = v;
        }
        chatter /= a.len() as f64;
        match self.cfg.action_mode {
            ActionMode::Gains => {
                let rate = self.cfg.gain_rate;
                for (g, &ai) in self.gain_action.iter_mut().zip(a) {
                    *g += (ai - *g).clamp(-rate, rate);
                }
                self.applied_action = self.gain_action;
                let interval = self.certified_interval();
                // exp(0) is exactly 1: a zero action is the default gains, bit for bit.
                let m: [f64; 5] = std::array::from_fn(|i| {
                    (self.applied_action[i] * self.cfg.gain_range[i].ln()).exp()
                });
                let mut g = self.gains;
                g.lambda *= m[0];
                g.k *= m[1];
                g.eps *= m[2];
                g.gamma *= m[3];
                // The paper's condition Kv > Im (W of eq. 33 positive definite).
                g.kv = (g.kv * m[4]).max(1.05 * self.ctrl_model_im());
                if let Some(iv) = interval {
                    bound_to_certified(&mut g, &self.gains, iv);
                }
                self.ctrl.gains = g;
            }
            ActionMode::Residual => {
                let s = &self.cfg.residual_scale;
                self.residual = SVector::from_fn(|i, _| a[i] * s[i]);
                // Certified: the default gains' adaptation bounded as the zero
                // gain action bounds it.
                let cert = self.cfg.file.certificate.as_ref();
                if let (true, Some(iv)) =
                    (self.cfg.certified, cert.and_then(|c| c.interval(0.0, 0.0)))
                {
                    let mut g = self.gains;
                    bound_to_certified(&mut g, &self.gains, iv);
                    self.ctrl.gains = g;
                }
            }
        }
        chatter
    }

    /// With `certified`: the certified boundary-layer range at the gain
    /// action in force, `(a_Lambda, a_Kv)` first pulled along the segment to
    /// `(0, 0)` (certified, checked at construction) until it is in a
    /// certified cell (bisection; `applied_action` shows the result).
    fn certified_interval(&mut self) -> Option<(f64, f64)> {
        if !self.cfg.certified {
            return None;
        }
        let cert = self.cfg.file.certificate.as_ref()?;
        // The table bounds the linear gain (k + rho) / eps; the force the
        // robust term saturates at, k + rho, holds the plant only if eps is no
        // thinner than the default it was found at: eps is kept >= eps0.
        self.applied_action[2] = self.gain_action[2].max(0.0);
        let (al, ak) = (self.gain_action[0], self.gain_action[4]);
        if let Some(iv) = cert.interval(al, ak) {
            return Some(iv);
        }
        let ok = crate::certify::pull_fraction(|t| cert.interval(t * al, t * ak).is_some());
        self.applied_action[0] = ok * al;
        self.applied_action[4] = ok * ak;
        cert.interval(ok * al, ok * ak)
    }

    fn ctrl_model_im(&self) -> f64 {
        self.cfg
            .file
            .nominal
            .drum_inertia
            .iter()
            .cloned()
            .fold(0.0, f64::max)
    }

    /// Cable stretch rates `L1dot - L2dot` (m/s) as the controller estimates them.
    #[inline(always)]
    fn stretch_rate(&self) -> SVector<f64, M> {
        let s = &self.state;
        let k = self.ctrl.model().kinematics(&s.pose);
        k.jac * s.twist - s.qd * self.ctrl.model().r
    }

    pub fn step(&mut self, a: &[f64]) -> RobotStepInfo {
        static NEVER: AtomicBool = AtomicBool::new(false);
        self.step_until(a, &NEVER).0
    }

    /// One agent step; the action must already be valid ([`Self::check_action`]).
    pub fn step_until(&mut self, a: &[f64], stop: &AtomicBool) -> (RobotStepInfo, bool) {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::wide::<N>() {
            // SAFETY: the CPU has AVX2 and FMA (detected at run time).
            return unsafe { self.step_until_avx2(a, stop) };
        }
        self.step_until_of(a, stop)
    }

    /// [`Self::step_until`] compiled for AVX2 ([`crate::simd`]): the
    /// tensions and stretch rates of a period's costs ran as baseline code
    /// (1,393 of a spatial period's 11,311 instructions, callgrind; the
    /// period now takes 10,460).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn step_until_avx2(&mut self, a: &[f64], stop: &AtomicBool) -> (RobotStepInfo, bool) {
        self.step_until_of(a, stop)
    }

    #[inline(always)]
    fn step_until_of(&mut self, a: &[f64], stop: &AtomicBool) -> (RobotStepInfo, bool) {
        let chatter = self.apply_action(a);
        let t_min = self.cfg.file.t_min.max(1e-9);
        let t_max = self.cfg.t_max;
        let (w_over, w_vib) = (self.cfg.w_overload, self.cfg.w_vibration);
        let h = CONTROL_DT / self.substeps as f64;
        let mut tracking = 0.0;
        let mut sq = [0.0; 4];
        let (mut tension_cost, mut overload_cost, mut vibration) = (0.0, 0.0, 0.0);
        let mut min_tension = f64::INFINITY;
        let mut max_tension = f64::NEG_INFINITY;
        let mut reason = Termination::None;
        let mut n = 0;
        let mut finished = true;
        for _ in 0..self.cfg.periods_per_step {
            if n % STOP_CHECK_PERIODS == 0 && stop.load(Ordering::Relaxed) {
                finished = false;
                break;
            }
            let o = self
                .ctrl
                .update_with(&self.state, &self.reference, &self.residual, CONTROL_DT);
            let t0 = self.time();
            let mut next = self.state;
            for j in 0..self.substeps {
                next = crate::plant::rk4_step(&self.plant, t0 + j as f64 * h, &next, &o.u, h);
            }
            let diverged = self.plant.divergence(&next);
            if diverged == Some(crate::plant::NON_FINITE) {
                // The episode ends at the last finite state, so that neither
                // the observation nor this period's costs carry a NaN.
                reason = Termination::Diverged;
                break;
            }
            self.state = next;
            self.periods += 1;
            n += 1;
            self.reference = P::reference(Some(&self.trajectory), self.time(), &self.home);
            let s = &self.state;
            let (ep, np, nr) = P::tracking_error(&s.pose, &self.reference);
            tracking += np / 0.01 + nr / 0.1;
            sq[0] += ep[0] * ep[0];
            sq[1] += ep[1] * ep[1];
            sq[2] += ep[2] * ep[2];
            sq[3] += nr * nr;
            let t = self.plant.tensions(s);
            min_tension = min_tension.min(t.min());
            max_tension = max_tension.max(t.max());
            tension_cost += t
                .iter()
                .map(|&ti| (t_min - ti).max(0.0) / t_min)
                .sum::<f64>();
            if w_over > 0.0 {
                overload_cost += t
                    .iter()
                    .map(|&ti| (ti - t_max).max(0.0) / t_max)
                    .sum::<f64>();
            }
            if w_vib > 0.0 {
                vibration += self.stretch_rate().iter().map(|v| v.abs()).sum::<f64>() / 0.01;
            }
            if t.iter().any(|&ti| ti <= 0.0) {
                self.slack_time += CONTROL_DT;
            } else {
                self.slack_time = 0.0;
            }
            let s = &self.state;
            let (lo, hi) = &self.bounds;
            let p = P::position(&s.pose);
            if diverged.is_some() {
                reason = Termination::Diverged;
            } else if self.slack_time > self.cfg.slack_limit_s {
                reason = Termination::Slack;
            } else if (0..P::POINT_DIM).any(|j| p[j] < lo[j] || p[j] > hi[j]) {
                reason = Termination::LeftWorkspace;
            }
            if reason != Termination::None {
                break;
            }
        }
        self.steps += 1;
        let nf = n.max(1) as f64;
        let terminated = reason != Termination::None;
        let terms = [
            -(tracking / nf),
            -(self.cfg.w_tension * (tension_cost / nf)) - w_over * (overload_cost / nf),
            -(self.cfg.w_chatter * chatter),
            if terminated {
                -self.cfg.termination_penalty
            } else {
                0.0
            },
            -(w_vib * vibration / nf),
        ];
        self.last = RobotStepInfo {
            reward: terms.iter().sum(),
            terminated,
            truncated: !terminated && self.steps >= self.cfg.max_steps,
            termination: reason,
            reward_tracking: terms[0],
            reward_tension: terms[1],
            reward_chatter: terms[2],
            reward_termination: terms[3],
            reward_vibration: terms[4],
            time: self.time(),
            min_tension,
            max_tension,
            mse: sq.map(|v| v / nf),
            gains: self.applied_gains(),
        };
        (self.last, finished)
    }

    /// Write the observation (see the env docstring's table) into `out`.
    pub fn observe(&mut self, out: &mut [f32]) {
        let s = self.state;
        let r = self.reference;
        let (e, ed) = P::observed_errors(&s.pose, &s.twist, &r, self.cfg.obs_noise, &mut self.rng);
        let g = &self.ctrl.gains;
        let tension = self.plant.tensions(&s);
        let stretch = self.stretch_rate();
        let agent_dt = self.cfg.periods_per_step as f64 * CONTROL_DT;
        let next = self.reference_at(self.time() + agent_dt);
        let k_file = {
            let k = &self.cfg.file.truth.stiffness;
            k.iter().sum::<f64>() / k.len() as f64
        };
        let k_now = self.plant.robot().stiffness.mean();
        let horizon = self.cfg.max_steps as f64 * agent_dt;
        let mut i = 0;
        let mut push = |x: f64| {
            if let Some(o) = out.get_mut(i) {
                // Smooth and one-to-one: nothing is lost at the bound.
                *o = (OBS_CLIP as f64 * (x / OBS_CLIP as f64).tanh()) as f32;
            }
            i += 1;
        };
        for j in 0..N {
            push(e[j] / POSE_SCALE);
        }
        for j in 0..N {
            push(ed[j] / RATE_SCALE);
        }
        for j in 0..N {
            push((ed[j] + g.lambda[j] * e[j]) / RATE_SCALE);
        }
        for j in 0..N {
            push(self.ctrl.rho[j].max(1e-30).ln() / 5.0);
        }
        for j in 0..M {
            push(tension[j] / TENSION_SCALE);
        }
        for j in 0..M {
            push(stretch[j] / STRETCH_SCALE);
        }
        P::push_reference(&next, &self.home, &mut push);
        push((k_now / k_file).log10());
        push(self.time() / horizon);
        if self.cfg.action_mode == ActionMode::Gains {
            for j in 0..5 {
                push(self.applied_action[j]);
            }
        }
    }

    /// Anchors, attachment points in the world (both `M x 3`, flat; planar
    /// `z = 0`) and tensions.
    pub fn frame(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let r = self.plant.robot();
        let k = r.kinematics(&self.state.pose);
        let anchors = r.anchors.iter().flat_map(point3::<P, N>).collect();
        let p = point3::<P, N>(&P::position(&self.state.pose));
        let pts = (0..M)
            .flat_map(|i| {
                let arm = point3::<P, N>(&k.arms[i]);
                [p[0] + arm[0], p[1] + arm[1], p[2] + arm[2]]
            })
            .collect();
        (
            anchors,
            pts,
            self.plant.tensions(&self.state).as_slice().to_vec(),
        )
    }

    /// `[pose, twist, q (M), qd (M)]`: spatial `[p (3), quat (4), v (3),
    /// omega_body (3), ...]`, planar `[x, y, phi, xd, yd, phid, ...]`.
    pub fn state_vec(&self) -> Vec<f64> {
        let s = &self.state;
        let mut v = Vec::with_capacity(13 + 2 * M);
        v.extend_from_slice(&P::coords(&s.pose)[..P::POSE_NAMES.len()]);
        v.extend_from_slice(s.twist.as_slice());
        v.extend_from_slice(s.q.as_slice());
        v.extend_from_slice(s.qd.as_slice());
        v
    }
}

/// Keep each axis's boundary-layer gain `(k + rho) / eps` of `g` inside
/// `[lo, hi]` times the defaults' (`d`): cap `k`, bound law (9) from below,
/// and cap the gain from above by widening the layer ([`LawGains::gain_cap`]).
fn bound_to_certified<const N: usize>(g: &mut LawGains<N>, d: &LawGains<N>, range: (f64, f64)) {
    for i in 0..N {
        let g0 = (d.k[i] + d.rho0[i]) / d.eps[i];
        // The planar mapping's k and lower edge; the upper edge as a cap on
        // the linear gain (the layer widens) rather than on rho, so that the
        // saturated force may still grow to k + rho_max.
        let (k, rho_min, _) =
            crate::certify::bound_axis(g.k[i], g.eps[i], g0, d.rho_min[i], d.rho_max[i], range);
        g.k[i] = k;
        g.rho_min[i] = rho_min;
        g.rho_max[i] = d.rho_max[i];
        g.gain_cap[i] = range.1 * g0;
    }
}

/// An env on any supported robot file (platform and cable count),
/// dispatched once per call.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub enum AnyRobotEnv {
    S7(SpatialEnv<7>),
    S8(SpatialEnv<8>),
    S9(SpatialEnv<9>),
    S10(SpatialEnv<10>),
    S11(SpatialEnv<11>),
    S12(SpatialEnv<12>),
    P4(PlanarFileEnv<4>),
    P5(PlanarFileEnv<5>),
    P6(PlanarFileEnv<6>),
    P7(PlanarFileEnv<7>),
    P8(PlanarFileEnv<8>),
}

/// `$body` with `$e` bound to the concrete env.
#[macro_export]
macro_rules! on_robot_env {
    ($env:expr, $e:ident => $body:expr) => {
        match $env {
            $crate::robot_env::AnyRobotEnv::S7($e) => $body,
            $crate::robot_env::AnyRobotEnv::S8($e) => $body,
            $crate::robot_env::AnyRobotEnv::S9($e) => $body,
            $crate::robot_env::AnyRobotEnv::S10($e) => $body,
            $crate::robot_env::AnyRobotEnv::S11($e) => $body,
            $crate::robot_env::AnyRobotEnv::S12($e) => $body,
            $crate::robot_env::AnyRobotEnv::P4($e) => $body,
            $crate::robot_env::AnyRobotEnv::P5($e) => $body,
            $crate::robot_env::AnyRobotEnv::P6($e) => $body,
            $crate::robot_env::AnyRobotEnv::P7($e) => $body,
            $crate::robot_env::AnyRobotEnv::P8($e) => $body,
        }
    };
}

impl AnyRobotEnv {
    pub fn new(cfg: RobotEnvConfig, seed: u64) -> Result<Self> {
        use AnyRobotEnv::*;
        Ok(match (cfg.file.kind, cfg.file.cables()) {
            (Kind::Spatial, 7) => S7(RobotEnv::new(cfg, seed)?),
            (Kind::Spatial, 8) => S8(RobotEnv::new(cfg, seed)?),
            (Kind::Spatial, 9) => S9(RobotEnv::new(cfg, seed)?),
            (Kind::Spatial, 10) => S10(RobotEnv::new(cfg, seed)?),
            (Kind::Spatial, 11) => S11(RobotEnv::new(cfg, seed)?),
            (Kind::Spatial, 12) => S12(RobotEnv::new(cfg, seed)?),
            (Kind::Planar, 4) => P4(RobotEnv::new(cfg, seed)?),
            (Kind::Planar, 5) => P5(RobotEnv::new(cfg, seed)?),
            (Kind::Planar, 6) => P6(RobotEnv::new(cfg, seed)?),
            (Kind::Planar, 7) => P7(RobotEnv::new(cfg, seed)?),
            (Kind::Planar, 8) => P8(RobotEnv::new(cfg, seed)?),
            _ => return Err(crate::robot_file::unsupported_cables(&cfg.file)),
        })
    }

    pub fn cfg(&self) -> &RobotEnvConfig {
        on_robot_env!(self, e => &e.cfg)
    }

    pub fn check_restored(&mut self) -> Result<()> {
        on_robot_env!(self, e => e.check_restored())
    }

    pub fn last_info(&self) -> &RobotStepInfo {
        on_robot_env!(self, e => e.last_info())
    }

    pub fn step(&mut self, a: &[f64]) -> RobotStepInfo {
        on_robot_env!(self, e => e.step(a))
    }

    pub fn episode_plant(&self) -> Vec<f64> {
        on_robot_env!(self, e => e.episode_plant())
    }

    /// Names of [`Self::episode_plant`]'s entries.
    pub fn plant_names(&self) -> &'static [&'static str] {
        match self.cfg().file.kind {
            Kind::Planar => PLANAR_PLANT_NAMES,
            Kind::Spatial => SPATIAL_PLANT_NAMES,
        }
    }

    /// The error axes (the twist's coordinates).
    pub fn axis_names(&self) -> &'static [&'static str] {
        match self.cfg().file.kind {
            Kind::Planar => &<Planar as Platform<3>>::AXIS_NAMES,
            Kind::Spatial => &<Spatial as Platform<6>>::AXIS_NAMES,
        }
    }

    pub fn applied_gains(&self) -> [f64; 5] {
        on_robot_env!(self, e => e.applied_gains())
    }

    pub fn steps(&self) -> u32 {
        on_robot_env!(self, e => e.steps())
    }

    pub fn time(&self) -> f64 {
        on_robot_env!(self, e => e.time())
    }

    pub fn frame(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        on_robot_env!(self, e => e.frame())
    }

    pub fn state_vec(&self) -> Vec<f64> {
        on_robot_env!(self, e => e.state_vec())
    }

    pub fn cables(&self) -> usize {
        self.cfg().file.cables()
    }

    /// `[c_v, c_w]` of the law's speed-dependent internal-force floor
    /// (zero without it).
    pub fn floor_rate(&self) -> [f64; 2] {
        on_robot_env!(self, e => e.ctrl.gains.floor_rate)
    }

    /// Reference positions (world; planar `z = 0`) at `times`, flat `n x 3`.
    pub fn reference_positions(&self, times: &[f64]) -> Vec<f64> {
        fn of<P: EnvPlatform<N>, const N: usize, const M: usize>(
            e: &RobotEnv<P, N, M>,
            times: &[f64],
        ) -> Vec<f64> {
            times
                .iter()
                .flat_map(|&t| point3::<P, N>(&P::position(&P::ref_pose(&e.reference_at(t)))))
                .collect()
        }
        on_robot_env!(self, e => of(e, times))
    }
}

/// Write one step info into a row of [`ROBOT_INFO_COLUMNS`].
pub fn robot_info_row(info: &RobotStepInfo, row: &mut [f64]) {
    crate::write_info_row!(info, row);
}

impl AgentEnv for AnyRobotEnv {
    type Options = RobotResetOptions;
    const INFO_WIDTH: usize = ROBOT_INFO_COLUMNS.len();
    fn obs_dim(&self) -> usize {
        self.cfg().obs_dim()
    }
    fn act_dim(&self) -> usize {
        self.cfg().act_dim()
    }
    fn periods_per_step(&self) -> u32 {
        self.cfg().periods_per_step
    }
    fn seed(&mut self, seed: u64) {
        on_robot_env!(self, e => e.seed(seed))
    }
    fn reset(&mut self, opts: &RobotResetOptions) -> Result<()> {
        on_robot_env!(self, e => e.reset(opts))
    }
    fn check_action(&self, a: &[f64]) -> Result<()> {
        on_robot_env!(self, e => e.check_action(a))
    }
    fn step_until(&mut self, a: &[f64], stop: &AtomicBool) -> ((f64, bool, bool), bool) {
        let (s, finished) = on_robot_env!(self, e => e.step_until(a, stop));
        ((s.reward, s.terminated, s.truncated), finished)
    }
    fn observe(&mut self, out: &mut [f32]) {
        on_robot_env!(self, e => e.observe(out))
    }
    fn info_row(&self, row: &mut [f64]) {
        robot_info_row(self.last_info(), row)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(mode: ActionMode, task: RobotTask) -> RobotEnvConfig {
        RobotEnvConfig::v1(RobotFile::shipped("ipanema2").unwrap(), mode, task).unwrap()
    }

    #[test]
    fn zero_gain_action_is_the_core_composite_run() {
        // The env's speed floor passed to the core run as its setting.
        let mut c = cfg(ActionMode::Gains, RobotTask::CaseS);
        c.randomize_plant = false;
        let mut env = SpatialEnv::<8>::new(c, 3).unwrap();
        let f = RobotFile::shipped("ipanema2").unwrap();
        let rate = env.ctrl.gains.floor_rate;
        assert!(rate[0] > 0.0);
        let set = [("ctrl.floor_rate".to_string(), rate.to_vec())];
        let run =
            crate::spatial_control::run_case_s(&f, "composite", 2.0, None, 0.0, &set, "min_norm")
                .unwrap();
        for k in 0..99 {
            env.step(&[0.0; 5]);
            let row = 20 * (k + 1);
            assert_eq!(
                env.state.pose.p.as_slice(),
                &run.pose()[7 * row..7 * row + 3],
                "step {k}"
            );
            assert_eq!(
                env.state.pose.quat.as_slice(),
                &run.pose()[7 * row + 3..7 * row + 7]
            );
            assert_eq!(env.state.q.as_slice(), &run.q()[8 * row..8 * row + 8]);
        }
    }

    #[test]
    fn a_step_that_overflows_ends_at_the_last_finite_state() {
        // A twist no plant reaches: the period's RK4 step overflows. The
        // episode ends there, its reward and observation finite.
        let mut env = SpatialEnv::<8>::new(cfg(ActionMode::Gains, RobotTask::CaseS), 3).unwrap();
        env.step(&[0.0; 5]);
        env.state.twist[0] = 1e300;
        let before = env.state;
        let info = env.step(&[0.0; 5]);
        assert!(info.terminated && info.termination == Termination::Diverged);
        assert!(info.reward.is_finite(), "{info:?}");
        assert!(env.state.is_finite() && env.state.twist == before.twist);
        let mut obs = vec![0f32; 64];
        env.observe(&mut obs);
        assert!(obs.iter().all(|v| v.is_finite()), "{obs:?}");
    }

    #[test]
    fn random_references_start_at_home_and_episodes_are_seeded() {
        let c = cfg(ActionMode::Gains, RobotTask::Random);
        let mut a = SpatialEnv::<8>::new(c.clone(), 7).unwrap();
        let mut b = SpatialEnv::<8>::new(c, 7).unwrap();
        let mut kinds = [0; 4];
        for _ in 0..12 {
            a.reset(&RobotResetOptions::default()).unwrap();
            b.reset(&RobotResetOptions::default()).unwrap();
            let r0 = a.reference_at(0.0);
            assert!((r0.pos - a.home()).norm() < 1e-12);
            assert_eq!(a.trajectory, b.trajectory);
            kinds[match a.trajectory {
                Path::Six(SpatialTrajectory::Circle { .. }) => 0,
                Path::Six(SpatialTrajectory::Lissajous { .. }) => 1,
                Path::Six(SpatialTrajectory::MinJerk { .. }) => 2,
                _ => 3,
            }] += 1;
            let sa = a.step(&[0.3, -0.2, 0.1, 0.5, -0.4]);
            let sb = b.step(&[0.3, -0.2, 0.1, 0.5, -0.4]);
            assert_eq!(sa.reward.to_bits(), sb.reward.to_bits());
        }
        assert!(kinds[0] > 0 && kinds[1] > 0 && kinds[2] > 0, "{kinds:?}");
    }

    #[test]
    fn random_references_stay_in_the_reach_the_floor_covers() {
        let mut env = SpatialEnv::<8>::new(cfg(ActionMode::Gains, RobotTask::Random), 3).unwrap();
        for _ in 0..60 {
            env.reset(&RobotResetOptions::default()).unwrap();
            for i in 0..=400 {
                let t = 20.0 * i as f64 / 400.0;
                let Path::Six(tr) = env.trajectory else {
                    panic!("{:?}", env.trajectory)
                };
                let (c, _, _) = tr.coords(t).unwrap();
                for j in 0..3 {
                    assert!(c[j].abs() <= REF_REACH[j] + 1e-12, "{:?}", env.trajectory);
                    assert!(
                        c[3 + j].abs() <= REF_TILT[j] + 1e-12,
                        "{:?}",
                        env.trajectory
                    );
                }
            }
        }
    }

    #[test]
    fn the_floor_rate_is_zero_without_frame_error_and_grows_with_it() {
        let file = crate::robot_file::RobotFile::shipped("ipanema2").unwrap();
        let (_, nominal) = file.spatial::<8>().unwrap();
        assert_eq!(fast_term_floor_rate(&nominal, (1.0, 1.0)), [0.0, 0.0]);
        let a = fast_term_floor_rate(&nominal, (1.0, 1.05));
        let b = fast_term_floor_rate(&nominal, (1.0, 1.1));
        assert!(
            a[0] > 0.0 && a[1] > 0.0 && b[0] > a[0] && b[1] > a[1],
            "{a:?} {b:?}"
        );
        // A scale below 1 counts as well as one above.
        assert!(fast_term_floor_rate(&nominal, (0.95, 1.0))[0] > 0.0);
        // The env puts it on the law's gains, or leaves the law alone.
        let env = SpatialEnv::<8>::new(cfg(ActionMode::Gains, RobotTask::Random), 1).unwrap();
        assert_eq!(env.ctrl.gains.floor_rate, b);
        let mut c = cfg(ActionMode::Gains, RobotTask::Random);
        c.set("env.fast_term_floor", &[0.0]).unwrap();
        assert_eq!(
            SpatialEnv::<8>::new(c, 1).unwrap().ctrl.gains.floor_rate,
            [0.0; 2]
        );
    }

    #[test]
    fn actions_outside_the_space_are_refused_and_sizes_follow_m() {
        let env = SpatialEnv::<8>::new(cfg(ActionMode::Residual, RobotTask::CaseS), 1).unwrap();
        assert_eq!(env.cfg.obs_dim(), 54);
        assert!(env.check_action(&[0.0; 6]).is_ok());
        assert!(env.check_action(&[0.0; 5]).is_err());
        assert!(env.check_action(&[0.0, 0.0, 1.5, 0.0, 0.0, 0.0]).is_err());
        assert!(env
            .check_action(&[f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0])
            .is_err());
        let e = cfg(ActionMode::Gains, RobotTask::CaseS);
        assert_eq!(e.obs_dim(), 59);
        let mut c = e.clone();
        c.set("env.certified", &[1.0]).unwrap();
        assert!(c.validate().is_ok());
        c.set("env.plant_range.mass", &[10.0, 14.0]).unwrap();
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("plant_ranges.mass"));
        c.set("env.certified", &[0.0]).unwrap();
        c.controller = Law::Ctc;
        assert!(c.validate().unwrap_err().to_string().contains("controller"));
    }

    #[test]
    fn a_restored_env_with_an_infinite_held_floor_is_refused() {
        let mut env = SpatialEnv::<8>::new(cfg(ActionMode::Gains, RobotTask::CaseS), 1).unwrap();
        env.check_restored().unwrap();
        for bad in [f64::INFINITY, f64::NAN] {
            let mut e = env.clone();
            e.ctrl.set_floor_prev(bad);
            let msg = e.check_restored().unwrap_err().to_string();
            assert!(
                msg.contains("'pickle'") && msg.contains("episode state"),
                "{msg}"
            );
        }
        env.ctrl.set_floor_prev(f64::NEG_INFINITY);
        env.check_restored().unwrap();
    }

    fn planar_six() -> RobotFile {
        RobotFile::parse(
            include_str!("../tests/robots/planar_six.toml"),
            "planar_six.toml",
        )
        .unwrap()
    }

    fn planar_cfg(mode: ActionMode, task: RobotTask) -> RobotEnvConfig {
        RobotEnvConfig::v1(planar_six(), mode, task).unwrap()
    }

    #[test]
    fn planar_zero_gain_action_is_the_core_law_run() {
        // Case B about the file's home on its own true plant, the env's speed
        // floor passed to the run as its setting.
        let mut c = planar_cfg(ActionMode::Gains, RobotTask::CaseB);
        c.randomize_plant = false;
        let mut env = PlanarFileEnv::<6>::new(c, 3).unwrap();
        let rate = env.ctrl.gains.floor_rate;
        // The true frame is about 4 % wider than the nominal one.
        assert!(rate[0] > 0.0 && rate[1] > 0.0, "{rate:?}");
        let set = [
            ("ctrl.floor_rate".to_string(), rate.to_vec()),
            ("ctrl.rho_min".to_string(), vec![1e-3]),
            ("ctrl.rho_max".to_string(), vec![5.0]),
        ];
        let path = Some(Path::Lifted(Trajectory::CaseB));
        let run = crate::law::run(
            &planar_six(),
            "composite",
            2.0,
            None,
            0.0,
            &set,
            "min_norm",
            path,
        )
        .unwrap();
        assert_eq!(run.substeps, env.substeps());
        for k in 0..99 {
            let info = env.step(&[0.0; 5]);
            assert!(!info.terminated, "step {k}: {:?}", info.termination);
            let row = 20 * (k + 1);
            assert_eq!(
                env.state.pose.as_slice(),
                &run.pose()[3 * row..3 * row + 3],
                "step {k}"
            );
            assert_eq!(env.state.q.as_slice(), &run.q()[6 * row..6 * row + 6]);
        }
    }

    #[test]
    fn planar_sizes_follow_the_robot_and_its_axes() {
        let g = planar_cfg(ActionMode::Gains, RobotTask::Random);
        assert_eq!((g.obs_dim(), g.act_dim()), (20 + 12 + 5, 5));
        let r = planar_cfg(ActionMode::Residual, RobotTask::Random);
        assert_eq!((r.obs_dim(), r.act_dim()), (32, 3));
        let mut env = PlanarFileEnv::<6>::new(r, 1).unwrap();
        let mut obs = vec![f32::NAN; 32];
        env.observe(&mut obs);
        assert!(obs.iter().all(|v| v.is_finite()));
        assert_eq!(env.episode_plant().len(), PLANAR_PLANT_NAMES.len());
        assert_eq!(env.state_vec().len(), 6 + 12);
        let (a, b, t) = env.frame();
        assert_eq!((a.len(), b.len(), t.len()), (18, 18, 6));
        assert!(a.iter().skip(2).step_by(3).all(|&z| z == 0.0));
        assert!(env.check_action(&[0.0; 3]).is_ok());
        assert!(env.check_action(&[0.0; 6]).is_err());
        // A residual along +x or -x moves the platform that way against the
        // same episode without one.
        let xs = [1.0, 0.0, -1.0].map(|ax| {
            let mut c = planar_cfg(ActionMode::Residual, RobotTask::Random);
            c.set("env.residual_scale", &[20.0, 20.0, 1.0]).unwrap();
            let mut e = PlanarFileEnv::<6>::new(c, 1).unwrap();
            for _ in 0..10 {
                assert!(!e.step(&[ax, 0.0, 0.0]).terminated);
            }
            e.state.pose[0]
        });
        assert!(xs[0] > xs[1] && xs[1] > xs[2], "{xs:?}");
    }

    #[test]
    fn planar_random_references_start_at_home_inside_the_box_and_are_seeded() {
        let c = planar_cfg(ActionMode::Gains, RobotTask::Random);
        let mut a = PlanarFileEnv::<6>::new(c.clone(), 5).unwrap();
        let mut b = PlanarFileEnv::<6>::new(c, 5).unwrap();
        let mut kinds = [0; 4];
        for _ in 0..24 {
            a.reset(&RobotResetOptions::default()).unwrap();
            b.reset(&RobotResetOptions::default()).unwrap();
            assert_eq!(a.trajectory, b.trajectory);
            let h = a.home();
            let r0 = a.reference_at(0.0);
            assert!((r0.pos - PlanarPose::new(h.x, h.y, 0.0)).norm() < 1e-12);
            let Path::Lifted(tr) = a.trajectory else {
                panic!("{:?}", a.trajectory)
            };
            kinds[match tr {
                Trajectory::Circle { .. } => 0,
                Trajectory::Lissajous { .. } => 1,
                Trajectory::MinJerk { .. } => 2,
                _ => 3,
            }] += 1;
            // Inside the reach the floor covers, and the margin inside the box.
            let (lo, hi) = Planar::bounds(&a.plant.robot().anchors);
            let margin = <Planar as EnvPlatform<3>>::REF_BOX_MARGIN;
            for i in 0..=200 {
                let r = a.reference_at(20.0 * i as f64 / 200.0);
                assert!((r.pos[0] - h.x).abs() <= PLANAR_REF_REACH[0] + 1e-12);
                assert!((r.pos[1] - h.y).abs() <= PLANAR_REF_REACH[1] + 1e-12);
                assert!(r.pos[2].abs() <= PLANAR_REF_TILT + 1e-12);
                for j in 0..2 {
                    assert!(r.pos[j] > lo[j] + margin && r.pos[j] < hi[j] - margin);
                }
            }
            let sa = a.step(&[0.3, -0.2, 0.1, 0.5, -0.4]);
            let sb = b.step(&[0.3, -0.2, 0.1, 0.5, -0.4]);
            assert_eq!(sa.reward.to_bits(), sb.reward.to_bits());
            assert_eq!(sa.mse[2], 0.0);
        }
        assert!(kinds[0] > 0 && kinds[1] > 0 && kinds[2] > 0, "{kinds:?}");
    }

    #[test]
    fn planar_settings_that_do_not_apply_are_refused_by_name() {
        let msg = |c: RobotEnvConfig| c.validate().unwrap_err().to_string();
        assert!(msg(planar_cfg(ActionMode::Gains, RobotTask::CaseS)).contains("'task'"));
        assert!(msg(cfg(ActionMode::Gains, RobotTask::CaseA)).contains("'task'"));
        let mut c = planar_cfg(ActionMode::Gains, RobotTask::Random);
        c.set("env.certified", &[1.0]).unwrap();
        assert!(msg(c).contains("certified"));
        let mut c = planar_cfg(ActionMode::Residual, RobotTask::Random);
        assert!(c.set("env.residual_scale", &[1.0; 6]).is_err());
        c.set("env.residual_scale", &[2.0, 2.0, 0.5]).unwrap();
        assert!(c.validate().is_ok());
        // A six-coordinate reference or Case S in the options is refused,
        // and the refused reset leaves the env as it was.
        let mut env = PlanarFileEnv::<6>::new(c.clone(), 2).unwrap();
        let mut twin = PlanarFileEnv::<6>::new(c, 2).unwrap();
        let before = env.trajectory;
        for opts in [
            RobotResetOptions {
                trajectory: Some(Path::Six(SpatialTrajectory::CaseS)),
                ..Default::default()
            },
            RobotResetOptions {
                task: Some(RobotTask::CaseS),
                ..Default::default()
            },
        ] {
            let e = env.reset(&opts).unwrap_err().to_string();
            assert!(e.contains("options."), "{e}");
            assert_eq!(env.trajectory, before);
        }
        // The random stream too: the next episodes are the twin's.
        for _ in 0..3 {
            env.reset(&RobotResetOptions::default()).unwrap();
            twin.reset(&RobotResetOptions::default()).unwrap();
            assert_eq!(env.trajectory, twin.trajectory);
            assert_eq!(env.episode_plant(), twin.episode_plant());
        }
    }
}
