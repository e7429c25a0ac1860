"""CableRobot-v1 on a planar robot file that the planar core does not run
(tests/robots/planar_six.toml: six cables, home off the origin): sizes from
the robot, the zero action against the core's closed-loop run, the env's
promises (checkers, seeding, vector equals single, copy and pickle) and the
refusals that name what does not apply to a planar robot."""
import copy
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import cdpr_env
from cdpr_env import _core
from cdpr_env.env import CableRobotEnvV1
from cdpr_env.spatial_env import (PlanarFileCableRobotEnvV1, RobotFileCableRobotEnvV1,
                                  SpatialCableRobotEnvV1, observation_names)
from cdpr_env.vector import CableRobotVectorEnvV1, PlanarFileCableRobotVectorEnvV1

SIX = str(Path(__file__).parent / "robots" / "planar_six.toml")
SHORT = dict(robot=SIX, episode_seconds=1.0)


def test_make_gives_the_planar_file_env_with_sizes_from_the_robot():
    env = gym.make("cdpr_env/CableRobot-v1", robot=SIX)
    u = env.unwrapped
    assert isinstance(u, PlanarFileCableRobotEnvV1) and isinstance(u, RobotFileCableRobotEnvV1)
    assert not isinstance(u, SpatialCableRobotEnvV1) and u.planar
    # 3 axes: 4 x 3 (error, rate, surface, ln rho) + 2 x 6 cables + 6 + 2 (+ 5).
    assert env.observation_space.shape == (37,) and env.action_space.shape == (5,)
    assert len(observation_names(6, planar=True)) == 37
    assert len(observation_names(6, "residual", planar=True)) == 32
    res = gym.make("cdpr_env/CableRobotResidual-v1", robot=SIX)
    assert res.observation_space.shape == (32,) and res.action_space.shape == (3,)
    obs, info = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    assert list(info["plant"]) == list(_core.PLANAR_PLANT_NAMES)
    assert info["stiffness"] == info["plant"]["plant.K"]
    assert u._core.axes == ["x", "y", "phi"] and u._core.plant_names == _core.PLANAR_PLANT_NAMES
    # The paper's robot file still gets the planar core's env.
    env = gym.make("cdpr_env/CableRobot-v1", robot="kntu_planar")
    assert type(env.unwrapped) is CableRobotEnvV1


def test_both_env_checkers_pass():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check

    for mode in ("gains", "residual"):
        check_env(gym.make("cdpr_env/CableRobot-v1", action_mode=mode, disable_env_checker=True,
                           **SHORT).unwrapped)
        sb3_check(CableRobotEnvV1(action_mode=mode, **SHORT), warn=False)


@pytest.mark.parametrize("case, task", [("A", "case_a"), ("B", "case_b")])
def test_zero_action_is_the_core_closed_loop_run(case, task):
    """The env on the file's own true plant, its speed floor and v1's bounds
    on ``rho`` passed to the core's run as settings: the same periods, bit
    for bit."""
    env = CableRobotEnvV1(robot=SIX, task=task, randomize_plant=False, episode_seconds=2.0)
    env.reset(seed=0)
    assert env.floor_rate[0] > 0  # the true frame is wider than the nominal one
    run = cdpr_env.simulate_robot(SIX, case, "composite", duration=2.0,
                                  settings={"ctrl.floor_rate": list(env.floor_rate),
                                            "ctrl.rho_min": 1e-3, "ctrl.rho_max": 5.0})
    assert tuple(run.pose_names) == ("x", "y", "phi")
    for k in range(1, 100):
        _, _, term, _, _ = env.step(np.zeros(5, np.float32))
        assert not term
        s = env.state()
        assert np.array_equal(s[:3], run.pose[20 * k]), k
        assert np.array_equal(s[6:12], run.q[20 * k]), k


def test_residual_moves_the_platform_its_way():
    def x_after(ax):
        env = CableRobotEnvV1(robot=SIX, action_mode="residual", randomize_plant=False,
                              task="case_b", episode_seconds=1.0)
        env.reset(seed=0)
        for _ in range(10):
            env.step(np.array([ax, 0.0, 0.0], np.float32))
        return env.state()[0]

    assert x_after(1.0) > x_after(0.0) > x_after(-1.0)


def test_seeded_rollouts_are_bit_identical_and_seeds_differ():
    def roll(seed):
        env = CableRobotEnvV1(**SHORT)
        obs, info = env.reset(seed=seed)
        out = [obs]
        rng = np.random.default_rng(1)
        for _ in range(50):
            obs, r, term, trunc, info_s = env.step(rng.uniform(-1, 1, 5).astype(np.float32))
            assert info_s["mse_z"] == 0.0
            # v1's bounds on law (9): rho in [1e-3, 5] on every axis.
            rho = np.exp(5 * 10 * np.arctanh(obs[9:12].astype(float) / 10))
            assert np.all((rho > 1e-3 * 0.999) & (rho < 5 * 1.001)), rho
            out.append(np.append(obs, r))
            if term or trunc:
                break
        return np.concatenate(out), info["plant"]

    a, pa = roll(3)
    b, pb = roll(3)
    c, pc = roll(4)
    assert np.array_equal(a, b) and pa == pb
    assert pa != pc


def test_vector_sub_env_equals_single_env_whatever_the_threads():
    for threads in (1, 2):
        vec = CableRobotVectorEnvV1(3, num_threads=threads, **SHORT)
        assert isinstance(vec, PlanarFileCableRobotVectorEnvV1)
        assert vec.plant_names == tuple(_core.PLANAR_PLANT_NAMES)
        vobs, vinfo = vec.reset(seed=5)
        single = CableRobotEnvV1(**SHORT)
        sobs, sinfo = single.reset(seed=7)
        assert np.array_equal(vobs[2], sobs)
        assert vinfo["plant"]["plant.Iz"][2] == sinfo["plant"]["plant.Iz"]
        rng = np.random.default_rng(0)
        done = False
        for _ in range(60):  # past the 50-step episode: autoreset included
            a = rng.uniform(-1, 1, (3, 5)).astype(np.float32)
            vobs, vr, vt, vtr, vi = vec.step(a)
            if done:
                sobs, _ = single.reset()
                sr, done = 0.0, False
            else:
                sobs, sr, st, stt, si = single.step(a[2])
                done = st or stt
                assert vi["mse_rot"][2] == si["mse_rot"]
            assert np.array_equal(vobs[2], sobs) and vr[2] == sr
        vec.close()


def test_copy_and_pickle_mid_episode_continue_identically():
    env = CableRobotEnvV1(**SHORT)
    env.reset(seed=2)
    for _ in range(10):
        env.step(np.full(5, 0.4, np.float32))
    twins = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    a = np.array([0.2, -0.5, 0.1, 0.9, -0.3], np.float32)
    want = env.step(a)
    for t in twins:
        got = t.step(a)
        assert np.array_equal(got[0], want[0]) and got[1] == want[1]


def test_reset_options_take_planar_references_about_home():
    env = CableRobotEnvV1(**SHORT)
    home = cdpr_env.robot_description(SIX)["home"]
    _, info = env.reset(seed=0, options={
        "stiffness": 2e4, "plant": {"plant.m": 3.5},
        "trajectory": {"name": "minjerk", "goal": [0.2, -0.1, 0.05], "duration": 0.5}})
    assert info["stiffness"] == 2e4 and info["plant"]["plant.m"] == 3.5
    ref = env._core.reference(np.array([0.0, 1.0]))
    assert np.allclose(ref[0], [home[0], home[1], 0.0], atol=1e-12)
    assert np.allclose(ref[1] - ref[0], [0.2, -0.1, 0.0], atol=1e-12)
    env.reset(options={"task": "case_b"})
    for _ in range(3):
        env.step(np.zeros(5, np.float32))


@pytest.mark.parametrize("kwargs, match", [
    (dict(task="case_s"), "task"),
    (dict(certified=True), "certified"),
    (dict(action_mode="residual", settings={"ctrl.Lambda": [1.0] * 6}), "ctrl.Lambda"),
    (dict(disturbance=-1.0), "disturbance"),
    (dict(tension_method="pott"), "closed_form"),
])
def test_bad_arguments_get_one_named_error(kwargs, match):
    with pytest.raises(cdpr_env.CdprError, match=match):
        CableRobotEnvV1(robot=SIX, **kwargs)


def test_refusals_name_what_does_not_apply_and_leave_the_env_usable():
    env = CableRobotEnvV1(**SHORT)
    env.reset(seed=0)
    for options, match in [({"task": "case_s"}, "options.task"),
                           ({"trajectory": "case_s"}, "trajectory"),
                           ({"trajectory": {"name": "circle", "radius": 0.2, "period": 5.0,
                                            "centre": [0.0] * 6}}, "centre"),
                           ({"trajectory": {"name": "circle", "radius": 3.0, "period": 5.0}},
                            "options.trajectory")]:
        with pytest.raises(cdpr_env.CdprError, match=match):
            env.reset(options=options)
    for a in (np.zeros(3), np.full(5, 2.0)):
        with pytest.raises(cdpr_env.InvalidParameterError, match="action"):
            env.step(a)
    obs, r, *_ = env.step(np.zeros(5, np.float32))
    assert np.all(np.isfinite(obs)) and np.isfinite(r)
    # Each class takes its own platform's robots.
    with pytest.raises(cdpr_env.InvalidParameterError, match="robot"):
        PlanarFileCableRobotEnvV1(robot="ipanema2")
    with pytest.raises(cdpr_env.InvalidParameterError, match="robot"):
        PlanarFileCableRobotEnvV1()
    with pytest.raises(cdpr_env.InvalidParameterError, match="robot"):
        SpatialCableRobotEnvV1(robot=SIX)
    with pytest.raises(cdpr_env.InvalidParameterError, match="planar core"):
        RobotFileCableRobotEnvV1(robot="kntu_planar")


def test_render_draws_the_planar_robot():
    env = CableRobotEnvV1(render_mode="rgb_array", **SHORT)
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.std() > 0


def test_the_sb3_adapter_runs_a_planar_file():
    from cdpr_env.sb3 import CableRobotSB3VecEnvV1

    venv = CableRobotSB3VecEnvV1(2, **SHORT)
    obs = venv.reset()
    assert obs.shape == (2, 37)
    assert set(venv.reset_infos[0]["plant"]) == set(_core.PLANAR_PLANT_NAMES)
    obs, reward, done, infos = venv.step(np.zeros((2, 5), np.float32))
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
    venv.close()


def test_the_certified_set_on_a_planar_file(tmp_path):
    """The analysis of the spatial robot's table on the planar composite loop
    finishes (the unbounded Schur iteration never returned on this robot's
    clustered drum modes) and certifies a set that excludes the paper's
    boundary-layer gain at the default Lambda and Kv (the hold is unstable
    there); a copy of the file with the table runs certified by default and
    pulls an uncertified gain action into the set."""
    from cdpr_env.certify import main, spatial_section

    assert _core.spatial_hold_radius(SIX, 1.0, 1.0, 1.0) > 1.0
    assert _core.spatial_hold_radius(SIX, 1.0, 3.0, 1.0) < 1.0
    d = _core.spatial_certify(SIX, 5, 2)
    lo, hi = np.array(d["lo"]), np.array(d["hi"])
    assert lo.shape == (5, 5) and 0.0 < lo[2, 2] <= hi[2, 2] < 1.0  # the default gains' cell
    assert hi[4, 0] == 0.0  # Lambda x3, Kv /3: nothing certified
    with pytest.raises(cdpr_env.InvalidParameterError, match="no certified gain table"):
        CableRobotEnvV1(robot=SIX, certified=True)
    copy = tmp_path / "six_certified.toml"
    copy.write_text(Path(SIX).read_text().rstrip("\n") + "\n\n" + spatial_section(SIX, 5, 2))
    env = CableRobotEnvV1(robot=str(copy), episode_seconds=1.0)
    assert env.certified
    env.reset(seed=0)
    for _ in range(8):  # the gain action is rate-limited to 0.2 per step
        obs, _, term, _, _ = env.step(np.array([1.0, 0.0, 0.0, 0.0, -1.0], np.float32))
        assert not term
    applied = 10 * np.arctanh(obs[-5:].astype(float) / 10)
    assert applied[0] < 1.0 - 1e-6 and applied[4] > -1.0 + 1e-6, applied
    assert main(["--check", "--robot", "kntu_planar"]) == 2


def test_observation_names_match_the_layout():
    """A setpoint off home shows in the entries the names give it."""
    env = CableRobotEnvV1(robot=SIX, randomize_plant=False, episode_seconds=1.0)
    names = observation_names(6, planar=True)
    obs, _ = env.reset(seed=0, options={"trajectory": {"name": "setpoint",
                                                       "pose": [0.004, -0.003, 0.002]}})
    raw = 10 * np.arctanh(obs.astype(float) / 10)
    at = {n: raw[i] for i, n in enumerate(names)}
    # Error = pose - reference (1 cm, 0.01 rad), the reference as an offset from home.
    np.testing.assert_allclose([at["error_x"], at["error_y"], at["error_phi"]],
                               [-0.4, 0.3, -0.2], atol=1e-5)
    np.testing.assert_allclose([at["ref_x"], at["ref_y"], at["ref_phi"]],
                               [0.004, -0.003, 0.002], atol=1e-6)
    assert at["ref_vx"] == at["ref_vy"] == at["ref_vphi"] == 0.0
    assert at["rate_x"] == at["rate_y"] == at["rate_phi"] == 0.0
    assert all(raw[names.index(f"tension_{i}")] > 0 for i in range(1, 7))
    assert at["phase"] == 0.0 and at["gain_action_Kv"] == 0.0


def _with_gains(tmp_path, section: str, name: str = "six_gains.toml") -> str:
    path = tmp_path / name
    path.write_text(Path(SIX).read_text() + "\n[gains]\n" + section + "\n")
    return str(path)


def test_a_gains_section_is_the_robots_default_gains(tmp_path):
    """A robot file's ``[gains]`` replace its platform's defaults wherever the
    file's gains are read: the closed-loop run equals the plain file's run
    with the same gains as settings, the hold the certifier analyses moves
    with them (three times the paper's ``Kv`` makes this robot's hold
    stable), and the env runs them."""
    kv = 3 * 600.0
    g = _with_gains(tmp_path, f"ctrl.Kv = {kv}\nctrl.Lambda = [12.0, 12.0, 8.0]")
    gains = cdpr_env.robot_description(g)["gains"]
    assert sorted(gains) == ["ctrl.Kv", "ctrl.Lambda"]
    assert list(gains["ctrl.Lambda"]) == [12.0, 12.0, 8.0]
    assert cdpr_env.robot_description(SIX)["gains"] == {}
    settings = {"ctrl.Kv": kv, "ctrl.Lambda": [12.0, 12.0, 8.0]}
    a = cdpr_env.simulate_robot(g, "B", duration=1.0)
    b = cdpr_env.simulate_robot(SIX, "B", duration=1.0, settings=settings)
    for name in ("pose", "q", "tension", "u", "rho"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert not np.array_equal(a.pose, cdpr_env.simulate_robot(SIX, "B", duration=1.0).pose)
    # Settings still apply over the file's gains.
    c = cdpr_env.simulate_robot(g, "B", duration=1.0, settings={"ctrl.Kv": 600.0})
    d = cdpr_env.simulate_robot(SIX, "B", duration=1.0, settings={"ctrl.Lambda": [12.0, 12.0, 8.0]})
    assert np.array_equal(c.pose, d.pose)

    kv_only = _with_gains(tmp_path, f"ctrl.Kv = {kv}", "six_kv.toml")
    from cdpr_env.certify import hold_radius

    r = hold_radius(kv_only)
    assert r == hold_radius(SIX, m_kv=3.0) and r < 1.0
    assert hold_radius(SIX) > 1.0 and hold_radius(SIX, stiffness=2e4) > 1.0

    env = CableRobotEnvV1(robot=g, episode_seconds=1.0)
    ref = CableRobotEnvV1(robot=SIX, episode_seconds=1.0, settings=settings)
    for e in (env, ref):
        e.reset(seed=3)
    for _ in range(5):
        o1, r1, *_ = env.step(np.zeros(5, np.float32))
        o2, r2, *_ = ref.step(np.zeros(5, np.float32))
        assert np.array_equal(o1, o2) and r1 == r2


def test_a_floor_release_in_the_file_is_the_envs_and_the_cores(tmp_path):
    """``ctrl.floor_release`` in ``[gains]``: the env's zero action is the
    core's run with the same setting (and the env's speed floor), bit for
    bit; the limit changes the run (the floor is held after Case B's moves);
    ``inf`` is no limit; bad values are refused by name."""
    g = _with_gains(tmp_path, "ctrl.floor_release = 30.0")
    env = CableRobotEnvV1(robot=g, task="case_b", randomize_plant=False, episode_seconds=2.0)
    env.reset(seed=0)
    floor = {"ctrl.floor_rate": list(env.floor_rate), "ctrl.rho_min": 1e-3, "ctrl.rho_max": 5.0}
    run = cdpr_env.simulate_robot(SIX, "B", "composite", duration=2.0,
                                  settings={**floor, "ctrl.floor_release": 30.0})
    plain = cdpr_env.simulate_robot(SIX, "B", "composite", duration=2.0, settings=floor)
    assert not np.array_equal(run.tension, plain.tension)
    for k in range(1, 100):
        env.step(np.zeros(5, np.float32))
        assert np.array_equal(env.state()[:3], run.pose[20 * k]), k
    unlimited = _with_gains(tmp_path, "ctrl.floor_release = inf", "six_inf.toml")
    a = cdpr_env.simulate_robot(unlimited, "B", "composite", duration=2.0, settings=floor)
    for name in ("pose", "tension", "u"):
        assert np.array_equal(getattr(a, name), getattr(plain, name)), name
    for bad in (0.0, -1.0, float("nan"), [1.0, 2.0]):
        with pytest.raises(cdpr_env.InvalidParameterError, match="'ctrl.floor_release'"):
            cdpr_env.simulate_robot(SIX, "B", duration=0.1, settings={"ctrl.floor_release": bad})


def test_bad_gains_get_one_error_naming_the_file_and_the_gain(tmp_path):
    import subprocess
    import sys

    for section, words in [("ctrl.Kvv = 1.0", ("gains.ctrl.Kvv", "did you mean 'ctrl.Kv'")),
                           ("ctrl.Lambda = [1.0, 2.0]", ("gains.ctrl.Lambda", "1 or 3")),
                           ("ctrl.eps = -0.1", ("gains.ctrl.eps",)),
                           ("ctrl.floor_release = 0.0",
                            ("gains.ctrl.floor_release", "must be > 0 (inf: no limit)"))]:
        g = _with_gains(tmp_path, section)
        with pytest.raises(cdpr_env.InvalidParameterError) as e:
            cdpr_env.robot_description(g)
        assert all(w in str(e.value) for w in ("six_gains.toml", *words)), str(e.value)
        bad = subprocess.run([sys.executable, "-m", "cdpr_env.cli", "simulate", "--robot", g,
                              "--csv", str(tmp_path / "never.csv")], capture_output=True, text=True)
        assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and words[0] in bad.stderr
        assert not (tmp_path / "never.csv").exists()
    planar_core = tmp_path / "kntu.toml"
    planar_core.write_text(Path(cdpr_env.__file__).parent.joinpath("robots", "kntu_planar.toml")
                           .read_text() + "\n[gains]\nctrl.Kv = 100.0\n")
    with pytest.raises(cdpr_env.InvalidParameterError, match="planar core"):
        cdpr_env.robot_description(str(planar_core))


def test_writing_a_table_keeps_the_sections_after_it():
    """``certify --robot FILE --write`` replaces the ``[certified]`` table only:
    a ``[gains]`` section written after an earlier table is kept (the first
    version cut the file at the table), and a file without a table gets one."""
    import tomllib

    from cdpr_env.certify import with_section

    base = Path(SIX).read_text()
    fresh = "[certified]\n# new\nstiffness = [1.0, 2.0]\nlo = [\n  [0.5],\n]\n"
    old = "[certified] # old\nstiffness = [3.0, 4.0]\nlo = [\n  [0.1],\n]\n"
    text = base + "\n" + old + "\n[gains]\nctrl.Kv = 1800.0\nctrl.Lambda = [\n12.0, 12.0, 8.0]\n"
    d = tomllib.loads(with_section(text, fresh))
    assert d["gains"] == {"ctrl": {"Kv": 1800.0, "Lambda": [12.0, 12.0, 8.0]}}
    assert d["certified"] == {"stiffness": [1.0, 2.0], "lo": [[0.5]]}
    assert {k: v for k, v in d.items() if k not in ("gains", "certified")} == tomllib.loads(base)
    assert tomllib.loads(with_section(base, fresh))["certified"]["stiffness"] == [1.0, 2.0]


def test_a_table_edited_under_is_refused(tmp_path):
    """A table records the digest of the sections it was computed from; after
    the file's ``[gains]`` (or bodies, or limits) change, the env refuses it by
    name instead of mapping actions onto a set computed for other gains."""
    from cdpr_env.certify import spatial_section

    g = _with_gains(tmp_path, "ctrl.Kv = 1800.0")
    text = Path(g).read_text() + "\n" + spatial_section(g, 3, 1)
    Path(g).write_text(text)
    env = CableRobotEnvV1(robot=g, episode_seconds=0.2)
    assert env.certified
    Path(g).write_text(text.replace("ctrl.Kv = 1800.0", "ctrl.Kv = 1500.0"))
    with pytest.raises(cdpr_env.InvalidParameterError, match="computed for other gains"):
        CableRobotEnvV1(robot=g, episode_seconds=0.2)
    assert not CableRobotEnvV1(robot=g, episode_seconds=0.2, certified=False).certified
    moved = tmp_path / "elsewhere.toml"  # the digest is of the contents, not the path
    moved.write_text(text)
    assert CableRobotEnvV1(robot=str(moved), episode_seconds=0.2).certified
