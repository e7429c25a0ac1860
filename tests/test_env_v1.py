"""CableRobot-v1: certified action set, reward and observation, conventions."""
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import cdpr_env
from cdpr_env import _core
from cdpr_env.env import CableRobotEnvV1
from cdpr_env.vector import CableRobotVectorEnvV1

PAPER = {"Lambda": 10.0, "k": 2.0, "eps": 0.05, "Gamma": 0.25, "Kv": 600.0}


def test_registered_with_conventions():
    env = gym.make("cdpr_env/CableRobot-v1")
    assert env.spec.max_episode_steps == 1000
    assert env.unwrapped.dt == 0.02 and env.metadata["render_fps"] == 50
    obs, info = env.reset(seed=1)
    assert obs.shape == (33,) and env.observation_space.contains(obs)
    assert set(info["plant"]) >= {"plant.m", "plant.K"} and info["stiffness"] == info["plant"]["plant.K"]
    fast = gym.make("cdpr_env/CableRobot-v1", agent_dt=0.05, episode_seconds=2.0).unwrapped
    assert fast.dt == 0.05 and fast.metadata["render_fps"] == 20


def test_both_env_checkers_pass():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check

    for mode in ("gains", "residual"):
        check_env(gym.make("cdpr_env/CableRobot-v1", action_mode=mode, episode_seconds=1.0,
                           disable_env_checker=True).unwrapped)
        sb3_check(CableRobotEnvV1(action_mode=mode, episode_seconds=1.0), warn=False)


def test_zero_action_is_the_paper_gains_and_the_uncertified_run():
    kw = dict(task="case_a", randomize_plant=False, stiffness=1e3, episode_seconds=4.0)
    a, b = CableRobotEnvV1(**kw), CableRobotEnvV1(certified=False, **kw)
    oa, _ = a.reset(seed=0)
    ob, _ = b.reset(seed=0)
    same = 0
    for _ in range(200):
        oa, ra, *_, ia = a.step(np.zeros(5, np.float32))
        ob, rb, *_, ib = b.step(np.zeros(5, np.float32))
        assert ia["gains"] == PAPER
        rho = np.exp(5 * 10 * np.arctanh(oa[9:12].astype(np.float64) / 10))  # squashed ln(rho)/5
        if np.all(rho[:2] < 0.49) and rho[2] < 0.19:
            assert np.array_equal(oa, ob) and ra == rb
            same += 1
        else:
            break
    assert same >= 50, same


def test_unsafe_corner_is_pulled_into_the_certified_set():
    env = CableRobotEnvV1(task="case_b", randomize_plant=False, stiffness=1e4, episode_seconds=4.0)
    env.reset(seed=0)
    corner = np.array([1, 1, -1, 1, -1], np.float32)  # Lambda x3, k x4, eps /4, Kv /3
    for _ in range(20):
        obs, *_, info = env.step(corner)
    applied = np.arctanh(obs[-5:].astype(np.float64) / 10) * 10
    a_lam, a_kv = applied[0], applied[4]
    assert a_lam < 1 - 1e-6 and a_kv > -1 + 1e-6  # moved towards the paper's gains
    assert abs(a_lam / a_kv - (-1.0)) < 1e-4  # along the segment to the origin
    g = info["gains"]
    # k x4 / eps /4 would be 16 x Table 1's k / eps: capped at the table's largest edge.
    hi_max = np.max(_core.CERTIFIED_HI)
    assert g["k"] / g["eps"] <= hi_max * (2.0 + 0.1) / 0.05
    assert g["Lambda"] < 30.0 and g["Kv"] > 200.0


def test_stiffness_is_drawn_over_the_range_and_checked():
    env = CableRobotEnvV1(episode_seconds=1.0)
    ks = [env.reset(seed=s)[1]["stiffness"] for s in range(40)]
    assert min(ks) >= 1e3 and max(ks) <= 1e5
    assert min(ks) < 3e3 and max(ks) > 3e4  # both of the paper's cases in distribution
    with pytest.raises(cdpr_env.InvalidParameterError, match="stiffness_range"):
        CableRobotEnvV1(stiffness_range=(1e3, 1e6))
    CableRobotEnvV1(stiffness_range=(1e3, 1e6), certified=False)
    with pytest.raises(cdpr_env.InvalidParameterError, match="certified"):
        CableRobotEnvV1(certified="yes")
    with pytest.raises(cdpr_env.InvalidParameterError, match="t_max"):
        CableRobotEnvV1(t_max=0.0)


def test_reward_terms_sum_and_penalty_is_fixed():
    env = CableRobotEnvV1(episode_seconds=2.0, w_vibration=1.0, termination_penalty=7.0)
    env.reset(seed=3)
    keys = ["reward_tracking", "reward_tension", "reward_chatter", "reward_termination",
            "reward_vibration"]
    for _ in range(20):
        _, r, term, _, info = env.step(np.ones(5, np.float32))
        assert abs(r - sum(info[k] for k in keys)) < 1e-12
        assert info["reward_vibration"] < 0
    # A 300 N push the cables cannot resist ends the episode early with exactly
    # the fixed penalty, however many steps are left.
    env = CableRobotEnvV1(episode_seconds=2.0, termination_penalty=7.0,
                          settings={"plant.Td": [300.0, 0.0, 0.0]})
    env.reset(seed=0)
    for _ in range(100):
        *_, term, trunc, info = env.step(np.zeros(5, np.float32))
        if term:
            assert info["reward_termination"] == -7.0
            break
    else:
        pytest.fail("the overloaded plant never terminated")


def _same_info(sync: dict, native: dict, where: str) -> None:
    """Same keys, and the same values, nested dicts and masks included."""
    assert set(sync) == set(native), f"{where}: {set(sync) ^ set(native)}"
    for k, v in sync.items():
        if isinstance(v, dict):
            _same_info(v, native[k], f"{where}.{k}")
        else:
            a, b = np.asarray(v), np.asarray(native[k])
            if a.dtype == object:
                assert list(a) == list(b), f"{where}.{k}"
            else:
                assert np.array_equal(a.astype(float), b.astype(float)), f"{where}.{k}"


def test_info_keys_match_across_single_sync_and_native_vector():
    # SyncVectorEnv of single envs is the reference: the native vector env
    # must report the same keys, nested dicts and values, at reset and step.
    n, kw = 3, dict(episode_seconds=1.0, reset_noise_scale=0.05)
    sync = gym.vector.SyncVectorEnv([lambda: CableRobotEnvV1(**kw) for _ in range(n)])
    native = CableRobotVectorEnvV1(n, **kw)
    _, sinfo = sync.reset(seed=3)
    _, ninfo = native.reset(seed=3)
    _same_info(sinfo, ninfo, "reset")
    assert set(ninfo["plant"]) - {k for k in ninfo["plant"] if k.startswith("_")} == set(
        _core.PLANT_NAMES)
    rng = np.random.default_rng(1)
    for t in range(5):
        a = rng.uniform(-1, 1, (n, 5)).astype(np.float32)
        *_, sinfo = sync.step(a)
        *_, ninfo = native.step(a)
        _same_info(sinfo, ninfo, f"step {t}")
    assert list(ninfo["termination_reason"]) == [""] * n
    single = CableRobotEnvV1(**kw)
    _, info0 = single.reset(seed=3)
    *_, info = single.step(np.zeros(5, np.float32))
    assert all(info["gain_" + g] == v for g, v in info["gains"].items())
    assert info0["stiffness"] == info0["plant"]["plant.K"]


def test_sb3_adapter_infos_have_the_single_env_keys():
    from cdpr_env.sb3 import CableRobotSB3VecEnvV1

    single = CableRobotEnvV1(episode_seconds=1.0)
    _, reset_info = single.reset(seed=4)
    *_, info = single.step(np.zeros(5, np.float32))
    vec = CableRobotSB3VecEnvV1(2, episode_seconds=1.0)
    vec.seed(4)
    vec.reset()
    assert vec.reset_infos[0] == reset_info
    _, _, _, infos = vec.step(np.zeros((2, 5), np.float32))
    assert set(info) <= set(infos[0])
    assert infos[0]["gains"] == info["gains"]
    vec.close()


def test_vector_sub_env_equals_single_env():
    vec = CableRobotVectorEnvV1(3, episode_seconds=1.0)
    vobs, _ = vec.reset(seed=5)
    single = CableRobotEnvV1(episode_seconds=1.0)
    sobs, _ = single.reset(seed=7)
    assert np.array_equal(vobs[2], sobs)
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.uniform(-1, 1, (3, 5)).astype(np.float32)
        vobs, *_ = vec.step(a)
        sobs, *_ = single.step(a[2])
        assert np.array_equal(vobs[2], sobs)


def test_falsification_quick_suite_has_no_divergence():
    out = subprocess.run([sys.executable, "-m", "cdpr_env.falsify", "--quick"],
                         capture_output=True, text=True, timeout=300)
    assert "total terminated" in out.stdout, out.stderr
    rows = [line.split() for line in out.stdout.splitlines()[1:-1]]
    assert all(int(r[3]) == 0 for r in rows), out.stdout  # no family diverged


def test_rendering_opens_no_pyplot_figure_and_keeps_the_backend():
    import matplotlib
    import matplotlib.pyplot as plt

    backend = matplotlib.get_backend()
    plt.close("all")
    envs = [CableRobotEnvV1(render_mode="rgb_array", episode_seconds=1.0) for _ in range(25)]
    frames = []
    for e in envs:
        e.reset(seed=0)
        e.step(np.zeros(5, np.float32))
        frames.append(e.render())
    assert plt.get_fignums() == [] and matplotlib.get_backend() == backend
    assert frames[0].shape == (400, 460, 3) and frames[0].dtype == np.uint8
    # The colour bar: the plasma colour map's top colour appears in the frame.
    top = (np.array(matplotlib.colormaps["plasma"](1.0)[:3]) * 255).round()
    assert (np.abs(frames[0].astype(int) - top).sum(axis=2) < 12).sum() > 20
    for e in envs:
        e.close()


def test_reset_noise_starts_balanced_off_the_origin():
    quiet, noisy = CableRobotEnvV1(), CableRobotEnvV1(reset_noise_scale=0.05)
    _, iq = quiet.reset(seed=4)
    _, i_n = noisy.reset(seed=4)
    assert iq["plant"] == i_n["plant"]  # the noise is drawn after everything else
    np.testing.assert_array_equal(quiet.unwrapped._core.reference(np.linspace(0, 20, 9)),
                                  noisy.unwrapped._core.reference(np.linspace(0, 20, 9)))
    s = noisy.state()
    assert np.all(np.abs(s[:3]) <= 0.05) and np.any(s[:3] != 0) and np.all(s[3:6] == 0)
    assert np.all(quiet.state()[:3] == 0)
    vec = CableRobotVectorEnvV1(2, reset_noise_scale=0.05)
    vec.reset(seed=3)
    np.testing.assert_array_equal(vec.state(1), s)
    _, _, _, _, info = noisy.step(np.zeros(5, np.float32))
    assert info["min_tension"] > 15
    with pytest.raises(cdpr_env.InvalidParameterError, match="reset_noise_scale"):
        CableRobotEnvV1(reset_noise_scale=0.5)


def test_plant_ranges_are_arguments_and_checked():
    env = CableRobotEnvV1(plant_ranges={"plant.m": (2.5, 2.5), "plant.xA": (1.9, 2.0)})
    for seed in range(5):
        _, info = env.reset(seed=seed)
        assert info["plant"]["plant.m"] == 2.5
        assert 1.9 <= info["plant"]["plant.xA"] <= 2.0
        assert 0.02 <= info["plant"]["plant.Iz"] <= 0.04  # the default range
    # The defaults given explicitly draw the same episodes as no argument.
    a, b = CableRobotEnvV1(), CableRobotEnvV1(plant_ranges=dict(cdpr_env.env.PLANT_RANGES))
    assert np.array_equal(a.reset(seed=9)[0], b.reset(seed=9)[0])
    assert a.reset(seed=9)[1] == b.reset(seed=9)[1]
    with pytest.raises(cdpr_env.InvalidParameterError, match=r"plant_ranges\['plant.m'\].*certified"):
        CableRobotEnvV1(plant_ranges={"plant.m": (1.0, 3.0)})
    wide = CableRobotEnvV1(certified=False, plant_ranges={"plant.m": (4.0, 4.0)})
    assert wide.reset(seed=0)[1]["plant"]["plant.m"] == 4.0
    for bad, match in [({"plant.q": (1, 2)}, "unknown setting"), ({"plant.m": (3.0, 2.0)}, "above"),
                       ({"plant.m": (2.0,)}, "low, high"), ({"plant.m": (2.0, float("nan"))}, "> 0"),
                       ([1, 2], "setting: ")]:
        with pytest.raises(cdpr_env.InvalidParameterError, match=match):
            CableRobotEnvV1(plant_ranges=bad)
    with pytest.raises(cdpr_env.InvalidParameterError, match="plant_ranges"):
        CableRobotVectorEnvV1(2, plant_ranges={"plant.Im": (0.1, 0.2)})


def test_reference_families_are_arguments():
    times = np.linspace(5.0, 20.0, 61)
    for family in ("circle", "lissajous", "minjerk"):
        env = CableRobotEnvV1(reference_families=(family,))
        for seed in range(4):
            env.reset(seed=seed)
            ref = env.unwrapped._core.reference(times)
            moving = np.ptp(ref[:, :2], axis=0).max() > 1e-9
            if family == "circle":
                assert moving and np.all(ref[:, 2] == 0.0)
            elif family == "lissajous":
                assert moving and np.ptp(ref[:, 2]) > 0.0
            else:
                assert not moving  # at rest at its goal after at most 5 s
    # Named in a different order or all three: the default stream.
    a = CableRobotEnvV1()
    b = CableRobotEnvV1(reference_families=("minjerk", "circle", "lissajous"))
    for seed in range(3):
        a.reset(seed=seed), b.reset(seed=seed)
        assert np.array_equal(a._core.reference(times), b._core.reference(times))
    for bad in [(), ("spiral",), "circles"]:
        with pytest.raises(cdpr_env.InvalidParameterError, match="reference_families"):
            CableRobotEnvV1(reference_families=bad)


def _planar_floor_rate_numpy(xs, ys):
    """The planar speed floor's rates by the docs' rule, in NumPy: the largest
    Jacobian-row differences between the model's anchors and anchor
    rectangles ``xA x yA`` at the box's corners, over ``|x|, |y| <= 0.5``,
    ``|phi| <= 0.15``, over the drum radius."""
    d = cdpr_env.robot_description("kntu_planar")
    a0, b, r = d["nominal"]["anchors"], d["true"]["attach"], d["nominal"]["drum_radius"]
    bv = bw = 0.0
    for xa in xs:
        for ya in ys:
            a1 = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [xa / 2, ya / 2]
            for x in np.linspace(-0.5, 0.5, 5):
                for y in np.linspace(-0.5, 0.5, 5):
                    for phi in (-0.15, 0.0, 0.15):
                        c, s = np.cos(phi), np.sin(phi)
                        arm = b @ np.array([[c, -s], [s, c]]).T
                        rows = []
                        for a, bb in ((a0, d["nominal"]["attach"] @ np.array([[c, -s], [s, c]]).T), (a1, arm)):
                            u = a - ([x, y] + bb)
                            u /= np.linalg.norm(u, axis=1)[:, None]
                            rows.append((u, bb[:, 0] * u[:, 1] - bb[:, 1] * u[:, 0]))
                        bv = max(bv, np.linalg.norm(rows[0][0] - rows[1][0], axis=1).max())
                        bw = max(bw, np.abs(rows[0][1] - rows[1][1]).max())
    return bv / r, bw / r


def test_the_planar_speed_floor_is_opt_in_with_rates_numpy_agrees_with():
    assert CableRobotEnvV1().floor_rate == (0.0, 0.0)
    env = CableRobotEnvV1(fast_term_floor=True)
    assert np.allclose(env.floor_rate, _planar_floor_rate_numpy((1.8, 2.2), (1.8, 2.2)), rtol=1e-9)
    fixed = CableRobotEnvV1(fast_term_floor=True, randomize_plant=False)
    assert np.allclose(fixed.floor_rate, _planar_floor_rate_numpy((2.2,), (2.2,)), rtol=1e-9)
    vec = CableRobotVectorEnvV1(2, fast_term_floor=True, episode_seconds=1.0)
    vec.reset(seed=0)
    obs, *_ = vec.step(np.zeros((2, 5), np.float32))
    assert np.isfinite(obs).all()
    vec.close()
    with pytest.raises(cdpr_env.InvalidParameterError, match="fast_term_floor"):
        CableRobotEnvV1(fast_term_floor=1)


def test_the_planar_core_env_takes_its_own_tension_method_and_refuses_others():
    # Its step is the paper's (null_shift); robot files' envs take the others.
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # v1 is not the newest
        for robot in (None, "kntu_planar"):
            kw = {} if robot is None else {"robot": robot}
            a = gym.make("cdpr_env/CableRobot-v1", tension_method="null_shift", **kw)
            b = gym.make("cdpr_env/CableRobot-v1", **kw)
            oa, _ = a.reset(seed=3)
            ob, _ = b.reset(seed=3)
            for _ in range(5):
                oa = a.step(np.zeros(a.action_space.shape, np.float32))[0]
                ob = b.step(np.zeros(b.action_space.shape, np.float32))[0]
            np.testing.assert_array_equal(oa, ob)
            a.close()
            b.close()
            with pytest.raises(cdpr_env.InvalidParameterError, match="tension_method.*'min_norm'"):
                gym.make("cdpr_env/CableRobot-v1", tension_method="min_norm", **kw)
        with pytest.raises(cdpr_env.InvalidParameterError, match="tension_method"):
            gym.make_vec("cdpr_env/CableRobot-v1", num_envs=2, vectorization_mode="vector_entry_point",
                         tension_method="closed_form")
