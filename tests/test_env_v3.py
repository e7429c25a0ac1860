"""CableRobot-v3 (v2 with symlog observations) and the opt-in peak-bound release rate."""
import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import cdpr_env
from cdpr_env.env import CableRobotEnv, CableRobotEnvV1
from conftest import quick_falsify

EVALUATE = Path(__file__).resolve().parents[1] / "training" / "evaluate.py"
V1, V2, V3 = (f"cdpr_env/CableRobot-v{v}" for v in (1, 2, 3))


def _peak_rate(t_min, r, k, kv, im_hi):
    """docs/certified_gains.md: R = (t_min / 2) w / f(zeta), f the integral of
    the negative part of the impulse response of (s + 2 zeta) / (s^2 + 2 zeta s
    + 1), here by quadrature; w and zeta at the largest drum inertia."""
    w = r * np.sqrt(k / im_hi)
    zeta = kv / (2 * np.sqrt(im_hi * k))
    if zeta >= 1:
        return np.inf
    wd = np.sqrt(1 - zeta**2)
    t = np.linspace(0, 60 / zeta, 600_001)
    g = np.exp(-zeta * t) * (np.cos(wd * t) + zeta / wd * np.sin(wd * t))
    f = np.trapezoid(np.maximum(-g, 0), t)
    return 0.5 * t_min * w / f


def _rate(env_id, seed, **kw):
    env = gym.make(env_id, **kw)
    _, info = env.reset(seed=seed)
    return env.unwrapped.release_rate, info["stiffness"]


def test_the_peak_release_rate_is_the_exact_bound():
    # Kv reaches 600 / 3 = 200 under gain actions; drums 0.5-0.7 kg m^2.
    for seed in (10007, 10038, 10032):  # K = 8.9e4, 3.2e4, 7.0e3 N/m
        rate, k = _rate(V1, seed, release_limit="peak")
        assert rate == pytest.approx(_peak_rate(20.0, 0.035, k, 200.0, 0.7), rel=1e-6)
        assert (seed != 10032) == np.isfinite(rate), (seed, k, rate)
        # Above v2's rate wherever the mode is damped enough to allow it.
        assert rate > _rate(V2, seed)[0] or not np.isfinite(rate)
        assert _rate(V1, seed, action_mode="residual", release_limit="peak")[0] == np.inf
        # v3 keeps v2's rate.
        assert _rate(V3, seed)[0] == _rate(V2, seed)[0]


def _symlog_squash(raw):
    y = raw.copy()
    y[:26] = np.sign(y[:26]) * np.log1p(np.abs(y[:26]))
    return 10 * np.tanh(y / 10)


def test_v3_is_v2_with_v1s_observation_through_symlog():
    v3 = gym.make(V3)
    assert v3.spec.kwargs == {"release_limit": True, "symlog_obs": True}
    assert v3.spec.max_episode_steps == 1000
    assert v3.observation_space == gym.make(V2).observation_space
    runs = []
    for env_id in (V2, V3):
        env = gym.make(env_id)
        o, _ = env.reset(seed=10007)  # K = 8.9e4 N/m: the release limit acts
        rng = np.random.default_rng(0)
        runs.append([(o, 0.0)] + [env.step(rng.uniform(-1, 1, 5).astype(np.float32))[:2]
                                  for _ in range(100)])
    big = 0.0
    for (o2, r2), (o3, r3) in zip(*runs):
        assert r2 == r3
        raw = 10 * np.arctanh(o2.astype(np.float64) / 10)
        np.testing.assert_allclose(o3, _symlog_squash(raw), rtol=2e-6, atol=2e-6)
        big = max(big, np.abs(raw[:26]).max())
    assert big > 1.0  # the symlog's curved part was exercised


def test_v2_counterexample_holds_under_the_peak_rate():
    """Falsification plant 38 (seed 10038, K = 3.2e4 N/m) under the corner
    Lambda x3, k /4, eps /4, Gamma /10, Kv /3: v2's release rate (44 N/s,
    from a loose energy bound) ratchets the internal force up to about
    2,000 N over repeated moves; through the plant's anchor error that
    force twists the platform (phi error 0.7 rad) until a cable goes slack
    at 45 s. The peak bound allows 549 N/s here: the tensions stay near v1's
    and the episode runs 60 s."""
    corner = np.array([1, -1, -1, -1, -1], np.float32)
    ends = {}
    for env_id, kw in ((V2, {}), ("peak", {"release_limit": "peak"})):
        env = gym.make(V1 if kw else V2, episode_seconds=60.0, max_episode_steps=3000, **kw)
        env.reset(seed=10038)
        highest = []
        for _ in range(3000):
            _, _, term, trunc, info = env.step(corner)
            highest.append(info["max_tension"])
            if term or trunc:
                break
        ends[env_id] = (info["time"], info["termination_reason"], term, np.median(highest))
    # The median step's highest tension: held in v2, v1's level (190 N) under the peak rate.
    assert ends[V2][1] == "cable_slack" and ends[V2][3] > 1500, ends
    assert not ends["peak"][2] and ends["peak"][0] == pytest.approx(60.0) and ends["peak"][3] < 500, ends


def test_falsification_quick_suite_on_v3_terminates_nothing_and_nothing_saturates():
    stdout = quick_falsify("--env-version", "3")
    assert "release limit True, symlog observations True" in stdout
    rows = [line.split() for line in stdout.splitlines() if line.split()[:1]
            and line.split()[0] in ("corners", "random", "adversary", "zero_plants")]
    assert len(rows) == 4, stdout
    for row in rows:  # saturated, beyond v0's clip level
        assert float(row[6].rstrip("%")) < 1.0, row


def test_v3_arguments_are_checked():
    for bad in ({"release_limit": "fast"}, {"release_limit": 2}, {"symlog_obs": 1}):
        name = next(iter(bad))
        with pytest.raises(cdpr_env.InvalidParameterError, match=name):
            CableRobotEnvV1(**bad)
    with pytest.raises(cdpr_env.InvalidParameterError, match="symlog_obs"):
        CableRobotEnvV1(robot="ipanema2", symlog_obs=True)
    for setting, value in (("env.release_limit", 3.0), ("env.obs_version", 3.0)):
        with pytest.raises(cdpr_env.InvalidParameterError, match=setting):
            CableRobotEnv(_env_settings=[(setting, [value])])


def test_evaluate_in_v3_runs_constants_and_refuses_policies_trained_on_v1s_observations(tmp_path):
    ep = {"name": "k3e4", "group": "g", "seed": 10038, "task": "random", "randomize_plant": True,
          "stiffness": None, "plant": {}, "trajectory": None, "episode_seconds": 2.0}
    suite = tmp_path / "suite.json"
    suite.write_text(json.dumps({"episodes": [ep]}))
    ok = subprocess.run([sys.executable, str(EVALUATE), "--suite", str(suite), "--policy", "paper",
                         "--policy", "es_constant_seed0", "--out", str(tmp_path / "v3"),
                         "--env-version", "3"], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert json.loads((tmp_path / "v3" / "evaluation.json").read_text())["env_version"] == 3
    bad = subprocess.run([sys.executable, str(EVALUATE), "--suite", str(suite), "--policy",
                          "sac_gains_seed0", "--out", str(tmp_path / "x"), "--env-version", "3"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "sac_gains_seed0 reads CableRobot-v1" in bad.stderr, bad.stderr
    assert not (tmp_path / "x" / "evaluation.json").exists()


def test_a_policy_trained_on_v3_is_evaluated_on_v3_only(tmp_path):
    ep = {"name": "k1e5", "group": "g", "seed": 5_000_001, "stiffness": 1e5, "episode_seconds": 2.0}
    suite = tmp_path / "suite.json"
    suite.write_text(json.dumps({"episodes": [ep]}))
    train = EVALUATE.parent / "train.py"
    out = subprocess.run([sys.executable, str(train), "--algo", "ppo", "--env-version", "3",
                          "--timesteps", "1024", "--n-envs", "2", "--eval-every", "1024",
                          "--validation", str(suite), "--run-dir", str(tmp_path / "run"),
                          "--policy-dir", str(tmp_path / "ppo_v3")],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    meta = json.loads((tmp_path / "ppo_v3" / "policy.json").read_text())
    assert meta["env_id"] == V3 and V3 in (tmp_path / "ppo_v3" / "config.yml").read_text()
    for version, rc in ((3, 0), (1, 2)):
        res = subprocess.run([sys.executable, str(EVALUATE), "--suite", str(suite), "--policy",
                              str(tmp_path / "ppo_v3"), "--out", str(tmp_path / f"e{version}"),
                              "--env-version", str(version)], capture_output=True, text=True,
                             timeout=300)
        assert res.returncode == rc, res.stderr
    assert "ppo_v3 reads CableRobot-v3" in res.stderr
