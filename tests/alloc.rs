//! No heap allocation per batched step once the envs are built and reset,
//! autoresets included (a counting global allocator).

use _core::batch::{Autoreset, BatchEnv, OwnedBuffers};
use _core::env::{ActionMode, EnvConfig, ResetOptions, Task};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_per_step(n: usize, threads: usize, mode: Autoreset) -> usize {
    let mut cfg = EnvConfig::paper(ActionMode::Gains, Task::Random);
    cfg.randomize_plant = true;
    cfg.max_steps = 5; // several autoresets inside the measured steps
    let seeds: Vec<u64> = (0..n as u64).collect();
    let mut b = BatchEnv::new(cfg, &seeds, mode, threads).unwrap();
    let (d, a) = b.dims();
    let mut out = OwnedBuffers::new(n, d);
    b.reset(&ResetOptions::default(), &mut out.obs).unwrap();
    let act = vec![0.25; n * a];
    let mut step = |b: &mut BatchEnv| b.step(&act, out.views()).unwrap();
    // Warm up: the pool's threads and their thread-locals start lazily.
    for _ in 0..3 {
        step(&mut b);
    }
    let before = ALLOCS.load(Ordering::SeqCst);
    for _ in 0..30 {
        step(&mut b);
    }
    (ALLOCS.load(Ordering::SeqCst) - before) / 30
}

#[test]
fn batched_steps_do_not_allocate() {
    assert_eq!(allocations_per_step(3, 1, Autoreset::NextStep), 0);
    assert_eq!(allocations_per_step(16, 1, Autoreset::SameStep), 0);
    assert_eq!(allocations_per_step(16, 2, Autoreset::NextStep), 0);
    // In the same test: the counter is global and tests run in parallel.
    let spatial = _core::robot_file::RobotFile::shipped("ipanema2").unwrap();
    assert_eq!(
        robot_allocations_per_step(&spatial, 3, 1, Autoreset::NextStep),
        0
    );
    assert_eq!(
        robot_allocations_per_step(&spatial, 16, 2, Autoreset::NextStep),
        0
    );
    assert_eq!(
        robot_allocations_per_step(&spatial, 16, 1, Autoreset::SameStep),
        0
    );
    let text = include_str!("robots/planar_six.toml");
    let planar = _core::robot_file::RobotFile::parse(text, "planar_six.toml").unwrap();
    assert_eq!(
        robot_allocations_per_step(&planar, 16, 2, Autoreset::NextStep),
        0
    );
    // The residual action mode, and Pott's closed-form distribution.
    let residual = robot_config(&spatial, ActionMode::Residual);
    assert_eq!(allocations_of(residual, 16, 2), 0);
    let mut closed = robot_config(&spatial, ActionMode::Gains);
    closed.tension_method = _core::tension::TensionMethod::ClosedForm;
    assert_eq!(allocations_of(closed, 16, 2), 0);
    // Twelve cables: redundancy six, past the enumeration, so the dual
    // active-set method distributes the tensions.
    let twelve = twelve_cables(&spatial);
    assert_eq!(twelve.cables(), 12);
    assert_eq!(
        robot_allocations_per_step(&twelve, 16, 2, Autoreset::NextStep),
        0
    );
}

/// The IPAnema 2 with four cables more (two upper ones at the middle of the
/// long edges, two lower ones at the middle of the short edges), as
/// `tests/test_spatial.py` builds it.
fn twelve_cables(ipanema2: &_core::robot_file::RobotFile) -> _core::robot_file::RobotFile {
    let src = include_str!("../cdpr_env/robots/ipanema2.toml");
    let add = |t: String, last: &str, extra: &str| {
        let from = format!("{last},\n]");
        assert!(t.contains(&from), "{last} not in the file");
        t.replace(&from, &format!("{last},\n{extra}\n]"))
    };
    let t = add(
        src.to_string(),
        "[-4.0, -3.0, 1.0]",
        "[0.0, 3.0, 5.0], [0.0, -3.0, 5.0], [4.0, 0.0, 1.0], [-4.0, 0.0, 1.0],",
    );
    let t = add(
        t,
        "[-4.2, -3.15, 1.0]",
        "[0.0, 3.15, 5.0], [0.0, -3.15, 5.0], [4.2, 0.0, 1.0], [-4.2, 0.0, 1.0],",
    );
    let t = add(
        t,
        "[-0.75, -0.10,   0.25]",
        "[0.0, 0.125, -0.25], [0.0, -0.125, -0.25], [0.75, 0.0, 0.25], [-0.75, 0.0, 0.25],",
    );
    let f = _core::robot_file::RobotFile::parse(&t, "twelve.toml").unwrap();
    assert_eq!(f.kind, ipanema2.kind);
    f
}

fn robot_config(
    file: &_core::robot_file::RobotFile,
    mode: ActionMode,
) -> _core::robot_env::RobotEnvConfig {
    use _core::robot_env::{RobotEnvConfig, RobotTask};
    let mut cfg = RobotEnvConfig::v1(file.clone(), mode, RobotTask::Random).unwrap();
    cfg.max_steps = 5; // several autoresets inside the measured steps
    cfg
}

fn robot_allocations_per_step(
    file: &_core::robot_file::RobotFile,
    n: usize,
    threads: usize,
    mode: Autoreset,
) -> usize {
    robot_allocations(robot_config(file, ActionMode::Gains), n, threads, mode)
}

fn allocations_of(cfg: _core::robot_env::RobotEnvConfig, n: usize, threads: usize) -> usize {
    robot_allocations(cfg, n, threads, Autoreset::NextStep)
}

fn robot_allocations(
    cfg: _core::robot_env::RobotEnvConfig,
    n: usize,
    threads: usize,
    mode: Autoreset,
) -> usize {
    use _core::robot_env::{AnyRobotEnv, RobotResetOptions};
    let envs = (0..n as u64)
        .map(|s| AnyRobotEnv::new(cfg.clone(), s).unwrap())
        .collect();
    let mut b = BatchEnv::from_envs(envs, mode, threads).unwrap();
    let (d, a) = b.dims();
    let mut out = OwnedBuffers::with_info(n, d, _core::robot_env::ROBOT_INFO_COLUMNS.len());
    b.reset(&RobotResetOptions::default(), &mut out.obs)
        .unwrap();
    let act = vec![0.25; n * a];
    for _ in 0..3 {
        b.step(&act, out.views()).unwrap();
    }
    let before = ALLOCS.load(Ordering::SeqCst);
    for _ in 0..30 {
        b.step(&act, out.views()).unwrap();
    }
    // Every allocation counts: 30 steps with six autoresets per env.
    ALLOCS.load(Ordering::SeqCst) - before
}
