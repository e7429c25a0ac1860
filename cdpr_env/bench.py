"""Benchmarks of the core and the environments. Every row is measured in this
one process beside its reference (these machines are shared and noisy: read the
ratios):

    .venv/bin/cdpr-sim bench [--json FILE] [--quick] [--only SECTION]

The rows against the independent NumPy implementations need them from a
source checkout (``tests/numpy_reference.py``, ``tests/numpy_spatial.py``);
from an installed package those rows are skipped with a note.

Rust-side micro-benchmarks: ``cargo bench --bench micro``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

import gymnasium as gym  # noqa: E402

from cdpr_env import _core, simulate  # noqa: E402
from cdpr_env.env import CableRobotEnv  # noqa: E402
from cdpr_env.vector import CableRobotVectorEnv  # noqa: E402

TESTS = Path(__file__).resolve().parent.parent / "tests"
if (TESTS / "numpy_reference.py").exists():
    sys.path.insert(0, str(TESTS))
    import numpy_reference as ref  # noqa: E402
else:  # an installed package: no NumPy reference
    ref = None
NO_REFERENCE = "NumPy reference: needs a source checkout (skipped)"

ENV_KW = dict(action_mode="gains", task="case_b", episode_seconds=10.0)
#: Integrator settings compared in the accuracy table; 0 is the default (auto).
STEPS = [("default (auto)", 0.0), ("RK4 1 ms", 1e-3), ("RK4 0.5 ms", 5e-4),
         ("RK4 0.1 ms (paper mode)", 1e-4)]


def best(fn, repeats: int):
    out, t = None, float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        t = min(t, time.perf_counter() - t0)
    return t, out


def core_time(controller, traj, duration, k, dt, repeats=3):
    times, last = [], None
    for _ in range(repeats):
        last = _core.simulate(controller, traj, duration, k, [("sim.dt", [dt])] if dt else [])
        times.append(last["core_s"])
    return min(times), last


def accuracy_table(quick: bool) -> list[dict]:
    rows = []
    dur = 1.0 if quick else 2.0
    for k in (1e3, 1e4, 1e5, 1e6):
        fine = _core.simulate("composite", "case_b", dur, k, [("sim.dt", [1e-6])])
        ref_cost, _ = core_time("composite", "case_b", dur, k, 1e-4)
        for label, dt in STEPS:
            cost, r = core_time("composite", "case_b", dur, k, dt)
            err = float(np.abs(r["state"][:, :2] - fine["state"][:, :2]).max())
            rows.append({
                "workload": f"accuracy, Case B {dur:g} s, K = {k:.0e} N/m, {label}",
                "figure": f"error {err:.1e} m, {cost / dur * 1e3:.2f} ms per simulated s"
                          f" ({r['substeps']} substep(s)/period){' DIVERGED' if r['diverged'] else ''}",
                "reference": "RK4 0.1 ms, same model",
                "ratio": ref_cost / cost, "error_m": err, "cost_s_per_s": cost / dur,
                "stiffness": k, "setting": label,
            })
    return rows


def single_simulation(quick: bool) -> list[dict]:
    dur = 4.0 if quick else 20.0
    core, _ = core_time("composite", "case_b", dur, 1e4, 0.0, repeats=5)
    same_step, _ = core_time("composite", "case_b", dur, 1e4, 1e-4, repeats=3)
    api, _ = best(lambda: simulate("B", "composite", duration=dur), 5)
    if ref is None:
        return [{"workload": f"single simulation, Case B {dur:g} s, composite, K = 1e4 (Rust core)",
                 "figure": f"{core * 1e3:.1f} ms = {dur / core:.0f}x real time",
                 "reference": NO_REFERENCE, "ratio": float("nan")},
                {"workload": f"single simulation, Case B {dur:g} s (Python simulate(), arrays included)",
                 "figure": f"{api * 1e3:.1f} ms = {dur / api:.0f}x real time",
                 "reference": NO_REFERENCE, "ratio": float("nan")}]
    t0 = time.perf_counter()
    ref.run(K=10000.0, traj=ref.case_b, duration=dur)
    numpy_s = time.perf_counter() - t0
    return [
        {"workload": f"single simulation, Case B {dur:g} s, composite, K = 1e4, both at paper mode's "
                     "0.1 ms step (Rust core)",
         "figure": f"{same_step * 1e3:.1f} ms = {dur / same_step:.0f}x real time",
         "reference": f"NumPy reference {numpy_s:.2f} s", "ratio": numpy_s / same_step},
        {"workload": f"single simulation, Case B {dur:g} s, composite, K = 1e4 (Rust core)",
         "figure": f"{core * 1e3:.1f} ms = {dur / core:.0f}x real time",
         "reference": f"NumPy reference {numpy_s:.2f} s", "ratio": numpy_s / core},
        {"workload": f"single simulation, Case B {dur:g} s (Python simulate(), arrays included)",
         "figure": f"{api * 1e3:.1f} ms = {dur / api:.0f}x real time",
         "reference": f"NumPy reference {numpy_s:.2f} s", "ratio": numpy_s / api},
    ]


def spatial_simulation(quick: bool) -> list[dict]:
    """Case S on the IPAnema 2 (composite), the core against the independent
    NumPy plant and law of tests/numpy_spatial.py, both at a 0.5 ms RK4 step;
    the reference runs 1 s and is scaled to the core's duration."""
    import cdpr_env

    dur = 4.0 if quick else 20.0
    core, _ = best(lambda: cdpr_env.simulate_robot("ipanema2", "S", "composite", duration=dur,
                                                   dt=5e-4), 3)
    auto, _ = best(lambda: cdpr_env.simulate_robot("ipanema2", "S", "composite", duration=dur), 5)
    if ref is None:
        return [{"workload": f"spatial simulation, Case S {dur:g} s, composite, automatic step",
                 "figure": f"{auto * 1e3:.1f} ms = {dur / auto:.0f}x real time",
                 "reference": NO_REFERENCE, "ratio": float("nan")}]
    import numpy_spatial as sref
    d = cdpr_env.robot_description("ipanema2")
    plant, model = sref.Spatial(d, "true"), sref.Spatial(d, "nominal")
    ctrl = sref.Composite(model, d["t_min"])
    q0 = cdpr_env.open_loop("ipanema2", np.zeros((1, 8))).q[0]
    x = np.concatenate([plant.home, [1.0, 0, 0, 0], np.zeros(6), q0, np.zeros(8)])
    ref_dur = 1.0
    t0 = time.perf_counter()
    for k in range(int(ref_dur / 1e-3)):
        u = ctrl.update(x, sref.case_s(k * 1e-3, plant.home), 1e-3)
        for _ in range(2):
            x = plant.rk4(x, u, 5e-4)
    numpy_s = (time.perf_counter() - t0) * dur / ref_dur
    return [
        {"workload": f"spatial simulation, Case S {dur:g} s, composite, IPAnema 2, K = 5e4, "
                     "both at a 0.5 ms step (Python simulate_robot(), arrays included)",
         "figure": f"{core * 1e3:.1f} ms = {dur / core:.0f}x real time, "
                   f"{core / (dur / 1e-3) * 1e6:.2f} us per control period",
         "reference": f"NumPy reference {numpy_s:.1f} s (1 s run, scaled)", "ratio": numpy_s / core},
        {"workload": f"spatial simulation, Case S {dur:g} s, composite, automatic step (1 ms here)",
         "figure": f"{auto * 1e3:.1f} ms = {dur / auto:.0f}x real time",
         "reference": f"NumPy reference {numpy_s:.1f} s (0.5 ms step)", "ratio": numpy_s / auto},
    ]


def batched_core(quick: bool) -> list[dict]:
    rows = []
    sizes = (1, 64, 1024) if quick else (1, 64, 1024, 4096)
    base = {}
    for threads in (1, 2):
        for n in sizes:
            b = _core.CoreBatch(list(range(n)), _core.EnvConfig(task="case_b"), num_threads=threads)
            obs = np.zeros((n, b.obs_dim), np.float32)
            b.reset(obs)
            steps = max(3, 4000 // n)
            t = min(b._bench(steps) for _ in range(3)) / steps
            rate = 20 * n / t
            if threads == 1:
                base[n] = rate
            rows.append({
                "workload": f"batched core, N = {n}, {threads} thread(s)",
                "figure": f"{rate:,.0f} control periods/s ({n / t:,.0f} env-steps/s)",
                "reference": "same N on 1 thread" if threads > 1 else "N = 1 on 1 thread",
                "ratio": rate / (base[n] if threads > 1 else base[1]),
                "value": rate,
            })
    rows.append({
        "workload": "memory per environment",
        "figure": f"{_core.env_size_bytes()} bytes of core state, no heap; "
                  f"buffers {(2 * 31 * 4 + 8 + 3 + 12 * 8)} bytes",
        "reference": "-", "ratio": float("nan"),
    })
    return rows


def single_env_step(quick: bool) -> list[dict]:
    n = 3000 if quick else 20000
    env = CableRobotEnv(**ENV_KW)
    env.reset(seed=0)
    a = np.zeros(5, np.float32)
    rust = min(env._core._bench_steps(n, [0.0] * 5) for _ in range(3)) / n

    def loop():
        for _ in range(n):
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()

    py, _ = best(loop, 3)
    py /= n
    return [{
        "workload": "single env step from Python (20 control periods)",
        "figure": f"{py * 1e6:.2f} us per step, {(py - rust) * 1e6:.2f} us beyond its Rust work",
        "reference": f"the same steps in a Rust loop {rust * 1e6:.2f} us",
        "ratio": py / rust, "overhead_us": (py - rust) * 1e6,
    }]


def _native_against_sync(label: str, n: int, steps: int, make_vector, make_single) -> dict:
    """One row: ``n`` zero-action steps of a native vector env against
    ``SyncVectorEnv`` over single envs, in the same run."""
    venv = make_vector(n)
    venv.reset(seed=0)
    act = np.zeros((n,) + venv.single_action_space.shape, np.float32)
    native, _ = best(lambda: [venv.step(act) for _ in range(steps)], 3)
    native /= steps
    venv.close()
    sync = gym.vector.SyncVectorEnv([make_single for _ in range(n)])
    sync.reset(seed=0)
    s_steps = max(3, steps // 10)
    ref_s, _ = best(lambda: [sync.step(act) for _ in range(s_steps)], 2)
    ref_s /= s_steps
    sync.close()
    return {
        "workload": f"{label}, N = {n}",
        "figure": f"{n / native:,.0f} env-steps/s",
        "reference": f"SyncVectorEnv {n / ref_s:,.0f} env-steps/s",
        "ratio": ref_s / native,
    }


def vector_vs_sync(quick: bool) -> list[dict]:
    return [_native_against_sync(
        "native vector env from Python", n, max(5, min(400, 20000 // n)),
        lambda n: CableRobotVectorEnv(n, copy=False, **ENV_KW), lambda: CableRobotEnv(**ENV_KW))
        for n in ((1, 64, 256) if quick else (1, 64, 1024))]


SPATIAL_ENV_KW = dict(robot="ipanema2", task="case_s", randomize_plant=False, episode_seconds=20.0)


def spatial_env(quick: bool) -> list[dict]:
    """``CableRobot-v1`` on the IPAnema 2: the batched core at N = 64 and 1024
    (against N = 1), and the native vector env against ``SyncVectorEnv`` of
    single spatial envs in the same run."""
    from cdpr_env.env import CableRobotEnvV1
    from cdpr_env.vector import CableRobotVectorEnvV1

    rows, base = [], None
    for n in (1, 64, 1024):
        venv = CableRobotVectorEnvV1(n, copy=False, **SPATIAL_ENV_KW)
        venv.reset(seed=0)
        steps = max(5, (2000 if quick else 20000) // n)
        t = min(venv._core._bench(steps) for _ in range(3)) / steps
        rate = 20 * n / t
        base = base or rate
        rows.append({
            "workload": f"batched spatial core (IPAnema 2, Case S), N = {n}, all cores",
            "figure": f"{rate:,.0f} control periods/s ({n / t:,.0f} env-steps/s)",
            "reference": "N = 1", "ratio": rate / base, "value": rate,
        })
        venv.close()
    for n in (64, 1024):
        rows.append(_native_against_sync(
            "native spatial vector env from Python", n,
            max(5, min(200, (4000 if quick else 20000) // n)),
            lambda n: CableRobotVectorEnvV1(n, copy=False, **SPATIAL_ENV_KW),
            lambda: CableRobotEnvV1(**SPATIAL_ENV_KW)))
    return rows


#: The six-cable planar test robot (in a source checkout).
PLANAR_SIX = Path(__file__).resolve().parents[1] / "tests" / "robots" / "planar_six.toml"


def planar_file_env(quick: bool) -> list[dict]:
    """``CableRobot-v1`` on a planar robot file beyond the planar core (six
    cables, Case B, fixed plant): the batched core on the env written once
    for every robot, against the planar core's batched env (the paper's
    robot, Case B) at the same ``N`` in the same run."""
    from cdpr_env.vector import CableRobotVectorEnvV1

    if not PLANAR_SIX.exists():
        return []
    kw = dict(robot=str(PLANAR_SIX), task="case_b", randomize_plant=False, episode_seconds=20.0)
    rows = []
    for n in (1, 64, 1024):
        steps = max(5, (2000 if quick else 20000) // n)
        venv = CableRobotVectorEnvV1(n, copy=False, **kw)
        venv.reset(seed=0)
        t = min(venv._core._bench(steps) for _ in range(3)) / steps
        venv.close()
        ref = CableRobotVectorEnvV1(n, copy=False, task="case_b", randomize_plant=False,
                                    episode_seconds=20.0)
        ref.reset(seed=0)
        t_ref = min(ref._core._bench(steps) for _ in range(3)) / steps
        ref.close()
        rate, rate_ref = 20 * n / t, 20 * n / t_ref
        rows.append({
            "workload": f"batched planar-file core (six cables, Case B), N = {n}, all cores",
            "figure": f"{rate:,.0f} control periods/s",
            "reference": f"planar core (paper's robot) {rate_ref:,.0f} control periods/s",
            "ratio": rate / rate_ref, "value": rate,
        })
    return rows


def mujoco_side_by_side(quick: bool) -> list[dict]:
    """The MuJoCo export and the core under the same 2 s open-loop torque
    schedule (+-20% sinusoids on every drum, the same RK4 step): wall time
    and the largest pose difference. Needs ``mujoco`` (the test extra)."""
    try:
        import mujoco
    except ImportError:
        return [{"workload": "MuJoCo export against the core", "figure": "mujoco not installed (skipped)",
                 "reference": "-", "ratio": float("nan")}]
    from cdpr_env import holding_torques, open_loop, to_mjcf

    rows = []
    periods = 500 if quick else 2000
    for robot in ("kntu_planar", "ipanema2"):
        model = mujoco.MjModel.from_xml_string(to_mjcf(robot))
        data = mujoco.MjData(model)
        hold = holding_torques(robot)
        t = np.arange(periods) * 1e-3
        torques = hold * (1 + 0.2 * np.sin(2 * np.pi * np.outer(t, 0.5 + 0.3 * np.arange(len(hold)))))
        core_s, ref = best(lambda: open_loop(robot, torques, dt=model.opt.timestep), 3)
        n = 3 if model.nq == 3 + model.nu else 7
        steps = int(round(1e-3 / model.opt.timestep))

        def run():
            mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
            for k in range(periods):
                data.ctrl[:] = torques[k]
                for _ in range(steps):
                    mujoco.mj_step(model, data)
            return data.qpos[:n].copy()

        mj_s, pose = best(run, 2)
        err = float(np.abs(pose - ref.pose[-1]).max())
        rows.append({
            "workload": f"open loop {periods / 1000:g} s, {robot}, RK4 {model.opt.timestep:g} s: MuJoCo export (mj_step from Python)",
            "figure": f"{mj_s * 1e3:.1f} ms, final pose within {err:.1e} of the core",
            "reference": f"the core {core_s * 1e3:.1f} ms", "ratio": mj_s / core_s,
        })
    return rows


SECTIONS = {
    "accuracy": accuracy_table, "single": single_simulation, "batched": batched_core,
    "env": single_env_step, "vector": vector_vs_sync, "spatial": spatial_simulation,
    "spatial_env": spatial_env, "planar_file_env": planar_file_env,
    "mujoco": mujoco_side_by_side,
}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="cdpr-sim bench")
    p.add_argument("--json", type=Path)
    p.add_argument("--quick", action="store_true", help="smaller workloads (a smoke run)")
    p.add_argument("--only", choices=sorted(SECTIONS), action="append")
    a = p.parse_args(argv)
    rows = []
    for name, fn in SECTIONS.items():
        if a.only and name not in a.only:
            continue
        rows += fn(a.quick)
    print(f"cores: {os.cpu_count()}")
    print("| workload | figure | reference (same run) | ratio |")
    print("|---|---|---|---|")
    for r in rows:
        ratio = "-" if r["ratio"] != r["ratio"] else f"{r['ratio']:.1f}x"
        print(f"| {r['workload']} | {r['figure']} | {r['reference']} | {ratio} |")
    if a.json:
        a.json.write_text(json.dumps({"cores": os.cpu_count(), "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
