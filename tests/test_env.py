"""The Gymnasium env, the native vector env and the SB3 adapter."""
import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.utils.env_checker import data_equivalence

import cdpr_env  # noqa: F401  (registers the env)
from cdpr_env import InvalidParameterError, UnknownParameterError, simulate
from cdpr_env.env import ENV_ID, CableRobotEnv
from cdpr_env.vector import CableRobotVectorEnv


def rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, trunc, info))
        if term or trunc:
            obs, _ = env.reset()
            out.append(obs)
    return out


@pytest.mark.parametrize("mode", ["gains", "residual"])
def test_gymnasium_env_checker(mode):
    env = gym.make(ENV_ID, action_mode=mode, task="random", randomize_plant=True)
    gym_check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("mode", ["gains", "residual"])
def test_sb3_env_checker(mode):
    from stable_baselines3.common.env_checker import check_env

    check_env(CableRobotEnv(action_mode=mode, task="case_b"), warn=True)


def test_make_vec_with_vector_entry_point():
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", task="case_b")
    assert isinstance(venv.unwrapped, CableRobotVectorEnv)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    obs, info = venv.reset(seed=0)
    assert obs.shape == (3, 31) and obs.dtype == np.float32
    obs, rew, term, trunc, info = venv.step(venv.action_space.sample())
    assert rew.shape == (3,) and term.dtype == bool
    assert info["reward_tracking"].shape == (3,) and info["_reward_tracking"].all()
    assert venv.single_action_space.shape == (5,)
    venv.close()


@pytest.mark.parametrize("mode", ["gains", "residual"])
def test_seeded_rollouts_are_identical(mode):
    kw = dict(action_mode=mode, task="random", randomize_plant=True, obs_noise=1e-3,
              disturbance=2.0, episode_seconds=0.4)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (45, 5 if mode == "gains" else 3)).astype(np.float32)
    a = rollout(gym.make(ENV_ID, **kw), 42, actions)
    b = rollout(gym.make(ENV_ID, **kw), 42, actions)
    assert data_equivalence(a, b, exact=True)
    c = rollout(gym.make(ENV_ID, **kw), 43, actions)
    assert not data_equivalence(a, c, exact=True)


@pytest.mark.parametrize("threads", [1, 2])
def test_vector_sub_env_equals_single_env(threads):
    kw = dict(action_mode="gains", task="random", randomize_plant=True, obs_noise=1e-3,
              episode_seconds=0.3)
    n, steps = 4, 40
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (steps, n, 5)).astype(np.float32)
    venv = CableRobotVectorEnv(n, num_threads=threads, **kw)
    obs, _ = venv.reset(seed=7)
    vec_trace = [obs]
    for k in range(steps):
        vec_trace.append(venv.step(actions[k])[:4])
    for i in range(n):
        env = CableRobotEnv(**kw)
        o, _ = env.reset(seed=7 + i)
        assert np.array_equal(o, vec_trace[0][i])
        autoreset = False
        for k in range(steps):
            vo, vr, vterm, vtrunc = (x[i] for x in vec_trace[k + 1])
            if autoreset:  # next-step autoreset: this step resets and ignores the action
                o, _ = env.reset()
                r, term, trunc = 0.0, False, False
            else:
                o, r, term, trunc, _ = env.step(actions[k, i])
            assert np.array_equal(o, vo), (i, k)
            assert r == vr and term == vterm and trunc == vtrunc, (i, k)
            autoreset = term or trunc
    venv.close()


def test_vector_results_do_not_depend_on_num_envs():
    kw = dict(task="random", randomize_plant=True, episode_seconds=0.2)
    a = CableRobotVectorEnv(2, **kw)
    b = CableRobotVectorEnv(5, **kw)
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    assert np.array_equal(oa, ob[:2])
    for _ in range(25):
        act = np.full((5, 5), 0.3, np.float32)
        ra = a.step(act[:2])
        rb = b.step(act)
        assert np.array_equal(ra[0], rb[0][:2]) and np.array_equal(ra[1], rb[1][:2])


@pytest.mark.parametrize("task,case", [("case_a", "A"), ("case_b", "B")])
def test_zero_gain_action_reproduces_core_composite_run(task, case):
    env = CableRobotEnv(action_mode="gains", task=task, episode_seconds=2.0)
    env.reset(seed=0)
    ref = simulate(case, "composite", duration=2.0)
    for k in range(1, 101):
        env.step(np.zeros(5, np.float32))
        np.testing.assert_array_equal(env.state(), ref.state[20 * k])


def test_copy_and_pickle_mid_episode_continue_identically():
    env = CableRobotEnv(task="random", randomize_plant=True, obs_noise=1e-3)
    env.reset(seed=5)
    rng = np.random.default_rng(2)
    for _ in range(30):
        env.step(rng.uniform(-1, 1, 5).astype(np.float32))
    clones = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    actions = rng.uniform(-1, 1, (40, 5)).astype(np.float32)
    want = [env.step(a) for a in actions]
    for c in clones:
        got = [c.step(a) for a in actions]
        assert data_equivalence(want, got, exact=True)


def test_bad_actions_are_refused_and_env_still_works():
    env = gym.make(ENV_ID, action_mode="residual").unwrapped
    env.reset(seed=0)
    before = env.state()
    for bad in ([2.0, 0.0, 0.0], [np.nan, 0.0, 0.0], [np.inf, 0, 0], [0.0, 0.0]):
        with pytest.raises(InvalidParameterError, match="action"):
            env.step(np.array(bad, np.float32))
    np.testing.assert_array_equal(env.state(), before)
    obs, r, term, trunc, info = env.step(np.zeros(3, np.float32))
    assert np.isfinite(obs).all() and np.isfinite(r)
    venv = CableRobotVectorEnv(2, action_mode="residual")
    venv.reset(seed=0)
    with pytest.raises(InvalidParameterError, match=r"actions\[1\]"):
        venv.step(np.array([[0, 0, 0], [0, 5, 0]], np.float32))
    venv.step(np.zeros((2, 3), np.float32))


def test_bad_constructor_arguments():
    with pytest.raises(UnknownParameterError, match="action_mode"):
        CableRobotEnv(action_mode="torques")
    with pytest.raises(UnknownParameterError, match="task"):
        CableRobotEnv(task="case_c")
    with pytest.raises(InvalidParameterError, match="agent_dt"):
        CableRobotEnv(agent_dt=0.0155)
    with pytest.raises(InvalidParameterError, match="stiffness"):
        CableRobotEnv(stiffness=-1.0)
    with pytest.raises(InvalidParameterError, match="obs_noise"):
        CableRobotEnv(obs_noise=float("nan"))
    with pytest.raises(InvalidParameterError, match="render_mode"):
        CableRobotEnv(render_mode="human")
    with pytest.raises(UnknownParameterError, match="options"):
        CableRobotEnv().reset(options={"plant_mass": 2.0})
    with pytest.raises(InvalidParameterError, match="options.trajectory"):
        CableRobotEnv().reset(options={"trajectory": {"radius": 0.1}})
    with pytest.raises(UnknownParameterError, match="trajectory"):
        CableRobotEnv().reset(options={"trajectory": "spiral"})


def test_reset_options_fix_plant_task_and_trajectory():
    env = CableRobotEnv(task="random", randomize_plant=True)
    held_out = {"plant.m": 2.2, "plant.Iz": 0.025, "plant.Im": 0.65, "plant.xA": 2.1,
                "plant.yA": 2.05}
    opts = {"task": "case_b", "plant": held_out, "stiffness": 8000.0}
    a, _ = env.reset(seed=1, options=opts)
    b, _ = env.reset(seed=2, options=opts)
    assert np.array_equal(a, b)  # nothing random left in the first observation
    c, _ = env.reset(seed=1, options={"task": "case_b"})
    assert not np.array_equal(a, c)  # the randomised plant differs
    env.reset(options={"trajectory": {"name": "circle", "radius": 0.1, "period": 6.0,
                                       "centre": [-0.1, 0.0, 0.0]}})
    for _ in range(50):
        env.step(np.zeros(5, np.float32))
    with pytest.raises(InvalidParameterError, match="plant.m"):
        env.reset(options={"plant": {"plant.m": -1.0}})
    env.step(np.zeros(5, np.float32))  # still usable after the refused reset


def test_gains_are_rate_limited_projected_and_reported():
    env = CableRobotEnv(action_mode="gains", task="case_b")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1, 1, -1, 1, -1], np.float32))
    g = info["gains"]
    assert g["Lambda"] == pytest.approx(10 * 3**0.2)
    assert g["eps"] == pytest.approx(0.05 * 4**-0.2)
    assert g["Kv"] > 0.6 * 1.05
    for _ in range(10):
        _, _, _, _, info = env.step(np.array([1, 1, -1, 1, -1], np.float32))
    assert info["gains"]["Lambda"] == pytest.approx(30.0)
    assert info["gains"]["Kv"] == pytest.approx(200.0)


def test_reward_terms_sum_to_reward():
    env = CableRobotEnv(task="random", action_mode="residual")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(20):
        _, r, _, _, info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        terms = (info["reward_tracking"] + info["reward_tension"] + info["reward_chatter"]
                 + info["reward_termination"])
        assert r == terms
        assert info["reward_chatter"] <= 0 and info["reward_tracking"] < 0


def test_divergent_gains_terminate_with_a_reason():
    # Removing nearly all of the fast term's damping at K = 1e3 is what the paper
    # shows to be unstable; the projection keeps Kv > Im only.
    env = CableRobotEnv(action_mode="gains", task="case_a",
                        settings={"ctrl.Kv": 0.7})
    env.reset(seed=0)
    for _ in range(500):
        obs, r, term, trunc, info = env.step(np.zeros(5, np.float32))
        assert np.isfinite(obs).all() and np.isfinite(r)
        if term:
            break
    assert term and info["termination_reason"] in ("diverged", "cable_slack", "left_workspace")
    assert info["reward_termination"] < 0


def test_render_rgb_array():
    env = CableRobotEnv(render_mode="rgb_array", task="case_b")
    env.reset(seed=0)
    env.step(np.zeros(5, np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0
    env.close()


def test_sb3_vecenv_adapter():
    from cdpr_env.sb3 import CableRobotSB3VecEnv

    venv = CableRobotSB3VecEnv(3, task="case_b", episode_seconds=0.1)
    venv.seed(11)
    obs = venv.reset()
    assert obs.shape == (3, 31)
    single = CableRobotEnv(task="case_b", episode_seconds=0.1)
    o1, _ = single.reset(seed=12)
    assert np.array_equal(obs[1], o1)
    for k in range(5):
        obs, rew, done, infos = venv.step(np.zeros((3, 5), np.float32))
    assert done.all()
    assert all(i["TimeLimit.truncated"] for i in infos)
    assert all(i["terminal_observation"].shape == (31,) for i in infos)
    # Same-step reset: the returned obs is already the next episode's first one.
    assert np.allclose(obs[:, :3], 0.0)
    assert venv.get_attr("action_mode") == ["gains"] * 3
    venv.set_attr("tag", 5, indices=[0])
    assert venv.get_attr("tag", indices=0) == [5]
    assert venv.env_method("state", indices=[2])[0].shape == (14,)
    assert venv.env_is_wrapped(gym.Wrapper) == [False] * 3


def test_sb3_ppo_runs_on_the_adapter():
    from stable_baselines3 import PPO

    from cdpr_env.sb3 import CableRobotSB3VecEnv

    venv = CableRobotSB3VecEnv(2, task="case_b", episode_seconds=0.2)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=32)


def test_the_cores_take_one_config_object_and_reset_without_options():
    """The env configuration crosses into the core as one checked object;
    its errors name the parameter when it is made, and every core's reset
    takes its options object or none."""
    from cdpr_env import _core
    with pytest.raises(cdpr_env.InvalidParameterError, match="agent_dt"):
        _core.EnvConfig(agent_dt=0.0105)
    cfg = _core.EnvConfig(task="case_b", episode_seconds=1.0)
    a, b = _core.CoreEnv(cfg, 3), _core.CoreEnv(cfg, 3)
    np.testing.assert_array_equal(a.reset(), b.reset(_core.ResetOptions()))
    batch = _core.CoreBatch([3, 4], cfg)
    obs = np.zeros((2, batch.obs_dim), np.float32)
    batch.reset(obs)
    np.testing.assert_array_equal(obs[0], a.reset())
    batch.reset_one(1, obs[1], _core.ResetOptions(stiffness=2e3))
    with pytest.raises(cdpr_env.InvalidParameterError, match="stiffness"):
        batch.reset(obs, _core.ResetOptions(stiffness=-1.0))
    s = _core.CoreSpatialEnv(_core.SpatialEnvConfig("ipanema2", episode_seconds=1.0))
    assert s.reset().shape == (s.obs_dim,)
