//! Rust-side micro-benchmarks (no external harness): the plant derivative, the
//! controller update, one control period, and one batched step; the same
//! pieces of a Case S period on the IPAnema 2.
//! `cargo bench --bench micro`

use _core::batch::{Autoreset, BatchEnv, StepBuffers, INFO_COLUMNS};
use _core::control::{ControllerKind, PlanarController};
use _core::dynamics::Plant;
use _core::env::{ActionMode, EnvConfig, ResetOptions, Task};
use _core::geometry::Pose;
use _core::params::SimConfig;
use _core::sim::{initial_state, Simulation};
use _core::trajectory::Trajectory;
use std::hint::black_box;
use std::time::Instant;

fn time<F: FnMut()>(name: &str, per: &str, iters: usize, mut f: F) -> f64 {
    // `cargo bench --bench micro -- WORD` runs only the benchmarks naming WORD.
    if let Some(filter) = std::env::args().skip(1).find(|a| !a.starts_with('-')) {
        if !name.contains(&filter) {
            return f64::NAN;
        }
    }
    // `MICRO_ONCE=1`: one pass of `iters` calls, untimed, for a profiler
    // that counts instructions.
    if std::env::var_os("MICRO_ONCE").is_some() {
        for _ in 0..iters {
            f();
        }
        println!("{name:<44} ran {iters} times");
        return f64::NAN;
    }
    for _ in 0..iters / 10 + 1 {
        f();
    }
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t0 = Instant::now();
        for _ in 0..iters {
            f();
        }
        best = best.min(t0.elapsed().as_secs_f64() / iters as f64);
    }
    println!("{name:<44} {:>10.1} ns/{per}", best * 1e9);
    best
}

fn main() {
    let c = SimConfig::paper(10000.0);
    let plant = Plant::from_config(&c.plant, &c.cable, &c.extras).unwrap();
    let (mut s, u) = initial_state(&plant, 20.0).unwrap();
    s.pose += Pose::new(0.01, -0.02, 0.03);
    time("plant derivative", "call", 2_000_000, || {
        black_box(plant.derivative(0.0, black_box(&s), black_box(&u)));
    });
    let mut ctrl = PlanarController::new(ControllerKind::Composite, &c.model, c.gains);
    let r = Trajectory::CaseB.eval(3.0);
    time("composite controller update", "call", 1_000_000, || {
        black_box(ctrl.update(black_box(&s), black_box(&r), 1e-3));
    });
    for (label, dt) in [("paper dt = 0.1 ms", 1e-4), ("auto dt", 0.0)] {
        let mut cfg = c;
        cfg.set("sim.dt", &[dt]).unwrap();
        let mut sim = Simulation::new(cfg, ControllerKind::Composite, Trajectory::CaseB).unwrap();
        time(
            &format!("one control period, Case B ({label})"),
            "period",
            200_000,
            || {
                black_box(sim.step());
            },
        );
    }
    spatial();
    for n in [1usize, 64, 1024] {
        let cfg = EnvConfig::paper(ActionMode::Gains, Task::CaseB);
        let seeds: Vec<u64> = (0..n as u64).collect();
        let mut b = BatchEnv::new(cfg, &seeds, Autoreset::NextStep, 0).unwrap();
        let (d, a) = b.dims();
        let mut obs = vec![0f32; n * d];
        b.reset(&ResetOptions::default(), &mut obs).unwrap();
        let mut fin = vec![0f32; n * d];
        let (mut rew, mut te, mut tr, mut has) =
            (vec![0.0; n], vec![false; n], vec![false; n], vec![false; n]);
        let mut info = vec![0.0; n * INFO_COLUMNS.len()];
        let act = vec![0.0; n * a];
        let per = time(
            &format!("batched env step, N = {n}"),
            "batch",
            (2000 / n).max(3),
            || {
                b.step(
                    &act,
                    StepBuffers {
                        obs: &mut obs,
                        reward: &mut rew,
                        terminated: &mut te,
                        truncated: &mut tr,
                        info: &mut info,
                        final_obs: &mut fin,
                        has_final: &mut has,
                    },
                )
                .unwrap();
            },
        );
        if per.is_finite() {
            println!(
                "{:<44} {:>10.0} control periods/s",
                "",
                n as f64 * 20.0 / per
            );
        }
    }
}

/// A Case S period on the IPAnema 2 (8 cables), piece by piece: the plant's
/// derivative, its RK4 step, and the composite law with its tension
/// distribution (warm-started, as in a run).
fn spatial() {
    use _core::law::Tracking;
    use _core::platform::{Platform, Spatial};
    use _core::spatial::SpatialPlant;
    use _core::spatial_control::{case_s, SpatialComposite, SpatialGains, SpatialLaw};
    let (truth, nominal) = _core::robot_file::ipanema2();
    let plant = SpatialPlant::new(truth).unwrap();
    let (s, u) = plant
        .equilibrium(&Spatial::pose_at(&truth.home), 20.0)
        .unwrap();
    time(
        "spatial plant derivative (8 cables)",
        "call",
        1_000_000,
        || {
            black_box(plant.derivative(0.0, black_box(&s), black_box(&u)));
        },
    );
    time("spatial RK4 step (8 cables)", "step", 300_000, || {
        black_box(_core::plant::rk4_step(&plant, 0.0, black_box(&s), &u, 1e-3));
    });
    let mut law = SpatialComposite::<8>::new(
        nominal,
        SpatialGains::ipanema2(),
        SpatialLaw::Adaptive { fast_term: true },
        20.0,
        2000.0,
    );
    let r = case_s(3.0, &truth.home);
    time(
        "spatial composite update (8 cables)",
        "call",
        300_000,
        || {
            black_box(law.update(black_box(&s), black_box(&r), 1e-3));
        },
    );
    let k = nominal.kinematics(&s.pose);
    time(
        "spatial kinematics and Jdot (8 cables)",
        "call",
        1_000_000,
        || {
            let k = nominal.kinematics(black_box(&s.pose));
            black_box(k.jac_dot(black_box(&s.twist)));
        },
    );
    let w = k.jac.transpose();
    let f = -truth.gravity_wrench();
    let (lo, hi) = (
        nalgebra::SVector::<f64, 8>::repeat(20.0),
        nalgebra::SVector::<f64, 8>::repeat(2000.0),
    );
    let mut hint = _core::tension::ActiveSet::default();
    time(
        "spatial tension distribution, warm (8 cables)",
        "call",
        1_000_000,
        || {
            black_box(
                _core::tension::min_norm_warm(black_box(&w), black_box(&f), &lo, &hi, &mut hint)
                    .ok(),
            );
        },
    );
    let file = _core::robot_file::RobotFile::shipped("ipanema2").unwrap();
    time("spatial Case S run, 20 s, composite", "run", 10, || {
        black_box(
            _core::law::run(&file, "composite", 20.0, None, 0.0, &[], "min_norm", None).unwrap(),
        );
    });
    time("spatial tracking errors", "call", 1_000_000, || {
        black_box(Spatial::errors(
            black_box(&s.pose),
            &s.twist,
            &k.rot,
            &r,
            &SpatialGains::ipanema2().lambda,
        ));
    });
}
