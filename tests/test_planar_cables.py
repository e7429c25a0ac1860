"""Planar robots with more than four cables: robot files, open-loop runs and
workspaces through the generic plant on the planar platform, against an
independent NumPy plant written here."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import cdpr_env

from numpy_spatial import min_norm_tensions

SIX_FILE = Path(__file__).parent / "robots" / "planar_six.toml"
SIX = SIX_FILE.read_text()


@pytest.fixture
def six():
    return SIX_FILE


class PlanarPlant:
    """The planar plant from the robot description, per cable and with a
    rotation matrix (the core uses sin/cos products and one Jacobian)."""

    def __init__(self, d, section="true"):
        b = d[section]
        self.A, self.b = np.asarray(b["anchors"]), np.asarray(b["attach"])
        self.m, self.iz = b["mass"], float(b["inertia"])
        self.r, self.im, self.K = b["drum_radius"], np.asarray(b["drum_inertia"]), np.asarray(b["stiffness"])
        # EA (N) where given: K = EA / L2, L2 the unstretched length.
        self.EA = np.asarray(b.get("axial_stiffness", np.zeros(len(b["anchors"]))), float)
        self.g, self.home = d["gravity"], np.asarray(d["home"])
        self.n = len(self.A)
        self.L0 = self.geometry(np.array([*self.home, 0.0]))[0]

    def geometry(self, x):
        c, s = np.cos(x[2]), np.sin(x[2])
        R = np.array([[c, -s], [s, c]])
        L, J = np.empty(self.n), np.empty((self.n, 3))
        for i in range(self.n):
            e = R @ self.b[i]
            d = x[:2] + e - self.A[i]
            L[i] = np.linalg.norm(d)
            u = d / L[i]
            J[i] = [u[0], u[1], e[0] * u[1] - e[1] * u[0]]
        return L, J

    def deriv(self, y, u):
        x, xd, q, qd = y[:3], y[3:6], y[6:6 + self.n], y[6 + self.n:]
        L, J = self.geometry(x)
        L2 = self.r * q + self.L0
        K = np.where(self.EA > 0, self.EA / L2, self.K)
        t = K * np.maximum(L - L2, 0.0)
        f = -J.T @ t + np.array([0.0, -self.m * self.g, 0.0])
        xdd = f / np.array([self.m, self.m, self.iz])
        return np.concatenate([xd, xdd, qd, (u + self.r * t) / self.im])

    def rk4(self, y, u, h):
        k1 = self.deriv(y, u)
        k2 = self.deriv(y + h / 2 * k1, u)
        k3 = self.deriv(y + h / 2 * k2, u)
        k4 = self.deriv(y + h * k3, u)
        return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_six_cable_planar_file_is_described_and_starts_at_the_minimum_norm_tensions(six):
    d = cdpr_env.robot_description(six)
    assert (d["kind"], d["dof"], d["cables"], d["pretension"]) == ("planar", 3, 6, 10.0)
    ref = PlanarPlant(d)
    _, J = ref.geometry(np.array([*ref.home, 0.0]))
    t = min_norm_tensions(J.T, np.array([0.0, -ref.m * ref.g, 0.0]), d["t_min"])
    run = cdpr_env.open_loop(six, np.zeros((1, 6)))
    assert run.pose_names == ["x", "y", "phi"] and run.pose.shape == (2, 3)
    np.testing.assert_allclose(run.tension[0], t, rtol=1e-10)
    np.testing.assert_allclose(cdpr_env.holding_torques(six), -ref.r * t, rtol=1e-10)
    # Held there: the holding torques keep it at rest.
    hold = cdpr_env.holding_torques(six)
    rest = cdpr_env.open_loop(six, np.tile(hold, (200, 1)))
    assert np.abs(rest.pose - [*ref.home, 0.0]).max() < 1e-12


def test_six_cable_open_loop_run_agrees_with_the_numpy_plant(six):
    d = cdpr_env.robot_description(six)
    ref = PlanarPlant(d)
    hold = cdpr_env.holding_torques(six)
    steps, dt, h = 1000, 1e-3, 2.5e-4
    tt = np.arange(steps) * dt
    torques = hold + 0.05 * np.sin(2 * np.pi * 2.0 * tt[:, None] + np.arange(6)[None, :])
    run = cdpr_env.open_loop(six, torques, control_dt=dt, dt=h)
    assert run.diverged is None and run.pose.shape == (steps + 1, 3)
    y = np.concatenate([run.pose[0], np.zeros(3), run.q[0], np.zeros(6)])
    worst = 0.0
    for k in range(steps):
        for _ in range(4):
            y = ref.rk4(y, torques[k], h)
        worst = max(worst, np.abs(y[:3] - run.pose[k + 1]).max(), np.abs(y[6:12] - run.q[k + 1]).max())
    assert worst < 1e-9, worst
    # It moved, and every cable stayed taut (the reference's max(., 0) unused).
    assert np.abs(run.pose[-1] - run.pose[0]).max() > 1e-4
    assert run.tension.min() > 0.0


def test_six_cable_workspace(six):
    r = cdpr_env.workspace(six, points=[[0.05, -0.1], [0.0, 0.5], [1.3, 0.0]], margins=True)
    assert list(r.inside) == [True, True, False]
    assert r.margin[0] > r.margin[1] > 0.0
    f = cdpr_env.workspace(six, "feasible", points=[[0.05, -0.1]], margins=True)
    # The home is held by tensions in [t_min, t_max], with the margin to spare.
    assert f.inside[0] and f.margin[0] > 0.0


def with_more_cables(tmp_path, name, extra):
    """The six-cable file with `extra` cables: (anchor, attach) pairs, the
    same on both models, one drum inertia and stiffness for all."""
    src = SIX.replace("[0.60, 0.62, 0.64, 0.66, 0.68, 0.70]", "0.6").replace(
        "[1.0e4, 1.2e4, 1.4e4, 1.6e4, 1.8e4, 2.0e4]", "1.0e4")
    anchors = "".join(f", [{a[0]}, {a[1]}]" for a, _ in extra)
    attach = "".join(f", [{b[0]}, {b[1]}]" for _, b in extra)
    for last in ("[-1.2, 1.0]]", "[-1.25, 1.0]]"):
        src = src.replace(last, last[:-1] + anchors + "]")
    src = src.replace("[-0.15, 0.05]]", "[-0.15, 0.05]" + attach + "]")
    f = tmp_path / name
    f.write_text(src)
    return f


def test_eight_cable_planar_robot_and_the_limits_by_name(six, tmp_path):
    # Eight cables: redundancy 5, beyond the enumeration; the dual
    # active-set method finds the same minimum-norm tensions as the
    # reference's enumeration.
    sides = [((-1.2, 0.0), (-0.15, 0.0)), ((1.2, 0.0), (0.15, 0.0))]
    eight = with_more_cables(tmp_path, "eight.toml", sides)
    d = cdpr_env.robot_description(eight)
    assert d["cables"] == 8
    ref = PlanarPlant(d)
    _, J = ref.geometry(np.array([*ref.home, 0.0]))
    t = min_norm_tensions(J.T, np.array([0.0, -ref.m * ref.g, 0.0]), d["t_min"])
    run = cdpr_env.open_loop(eight, np.tile(cdpr_env.holding_torques(eight), (100, 1)))
    np.testing.assert_allclose(run.tension[0], t, rtol=1e-9)
    assert np.abs(run.pose[-1] - [*ref.home, 0.0]).max() < 1e-12
    assert cdpr_env.workspace(eight, "feasible", points=[[0.0, 0.0]]).inside[0]
    # Nine: beyond the compiled instances, named on the file.
    nine = with_more_cables(tmp_path, "nine.toml", sides + [((0.6, 1.0), (0.1, 0.05))])
    with pytest.raises(cdpr_env.InvalidParameterError, match=r"nine\.toml.*9 cables.*4 to 8"):
        cdpr_env.robot_description(nine)
    out = tmp_path / "never.csv"
    bad = subprocess.run([sys.executable, "-m", "cdpr_env.cli", "open-loop", "--robot", str(nine),
                          "--duration", "0.1", "--csv", str(out)], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "9 cables" in bad.stderr
    assert not out.exists()
    # v2 to v4 are the planar core's (4 cables, home at the origin); v1 takes
    # any planar file through the env on robot files.
    import gymnasium as gym
    with pytest.raises(cdpr_env.InvalidParameterError, match="release_limit.*planar core"):
        gym.make("cdpr_env/CableRobot-v4", robot=str(six))
    env = gym.make("cdpr_env/CableRobot-v1", robot=str(eight), episode_seconds=0.2)
    assert env.observation_space.shape == (20 + 16 + 5,)
    env.reset(seed=0)
    for _ in range(10):
        assert not env.step(np.zeros(5, np.float32))[2]
    # Closed loop, through the law of any robot: eight cables track Case A.
    r = cdpr_env.simulate("A", robot=eight, duration=6.0)
    assert r.diverged is None and r.tension.shape == (6000, 8) and r.feasible.all()
    assert np.abs(r.position_error[-1000:]).max() < 0.01
    # A pretension outside (0, t_max) is named.
    worse = tmp_path / "worse.toml"
    worse.write_text(SIX.replace("t_max = 5.0e3", "t_max = 5.0e3\npretension = 6.0e3"))
    with pytest.raises(cdpr_env.InvalidParameterError, match=r"worse\.toml: limits\.pretension"):
        cdpr_env.robot_description(worse)


def test_six_cable_open_loop_on_the_command_line(six, tmp_path, capsys):
    from cdpr_env.cli import main
    out = tmp_path / "six.csv"
    assert main(["open-loop", "--robot", str(six), "--duration", "0.05", "--csv", str(out)]) == 0
    header = out.read_text().splitlines()[0].split(",")
    assert header[:4] == ["t", "x", "y", "phi"] and "t6" in header and "q6" in header


def test_a_four_cable_planar_file_off_the_origin_runs_open_loop_but_not_the_planar_core(tmp_path):
    src = (cdpr_env.ROBOTS_DIR / "kntu_planar.toml").read_text()
    moved = tmp_path / "moved.toml"
    moved.write_text(src.replace("position = [0.0, 0.0]", "position = [0.1, -0.05]"))
    hold = cdpr_env.holding_torques(moved)
    run = cdpr_env.open_loop(moved, np.tile(hold, (100, 1)))
    assert np.abs(run.pose - [0.1, -0.05, 0.0]).max() < 1e-12
    # The planar core starts at the origin of the anchor frame: refused by
    # name; CableRobot-v1 takes the file through the env on robot files.
    import gymnasium as gym
    with pytest.raises(cdpr_env.InvalidParameterError, match=r"moved\.toml: home\.position"):
        cdpr_env._core.planar_settings(str(moved))
    env = gym.make("cdpr_env/CableRobot-v1", robot=str(moved), episode_seconds=0.2)
    assert type(env.unwrapped).__name__ == "PlanarFileCableRobotEnvV1"
    assert env.reset(seed=0)[0].shape == (20 + 8 + 5,)
    # simulate() runs it through the law of any robot, Case A about its home.
    r = cdpr_env.simulate("A", robot=moved, duration=3.0)
    assert isinstance(r, cdpr_env.RobotResult) and r.diverged is None
    ref = cdpr_env.simulate("A", robot="kntu_planar", duration=3.0, stiffness=1e3)
    np.testing.assert_allclose(r.pose_ref - [0.1, -0.05, 0.0], ref.x_ref[:-1], atol=1e-15)


class PlanarComposite:
    """The composite law (eqs 4-9) on a planar robot with any cable count,
    written from the paper and docs/robot_files.md: Table 1's gains, the
    minimum-norm tensions of at least t_min by enumeration, Jdot by central
    differences along the motion (the core differentiates analytically)."""

    def __init__(self, model: PlanarPlant, t_min, kv=600.0):
        self.md, self.t_min, self.kv = model, t_min, kv
        self.lam = np.full(3, 10.0)
        self.k, self.gamma = np.array([2.0, 2.0, 1.0]), np.array([0.25, 0.25, 0.05])
        self.eps, self.rho = np.array([0.05, 0.05, 0.1]), np.array([0.1, 0.1, 0.01])

    def update(self, y, ref, dt, h=1e-7):
        md, n = self.md, self.md.n
        x, xd, qd = y[:3], y[3:6], y[6 + n:]
        pos, vel, acc = ref
        _, J = md.geometry(x)
        Jd = (md.geometry(x + h * xd)[1] - md.geometry(x - h * xd)[1]) / (2 * h)
        xt, xtd = x - pos, xd - vel
        S = xtd + self.lam * xt
        xr, xrd = vel - self.lam * xt, acc - self.lam * xtd
        M = np.array([md.m, md.m, md.iz])
        meq = md.r * M * xrd + J.T @ (md.im * (J @ xrd)) / md.r
        ceq = J.T @ (md.im * (Jd @ xr)) / md.r
        F = meq + ceq + md.r * np.array([0.0, md.m * md.g, 0.0]) - (self.k + self.rho) * np.tanh(S / self.eps)
        t = min_norm_tensions(J.T, -F / md.r, self.t_min)
        u = -md.r * t + self.kv * (J @ xd - md.r * qd)
        a = np.abs(S)
        self.rho = np.maximum(self.rho + dt * a * np.sign(a - self.eps) * self.rho / self.gamma, 0.0)
        return u


def test_six_cable_closed_loop_agrees_with_the_numpy_law_and_plant(six):
    """A circle from home, 1.5 s: the core's composite law and plant
    against the NumPy law above on the NumPy plant."""
    d = cdpr_env.robot_description(six)
    plant, model = PlanarPlant(d), PlanarPlant(d, "nominal")
    law = PlanarComposite(model, d["t_min"])
    centre, radius, period = np.array([-0.15, 0.0, 0.0]), 0.15, 4.0
    steps, h = 1500, 2.5e-4
    run = cdpr_env.simulate(None, robot=six, trajectory="circle", duration=steps * 1e-3,
                            trajectory_params={"centre": centre, "radius": radius, "period": period},
                            settings={"sim.dt": h})
    assert run.substeps == 4 and run.pose_names == ("x", "y", "phi")
    home = np.array([*plant.home, 0.0])
    np.testing.assert_array_equal(run.pose[0], home)
    y = np.concatenate([home, np.zeros(3), run.q[0], np.zeros(6)])
    w = 2 * np.pi / period
    worst = 0.0
    for k in range(steps):
        c, s = np.cos(w * k * 1e-3), np.sin(w * k * 1e-3)
        ref = (home + centre + radius * np.array([c, s, 0.0]), radius * w * np.array([-s, c, 0.0]),
               -radius * w * w * np.array([c, s, 0.0]))
        np.testing.assert_allclose(run.pose_ref[k], ref[0], atol=1e-14)
        rho = law.rho.copy()  # the gains in force this period, as the run records them
        u = law.update(y, ref, 1e-3)
        worst = max(worst, np.abs(y[:3] - run.pose[k]).max())
        if k < 5 or k % 100 == 0:
            np.testing.assert_allclose(run.u[k], u, rtol=1e-6, atol=1e-6)
        for _ in range(4):
            y = plant.rk4(y, u, h)
    assert worst < 1e-6, worst
    # It moved along the circle, every cable taut, rho adapted.
    assert np.abs(run.pose[-1] - home).max() > 0.05 and run.tension.min() > 0.0
    np.testing.assert_allclose(run.rho[-1], rho, rtol=1e-6)
    assert np.abs(rho - [0.1, 0.1, 0.01]).max() > 1e-3


def test_planar_closed_loop_runs_every_law_and_names_its_outputs(six, tmp_path):
    from cdpr_env.robot import simulate_robot
    for c in ("composite", "adaptive_robust", "composite_pid", "composite_ctc"):
        r = simulate_robot(six, "B", c, duration=0.5)
        assert r.case == "B" and r.pose.shape == (500, 3) and r.u.shape == (500, 6)
        assert np.isfinite(r.pose).all() and np.isfinite(r.u).all()
        assert np.isnan(r.rho).all() == (c in ("composite_pid", "composite_ctc"))
    header, rows = r.csv_rows()
    assert header[:7] == ["t", "x", "y", "phi", "x_d", "y_d", "phi_d"]
    assert [h for h in header if h.startswith("rho_")] == ["rho_x", "rho_y", "rho_phi"]
    assert rows.shape == (500, len(header))
    m = r.metrics()
    assert m["t_end"] == pytest.approx(0.499)
    # Settings name the planar robot's fields: two coordinates per anchor.
    moved = simulate_robot(six, "A", duration=0.2, settings={
        "model.anchors": np.asarray(cdpr_env.robot_description(six)["true"]["anchors"]).ravel(),
        "model.inertia": 0.04, "ctrl.Kv": 300.0})
    # Paper mode's name for the inertia works too.
    iz = simulate_robot(six, "A", duration=0.2, settings={
        "model.anchors": np.asarray(cdpr_env.robot_description(six)["true"]["anchors"]).ravel(),
        "model.Iz": 0.04, "ctrl.Kv": 300.0})
    np.testing.assert_array_equal(iz.u, moved.u)
    assert r.axes == ("x", "y", "phi")
    assert not np.array_equal(moved.u, simulate_robot(six, "A", duration=0.2).u)
    for settings, what in [({"plant.anchors": [0.0] * 18}, r"plant\.anchors.*12 \(2 per cable\)"),
                           ({"plant.EA": [1e5, 2e5]}, r"plant\.EA.*1 or 6"),
                           ({"ctrl.Lambda": [1.0, 2.0]}, r"ctrl\.Lambda.*1 or 3"),
                           ({"plant.inertia": [0.1, 0.1]}, r"plant\.inertia")]:
        with pytest.raises(cdpr_env.CdprError, match=what):
            simulate_robot(six, "A", duration=0.1, settings=settings)
    with pytest.raises(cdpr_env.UnknownParameterError, match="planar robot.*A, B"):
        simulate_robot(six, "C")
    with pytest.raises(cdpr_env.InvalidParameterError, match="'S' needs a spatial robot"):
        simulate_robot(six, "S")
    for settings, what in [({"plant.inertia": 0.0}, r"plant\.inertia.*> 0"),
                           ({"model.attach": [0.0] * 18}, r"model\.attach.*12 \(2 per cable\)")]:
        with pytest.raises(cdpr_env.InvalidParameterError, match=what):
            simulate_robot(six, "A", duration=0.1, settings=settings)
    # Pott's closed-form distribution on a planar robot: with t_max = 1000 N
    # every period feasible once the start's jump from the pretensioned rest
    # (all cables near 10 N) is past, tensions near mid-range rather than at
    # the floor.
    cf = simulate_robot(six, "B", duration=2.0, tension_method="closed_form",
                        settings={"ctrl.t_max": 1000.0})
    qp = simulate_robot(six, "B", duration=2.0)
    assert cf.diverged is None and cf.feasible[50:].all() and (~cf.feasible).sum() < 20
    assert cf.tension.mean() > qp.tension.mean() + 100.0
    # At the file's 5000 N its mid-range start needs moments the short
    # attachment arms cannot balance within the limits: it says so, period
    # by period, and the tensions stay finite and in bounds.
    wide = simulate_robot(six, "B", duration=2.0, tension_method="closed_form")
    assert (~wide.feasible).sum() > 100 and np.isfinite(wide.u).all()
    assert wide.tension.max() < 5000.0
    assert cdpr_env.robot_description(six)["planar_core"] is False
    assert cdpr_env.robot_description("kntu_planar")["planar_core"] is True
    with pytest.raises(cdpr_env.InvalidParameterError, match="trajectory.*needs a spatial robot"):
        simulate_robot(six, trajectory={"name": "setpoint", "pose": [0.1, 0, 0, 0, 0, 0]})
    # On the command line: the same run, its CSV and metrics.
    from cdpr_env.cli import main
    out = tmp_path / "six.csv"
    assert main(["simulate", "--robot", str(six), "--case", "B", "--duration", "0.3",
                 "--csv", str(out)]) == 0
    assert out.read_text().splitlines()[0].startswith("t,x,y,phi,x_d,y_d,phi_d,t1,")


def test_an_axial_stiffness_planar_file_runs_open_and_closed_loop_but_not_the_planar_core(tmp_path):
    ea = tmp_path / "ea.toml"
    ea.write_text(SIX.replace("stiffness = 1.0e4", "axial_stiffness = 1.2e4").replace(
        "stiffness = [1.0e4, 1.2e4, 1.4e4, 1.6e4, 1.8e4, 2.0e4]",
        "axial_stiffness = [1.0e4, 1.2e4, 1.4e4, 1.6e4, 1.8e4, 2.0e4]"))
    d = cdpr_env.robot_description(ea)
    assert (d["true"]["axial_stiffness"] > 0).all() and (d["nominal"]["axial_stiffness"] > 0).all()
    ref = PlanarPlant(d)
    assert ref.EA[5] == 2.0e4
    # Open loop against the NumPy plant with K = EA / L2 (L2 changing as the drums turn).
    hold = cdpr_env.holding_torques(ea)
    steps, h = 500, 2.5e-4
    torques = hold + 0.05 * np.sin(2 * np.pi * 2.0 * np.arange(steps)[:, None] * 1e-3 + np.arange(6))
    run = cdpr_env.open_loop(ea, torques, dt=h)
    y = np.concatenate([run.pose[0], np.zeros(3), run.q[0], np.zeros(6)])
    worst = 0.0
    for k in range(steps):
        for _ in range(4):
            y = ref.rk4(y, torques[k], h)
        worst = max(worst, np.abs(y[:3] - run.pose[k + 1]).max())
    assert worst < 1e-9, worst
    assert np.abs(run.q[-1]).max() > 1e-4  # the drums turned: L2, and so K, changed
    # Closed loop through the law of any robot; the planar core refuses it by name.
    r = cdpr_env.simulate("B", robot=ea, duration=2.0)
    assert isinstance(r, cdpr_env.RobotResult) and r.diverged is None
    # A four-cable EA file is still refused by the planar core, by name.
    import gymnasium as gym
    four = tmp_path / "four_ea.toml"
    four.write_text((cdpr_env.ROBOTS_DIR / "kntu_planar.toml").read_text().replace(
        "stiffness = 1.0e3", "axial_stiffness = 2.0e3"))
    with pytest.raises(cdpr_env.InvalidParameterError,
                       match=r"four_ea\.toml: axial_stiffness.*not EA.*simulate\(\)"):
        cdpr_env._core.planar_settings(str(four))
    env = gym.make("cdpr_env/CableRobot-v1", robot=str(four), episode_seconds=0.2)
    env.reset(seed=0)
    for _ in range(10):
        assert not env.step(np.zeros(5, np.float32))[2]
    r4 = cdpr_env.simulate("A", robot=four, duration=1.0)
    assert isinstance(r4, cdpr_env.RobotResult) and r4.diverged is None
    # By name, as a setting, on the file that gives K.
    k = cdpr_env.simulate("B", robot=SIX_FILE, duration=2.0, settings={"plant.EA": 1.2e4})
    assert not np.array_equal(k.pose, cdpr_env.simulate("B", robot=SIX_FILE, duration=2.0).pose)
