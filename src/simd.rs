//! Run-time choice of wider vector instructions (AVX2) for the hot loops:
//! the plant's derivative, the law's update and the tension distribution
//! are compiled twice, for the baseline x86-64 and for AVX2 with FMA, and
//! the CPU picks. Results are bit-identical either way: Rust never fuses a
//! multiply and an add, nor reorders floating-point operations, so the wider
//! registers change how many operations run at once, not their results
//! (tested: [`set_enabled`]).

use std::sync::atomic::{AtomicU8, Ordering};

/// 0: not yet detected; 1: baseline; 2: AVX2 and FMA.
static MODE: AtomicU8 = AtomicU8::new(0);

/// Whether the AVX2 copies run: the CPU has AVX2 and FMA, and
/// [`set_enabled`] has not turned them off.
#[inline]
pub fn avx2() -> bool {
    match MODE.load(Ordering::Relaxed) {
        2 => true,
        1 => false,
        _ => detect(),
    }
}

/// Whether the AVX2 copies run for a platform of `N` degrees of freedom:
/// the spatial ones only. Measured (`cargo bench --bench micro`, best of 6
/// runs each): a 20 s Case S run takes about a quarter less, but the planar
/// controller's update ran slower in its AVX2 copy (about 300 against 250 ns;
/// its 3 x 4 matrices are too small to gain), so the planar instances keep
/// the baseline code.
#[inline]
pub fn wide<const N: usize>() -> bool {
    N >= 6 && avx2()
}

#[cold]
fn detect() -> bool {
    #[cfg(target_arch = "x86_64")]
    let on =
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
    #[cfg(not(target_arch = "x86_64"))]
    let on = false;
    // Only "not yet detected" is replaced: a `set_enabled(false)` made
    // meanwhile stands.
    let _ = MODE.compare_exchange(
        0,
        if on { 2 } else { 1 },
        Ordering::Relaxed,
        Ordering::Relaxed,
    );
    MODE.load(Ordering::Relaxed) == 2
}

/// Allow the AVX2 copies where the CPU has them (`true`, the default) or
/// run the baseline ones (`false`), process-wide: for comparing the two.
pub fn set_enabled(enabled: bool) {
    MODE.store(if enabled { 0 } else { 1 }, Ordering::Relaxed);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_avx2_copies_give_the_baseline_results_to_the_bit() {
        // Case S on the IPAnema 2 under every law and both of its tension
        // methods, the paper's robot file under its own step, and env
        // episodes on the IPAnema 2: every recorded number equal, whichever
        // copies ran.
        let runs = |enabled: bool| {
            set_enabled(enabled);
            if !enabled {
                assert!(!avx2(), "set_enabled(false) left the AVX2 copies on");
            }
            let mut out = Vec::new();
            for (robot, methods) in [
                ("ipanema2", &["min_norm", "closed_form"][..]),
                ("kntu_planar", &["null_shift"][..]),
            ] {
                let f = crate::robot_file::RobotFile::shipped(robot).unwrap();
                let traj = (robot == "kntu_planar").then_some(crate::law::Path::Lifted(
                    crate::trajectory::Trajectory::CaseB,
                ));
                for law in crate::law::LAW_NAMES.split(", ") {
                    for m in methods {
                        let r = crate::law::run(&f, law, 4.0, None, 0.0, &[], m, traj).unwrap();
                        for v in [r.pose(), r.q(), r.tension(), r.u(), r.rho()] {
                            out.extend(v.iter().map(|x| x.to_bits()));
                        }
                    }
                }
            }
            // The env on the IPAnema 2: its step has an AVX2 copy of its own.
            use crate::batch::AgentEnv;
            for mode in [
                crate::env::ActionMode::Gains,
                crate::env::ActionMode::Residual,
            ] {
                let f = crate::robot_file::RobotFile::shipped("ipanema2").unwrap();
                let task = crate::robot_env::RobotTask::Random;
                let cfg = crate::robot_env::RobotEnvConfig::v1(f, mode, task).unwrap();
                let mut env = crate::robot_env::AnyRobotEnv::new(cfg, 5).unwrap();
                let mut obs = vec![0f32; env.obs_dim()];
                let a: Vec<f64> = (0..env.act_dim()).map(|i| 0.3 - 0.2 * i as f64).collect();
                AgentEnv::reset(&mut env, &Default::default()).unwrap();
                for _ in 0..100 {
                    let info = env.step(&a);
                    AgentEnv::observe(&mut env, &mut obs);
                    out.extend(obs.iter().map(|x| u64::from(x.to_bits())));
                    out.extend([info.reward, info.min_tension].map(f64::to_bits));
                    if info.terminated || info.truncated {
                        AgentEnv::reset(&mut env, &Default::default()).unwrap();
                    }
                }
            }
            out
        };
        let wide = runs(true);
        let base = runs(false);
        // Still off after the runs: their detections did not overwrite it.
        assert!(!avx2());
        set_enabled(true);
        if !avx2() {
            eprintln!("this CPU has no AVX2 and FMA: both passes ran the baseline copies");
        }
        assert!(wide.len() > 100_000);
        let first = wide.iter().zip(&base).position(|(a, b)| a != b);
        assert_eq!(first, None, "AVX2 {}", avx2());
        assert_eq!(wide.len(), base.len());
    }
}
