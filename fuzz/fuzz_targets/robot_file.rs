//! Any bytes as a robot file: an error or a robot, never a panic; a robot
//! that parses runs a short open-loop run and, if spatial, a short Case S
//! run to finite numbers or a reported divergence.
#![no_main]

use _core::robot_file::{Kind, RobotFile};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(file) = RobotFile::parse(text, "fuzz.toml") else {
        return;
    };
    let m = file.cables();
    let torques = vec![0.0; 20 * m];
    if let Ok(run) = _core::open_loop::run(&file, &torques, 1e-3, 0.0) {
        if run.diverged.is_none() {
            assert!(run.pose().iter().all(|v| v.is_finite()));
        }
    }
    if file.kind == Kind::Spatial {
        if let Ok(run) =
            _core::spatial_control::run_case_s(&file, "composite", 0.05, None, 0.0, &[], "min_norm")
        {
            if run.diverged.is_none() {
                assert!(run.pose().iter().chain(run.tension()).all(|v| v.is_finite()));
            }
        }
    }
});
