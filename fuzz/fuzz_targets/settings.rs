//! Any parameter name and values on the planar core and on the spatial
//! robot: accepted (then a short run gives finite numbers or a reported
//! divergence) or refused with a typed error, never a panic.
#![no_main]

use _core::control::ControllerKind;
use _core::params::{SimConfig, PARAMETER_NAMES};
use _core::robot_file::{RobotFile, SPATIAL_SETTING_NAMES};
use _core::sim::Simulation;
use _core::trajectory::Trajectory;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.len() < 2 {
        return;
    }
    let (pick, rest) = (data[0] as usize, &data[1..]);
    let values: Vec<f64> = rest
        .chunks_exact(8)
        .take(24)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let planar = PARAMETER_NAMES[pick % PARAMETER_NAMES.len()];
    let mut cfg = SimConfig::paper(1e4);
    if cfg.set(planar, &values).is_ok() && cfg.validate().is_ok() {
        let traj = Trajectory::from_name("case_b", &|_| None).unwrap();
        if let Ok(mut sim) = Simulation::new(cfg, ControllerKind::Composite, traj) {
            if let Ok(rec) = sim.run(0.02) {
                if rec.diverged.is_none() {
                    assert!(sim.state.pose.iter().all(|v| v.is_finite()));
                }
            }
        }
    }
    let spatial = SPATIAL_SETTING_NAMES[pick % SPATIAL_SETTING_NAMES.len()];
    let file = RobotFile::shipped("ipanema2").unwrap();
    let settings = [(spatial.to_string(), values)];
    if let Ok(run) = _core::spatial_control::run_case_s(
        &file,
        "composite",
        0.02,
        None,
        0.0,
        &settings,
        "min_norm",
    ) {
        if run.diverged.is_none() {
            assert!(run.pose().iter().all(|v| v.is_finite()));
        }
    }
});
