"""Held-out evaluation, policy directories, the tuning and training scripts."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from cdpr_env import evaluation, policies
from cdpr_env._core import InvalidParameterError, UnknownParameterError
from cdpr_env.env import CableRobotEnvV1

ROOT = Path(__file__).resolve().parent.parent
TRAINING = ROOT / "training"


def episodes(seconds=2.0):
    raw = [
        {"name": "a", "group": "K=1e3", "seed": 11, "stiffness": 1e3, "episode_seconds": seconds},
        {"name": "b", "group": "K=1e5", "seed": 12, "stiffness": 1e5, "episode_seconds": seconds},
        {"name": "c", "group": "K=1e5", "seed": 13, "episode_seconds": seconds,
         "plant": {"plant.m": 2.9}, "trajectory": {"name": "circle", "radius": 0.1, "period": 4.0}},
        {"name": "case_b", "group": "case B", "seed": 14, "task": "case_b", "randomize_plant": False,
         "stiffness": 1e4, "episode_seconds": seconds},
    ]
    return [evaluation.check_episode(e, "test") for e in raw]


def single_env_episode(ep, action, **kw):
    """What evaluation promises an episode is: a single env, reset with the seed."""
    env = CableRobotEnvV1(task=ep["task"], randomize_plant=ep["randomize_plant"],
                          episode_seconds=ep["episode_seconds"], **kw)
    _, info = env.reset(seed=ep["seed"], options=evaluation._options(ep))
    ret, track, n, mse, late = 0.0, 0.0, 0, np.zeros(3), 0
    while True:
        _, r, term, trunc, i = env.step(action)
        ret += r
        track -= i["reward_tracking"]
        n += 1
        if i["time"] - env.agent_dt >= evaluation.TRANSIENT_S - 1e-9:
            mse += [i["mse_x"], i["mse_y"], i["mse_phi"]]
            late += 1
        if term or trunc:
            return info, {"return": ret, "tracking_cost": track / n, "steps": n,
                          "terminated": i["termination_reason"],
                          "rms": np.sqrt(mse / late) if late else None}


@pytest.mark.parametrize("policy", [policies.paper(), policies.constant("c", [0.5, -0.3, 0.2, 0.9, -0.6]),
                                    policies.controller("composite_ctc")], ids=lambda p: p.name)
def test_batched_evaluation_equals_single_env_episodes(policy):
    eps = episodes(6.0)
    res = evaluation.run_policy(policy, eps)
    action = np.asarray(policy.act(np.zeros((1, 1))), np.float32)[0]
    for ep, r in zip(eps, res):
        info, ref = single_env_episode(ep, action, controller=policy.controller,
                                       action_mode=policy.action_mode)
        assert r["name"] == ep["name"] and r["group"] == ep["group"]
        assert r["return"] == ref["return"] and r["tracking_cost"] == ref["tracking_cost"]
        assert r["steps"] == ref["steps"] and r["terminated"] == ref["terminated"]
        assert r["plant"] == info["plant"]
        np.testing.assert_array_equal(r["rms_error_after_5s"], ref["rms"])
    assert res[0]["stiffness"] == 1e3 and res[1]["stiffness"] == 1e5
    assert res[2]["plant"]["plant.m"] == 2.9


def test_every_policy_sees_the_same_plant_and_reference():
    eps = episodes()
    a = evaluation.run_policy(policies.paper(), eps)
    b = evaluation.run_policy(policies.controller("composite_pid"), eps)
    assert [x["plant"] for x in a] == [x["plant"] for x in b]
    env = CableRobotEnvV1()
    for ep in eps[:2]:
        # The reference of a random episode depends only on the seed.
        refs = []
        for mode, ctrl in (("gains", "composite"), ("residual", "composite_ctc")):
            e = CableRobotEnvV1(action_mode=mode, controller=ctrl)
            e.reset(seed=ep["seed"], options=evaluation._options(ep))
            refs.append(e.unwrapped._core.reference(np.linspace(0, 20, 50)))
        np.testing.assert_array_equal(*refs)
    env.close()


def test_mse_info_is_the_squared_pose_error():
    # One control period per step: the step's mean is the period's value.
    env = CableRobotEnvV1(agent_dt=0.001, episode_seconds=0.5)
    env.reset(seed=3)
    for _ in range(300):
        _, _, term, trunc, info = env.step(np.zeros(5, np.float32))
        e = env.state()[:3] - env.unwrapped._core.reference(np.array([info["time"]]))[0]
        np.testing.assert_allclose([info["mse_x"], info["mse_y"], info["mse_phi"]], e**2,
                                   rtol=1e-12, atol=1e-300)
    assert max(e**2) > 0


def test_suite_errors_name_the_field(tmp_path):
    def bad(data, field):
        p = tmp_path / "s.json"
        p.write_text(json.dumps(data))
        with pytest.raises(InvalidParameterError, match=field):
            evaluation.load_suite(p)

    good = {"name": "x", "group": "g", "seed": 1}
    bad({"episodes": []}, "episodes")
    bad({"episodes": [{"group": "g", "seed": 1}]}, "'name'")
    bad({"episodes": [{**good, "seed": -1}]}, "'seed'")
    bad({"episodes": [{**good, "seed": 1.5}]}, "'seed'")
    bad({"episodes": [{**good, "stifness": 1e3}]}, "'stifness'")
    bad({"episodes": [{**good, "stiffness": float("nan")}]}, "'stiffness'")
    bad({"episodes": [{**good, "plant": {"sim.control_dt": 3e-3}}]}, "'plant'")
    bad({"episodes": [good, good]}, "duplicate")
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(InvalidParameterError, match="suite"):
        evaluation.load_suite(tmp_path / "broken.json")


def test_shipped_suites_load_and_cover_the_stiffness_range():
    test = evaluation.load_suite(TRAINING / "suites" / "test.json")
    val = evaluation.load_suite(TRAINING / "suites" / "validation.json")
    groups = {e["group"] for e in test}
    assert {"K=1e3", "K=3e3", "K=1e4", "K=3e4", "K=1e5", "case A", "case B"} <= groups
    assert not {e["seed"] for e in test if e["randomize_plant"]} & {e["seed"] for e in val}
    # Training streams (seeds below 1e6) never meet a suite's seeds.
    assert min(e["seed"] for e in test + val) >= 1_000_000


def test_policy_resolution_and_errors(tmp_path):
    assert policies.resolve("paper").action_mode == "gains"
    c = policies.resolve("controller:composite_ctc")
    assert (c.action_mode, c.controller) == ("residual", "composite_ctc")
    with pytest.raises(UnknownParameterError, match="controller"):
        policies.resolve("controller:pid")
    with pytest.raises(InvalidParameterError, match="policy"):
        policies.resolve(str(tmp_path / "nowhere"))
    d = tmp_path / "p"
    d.mkdir()
    (d / "policy.json").write_text(json.dumps({"kind": "constant", "action_mode": "gains",
                                               "action": [0, 0, 0, 0, 2]}))
    with pytest.raises(InvalidParameterError, match="action"):
        policies.resolve(str(d))
    (d / "policy.json").write_text(json.dumps({"kind": "magic", "action_mode": "gains"}))
    with pytest.raises(InvalidParameterError, match="kind"):
        policies.resolve(str(d))
    with pytest.raises(InvalidParameterError, match="controller"):
        CableRobotEnvV1(controller="composite_pid")  # gains actions need the composite law


def test_policy_agent_dt_is_the_env_it_runs_under(tmp_path):
    d = tmp_path / "slow"
    d.mkdir()
    a = [0.4, 0.2, 0.8, 0.3, -0.2]
    (d / "policy.json").write_text(json.dumps({"kind": "constant", "action_mode": "gains",
                                               "action": a, "agent_dt": 0.2}))
    p = policies.resolve(str(d))
    assert p.agent_dt == 0.2
    ep = episodes(6.0)[0]
    r = evaluation.run_policy(p, [ep])[0]
    _, ref = single_env_episode(ep, np.asarray(a, np.float32), agent_dt=0.2)
    assert r["steps"] == ref["steps"] == 30 and r["tracking_cost"] == ref["tracking_cost"]
    # Same episode (plant, reference), other decision rate: another result.
    assert r["plant"] == evaluation.run_policy(policies.constant("c", a), [ep])[0]["plant"]
    for bad in (0, -1, "0.2", True, 1e3):
        (d / "policy.json").write_text(json.dumps({"kind": "constant", "action_mode": "gains",
                                                   "action": a, "agent_dt": bad}))
        with pytest.raises(InvalidParameterError, match="agent_dt"):
            policies.resolve(str(d))


def test_shipped_fixed_gains_policy_is_a_constant_in_the_box():
    p = policies.resolve("fixed_gains", TRAINING / "policies")
    a = p.act(np.zeros((2, 33), np.float32))
    assert a.shape == (2, 5) and np.all(np.abs(a) <= 1) and np.any(a != 0)
    assert p.meta["tracking_cost"] < p.meta["paper_tracking_cost"]


def test_sb3_policy_directory_round_trip(tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from cdpr_env.sb3 import CableRobotSB3VecEnvV1

    venv = VecNormalize(CableRobotSB3VecEnvV1(2, episode_seconds=1.0))
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(128)
    policies.save_sb3(tmp_path / "ppo", model, "ppo", "gains", venv, revision="test")
    p = policies.load_dir(tmp_path / "ppo")
    obs = np.random.default_rng(0).normal(size=(4, 33)).astype(np.float32)
    expect = model.predict(venv.normalize_obs(obs), deterministic=True)[0]
    np.testing.assert_array_equal(p.act(obs), expect)
    assert p.meta["revision"] == "test" and p.name == "ppo"


def test_markdown_groups_seed_families():
    eps = episodes()
    res = evaluation.evaluate([policies.paper()], eps)
    res["policies"]["ppo_gains_seed0"] = res["policies"]["paper"]
    res["policies"]["ppo_gains_seed1"] = res["policies"]["paper"]
    text = evaluation.markdown(res)
    assert "ppo_gains (2 seeds)" in text and "+- 0.000" in text
    assert res["policies"]["paper"]["groups"]["K=1e5"]["episodes"] == 2


def squash(x):
    return 10.0 * np.tanh(np.asarray(x, float) / 10.0)


def test_schedule_features_follow_their_definitions():
    raw = np.zeros(33)
    raw[0:3] = [3.0, 4.0, 2.0]                 # e = 3 cm, 4 cm, 0.02 rad
    raw[6:9] = [0.0, 3.0, 4.0]                 # |S| / 0.1 = 5
    raw[9:12] = [-1.0, -0.5, 0.0]              # ln(rho) / 5
    raw[12:16] = [0.05, 0.2, 0.3, 0.4]         # 15 N is the smallest tension
    raw[16:20] = [0.5, -2.0, 1.0, 0.0]         # 20 cm/s the largest stretch rate
    raw[23:26] = [0.06, -0.08, 0.1]            # 0.1 m/s, 0.1 rad/s
    raw[26], raw[27] = -0.5, 0.25
    raw[28:33] = [0.1, -0.2, 0.3, -0.4, 0.5]
    f = policies.schedule_features(squash(raw)[None].astype(np.float32))[0]
    expect = [0.5, 0.5, np.log(6.0), np.log(3.0), np.log(6.0), -0.5, -0.5, 0.25, 1.5, np.log(3.0),
              0.1, -0.2, 0.3, -0.4, 0.5]
    assert f.shape == (len(policies.SCHEDULE_FEATURES),)
    np.testing.assert_allclose(f, expect, rtol=1e-5, atol=1e-6)
    with pytest.raises(InvalidParameterError, match="'obs'"):
        policies.schedule_features(np.zeros((2, 31)))


def test_schedule_features_of_a_real_episode():
    env = CableRobotEnvV1(episode_seconds=2.0)
    obs, _ = env.reset(seed=4, options={"stiffness": 3e3})
    for _ in range(10):
        obs, *_ = env.step(np.full(5, 0.5, np.float32))
    f = policies.schedule_features(obs[None])[0]
    assert f[5] == pytest.approx(np.log10(0.3), abs=1e-6)
    assert f[7] == pytest.approx(10 * env.agent_dt / 2.0, abs=1e-6)
    np.testing.assert_allclose(f[10:15], 0.5, atol=1e-6)      # reached within the rate limit
    assert np.all(np.isfinite(f))


def test_linear_policy_with_zero_weights_is_its_center():
    center = [0.5, -0.3, 0.2, 0.9, -0.6]
    eps = episodes(3.0)
    lin = evaluation.run_policy(policies.linear("lin", center, np.zeros((5, 15))), eps)
    const = evaluation.run_policy(policies.constant("c", center), eps)
    for a, b in zip(lin, const):
        assert a["tracking_cost"] == b["tracking_cost"] and a["return"] == b["return"]
    # Weights on the tension shortfall change the actions only where a cable runs low.
    w = np.zeros((5, 15))
    w[4, 8] = 1.0
    act = policies.linear("w", center, w).act
    obs = np.zeros((2, 33), np.float32)
    obs[:, 12:16] = 0.5                       # 150 N in every cable
    obs[1, 12] = squash(10.0 / 300.0)         # 10 N: 2 below the knee
    a = act(obs)
    assert a[0, 4] == pytest.approx(-0.6, abs=1e-6)
    assert a[1, 4] == pytest.approx(np.tanh(np.arctanh(-0.6) + 2.0), abs=1e-5)


def test_linear_policy_directory_and_errors(tmp_path):
    w = np.zeros((5, 15))
    w[0, 0] = 0.1
    d = tmp_path / "lin"
    d.mkdir()
    meta = {"kind": "linear", "action_mode": "gains", "features": "v1",
            "center": [0.1, 0.2, 0.3, 0.4, 0.5], "weights": w.tolist()}
    (d / "policy.json").write_text(json.dumps(meta))
    p = policies.resolve(str(d))
    assert p.meta["kind"] == "linear" and p.action_mode == "gains"
    assert np.asarray(p.act(np.zeros((3, 33), np.float32))).shape == (3, 5)
    for change, field in (({"weights": [[0.0] * 14] * 5}, "weights"), ({"center": [1.0] * 5}, "center"),
                          ({"features": "v2"}, "features"), ({"action_mode": "residual"}, "features")):
        (d / "policy.json").write_text(json.dumps({**meta, **change}))
        with pytest.raises(InvalidParameterError, match=f"'{field}'"):
            policies.resolve(str(d))


def test_residual_variant_is_registered():
    env = gym.make("cdpr_env/CableRobotResidual-v1")
    assert env.action_space.shape == (3,) and env.spec.max_episode_steps == 1000
    env.close()


def run_script(*args, cwd):
    out = subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True, cwd=cwd,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return out


def test_smoke_tune_train_evaluate(tmp_path):
    """The CI smoke run: tune_fixed for two generations, a few thousand PPO steps
    on v1 through the native vector env, evaluate on a two-episode suite."""
    suite = tmp_path / "suite.json"
    suite.write_text(json.dumps({"episodes": [
        {"name": "one", "group": "K=1e3", "seed": 5_000_000, "stiffness": 1e3, "episode_seconds": 6.0},
        {"name": "two", "group": "K=1e5", "seed": 5_000_001, "stiffness": 1e5, "episode_seconds": 6.0},
    ]}))
    run_script(TRAINING / "tune_fixed.py", "--generations", 2, "--popsize", 3, "--episodes", 2,
               "--episode-seconds", 2, "--storage", f"sqlite:///{tmp_path / 'study.db'}",
               "--out", tmp_path / "fixed", cwd=tmp_path)
    fixed = json.loads((tmp_path / "fixed" / "policy.json").read_text())
    assert fixed["trials"] == 6 and len(fixed["action"]) == 5
    run_script(TRAINING / "train.py", "--algo", "ppo", "--timesteps", 2048, "--n-envs", 4,
               "--eval-every", 1024, "--validation", suite, "--run-dir", tmp_path / "run",
               "--policy-dir", tmp_path / "ppo_gains_seed0", cwd=tmp_path)
    meta = json.loads((tmp_path / "ppo_gains_seed0" / "policy.json").read_text())
    assert meta["training"]["total_timesteps"] >= 2048 and meta["kind"] == "sb3"
    assert (tmp_path / "run" / "tensorboard").is_dir()
    run_script(TRAINING / "evaluate.py", "--suite", suite, "--policy", "paper", "--policy",
               tmp_path / "fixed", "--policy", tmp_path / "ppo_gains_seed0", "--policy",
               "controller:composite_ctc", "--out", tmp_path / "eval", cwd=tmp_path)
    res = json.loads((tmp_path / "eval" / "evaluation.json").read_text())
    assert set(res["policies"]) == {"paper", "fixed", "ppo_gains_seed0", "controller:composite_ctc"}
    for p in res["policies"].values():
        assert [e["name"] for e in p["episodes"]] == ["one", "two"]
        assert p["groups"]["all"]["episodes"] == 2
    assert (tmp_path / "eval" / "evaluation.md").read_text().count("|") > 10
    assert (tmp_path / "eval" / "error_distributions.png").stat().st_size > 1000
    assert (tmp_path / "eval" / "rollout.png").stat().st_size > 1000
    for extra, kind in (([], "linear"), (["--constant-only"], "constant")):
        run_script(TRAINING / "train_es.py", "--generations", 2, "--popsize", 4, "--episodes", 2,
                   "--episode-seconds", 2, "--eval-every", 1, "--validation", suite, *extra,
                   "--run-dir", tmp_path / f"es_run_{kind}", "--out", tmp_path / f"es_{kind}", cwd=tmp_path)
        es = json.loads((tmp_path / f"es_{kind}" / "policy.json").read_text())
        assert es["kind"] == kind and es["training"]["episodes_simulated"] == 2 * 5 * 2
        assert (tmp_path / f"es_{kind}" / "validation.csv").read_text().count("\n") == 4
        assert policies.resolve(str(tmp_path / f"es_{kind}")).meta["kind"] == kind
    bad = subprocess.run([sys.executable, TRAINING / "evaluate.py", "--suite", tmp_path / "nope.json",
                          "--policy", "paper", "--out", tmp_path / "e2"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "suite" in bad.stderr
