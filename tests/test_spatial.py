"""The spatial plant and robot files against an independent NumPy reference."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import cdpr_env
from cdpr_env import _core
from cdpr_env.robot import _angle

from numpy_spatial import Composite, Spatial, case_s, min_norm_tensions

ID = np.array([1.0, 0.0, 0.0, 0.0])


def holding(robot):
    return _core.open_loop(robot, np.zeros((1, cdpr_env.robot_description(robot)["cables"])))["holding"]


def test_home_tensions_are_the_minimum_norm_ones_of_the_reference():
    d = cdpr_env.robot_description("ipanema2")
    for section, upper in (("true", 112.97), ("nominal", 95.5)):
        ref = Spatial(d, section)
        _, J = ref.lengths(ref.home, ID)
        t = min_norm_tensions(J.T, np.array([0, 0, -ref.m * ref.g, 0, 0, 0]), d["t_min"])
        assert np.allclose(t[:4], upper, atol=0.05) and np.allclose(t[4:], 20.0)
    # The core starts the true plant there, balanced: its tensions and the
    # reference's agree, and the holding torques are -r t.
    run = _core.open_loop("ipanema2", np.zeros((1, 8)))
    ref = Spatial(d)
    _, J = ref.lengths(ref.home, ID)
    t = min_norm_tensions(J.T, np.array([0, 0, -ref.m * ref.g, 0, 0, 0]), 20.0)
    np.testing.assert_allclose(run["tension"][0], t, rtol=1e-10)
    np.testing.assert_allclose(run["holding"], -ref.r * t, rtol=1e-10)


def test_open_loop_run_agrees_with_the_reference():
    d = cdpr_env.robot_description("ipanema2")
    ref = Spatial(d)
    hold = holding("ipanema2")
    steps, dt = 1000, 1e-3
    tt = np.arange(steps) * dt
    # Holding torques plus a 2 Hz wobble, different per cable.
    torques = hold + 0.05 * np.sin(2 * np.pi * 2.0 * tt[:, None] + np.arange(8)[None, :])
    run = cdpr_env.open_loop("ipanema2", torques, control_dt=dt, dt=2.5e-4)
    assert run.diverged is None and run.pose.shape == (steps + 1, 7)
    # The reference starts from the core's initial drum angles (the check
    # above ties them to the reference's own tensions).
    x = np.concatenate([ref.home, ID, np.zeros(6), run.q[0], np.zeros(8)])
    worst = 0.0
    for k in range(steps):
        for _ in range(4):
            x = ref.rk4(x, torques[k], 2.5e-4)
        worst = max(worst, np.abs(x[:7] - run.pose[k + 1]).max(),
                    np.abs(x[13:21] - run.q[k + 1]).max())
    assert worst < 1e-9, worst
    t_ref, _ = ref.tensions(x)
    np.testing.assert_allclose(run.tension[-1], t_ref, rtol=1e-7, atol=1e-7)
    # The platform really moved (the test would pass trivially at rest).
    assert np.abs(run.pose[-1, :3] - ref.home).max() > 1e-4
    # The record's columns: separate C-contiguous views of one buffer.
    names = ("t", "pose", "q", "tension")
    for n in names:
        a = getattr(run, n)
        assert a.dtype == np.float64 and a.flags.c_contiguous and len(a) == steps + 1, n
        assert not any(np.shares_memory(a, getattr(run, o)) for o in names if o != n), n
    np.testing.assert_array_equal(run.t, np.arange(steps + 1) * dt)


def test_axial_stiffness_robot_agrees_with_the_reference(tmp_path):
    """A robot file with EA instead of K: the core's open-loop run against the
    reference, whose stiffness is EA / L2 with L2 from the drum angle."""
    src = (cdpr_env.ROBOTS_DIR / "ipanema2.toml").read_text()
    i = src.index("[true]")
    ea = src[:i] + src[i:].replace("stiffness = 5.0e4", "axial_stiffness = [2.0e5, 2.2e5, 2.4e5, 2.6e5, "
                                   "2.0e5, 2.2e5, 2.4e5, 2.6e5]", 1)
    f = tmp_path / "ea.toml"
    f.write_text(ea)
    d = cdpr_env.robot_description(f)
    assert d["true"]["axial_stiffness"][1] == 2.2e5 and not d["nominal"]["axial_stiffness"].any()
    ref = Spatial(d)
    hold = holding(str(f))
    steps, dt = 500, 1e-3
    tt = np.arange(steps) * dt
    torques = hold + 0.3 * np.sin(2 * np.pi * 2.0 * tt[:, None] + np.arange(8)[None, :])
    run = cdpr_env.open_loop(f, torques, control_dt=dt, dt=2.5e-4)
    t0, _ = ref.tensions(np.concatenate([ref.home, ID, np.zeros(6), run.q[0], np.zeros(8)]))
    np.testing.assert_allclose(run.tension[0], t0, rtol=1e-9)   # the same equilibrium
    x = np.concatenate([ref.home, ID, np.zeros(6), run.q[0], np.zeros(8)])
    worst = 0.0
    for k in range(steps):
        for _ in range(4):
            x = ref.rk4(x, torques[k], 2.5e-4)
        worst = max(worst, np.abs(x[:7] - run.pose[k + 1]).max(), np.abs(x[13:21] - run.q[k + 1]).max())
    assert worst < 1e-9, worst
    assert np.abs(run.pose[-1, :3] - ref.home).max() > 1e-3
    # Case S runs on it too, and "plant.EA" is a setting by name.
    r = cdpr_env.simulate("S", robot=f, duration=2.0)
    assert not r.metrics()["diverged"]
    soft = cdpr_env.simulate("S", robot="ipanema2", duration=2.0, settings={"plant.EA": 1e5})
    assert not np.array_equal(soft.pose, cdpr_env.simulate("S", robot="ipanema2", duration=2.0).pose)


def test_planar_robot_file_runs_the_planar_plant():
    d = cdpr_env.robot_description("kntu_planar")
    assert (d["kind"], d["dof"], d["cables"]) == ("planar", 3, 4)
    hold = holding("kntu_planar")
    run = _core.open_loop("kntu_planar", np.tile(hold, (50, 1)))
    assert run["pose_names"] == ["x", "y", "phi"]
    # At rest under its holding torques, with the planar core's pretension
    # (the file's limits.pretension), from the generic plant on the planar
    # platform: the planar core's initial state to round-off.
    assert np.abs(run["pose"]).max() < 1e-12 and run["tension"].min() >= 20.0 - 1e-9
    assert d["pretension"] == 20.0 and d["t_min"] == 5.0
    init, u = _core.initial_condition(1e3)
    np.testing.assert_allclose(hold, u, rtol=1e-12)


def test_robot_files_from_a_path_and_their_errors(tmp_path):
    src = (cdpr_env.ROBOTS_DIR / "ipanema2.toml").read_text()
    good = tmp_path / "mine.toml"
    good.write_text(src.replace("mass = 12.0", "mass = 11.0"))
    assert cdpr_env.robot_description(str(good))["true"]["mass"] == 11.0
    bad = tmp_path / "bad.toml"
    bad.write_text(src.replace("mass = 12.0", "mass = 0.0"))
    with pytest.raises(cdpr_env.InvalidParameterError, match=r"bad\.toml: true\.mass"):
        cdpr_env.robot_description(str(bad))
    with pytest.raises(cdpr_env.InvalidParameterError, match="cannot read robot file"):
        cdpr_env.robot_description(str(tmp_path / "missing.toml"))
    with pytest.raises(cdpr_env.UnknownParameterError, match="ipanema2"):
        cdpr_env.robot_description("ipanema")
    outside = tmp_path / "outside.toml"
    outside.write_text(src.replace("position = [0.0, 0.0, 3.5]", "position = [0.0, 0.0, 9.0]"))
    with pytest.raises(cdpr_env.SingularGeometryError, match="outside.toml"):
        cdpr_env.robot_description(str(outside))


def test_simulate_open_loop_controller_holds_the_schedule():
    d = cdpr_env.robot_description("ipanema2")
    ref = Spatial(d)
    steps = 200
    tt = np.arange(steps) * 1e-3
    torques = holding("ipanema2") + 0.05 * np.sin(2 * np.pi * 3.0 * tt[:, None] + np.arange(8)[None, :])
    run = cdpr_env.simulate(None, "open_loop", robot="ipanema2", torques=torques)
    assert isinstance(run, cdpr_env.OpenLoopResult) and run.diverged is None
    np.testing.assert_array_equal(run.u[:-1], torques)
    assert np.isnan(run.u[-1]).all() and run.metrics()["periods"] == steps
    h = 1e-3 / run.substeps
    x = np.concatenate([ref.home, ID, np.zeros(6), run.q[0], np.zeros(8)])
    worst = 0.0
    for k in range(steps):
        for _ in range(run.substeps):
            x = ref.rk4(x, torques[k], h)
        worst = max(worst, np.abs(x[:7] - run.pose[k + 1]).max())
    assert worst < 1e-9, worst
    # Without a schedule: paper mode's robot under its holding torques, at rest.
    rest = cdpr_env.simulate(None, "open_loop", duration=0.5)
    assert rest.metrics()["periods"] == 500 and np.abs(rest.pose).max() < 1e-9
    header = rest.csv_rows()[0]
    assert header[:4] == ["t", "x", "y", "phi"] and header[-4:] == ["u1", "u2", "u3", "u4"]


def test_the_open_loop_controller_takes_no_closed_loop_arguments():
    for kw, name in [({"settings": {"plant.m": 3.0}}, "settings"), ({"stiffness": 1e4}, "stiffness"),
                     ({"trajectory": "circle"}, "trajectory"),
                     ({"tension_method": "min_norm"}, "tension_method"),
                     ({"duration": -1.0}, "duration")]:
        with pytest.raises(cdpr_env.InvalidParameterError, match=f"'{name}'"):
            cdpr_env.simulate(None, "open_loop", **kw)
    with pytest.raises(cdpr_env.InvalidParameterError, match="'torques'.*open_loop"):
        cdpr_env.simulate("A", "composite", torques=np.zeros((3, 4)))
    with pytest.raises(cdpr_env.InvalidParameterError, match="7 columns, expected 8"):
        cdpr_env.simulate(None, "open_loop", robot="ipanema2", torques=np.zeros((3, 7)))


@pytest.mark.parametrize("k", [1e4, 1e6])
def test_the_automatic_step_is_within_a_micrometre_of_a_converged_run(k):
    # Case S's first 2 s (the transient, the fastest motion) against a 10 us step.
    auto = cdpr_env.simulate_robot("ipanema2", "S", "composite", duration=2.0, stiffness=k)
    fine = cdpr_env.simulate_robot("ipanema2", "S", "composite", duration=2.0, stiffness=k,
                                   settings={"sim.dt": 1e-5})
    assert auto.substeps < 10 and fine.substeps == 100
    assert np.abs(auto.pose[:, :3] - fine.pose[:, :3]).max() < 1e-6
    assert _angle(auto.pose[:, 3:], fine.pose[:, 3:]).max() < 1e-6


def test_bad_torque_schedules_are_refused_by_name():
    for t, match in [(np.zeros((3, 7)), "7 columns, expected 8"), (np.full((2, 8), np.nan), "row 0, cable 1"),
                     (np.zeros((0, 8)), "rows of 8")]:
        with pytest.raises(cdpr_env.InvalidParameterError, match=match):
            cdpr_env.open_loop("ipanema2", t)
    with pytest.raises(cdpr_env.InvalidParameterError, match="not contiguous|contiguous"):
        _core.open_loop("ipanema2", np.zeros((4, 16))[:, ::2])
    with pytest.raises(cdpr_env.InvalidParameterError, match="2-D"):
        cdpr_env.open_loop("ipanema2", np.zeros(8))


def test_case_s_composite_is_stable_and_the_fast_term_decides_it():
    r = cdpr_env.simulate("S", "composite", robot="ipanema2")
    m = r.metrics()
    assert not m["diverged"] and m["t_end"] > 19.99
    assert m["min_tension"] > 0.0 and m["infeasible_periods"] == 0
    assert max(m["rms_position_error_after_5s"]) < 0.01 and m["rms_orientation_error_after_5s"] < 0.01
    # Without the fast term the same law loses the platform within seconds.
    bare = cdpr_env.simulate_robot("ipanema2", "S", "adaptive_robust")
    assert bare.diverged is not None and bare.t[-1] < 5.0


def test_composite_law_agrees_with_the_reference_over_two_seconds():
    d = cdpr_env.robot_description("ipanema2")
    plant, model = Spatial(d, "true"), Spatial(d, "nominal")
    ctrl = Composite(model, d["t_min"])
    core = cdpr_env.simulate_robot("ipanema2", "S", "composite", duration=2.0, dt=5e-4)
    x = np.concatenate([plant.home, ID, np.zeros(6), core.q[0], np.zeros(8)])
    worst = 0.0
    for k in range(len(core.t)):
        worst = max(worst, np.abs(x[:7] - core.pose[k]).max(), np.abs(x[13:21] - core.q[k]).max())
        u = ctrl.update(x, case_s(core.t[k], plant.home), 1e-3)
        if k < 5:
            np.testing.assert_allclose(core.u[k], u, rtol=1e-6, atol=1e-9)
        for _ in range(2):
            x = plant.rk4(x, u, 5e-4)
    assert worst < 1e-6, worst
    # The platform moved along the reference (y moves at 0.16 m/s from t = 0).
    assert core.pose[-1, 1] > 0.2


def test_closed_form_tension_distribution_agrees_with_the_reference():
    d = cdpr_env.robot_description("ipanema2")
    plant, model = Spatial(d, "true"), Spatial(d, "nominal")
    ctrl = Composite(model, d["t_min"], t_max=d["t_max"])
    core = cdpr_env.simulate_robot("ipanema2", "S", "composite", duration=0.5, dt=5e-4,
                                   tension_method="closed_form")
    qp = cdpr_env.simulate_robot("ipanema2", "S", "composite", duration=0.5, dt=5e-4)
    assert core.feasible.all() and core.metrics()["tension_method"] == "closed_form"
    # Mid-range tensions, well above the minimum-norm ones.
    assert core.tension[-1].mean() > qp.tension[-1].mean() + 10.0
    x = np.concatenate([plant.home, ID, np.zeros(6), core.q[0], np.zeros(8)])
    for k in range(len(core.t)):
        assert np.abs(x[:7] - core.pose[k]).max() < 1e-6
        u = ctrl.update(x, case_s(core.t[k], plant.home), 1e-3)
        np.testing.assert_allclose(core.u[k], u, rtol=1e-6, atol=1e-6)
        for _ in range(2):
            x = plant.rk4(x, u, 5e-4)


def test_tension_method_choice_and_errors(capsys):
    from cdpr_env.cli import main

    r = cdpr_env.simulate("S", robot="ipanema2", duration=1.0, tension_method="closed_form")
    assert r.tension_method == "closed_form" and not r.metrics()["diverged"]
    with pytest.raises(cdpr_env.UnknownParameterError, match="min_norm, closed_form"):
        cdpr_env.simulate_robot("ipanema2", tension_method="pott")
    with pytest.raises(cdpr_env.InvalidParameterError, match="'tension_method'"):
        cdpr_env.simulate("A", duration=0.1, tension_method="closed_form")
    assert main(["simulate", "--robot", "ipanema2", "--duration", "1", "--tension-method",
                 "closed_form"]) == 0
    assert json.loads(capsys.readouterr().out)["tension_method"] == "closed_form"


def test_null_shift_is_paper_mode_on_the_paper_robot_file_and_refused_elsewhere(tmp_path, capsys):
    from cdpr_env.cli import main
    from cdpr_env.spatial_env import SpatialCableRobotEnvV1

    # The paper's internal-force step without a ceiling: the robot file
    # through the law of any robot is paper mode, number for number.
    a = cdpr_env.simulate("A", "composite", duration=2.0, stiffness=1e4)
    b = cdpr_env.simulate_robot("kntu_planar", "A", "composite", duration=2.0, stiffness=1e4,
                                tension_method="null_shift",
                                settings={"ctrl.t_max": float("inf")})
    n = len(b.t)
    assert n == 2000 and b.tension_method == "null_shift"
    # Paper mode takes the name of its own step, and no other.
    same = cdpr_env.simulate("A", "composite", duration=2.0, stiffness=1e4,
                             tension_method="null_shift")
    assert np.array_equal(same.pose, a.pose)
    with pytest.raises(cdpr_env.InvalidParameterError, match="paper mode's .* 'null_shift'"):
        cdpr_env.simulate("A", duration=0.1, robot="kntu_planar", tension_method="min_norm")
    for name in ("pose", "tension", "u"):
        assert np.array_equal(np.asarray(getattr(a, name))[:n], np.asarray(getattr(b, name))), name
    # One degree of redundancy only: 8 cables on 6 DOF, 6 on 3.
    six = str(Path(__file__).parent / "robots" / "planar_six.toml")
    for robot, m, dof in (("ipanema2", 8, 6), (six, 6, 3)):
        with pytest.raises(cdpr_env.InvalidParameterError,
                           match=rf"'tension_method'.*m = n \+ 1.*{m} cables on {dof} DOF"):
            cdpr_env.simulate_robot(robot, duration=0.1, tension_method="null_shift")
    with pytest.raises(cdpr_env.InvalidParameterError, match="'tension_method'"):
        SpatialCableRobotEnvV1(tension_method="null_shift")
    out = tmp_path / "run.csv"
    assert main(["simulate", "--robot", "ipanema2", "--duration", "0.1", "--tension-method",
                 "null_shift", "--csv", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tension_method" in err[0] and not out.exists()


def test_a_planar_robot_file_sets_the_simulated_plant(tmp_path):
    src = (cdpr_env.ROBOTS_DIR / "kntu_planar.toml").read_text()
    i = src.index("[true]")
    f = tmp_path / "heavy.toml"
    f.write_text(src[:i] + src[i:].replace("mass = 3.0", "mass = 3.6", 1))
    heavy = cdpr_env.simulate("B", robot=f, duration=3.0)
    base = cdpr_env.simulate("B", robot="kntu_planar", duration=3.0)
    assert not np.array_equal(heavy.state, base.state)
    same = cdpr_env.simulate("B", duration=3.0, settings={"plant.m": 3.6})
    np.testing.assert_array_equal(heavy.state, same.state)


def test_planar_robot_file_in_simulate_is_paper_mode():
    a = cdpr_env.simulate("B", robot="kntu_planar", duration=3.0)
    b = cdpr_env.simulate("B", duration=3.0)
    np.testing.assert_array_equal(a.state, b.state)
    with pytest.raises(cdpr_env.InvalidParameterError, match="planar"):
        cdpr_env.simulate("S", robot="kntu_planar")
    with pytest.raises(cdpr_env.UnknownParameterError, match="controller"):
        cdpr_env.simulate("S", "lqr", robot="ipanema2")
    with pytest.raises(cdpr_env.UnknownParameterError, match="case"):
        cdpr_env.simulate("A", robot="ipanema2")
    # Settings by name on the spatial robot too, with a suggestion for typos.
    heavy = cdpr_env.simulate("S", robot="ipanema2", duration=2.0, settings={"plant.m": 13.0})
    base = cdpr_env.simulate("S", robot="ipanema2", duration=2.0)
    assert not np.array_equal(heavy.pose, base.pose)
    with pytest.raises(cdpr_env.UnknownParameterError, match="did you mean 'ctrl.Kv'"):
        cdpr_env.simulate("S", robot="ipanema2", settings={"ctrl.kv": 3})
    # A planar family as the spatial reference: x, y about home, yaw from phi.
    c = cdpr_env.simulate("S", robot="ipanema2", trajectory="circle", duration=6.0,
                          trajectory_params={"radius": 0.3, "period": 6.0, "centre": [0.1, 0.0, 0.05]})
    assert c.case == "circle" and not c.metrics()["diverged"]
    home = cdpr_env.robot_description("ipanema2")["home"]
    np.testing.assert_allclose(c.pose_ref[0, :3], [home[0] + 0.4, home[1], home[2]], atol=1e-12)
    np.testing.assert_allclose(c.pose_ref[0, 3:], [np.cos(0.025), 0, 0, np.sin(0.025)], atol=1e-12)
    assert np.abs(c.pose[3000:, :2] - c.pose_ref[3000:, :2]).max() < 0.02
    with pytest.raises(cdpr_env.UnknownParameterError, match="radus"):
        cdpr_env.simulate("S", robot="ipanema2", trajectory="circle", trajectory_params={"radus": 0.3})
    with pytest.raises(cdpr_env.InvalidParameterError, match="'trajectory_params'"):
        cdpr_env.simulate("S", robot="ipanema2", trajectory_params={"radius": 0.3})
    assert "plant.anchors" in cdpr_env.robot.spatial_parameter_names()


@pytest.mark.parametrize("controller", ["composite_pid", "composite_ctc"])
def test_baselines_with_the_fast_term_run_case_s(controller):
    r = cdpr_env.simulate_robot("ipanema2", "S", controller)
    m = r.metrics()
    assert r.t[-1] > 19.99 and not m["diverged"], m["reason"]
    assert m["min_tension"] > 0.0 and np.isnan(r.rho).all() and m["final_rho"] is None
    json.dumps(m, allow_nan=False)
    assert max(m["rms_position_error_after_5s"]) < 0.02


def test_workspace_agrees_with_independent_tests_at_random_poses():
    from numpy_spatial import closure_by_null_space_angles, feasible_by_enumeration

    d = cdpr_env.robot_description("ipanema2")
    ref = Spatial(d)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-5, 5, 150), rng.uniform(-4, 4, 150), rng.uniform(0.5, 5.5, 150)])
    close = cdpr_env.workspace("ipanema2", "closure", points=pts)
    feas = cdpr_env.workspace("ipanema2", "feasible", points=pts)
    g = np.array([0, 0, -ref.m * ref.g, 0, 0, 0])
    checked = 0
    for p, c, cm, fe, fm in zip(pts, close.inside, close.margin, feas.inside, feas.margin):
        _, J = ref.lengths(p, ID)
        if cm > 1e-4 or not c:  # skip the few points on the boundary itself
            assert c == closure_by_null_space_angles(J.T), p
        if abs(fm) > 1e-3:
            assert fe == feasible_by_enumeration(J.T, g, d["t_min"], d["t_max"]), p
            checked += 1
    assert checked > 100 and 0 < close.inside.sum() < len(pts) and 0 < feas.inside.sum() < len(pts)


def test_wrench_box_feasibility_agrees_with_the_reference():
    """Inside with a box: every wrench of the box is held with tensions in the
    limits (random wrenches of the box, the independent enumeration test);
    outside with it but inside without: some vertex of the box is not."""
    import itertools

    from numpy_spatial import feasible_by_enumeration

    d = cdpr_env.robot_description("ipanema2")
    ref = Spatial(d)
    box = 10 * np.array([[-30, 30], [-30, 30], [-60, 20], [-5, 5], [-5, 5], [-8, 8]], float)
    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.uniform(-3.8, 3.8, 60), rng.uniform(-2.8, 2.8, 60), rng.uniform(1.5, 4.8, 60)])
    ws = cdpr_env.workspace("ipanema2", "feasible", points=pts, wrench=box)
    bare = cdpr_env.workspace("ipanema2", "feasible", points=pts)
    assert ws.inside.sum() >= 5 and (bare.inside & ~ws.inside).sum() >= 3
    assert not (ws.inside & ~bare.inside).any()            # a box only takes points away
    assert np.all(ws.margin[ws.inside] <= bare.margin[ws.inside] + 1e-6)
    g = np.array([0, 0, -ref.m * ref.g, 0, 0, 0])
    held = lambda J, e: feasible_by_enumeration(J.T, g + e, d["t_min"], d["t_max"])  # noqa: E731
    for p, inside, m in zip(pts, ws.inside, ws.margin):
        _, J = ref.lengths(p, ID)                            # identity orientation: world = body
        if abs(m) < 1e-3:
            continue
        if inside:
            assert all(held(J, rng.uniform(box[:, 0], box[:, 1])) for _ in range(10)), p
        elif feasible_by_enumeration(J.T, g, d["t_min"], d["t_max"]):
            assert not all(held(J, np.array(v)) for v in itertools.product(*box)), p
    # At a turned orientation the box's moments are world-frame: the
    # structure matrix's moment rows are platform-frame, so they turn too.
    a = 0.4
    q = np.array([np.cos(a / 2), 0.0, np.sin(a / 2) * 0.6, np.sin(a / 2) * 0.8])
    from numpy_spatial import rot

    R = rot(q)
    mbox = np.array([[0, 0], [0, 0], [0, 0], [-80, 80], [-40, 40], [0, 0]], float)
    turned = cdpr_env.workspace("ipanema2", "feasible", points=pts[:30], orientation=q, wrench=mbox)
    checked = 0
    for p, inside, m in zip(pts[:30], turned.inside, turned.margin):
        if abs(m) < 1e-3:
            continue
        _, J = ref.lengths(p, q)
        vert = [np.r_[0, 0, 0, R.T @ np.array([mx, my, 0.0])] for mx in (-80, 80) for my in (-40, 40)]
        assert inside == all(held(J, v) for v in vert), p
        checked += 1
    assert checked >= 20 and 0 < turned.inside.sum() < 30
    with pytest.raises(cdpr_env.InvalidParameterError, match="'wrench'"):
        cdpr_env.workspace("ipanema2", "feasible", points=pts, wrench=box[:5])
    with pytest.raises(cdpr_env.InvalidParameterError, match="feasible workspace only"):
        cdpr_env.workspace("ipanema2", "closure", points=pts, wrench=box)


def test_workspace_grid_csv_and_errors(tmp_path, capsys):
    from cdpr_env.cli import main

    out = tmp_path / "ws.csv"
    png = tmp_path / "ws.png"
    assert main(["workspace", "--robot", "kntu_planar", "--kind", "feasible",
                 "--grid=-1.2:1.2:0.1,-1.2:1.2:0.1", "--csv", str(out), "--png", str(png)]) == 0
    assert png.stat().st_size > 5000
    spatial_png = cdpr_env.workspace("ipanema2", "closure", grid=[(-4, 4, 0.5), (-3, 3, 0.5), (2, 4, 1)]
                                     ).figure(tmp_path / "s.png")
    assert spatial_png.stat().st_size > 5000
    lines = out.read_text().splitlines()
    assert lines[0] == "x,y,inside,margin" and len(lines) == 25 * 25 + 1
    summary = json.loads(capsys.readouterr().out)
    assert summary["points"] == 625 and 0 < summary["inside"] < 625
    ws = cdpr_env.workspace("kntu_planar", "feasible", grid=[(-1.2, 1.2, 0.1), (-1.2, 1.2, 0.1)])
    assert ws.inside.sum() == summary["inside"]
    # The anchors are at +-1.1. Above the top ones every cable pulls down, as
    # gravity does; beside the frame every cable pulls the same way in x:
    # nothing there is feasible. Below the bottom ones the platform hangs from
    # all four cables, and some of those poses are.
    x, y = ws.points[:, 0], ws.points[:, 1]
    assert not ws.inside[(y > 1.1) | (np.abs(x) > 1.1 + 0.15)].any()
    assert ws.inside[y < -1.1].any()
    for kw, match in [(dict(grid=[(0, 1, 0.1)]), "axes"), (dict(grid=[(1, 0, 0.1), (0, 1, 0.1)]), "start"),
                      (dict(points=np.zeros((3, 3))), "points"), (dict(), "exactly one")]:
        with pytest.raises(cdpr_env.InvalidParameterError, match=match):
            cdpr_env.workspace("kntu_planar", "closure", **kw)
    with pytest.raises(cdpr_env.UnknownParameterError, match="workspace kind"):
        cdpr_env.workspace("kntu_planar", "reachable", points=[[0, 0]])


def test_planar_and_spatial_results_share_the_array_names():
    a = cdpr_env.simulate("B", duration=1.0)
    b = cdpr_env.simulate("S", robot="ipanema2", duration=1.0)
    for r, width, m in ((a, 3, 4), (b, 7, 8)):
        assert r.pose.shape[1] == r.pose_ref.shape[1] == len(r.pose_names) == width
        assert r.q.shape[1] == r.tension.shape[1] == r.u.shape[1] == m
    np.testing.assert_array_equal(a.pose, a.x)


def test_recorded_columns_are_separate_contiguous_views_that_outlive_later_runs():
    # The core hands the record over as one buffer; each column a view into it.
    names = ("t", "pose", "pose_ref", "q", "tension", "u", "rho")
    first = cdpr_env.simulate_robot("ipanema2", "S", "composite", duration=0.5)
    kept = {n: getattr(first, n).copy() for n in names}
    for n in names:
        a = getattr(first, n)
        assert a.dtype == np.float64 and a.flags.c_contiguous and len(a) == 500, n
        for other in names:
            if other != n:
                assert not np.shares_memory(a, getattr(first, other)), (n, other)
    # Later runs (freed buffers reused) leave a live result as it was.
    for _ in range(3):
        later = cdpr_env.simulate_robot("ipanema2", "S", "adaptive_robust", duration=0.5)
        assert not np.shares_memory(first.pose, later.pose)
    for n in names:
        np.testing.assert_array_equal(getattr(first, n), kept[n], err_msg=n)
    # A run that ends early: its blocks moved together, each the rows it ran.
    short = cdpr_env.simulate_robot("ipanema2", "S", "adaptive_robust", duration=20.0)
    assert short.diverged is not None and 0 < len(short.t) < 20_000
    head = cdpr_env.simulate_robot("ipanema2", "S", "adaptive_robust",
                                   duration=len(short.t) * 1e-3)
    for n in names:
        assert getattr(short, n).shape == getattr(head, n).shape, n
        np.testing.assert_array_equal(getattr(short, n), getattr(head, n), err_msg=n)


def _ipanema_variant(tmp_path, name, extra_anchor_true, extra_anchor_nominal, extra_attach):
    src = (cdpr_env.ROBOTS_DIR / "ipanema2.toml").read_text()
    t = src.replace("[-4.0, -3.0, 1.0],\n]", "[-4.0, -3.0, 1.0],\n" + extra_anchor_nominal + "\n]")
    t = t.replace("[-4.2, -3.15, 1.0],\n]", "[-4.2, -3.15, 1.0],\n" + extra_anchor_true + "\n]")
    t = t.replace("[-0.75, -0.10,   0.25],\n]", "[-0.75, -0.10,   0.25],\n" + extra_attach + "\n]")
    p = tmp_path / name
    p.write_text(t)
    return p


def test_spatial_robots_with_other_cable_counts(tmp_path):
    # Ten cables: two more upper cables at the middle of the long edges.
    ten = _ipanema_variant(tmp_path, "ten.toml", "[0.0, 3.15, 5.0], [0.0, -3.15, 5.0],",
                           "[0.0, 3.0, 5.0], [0.0, -3.0, 5.0],", "[0.0, 0.125, -0.25], [0.0, -0.125, -0.25],")
    assert cdpr_env.robot_description(ten)["cables"] == 10
    m = cdpr_env.simulate("S", robot=ten, duration=8.0).metrics()
    assert not m["diverged"] and m["min_tension"] > 0 and max(m["rms_position_error_after_5s"]) < 0.01
    hold = cdpr_env.holding_torques(ten)
    run = cdpr_env.open_loop(ten, np.tile(hold, (100, 1)))
    assert run.tension.shape == (101, 10) and np.abs(run.pose[-1, :3] - [0, 0, 3.5]).max() < 1e-9
    assert cdpr_env.workspace(ten, "feasible", points=[[0, 0, 3.5]]).inside[0]
    # Twelve: two lower cables more at the middle of the short edges;
    # redundancy 6, beyond the enumeration, so the dual active-set method
    # distributes the tensions (the same minimum-norm problem).
    up = "[0.0, 3.15, 5.0], [0.0, -3.15, 5.0],"
    up_nominal = "[0.0, 3.0, 5.0], [0.0, -3.0, 5.0],"
    up_attach = "[0.0, 0.125, -0.25], [0.0, -0.125, -0.25],"
    twelve = _ipanema_variant(tmp_path, "twelve.toml", up + "[4.2, 0.0, 1.0], [-4.2, 0.0, 1.0],",
                              up_nominal + "[4.0, 0.0, 1.0], [-4.0, 0.0, 1.0],",
                              up_attach + "[0.75, 0.0, 0.25], [-0.75, 0.0, 0.25],")
    assert cdpr_env.robot_description(twelve)["cables"] == 12
    m = cdpr_env.simulate("S", robot=twelve, duration=8.0).metrics()
    assert not m["diverged"] and m["min_tension"] > 0 and max(m["rms_position_error_after_5s"]) < 0.01
    assert m["infeasible_periods"] == 0
    run = cdpr_env.open_loop(twelve, np.tile(cdpr_env.holding_torques(twelve), (100, 1)))
    assert run.tension.shape == (101, 12) and np.abs(run.pose[-1, :3] - [0, 0, 3.5]).max() < 1e-9
    # Its home tensions are the minimum-norm ones (the reference enumerates).
    d = cdpr_env.robot_description(twelve)
    ref = Spatial(d)
    _, J = ref.lengths(ref.home, ID)
    t = min_norm_tensions(J.T, np.array([0, 0, -ref.m * ref.g, 0, 0, 0]), d["t_min"])
    np.testing.assert_allclose(run.tension[0], t, rtol=1e-9)
    # Thirteen: beyond the compiled instances; the error says so.
    thirteen = _ipanema_variant(tmp_path, "thirteen.toml", up + "[4.2, 0.0, 1.0], [-4.2, 0.0, 1.0], [0.0, 3.15, 1.0],",
                                up_nominal + "[4.0, 0.0, 1.0], [-4.0, 0.0, 1.0], [0.0, 3.0, 1.0],",
                                up_attach + "[0.75, 0.0, 0.25], [-0.75, 0.0, 0.25], [0.0, 0.10, 0.25],")
    with pytest.raises(cdpr_env.InvalidParameterError, match="13 cables are not supported.*7 to 12"):
        cdpr_env.robot_description(thirteen)


def test_a_seven_cable_spatial_robot_takes_the_papers_step():
    from cdpr_env.spatial_env import SpatialCableRobotEnvV1

    # One degree of redundancy on six DOF: the paper's step applies, and on
    # Case S it is the minimum-norm distribution to round-off.
    seven = Path(__file__).parent / "robots" / "spatial_seven.toml"
    d = cdpr_env.robot_description(seven)
    assert d["cables"] == 7
    runs = [cdpr_env.simulate_robot(seven, "S", duration=8.0, tension_method=m)
            for m in ("min_norm", "null_shift")]
    for r in runs:
        m = r.metrics()
        assert not m["diverged"] and m["min_tension"] > 0 and m["infeasible_periods"] == 0
        assert max(m["rms_position_error_after_5s"]) < 0.01
    assert np.abs(np.asarray(runs[0].pose) - np.asarray(runs[1].pose)).max() < 1e-10
    assert np.abs(np.asarray(runs[0].tension) - np.asarray(runs[1].tension)).max() < 1e-6
    # The rest state (paper mode's order of operations for one degree of
    # redundancy) holds the minimum-norm tensions of the NumPy reference.
    run = cdpr_env.open_loop(seven, np.tile(cdpr_env.holding_torques(seven), (100, 1)))
    assert np.abs(run.pose[-1, :3] - [0, 0, 3.5]).max() < 1e-9
    ref = Spatial(d)
    _, J = ref.lengths(ref.home, ID)
    t = min_norm_tensions(J.T, np.array([0, 0, -ref.m * ref.g, 0, 0, 0]), d["pretension"])
    np.testing.assert_allclose(run.tension[0], t, rtol=1e-9)
    # And the env on it.
    env = SpatialCableRobotEnvV1(robot=str(seven), tension_method="null_shift", episode_seconds=0.5)
    env.reset(seed=3)
    for _ in range(10):
        _, _, term, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert not term and np.isfinite(info["min_tension"])


def test_workspace_command_takes_a_wrench_box(capsys):
    from cdpr_env.cli import main

    cmd = ["workspace", "--robot", "ipanema2", "--kind", "feasible", "--grid=-3.5:3.5:0.5,-2.5:2.5:0.5,2:4:1"]
    assert main(cmd) == 0
    bare = json.loads(capsys.readouterr().out)["inside"]
    assert main(cmd + ["--wrench=-300:300,-300:300,-600:200,-50:50,-50:50,-80:80"]) == 0
    boxed = json.loads(capsys.readouterr().out)["inside"]
    assert 0 < boxed < bare
    for bad in ("--wrench=-10:10", "--wrench=1:0,0:0,0:0,0:0,0:0,0:0", "--wrench=a:b,0:0,0:0,0:0,0:0,0:0"):
        assert main(cmd + [bad]) == 2
        assert "'wrench'" in capsys.readouterr().err


def test_workspace_point_cloud(tmp_path):
    ws = cdpr_env.workspace("ipanema2", "feasible", grid=[(-4, 4, 0.5), (-3, 3, 0.5), (1.5, 4.5, 0.5)])
    out = ws.point_cloud(tmp_path / "cloud.png", max_points=500)
    assert out.stat().st_size > 5000
    planar = cdpr_env.workspace("kntu_planar", "closure", grid=[(-1, 1, 0.5), (-1, 1, 0.5)])
    with pytest.raises(cdpr_env.InvalidParameterError, match="planar"):
        planar.point_cloud(tmp_path / "p.png")
    with pytest.raises(cdpr_env.InvalidParameterError, match="'max_points'"):
        ws.point_cloud(tmp_path / "c.png", max_points=0)


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_orientation_range_ends_agree_with_the_reference(axis):
    from numpy_spatial import closure_by_null_space_angles

    d = cdpr_env.robot_description("ipanema2")
    ref = Spatial(d)
    p = np.array([0.8, -0.4, 3.2])
    lo, hi = cdpr_env.orientation_range("ipanema2", "closure", position=p, axis=axis)
    assert -np.pi < lo < 0 < hi < np.pi
    u = np.eye(3)["xyz".index(axis)]
    q = lambda a: np.concatenate([[np.cos(a / 2)], np.sin(a / 2) * u])  # noqa: E731
    for end in (lo, hi):
        inner, outer = end - 1e-4 * np.sign(end), end + 1e-4 * np.sign(end)
        assert closure_by_null_space_angles(ref.lengths(p, q(inner))[1].T)
        assert not closure_by_null_space_angles(ref.lengths(p, q(outer))[1].T)
    assert np.isnan(cdpr_env.orientation_range("ipanema2", position=[9.0, 0.0, 3.0], axis=axis)).all()


def test_orientation_range_command_and_errors(capsys):
    from cdpr_env.cli import main

    assert main(["workspace", "--robot", "kntu_planar", "--kind", "feasible", "--at", "0.2,0.1"]) == 0
    out = json.loads(capsys.readouterr().out)["orientation_range_deg"]
    lo, hi = out["z"]
    assert lo < 0 < hi and set(out) == {"z"}
    assert np.isclose(np.radians(hi), cdpr_env.orientation_range("kntu_planar", "feasible", position=[0.2, 0.1])[1])
    with pytest.raises(cdpr_env.InvalidParameterError, match="'axis'"):
        cdpr_env.orientation_range("kntu_planar", axis="x")
    with pytest.raises(cdpr_env.InvalidParameterError, match="'step'"):
        cdpr_env.orientation_range("ipanema2", step=0.0)
    assert main(["workspace", "--robot", "ipanema2"]) == 2
    assert main(["workspace", "--robot", "ipanema2", "--at", "0,0,3", "--csv", "x.csv"]) == 2


def _quat_zyx(yaw, pitch, roll):
    """Quaternion (w, x, y, z) of Rz(yaw) Ry(pitch) Rx(roll), by the half-angle formulas."""
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=-1)


def test_six_coordinate_references_move_z_roll_and_pitch():
    amp = np.array([0.2, 0.2, 0.15, 0.1, 0.05, 0.05])
    freq = np.array([0.1, 0.15, 0.2, 0.1, 0.15, 0.2])
    run = cdpr_env.simulate("S", "composite", robot="ipanema2", duration=6.0,
                            trajectory={"name": "lissajous", "amp": amp, "freq": freq})
    assert run.diverged is None and run.case == "lissajous"
    c = amp * np.sin(2 * np.pi * np.outer(run.t, freq))
    np.testing.assert_allclose(run.pose_ref[:, :3], c[:, :3] + [0.0, 0.0, 3.5], atol=1e-12)
    q = _quat_zyx(c[:, 3], c[:, 4], c[:, 5])
    np.testing.assert_allclose(run.pose_ref[:, 3:], q, atol=1e-12)
    # Tracked in z and in roll and pitch, not only in x, y and yaw.
    err = np.abs(run.pose - run.pose_ref)[3000:]
    assert err[:, 2].max() < 0.02 and np.abs(run.pose_ref[:, 2] - 3.5).max() > 0.1
    assert err[:, 4:6].max() < 0.01 and np.abs(run.pose_ref[:, 4:6]).max() > 0.02
    move = cdpr_env.simulate("S", "composite", robot="ipanema2", duration=3.0,
                             trajectory={"name": "minjerk", "goal": [0, 0, 0.3, 0, 0.05, 0],
                                         "duration": 2.0})
    assert abs(move.pose_ref[-1, 2] - 3.8) < 1e-9 and abs(move.pose[-1, 2] - 3.8) < 0.01


@pytest.mark.parametrize("trajectory, params, match", [
    ({"amp": [0.1] * 6}, None, "name"),
    ({"name": "spiral"}, None, "spiral"),
    ({"name": "lissajous", "amp": [0.1] * 5, "freq": [0.1] * 6}, None, "trajectory.amp"),
    ({"name": "circle", "radius": 0.2, "period": 5.0, "speed": 1.0}, None, "trajectory.speed"),
    ({"name": "setpoint"}, {"pose": [0] * 6}, "trajectory_params"),
    (3.0, None, "trajectory"),
])
def test_six_coordinate_reference_errors_are_named(trajectory, params, match):
    with pytest.raises(cdpr_env.CdprError, match=match):
        cdpr_env.simulate("S", "composite", robot="ipanema2", duration=0.1,
                          trajectory=trajectory, trajectory_params=params)


def test_six_coordinate_references_on_the_command_line(tmp_path, capsys):
    """``--six-coordinate`` runs the Python API's dict form of a reference,
    row for row; what it cannot run gets one error naming the parameter and
    writes nothing."""
    from cdpr_env.cli import main

    base = ["simulate", "--robot", "ipanema2", "--trajectory", "minjerk", "--duration", "1.5"]
    params = ["--param", "goal=0.1,0,0.05,0.1,0,0", "--param", "duration=1"]
    assert main(base + ["--six-coordinate", *params, "--csv", str(tmp_path / "six.csv")]) == 0
    cli = np.loadtxt(tmp_path / "six.csv", delimiter=",", skiprows=1)
    r = cdpr_env.simulate(None, "composite", duration=1.5, robot="ipanema2",
                          trajectory={"name": "minjerk", "goal": [0.1, 0, 0.05, 0.1, 0, 0],
                                      "duration": 1.0})
    api = np.array(r.csv_rows()[1], dtype=float)
    np.testing.assert_array_equal(cli, api)
    home = cdpr_env.robot_description("ipanema2")["home"]
    header = (tmp_path / "six.csv").read_text().splitlines()[0].split(",")
    z_d = cli[:, header.index("z_d")]
    assert z_d[-1] == pytest.approx(home[2] + 0.05) and z_d[0] == pytest.approx(home[2], abs=1e-6)
    capsys.readouterr()
    for args, needle in ((["simulate", "--six-coordinate", "--trajectory", "minjerk"], "six-coordinate"),
                         (["simulate", "--robot", "ipanema2", "--six-coordinate"], "six-coordinate"),
                         (base + ["--six-coordinate", "--param", "goal=0.1,0,0"], "trajectory.goal")):
        assert main(args + ["--csv", str(tmp_path / "bad.csv")]) == 2
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1, err
        assert not (tmp_path / "bad.csv").exists()
