"""CableRobot-v1 on a spatial robot: sizes from the robot, the planar env's
promises (checkers, seeding, vector equals single, copy and pickle, refused
actions), the zero action against the core's composite run."""
import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import cdpr_env
from cdpr_env import _core
from cdpr_env.env import CableRobotEnvV1
from cdpr_env.spatial_env import SpatialCableRobotEnvV1, observation_names
from cdpr_env.vector import CableRobotVectorEnvV1, SpatialCableRobotVectorEnvV1

SHORT = dict(robot="ipanema2", episode_seconds=1.0)


def test_make_gives_the_spatial_env_with_sizes_from_the_robot():
    env = gym.make("cdpr_env/CableRobot-v1", robot="ipanema2")
    u = env.unwrapped
    assert isinstance(u, SpatialCableRobotEnvV1) and isinstance(u, CableRobotEnvV1)
    assert env.observation_space.shape == (59,) and env.action_space.shape == (5,)
    assert len(observation_names(8)) == 59 and len(observation_names(8, "residual")) == 54
    res = gym.make("cdpr_env/CableRobotResidual-v1", robot="ipanema2")
    assert res.observation_space.shape == (54,) and res.action_space.shape == (6,)
    obs, info = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    assert set(info["plant"]) == set(_core.SPATIAL_PLANT_NAMES)
    assert info["stiffness"] == info["plant"]["plant.K"]
    # The planar env is unchanged, and a planar robot file gives it.
    assert gym.make("cdpr_env/CableRobot-v1").observation_space.shape == (33,)


def _robot_file(path, extra_anchor, extra_attach):
    """The IPAnema 2 file with a ninth cable."""
    desc = cdpr_env.robot_description("ipanema2")

    def rows(a, extra):
        a = np.vstack([np.asarray(a, float), extra])
        return "[" + ", ".join("[" + ", ".join(repr(float(v)) for v in r) + "]" for r in a) + "]"

    text = [f'name = "cut"', 'kind = "spatial"', f"gravity = {desc['gravity']!r}",
            "[home]", f"position = {list(map(float, desc['home']))}",
            "[limits]", f"t_min = {desc['t_min']!r}", f"t_max = {desc['t_max']!r}"]
    for sec in ("nominal", "true"):
        b = desc[sec]
        text += [f"[{sec}]", f"mass = {float(b['mass'])!r}",
                 f"inertia = {np.asarray(b['inertia'], float).ravel().tolist()}",
                 f"drum_radius = {float(b['drum_radius'])!r}",
                 f"drum_inertia = {float(np.asarray(b['drum_inertia'])[0])!r}",
                 f"stiffness = {float(np.asarray(b['stiffness'])[0])!r}",
                 f"anchors = {rows(b['anchors'], extra_anchor)}",
                 f"attach = {rows(b['attach'], extra_attach)}"]
    path.write_text("\n".join(text) + "\n")
    return path


def test_a_nine_cable_robot_file_sizes_the_spaces(tmp_path):
    path = _robot_file(tmp_path / "nine.toml", [0.0, 3.0, 5.0], [0.0, 0.1, 0.25])
    assert cdpr_env.robot_description(path)["cables"] == 9
    env = CableRobotEnvV1(robot=str(path), randomize_plant=False, task="case_s",
                          episode_seconds=1.0)
    assert isinstance(env, SpatialCableRobotEnvV1)
    assert env.observation_space.shape == (38 + 18 + 5,)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(np.zeros(5, np.float32))
    assert np.all(np.isfinite(obs))


def test_both_env_checkers_pass():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check

    for mode in ("gains", "residual"):
        check_env(gym.make("cdpr_env/CableRobot-v1", action_mode=mode, disable_env_checker=True,
                           **SHORT).unwrapped)
        sb3_check(CableRobotEnvV1(action_mode=mode, **SHORT), warn=False)


@pytest.mark.parametrize("floor", [True, False])
def test_zero_action_is_the_core_composite_run(floor):
    """With the env's speed floor passed to the core as ``ctrl.floor_rate``;
    without it, the core's plain composite law."""
    env = CableRobotEnvV1(robot="ipanema2", task="case_s", randomize_plant=False,
                          episode_seconds=2.0, certified=False, fast_term_floor=floor)
    env.reset(seed=0)
    assert (env.floor_rate[0] > 0) == floor
    settings = {"ctrl.floor_rate": list(env.floor_rate)} if floor else None
    run = cdpr_env.simulate("S", "composite", robot="ipanema2", duration=2.0, settings=settings)
    for k in range(1, 100):
        env.step(np.zeros(5, np.float32))
        s = env.state()
        assert np.array_equal(s[:7], run.pose[20 * k]), k


def test_seeded_rollouts_are_bit_identical_and_seeds_differ():
    def roll(seed):
        env = CableRobotEnvV1(**SHORT)
        obs, info = env.reset(seed=seed)
        out = [obs]
        rng = np.random.default_rng(1)
        for _ in range(50):
            obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, 5).astype(np.float32))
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
        assert isinstance(vec, SpatialCableRobotVectorEnvV1)
        vobs, vinfo = vec.reset(seed=5)
        single = CableRobotEnvV1(**SHORT)
        sobs, sinfo = single.reset(seed=7)
        assert np.array_equal(vobs[2], sobs)
        assert vinfo["plant"]["plant.m"][2] == sinfo["plant"]["plant.m"]
        rng = np.random.default_rng(0)
        done = False
        for _ in range(60):  # past the 50-step episode: autoreset included
            a = rng.uniform(-1, 1, (3, 5)).astype(np.float32)
            vobs, vr, vt, vtr, vi = vec.step(a)
            if done:  # next-step autoreset: the vector env resets, reward 0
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
    data = env._core.__reduce__()[1][0]
    with pytest.raises(cdpr_env.CdprError, match="unpickle"):
        _core._spatial_env_from_bytes(data[: len(data) // 2])


def test_bad_actions_are_refused_and_the_env_stays_usable():
    env = CableRobotEnvV1(**SHORT)
    env.reset(seed=0)
    for a in (np.full(5, 1.5), np.array([np.nan, 0, 0, 0, 0]), np.zeros(6), np.zeros(4)):
        with pytest.raises(cdpr_env.InvalidParameterError, match="action"):
            env.step(a)
    obs, r, *_ = env.step(np.zeros(5))
    assert np.all(np.isfinite(obs)) and np.isfinite(r)
    vec = CableRobotVectorEnvV1(2, **SHORT)
    vec.reset(seed=0)
    with pytest.raises(cdpr_env.InvalidParameterError, match=r"actions\[1\]"):
        vec.step(np.array([[0.0] * 5, [2.0] + [0.0] * 4]))
    vec.step(np.zeros((2, 5)))


@pytest.mark.parametrize("kwargs, match", [
    (dict(certified="yes"), "certified"),
    (dict(disturbance=-1.0), "disturbance"),
    (dict(task="case_a"), "task"),
    (dict(plant_ranges={"plant.m": (1, 2)}), "plant_ranges"),
    (dict(plant_ranges={"mass": (3, 2)}), "mass"),
    (dict(stiffness_range=(0.0, 1e5)), "plant_ranges.stiffness"),
    (dict(settings={"plant.mass": 3.0}), "plant.m"),
    (dict(tension_method="pott"), "closed_form"),
    (dict(controller="composite_pid"), "controller"),
])
def test_bad_arguments_get_one_named_error(kwargs, match):
    with pytest.raises(cdpr_env.CdprError, match=match):
        CableRobotEnvV1(robot="ipanema2", **kwargs)


def test_reset_options_fix_the_episode():
    env = CableRobotEnvV1(**SHORT)
    _, info = env.reset(seed=0, options={"stiffness": 2e5, "plant": {"plant.m": 11.0},
                                         "trajectory": {"name": "minjerk",
                                                        "goal": [0.3, 0, 0.1, 0.05, 0, 0],
                                                        "duration": 0.8}})
    assert info["stiffness"] == 2e5 and info["plant"]["plant.m"] == 11.0
    ref = env._core.reference(np.array([0.0, 2.0]))
    assert np.allclose(ref[1] - ref[0], [0.3, 0.0, 0.1])
    for bad, match in [({"trajectory": {"name": "circle", "radius": 0.2}}, "period"),
                       ({"trajectory": {"name": "circle", "radius": 0.2, "period": 5, "bogus": 1}},
                        "bogus"),
                       ({"plant": {"ctrl.Kv": 3.0}}, "plant"),
                       ({"stiffness": -1.0}, "stiffness"),
                       ({"stiffness": 5e3}, "certified table"),
                       ({"trajectory": {"name": "setpoint", "pose": [50, 0, 0, 0, 0, 0]}},
                        "anchors' box")]:
        with pytest.raises(cdpr_env.CdprError, match=match):
            env.reset(options=bad)
    env.step(np.zeros(5))


def test_random_references_stay_feasible_and_plants_follow_the_file_ranges():
    env = CableRobotEnvV1(robot="ipanema2", episode_seconds=2.0)
    desc = cdpr_env.robot_description("ipanema2")
    for seed in range(6):
        _, info = env.reset(seed=seed)
        p = info["plant"]
        assert 10.0 <= p["plant.m"] <= 14.0 and 1e4 <= p["plant.K"] <= 1e6
        assert 1.0 <= p["frame_scale"] <= 1.1
        ref = env._core.reference(np.linspace(0, 2.0, 50))
        assert np.all(np.abs(ref[:, :2]) < 3.5) and np.all((ref[:, 2] > 1.5) & (ref[:, 2] < 4.5))
    narrow = CableRobotEnvV1(robot="ipanema2", plant_ranges={"mass": (11.0, 11.0)},
                             stiffness_range=(3e4, 3e4), episode_seconds=1.0)
    _, info = narrow.reset(seed=0)
    assert info["plant"]["plant.m"] == 11.0 and info["plant"]["plant.K"] == 3e4
    assert desc["kind"] == "spatial"


def test_render_gives_a_3d_frame_and_episodes_record(tmp_path):
    from cdpr_env import video

    env = CableRobotEnvV1(render_mode="rgb_array", **SHORT)
    env.reset(seed=0)
    env.step(np.zeros(5))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 0
    out = video.record_episode(env, tmp_path / "ep.gif", seed=0, max_steps=4)
    assert out.read_bytes()[:6] == b"GIF89a"


def test_sb3_adapter_on_the_spatial_robot():
    from cdpr_env.sb3 import CableRobotSB3VecEnvV1

    venv = CableRobotSB3VecEnvV1(2, action_mode="residual", **SHORT)
    venv.seed(0)  # fixed plants: some of the box slacken a cable early (docs/spatial_env.md)
    obs = venv.reset()
    assert obs.shape == (2, 54) and set(venv.reset_infos[0]["plant"]) == set(_core.SPATIAL_PLANT_NAMES)
    for _ in range(50):  # same-step autoreset: the 50th step ends the episode
        obs, rew, dones, infos = venv.step(np.zeros((2, 6), np.float32))
    assert dones.all() and "terminal_observation" in infos[0] and "mse_z" in infos[0]
    venv.close()


def _certified_bounds():
    """The rho floor and the boundary-layer gain cap the certified env applies
    at the zero action, computed here from the robot file's table as the docs
    state the mapping."""
    import tomllib

    table = tomllib.loads((cdpr_env.ROBOTS_DIR / "ipanema2.toml").read_text())["certified"]
    c = len(table["grid"]) // 2
    lo, hi = table["lo"][c][c], table["hi"][c][c]
    k = [2.0, 2.0, 2.0, 1.0, 1.0, 1.0]
    eps = [0.05, 0.05, 0.05, 0.1, 0.1, 0.1]
    rho0 = [0.1, 0.1, 0.1, 0.01, 0.01, 0.01]
    rmin, cap = [], []
    for i in range(6):
        g0 = (k[i] + rho0[i]) / eps[i]
        top = max(hi * g0 * eps[i] - k[i], 1e-3)
        rmin.append(min(max(1e-3, lo * g0 * eps[i] - k[i]), min(5.0, top)))
        cap.append(hi * g0)
    return rmin, cap


def test_certified_zero_action_is_the_core_run_with_bounded_adaptation():
    env = CableRobotEnvV1(robot="ipanema2", task="case_s", randomize_plant=False,
                          episode_seconds=2.0)
    assert env.certified
    env.reset(seed=0)
    rmin, cap = _certified_bounds()
    assert min(rmin[:3]) > 0.5  # the table raises rho well above rho0 = 0.1
    run = cdpr_env.simulate("S", "composite", robot="ipanema2", duration=2.0,
                            settings={"ctrl.rho_min": rmin, "ctrl.gain_cap": cap,
                                      "ctrl.floor_rate": list(env.floor_rate)})
    for k in range(1, 100):
        env.step(np.zeros(5, np.float32))
        assert np.array_equal(env.state()[:7], run.pose[20 * k]), k


def test_the_certified_cap_widens_the_layer_and_lets_the_force_grow():
    """On the plant and reference that strayed 0.7 m when the certified env
    capped rho itself (11.7 kg, frame 1.099): rho passes the old cap of
    0.97, and the peak tracking cost stays small."""
    env = CableRobotEnvV1(robot="ipanema2", episode_seconds=6.0)
    env.reset(seed=10073)
    peak, rho_top = 0.0, 0.0
    for _ in range(300):
        obs, _, term, _, info = env.step(np.zeros(5, np.float32))
        peak = max(peak, -info["reward_tracking"])
        rho_top = max(rho_top, float(np.exp(50 * np.arctanh(obs[18:21].astype(float) / 10)).max()))
        assert not term
    assert rho_top > 2.0 and peak < 15.0, (rho_top, peak)


def test_uncertified_corners_are_pulled_into_the_certified_set():
    env = CableRobotEnvV1(robot="ipanema2", episode_seconds=2.0)
    env.reset(seed=0)
    for _ in range(10):  # past the rate limit
        obs, _, term, _, info = env.step(np.array([1.0, 1.0, -1.0, 1.0, -1.0], np.float32))
    applied = obs[-5:]
    # Lambda and Kv pulled to the origin (no certified cell with a_Lambda > 0
    # on the segment), eps kept at its default.
    assert abs(applied[0]) < 0.05 and abs(applied[4]) < 0.05 and applied[2] == 0.0
    assert info["gains"]["eps"] == 0.05 and not term
    free = CableRobotEnvV1(robot="ipanema2", certified=False, episode_seconds=2.0)
    free.reset(seed=0)
    for _ in range(10):
        obs, *_ = free.step(np.array([1.0, 1.0, -1.0, 1.0, -1.0], np.float32))
    assert np.allclose(obs[-5:], np.tanh(np.array([1.0, 1.0, -1.0, 1.0, -1.0]) / 10) * 10, atol=1e-6)


def test_certified_arguments_outside_the_table_are_refused():
    for kw, match in [(dict(plant_ranges={"mass": (10.0, 14.0)}), "plant_ranges.mass"),
                      (dict(stiffness_range=(5e3, 1e6)), "plant_ranges.stiffness"),
                      (dict(stiffness=2e6), "plant_ranges.stiffness"),
                      (dict(settings={"ctrl.Kv": 50.0}), "settings")]:
        with pytest.raises(cdpr_env.InvalidParameterError, match=match):
            CableRobotEnvV1(robot="ipanema2", **kw)
        CableRobotEnvV1(robot="ipanema2", certified=False, **kw)  # fine uncertified


def test_certified_table_recomputes_and_a_bad_table_is_refused(tmp_path):
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "cdpr_env.certify", "--robot", "ipanema2", "--check"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    text = (cdpr_env.ROBOTS_DIR / "ipanema2.toml").read_text()
    bad = text.replace("grid = [-1.0, -0.75,", "grid = [-0.75, -1.0,")
    (tmp_path / "bad.toml").write_text(bad)
    with pytest.raises(cdpr_env.InvalidParameterError, match="certified.grid"):
        cdpr_env.robot_description(tmp_path / "bad.toml")
    head = text.split("\n[certified]\n")[0]
    (tmp_path / "none.toml").write_text(head)
    assert not cdpr_env.robot_description(tmp_path / "none.toml")["certified"]
    with pytest.raises(cdpr_env.InvalidParameterError, match="no certified gain table"):
        CableRobotEnvV1(robot=str(tmp_path / "none.toml"), certified=True)
    assert not CableRobotEnvV1(robot=str(tmp_path / "none.toml")).certified


def test_hold_radius_predicts_growth_in_simulation():
    """Radius above 1 at twice the default boundary-layer gain on soft cables
    (K = 1e4), below 1 at the default: a run with rho frozen there (k = 0,
    Gamma huge) shakes itself loose in the first case only."""
    stable = _core.spatial_hold_radius("ipanema2", 1.0, 1.0, 1.0, stiffness=1e4)
    unstable = _core.spatial_hold_radius("ipanema2", 1.0, 1.0, 2.378, stiffness=1e4)
    assert stable < 1.0 < unstable
    spread = {}
    for m in (1.0, 2.378):
        rho = [m * (2.0 + 0.1)] * 3 + [m * (1.0 + 0.01)] * 3
        run = cdpr_env.simulate("S", "composite", robot="ipanema2", duration=6.0, stiffness=1e4,
                                trajectory="setpoint", settings={
                                    "ctrl.k": 0.0, "ctrl.rho0": rho, "ctrl.rho_min": rho,
                                    "ctrl.rho_max": rho, "ctrl.Gamma": 1e12})
        assert not run.diverged
        # Each cable's tension swing in the second and the last second.
        t = run.tension
        spread[m] = [float((w.max(axis=0) - w.min(axis=0)).max()) for w in (t[1000:2000], t[-1000:])]
    assert spread[1.0][1] < 0.01 < spread[1.0][0], spread  # decays
    assert spread[2.378][1] > max(10.0, spread[2.378][0]), spread  # grows


def test_falsification_quick_suite_on_the_spatial_robot_terminates_nothing():
    from cdpr_env import falsify

    assert falsify.main(["--quick", "--robot", "ipanema2"]) == 0
    assert falsify.main(["--quick", "--robot", "ipanema2", "--action-mode", "residual"]) == 0


def _rz(a):
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def _ry(a):
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def _rx(a):
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def _floor_rate_numpy(frames):
    """The speed floor's rates from the docs' rule, in NumPy: the largest
    translational and rotational differences between the nominal and the
    scaled frame's Jacobian rows over the references' reach, over r."""
    import tomllib

    f = tomllib.loads((cdpr_env.ROBOTS_DIR / "ipanema2.toml").read_text())
    a0, b = np.array(f["nominal"]["anchors"]), np.array(f["nominal"]["attach"])
    home, r = np.array(f["home"]["position"]), f["nominal"]["drum_radius"]
    tilts = [(0, 0, 0), (0.15, 0, 0), (-0.15, 0, 0), (0, 0.08, 0), (0, -0.08, 0),
             (0, 0, 0.08), (0, 0, -0.08)]
    bv = bw = 0.0
    for s in frames:
        a1 = a0 * np.array([s, s, 1.0])
        for x in np.linspace(-1, 1, 5):
            for y in np.linspace(-1, 1, 5):
                for z in np.linspace(-0.4, 0.4, 3):
                    for yaw, pitch, roll in tilts:
                        rot = _rz(yaw) @ _ry(pitch) @ _rx(roll)
                        p, arm = home + [x, y, z], b @ rot.T
                        rows = []
                        for a in (a0, a1):
                            u = a - (p + arm)
                            u /= np.linalg.norm(u, axis=1)[:, None]
                            rows.append((u, np.cross(arm, u)))
                        bv = max(bv, np.linalg.norm(rows[0][0] - rows[1][0], axis=1).max())
                        bw = max(bw, np.linalg.norm(rows[0][1] - rows[1][1], axis=1).max())
    return bv / r, bw / r


def test_the_speed_floor_rates_follow_the_frame_box_as_numpy_computes_them():
    env = CableRobotEnvV1(**SHORT)
    assert np.allclose(env.floor_rate, _floor_rate_numpy((1.0, 1.1)), rtol=1e-9)
    fixed = CableRobotEnvV1(**SHORT, randomize_plant=False, certified=False)
    assert np.allclose(fixed.floor_rate, _floor_rate_numpy((1.05, 1.05)), rtol=1e-9)
    assert CableRobotEnvV1(**SHORT, fast_term_floor=False).floor_rate == (0.0, 0.0)
    vec = CableRobotVectorEnvV1(2, **SHORT, fast_term_floor=False)
    vec.close()
    with pytest.raises(cdpr_env.InvalidParameterError, match="fast_term_floor"):
        CableRobotEnvV1(**SHORT, fast_term_floor="yes")
    with pytest.raises(cdpr_env.InvalidParameterError, match="ctrl.floor_rate"):
        cdpr_env.simulate("S", "composite", robot="ipanema2", duration=0.1,
                          settings={"ctrl.floor_rate": [1.0]})


def test_the_speed_floor_keeps_the_box_plant_that_slackened_a_cable_in_tension():
    """A plant of the box (10.25 kg, frame 1.089, K = 4.8e4) and its reference
    slacken a cable at 0.24 s under the zero action without the floor."""
    runs = {}
    for floor in (True, False):
        env = CableRobotEnvV1(**SHORT, fast_term_floor=floor)
        _, info = env.reset(seed=161)
        assert abs(info["plant"]["frame_scale"] - 1.0889) < 1e-4
        low = np.inf
        for _ in range(50):
            _, _, term, trunc, info = env.step(np.zeros(5, np.float32))
            low = min(low, info["min_tension"])
            if term or trunc:
                break
        runs[floor] = (info.get("termination_reason", ""), low)
    assert runs[False][0] == "cable_slack", runs
    assert runs[True][0] == "" and runs[True][1] > 20.0, runs


def test_a_disturbance_pushes_the_platform_and_leaves_the_draws_alone():
    """A constant force of 40 N (random direction) at home: the plant and
    the reference drawn are those of the undisturbed env with the same seed,
    and the held platform is pushed off (the plant's own response to the
    force is checked in the core's energy test)."""
    hold = {"trajectory": {"name": "setpoint", "pose": [0, 0, 0, 0, 0, 0]}}
    runs = {}
    for d in (0.0, 40.0):
        env = CableRobotEnvV1(**SHORT, disturbance=d, certified=False)
        _, info = env.reset(seed=3, options=hold)
        for _ in range(10):
            _, _, term, _, step = env.step(np.zeros(5, np.float32))
            assert not term
        runs[d] = (info["plant"], env.state()[:3].copy())
    assert runs[0.0][0] == runs[40.0][0]
    push = runs[40.0][1] - runs[0.0][1]
    assert 1e-6 < np.linalg.norm(push) < 0.05, push
    # Two envs, the same seed and disturbance: the same episode.
    a, b = (CableRobotEnvV1(**SHORT, disturbance=40.0) for _ in range(2))
    a.reset(seed=5)
    b.reset(seed=5)
    for _ in range(5):
        oa, *_ = a.step(np.zeros(5, np.float32))
        ob, *_ = b.step(np.zeros(5, np.float32))
    assert np.array_equal(oa, ob)


@pytest.mark.parametrize("value", [0.0, -1.0, [1.0] * 4, float("nan")])
def test_bad_gain_caps_are_refused_by_name(value):
    with pytest.raises(cdpr_env.CdprError, match="ctrl.gain_cap"):
        cdpr_env.simulate("S", "composite", robot="ipanema2", duration=0.1,
                          settings={"ctrl.gain_cap": value})
