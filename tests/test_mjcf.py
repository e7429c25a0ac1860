"""The MuJoCo export against the core: the same equilibrium, the same
open-loop motion, slack cables included."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import cdpr_env

mujoco = pytest.importorskip("mujoco")

# A planar robot on six cables (the generic plant's planar instance).
SIX = str(Path(__file__).parent / "robots" / "planar_six.toml")


def load(robot):
    model = mujoco.MjModel.from_xml_string(cdpr_env.to_mjcf(robot))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    return model, data


def tensions(model, data):
    return model.tendon_stiffness * np.maximum(data.ten_length - model.tendon_lengthspring[:, 1], 0.0)


@pytest.mark.parametrize("robot", ["ipanema2", "kntu_planar", SIX])
def test_home_keyframe_is_the_cores_equilibrium(robot):
    model, data = load(robot)
    mujoco.mj_forward(model, data)
    ref = cdpr_env.open_loop(robot, np.zeros((1, model.nu)))
    np.testing.assert_allclose(tensions(model, data), ref.tension[0], rtol=1e-9)
    np.testing.assert_allclose(data.ctrl, cdpr_env.holding_torques(robot), rtol=1e-12)
    # At rest and balanced: no acceleration anywhere (platform and drums).
    assert np.abs(data.qacc).max() < 1e-8


@pytest.mark.parametrize("robot, reverse, periods", [("ipanema2", 3.0, 300), ("kntu_planar", 10.0, 2000), (SIX, 10.0, 1000)])
def test_open_loop_motion_agrees_with_the_core_with_a_slack_cable(robot, reverse, periods):
    model, data = load(robot)
    hold = cdpr_env.holding_torques(robot)
    torques = np.tile(hold, (periods, 1))
    torques[:, 0] = -reverse * hold[0]      # drum 0 pays out: its cable goes slack
    torques[:, 1] *= 1.3
    ref = cdpr_env.open_loop(robot, torques, dt=model.opt.timestep)   # the same RK4 step
    n = 3 if model.nq == 3 + model.nu else 7
    steps = int(round(1e-3 / model.opt.timestep))
    slack = 0
    for k in range(len(torques)):
        data.ctrl[:] = torques[k]
        for _ in range(steps):
            mujoco.mj_step(model, data)
        np.testing.assert_allclose(data.qpos[:n], ref.pose[k + 1], atol=1e-8)
        t = tensions(model, data)
        np.testing.assert_allclose(t, ref.tension[k + 1], atol=1e-6 * max(1.0, ref.tension[k + 1].max()))
        slack += t[0] == 0.0
    assert slack > 50                       # the dead band was exercised
    # The platform moved well beyond the tolerance.
    assert np.abs(ref.pose[-1][:2] - ref.pose[0][:2]).max() > 1e-3


def test_spatial_open_loop_agrees_over_two_seconds_without_slack():
    """2 s of +-20% sinusoidal torques on every drum of the IPAnema 2."""
    model, data = load("ipanema2")
    hold = cdpr_env.holding_torques("ipanema2")
    t = np.arange(2000) * 1e-3
    torques = hold * (1 + 0.2 * np.sin(2 * np.pi * np.outer(t, 0.5 + 0.3 * np.arange(8))))
    ref = cdpr_env.open_loop("ipanema2", torques, dt=model.opt.timestep)
    assert len(ref.pose) == 2001
    steps = int(round(1e-3 / model.opt.timestep))
    for k in range(2000):
        data.ctrl[:] = torques[k]
        for _ in range(steps):
            mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.qpos[:7], ref.pose[-1], atol=1e-6)
    assert np.abs(ref.pose[-1][:3] - ref.pose[0][:3]).max() > 0.05


def test_after_a_slack_episode_the_spatial_open_loop_amplifies_round_off():
    """Why the spatial slack case is checked over 0.3 s, not 2 s: after a
    slack cable re-tensions, the IPAnema 2 under constant drum torques leaves
    home on a path that amplifies any difference about 10x per 0.2 s. Two
    core runs 1e-12 apart in one torque grow 1e6 times further apart over 1.6
    s, as the core and MuJoCo do (whose round-off differs)."""
    hold = cdpr_env.holding_torques("ipanema2")
    torques = np.tile(hold, (2000, 1))
    torques[:60, 0] = -hold[0]
    torques[60:120, 0] = 3 * hold[0]
    a = cdpr_env.open_loop("ipanema2", torques, dt=1e-4)
    torques[0, 3] *= 1 + 1e-12
    b = cdpr_env.open_loop("ipanema2", torques, dt=1e-4)
    assert (a.tension[:, 0] <= 0).sum() > 100
    gap = np.abs(a.pose - b.pose).max(axis=1)
    assert gap[2000] > 1e5 * max(gap[400], 1e-16), (gap[400], gap[2000])


def test_export_command_and_errors(tmp_path):
    run = [sys.executable, "-m", "cdpr_env.cli", "export-mjcf"]
    out = subprocess.run(run + ["--robot", "ipanema2"], capture_output=True, text=True, check=True)
    assert mujoco.MjModel.from_xml_string(out.stdout).ntendon == 8
    f = tmp_path / "planar.xml"
    subprocess.run(run + ["--robot", "kntu_planar", "--out", str(f), "--timestep", "5e-4"], check=True)
    m = mujoco.MjModel.from_xml_path(str(f))
    assert m.ntendon == 4 and m.opt.timestep == 5e-4
    # A robot file by path: its numbers reach the model.
    src = (cdpr_env.ROBOTS_DIR / "ipanema2.toml").read_text().replace("mass = 12.0", "mass = 13.5")
    (tmp_path / "heavy.toml").write_text(src)
    heavy = mujoco.MjModel.from_xml_string(cdpr_env.to_mjcf(tmp_path / "heavy.toml"))
    assert heavy.body("platform").mass[0] == 13.5
    for args, word in ((["--robot", "nope"], "robot"), (["--robot", "ipanema2", "--timestep", "1"], "timestep")):
        bad = subprocess.run(run + args, capture_output=True, text=True)
        assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and word in bad.stderr


def test_axial_stiffness_robot_keyframe_is_balanced(tmp_path):
    src = (cdpr_env.ROBOTS_DIR / "ipanema2.toml").read_text()
    i = src.index("[true]")
    f = tmp_path / "ea.toml"
    f.write_text(src[:i] + src[i:].replace("stiffness = 5.0e4", "axial_stiffness = 2.0e5", 1))
    model = mujoco.MjModel.from_xml_string(cdpr_env.to_mjcf(f))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    ref = cdpr_env.open_loop(f, np.zeros((1, 8)))
    np.testing.assert_allclose(tensions(model, data), ref.tension[0], rtol=1e-9)
    assert np.abs(data.qacc).max() < 1e-8
