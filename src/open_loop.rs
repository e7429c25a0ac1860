//! Open-loop runs of any robot file: hold a schedule of drum torques (one row
//! of `m` torques per control period) from rest at the home pose, balanced
//! there with the minimum-norm tensions of at least `t_min`. This is how a
//! plant is checked against another simulator.

use nalgebra::SVector;

use crate::error::{CdprError, Result};
use crate::plant::{self, Plant, State};
use crate::platform::Platform;
use crate::record::{Record, Recorder};
use crate::robot_file::RobotFile;
use crate::sim::{AUTO_H_OMEGA, MAX_RECORDED_PERIODS, MAX_SUBSTEPS};

/// One sample per control period, from `t = 0` (the initial state) to the end.
#[derive(Debug, Clone)]
pub struct OpenLoopRun {
    pub pose_names: &'static [&'static str],
    pub cables: usize,
    /// The recorded columns, blocks in the order of [`OpenLoopRun::BLOCKS`]
    /// (one buffer; [`crate::record`] says why).
    pub record: Record<4>,
    /// The torques that hold the initial state (N m): what a schedule adds to.
    pub holding: Vec<f64>,
    /// RK4 steps per control period.
    pub substeps: usize,
    /// Why the run stopped early, if it did (`non_finite`, `left_workspace`,
    /// `rotation_beyond_pi_over_2`).
    pub diverged: Option<&'static str>,
}

/// Checked run settings.
fn check(
    file: &RobotFile,
    torques: &[f64],
    control_dt: f64,
    dt: f64,
) -> Result<(usize, Option<usize>)> {
    let m = file.cables();
    if torques.is_empty() || !torques.len().is_multiple_of(m) {
        return Err(CdprError::invalid(
            "torques",
            format!(
                "expected rows of {m} torques (one per cable of {}), got {} values",
                file.name,
                torques.len()
            ),
        ));
    }
    if let Some(i) = torques.iter().position(|v| !v.is_finite()) {
        return Err(CdprError::invalid(
            "torques",
            format!("row {}, cable {} is {:?}", i / m, i % m + 1, torques[i]),
        ));
    }
    let rows = torques.len() / m;
    if rows >= MAX_RECORDED_PERIODS {
        return Err(CdprError::invalid(
            "torques",
            format!(
                "{rows} rows; at most {} are recorded",
                MAX_RECORDED_PERIODS - 1
            ),
        ));
    }
    if !(control_dt > 0.0 && control_dt <= 1.0) {
        return Err(CdprError::invalid(
            "control_dt",
            format!("must be in (0, 1] s, got {control_dt:?}"),
        ));
    }
    if !(dt >= 0.0 && dt.is_finite()) {
        return Err(CdprError::invalid(
            "dt",
            format!("must be >= 0 (0: automatic), got {dt:?}"),
        ));
    }
    let fixed = (dt > 0.0).then(|| ((control_dt / dt).round() as usize).max(1));
    Ok((rows, fixed))
}

/// RK4 steps per control period: `fixed`, or from the stiffest mode `omega`
/// (`h omega <= AUTO_H_OMEGA`, as the planar core chooses), at most
/// `MAX_SUBSTEPS`.
pub(crate) fn substeps(fixed: Option<usize>, omega: f64, control_dt: f64) -> Result<usize> {
    let n = fixed.unwrap_or_else(|| ((control_dt * omega / AUTO_H_OMEGA).ceil() as usize).max(1));
    if n > MAX_SUBSTEPS {
        return Err(CdprError::invalid(
            if fixed.is_some() { "dt" } else { "stiffness" },
            format!("needs {n} RK4 steps per control period (at most {MAX_SUBSTEPS})"),
        ));
    }
    Ok(n)
}

/// Run `torques` (row-major, `rows x m`) on the robot's true plant. `dt = 0`
/// picks the RK4 step from the stiffest cable mode at the start
/// (`h omega_max <= 0.5`, as the planar core does).
pub fn run(file: &RobotFile, torques: &[f64], control_dt: f64, dt: f64) -> Result<OpenLoopRun> {
    let (rows, fixed) = check(file, torques, control_dt, dt)?;
    crate::with_robot!(file, run_robot(file, torques, rows, control_dt, fixed))
}

impl OpenLoopRun {
    crate::record::record_blocks! {
        /// Time (s), `rows()`.
        t,
        /// `rows() x pose_names.len()`.
        pose,
        /// Drum angles, `rows() x cables` (rad).
        q,
        /// Tensions, `rows() x cables` (N).
        tension,
    }
}

fn run_robot<P: Platform<N>, const N: usize, const M: usize>(
    file: &RobotFile,
    torques: &[f64],
    rows: usize,
    control_dt: f64,
    fixed: Option<usize>,
) -> Result<OpenLoopRun> {
    let (truth, _) = file.robots::<P, N, M>()?;
    let plant = Plant::new(truth)?;
    let (mut s, hold) = plant.equilibrium(&P::pose_at(&truth.home), file.pretension())?;
    let n = substeps(fixed, plant.stiffest_mode(&s), control_dt)?;
    let h = control_dt / n as f64;
    let coords = P::POSE_NAMES.len();
    let mut rec = Recorder::new(rows + 1, [1, coords, M, M])
        .ok_or_else(|| crate::record::no_room("torques", format!("{} rows", rows + 1)))?;
    let mut record = |t: f64, s: &State<P, N, M>| {
        let pose = P::coords(&s.pose);
        rec.push([
            &[t],
            &pose[..coords],
            s.q.as_slice(),
            plant.tensions(s).as_slice(),
        ]);
    };
    record(0.0, &s);
    let mut diverged = None;
    for (k, row) in torques.chunks_exact(M).enumerate() {
        let u = SVector::<f64, M>::from_column_slice(row);
        for j in 0..n {
            s = plant::rk4_step(&plant, k as f64 * control_dt + j as f64 * h, &s, &u, h);
        }
        diverged = plant.divergence(&s);
        if diverged.is_some() {
            break;
        }
        record((k + 1) as f64 * control_dt, &s);
    }
    Ok(OpenLoopRun {
        pose_names: P::POSE_NAMES,
        cables: M,
        record: rec.finish(),
        holding: hold.as_slice().to_vec(),
        substeps: n,
        diverged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holding_torques_keep_both_robots_at_rest() {
        for name in ["kntu_planar", "ipanema2"] {
            let f = RobotFile::shipped(name).unwrap();
            let m = f.cables();
            let probe = run(&f, &vec![0.0; m], 1e-3, 0.0).unwrap();
            let sched: Vec<f64> = (0..200).flat_map(|_| probe.holding.clone()).collect();
            let r = run(&f, &sched, 1e-3, 0.0).unwrap();
            assert_eq!(r.rows(), 201, "{name}");
            assert!(r.diverged.is_none());
            let w = r.pose_names.len();
            let drift = r.pose()[200 * w..]
                .iter()
                .zip(&r.pose()[..w])
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            // The spatial home is unstable open loop: round-off grows at 1.4/s.
            assert!(drift < 1e-9, "{name}: {drift}");
        }
    }

    #[test]
    fn bad_schedules_are_refused_by_name() {
        let f = RobotFile::shipped("ipanema2").unwrap();
        for (t, what) in [
            (vec![0.0; 7], "rows of 8"),
            (vec![], "rows of 8"),
            ([vec![0.0; 7], vec![f64::NAN]].concat(), "row 0, cable 8"),
        ] {
            let e = run(&f, &t, 1e-3, 0.0).unwrap_err().to_string();
            assert!(e.contains("torques") && e.contains(what), "{e}");
        }
        assert!(run(&f, &[0.0; 8], 0.0, 0.0)
            .unwrap_err()
            .to_string()
            .contains("control_dt"));
        assert!(run(&f, &[0.0; 8], 1e-3, -1.0)
            .unwrap_err()
            .to_string()
            .contains("dt"));
    }

    #[test]
    fn released_torques_let_the_platform_fall_and_stop_the_run() {
        let f = RobotFile::shipped("ipanema2").unwrap();
        let r = run(&f, &vec![0.0; 8 * 3000], 1e-3, 0.0).unwrap();
        // Zero torque: the drums spin free, the cables pay out, the platform drops.
        assert!(r.diverged.is_some(), "{:?}", r.diverged);
        assert!(r.rows() < 3001);
        // Its record, moved together when it stopped, is the same as that of
        // a run of the periods it completed (every block, every number).
        let head = run(&f, &vec![0.0; 8 * (r.rows() - 1)], 1e-3, 0.0).unwrap();
        assert_eq!(head.rows(), r.rows());
        for (a, b) in [
            (r.t(), head.t()),
            (r.pose(), head.pose()),
            (r.q(), head.q()),
            (r.tension(), head.tension()),
        ] {
            assert_eq!(a, b);
        }
        assert_eq!(r.pose().len(), 7 * r.rows());
    }
}
