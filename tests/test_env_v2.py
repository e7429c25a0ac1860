"""CableRobot-v2: v1 with the internal force's release rate-limited."""
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import cdpr_env
from cdpr_env.env import CableRobotEnvV1
from conftest import quick_falsify


EVALUATE = Path(__file__).resolve().parents[1] / "training" / "evaluate.py"


def _release_rate(t_min, r, k, kv, im):
    # docs/certified_gains.md: no limit where even the smallest reachable Kv
    # damps the common mode critically (Kv >= 2 sqrt(Im_max K)), else
    # t_min w / 4 with w = r sqrt(K / Im_min).
    if kv >= 2 * np.sqrt(im[1] * k):
        return np.inf
    return t_min * r * np.sqrt(k / im[0]) / 4


def _rate_after_a_step(env_id, seed, **kw):
    env = gym.make(env_id, **kw)
    _, info = env.reset(seed=seed)
    env.step(np.zeros(env.action_space.shape, np.float32))
    return env.unwrapped.release_rate, info["stiffness"]


def test_v2_is_v1_with_the_release_limit():
    v2 = gym.make("cdpr_env/CableRobot-v2")
    assert v2.spec.kwargs == {"release_limit": True} and v2.spec.max_episode_steps == 1000
    # Kv reaches 600 / 3 = 200 under gain actions; drums 0.5-0.7 kg m^2.
    for seed in (10007, 10032):  # K = 8.9e4 and 7.0e3 N/m
        rate, k = _rate_after_a_step("cdpr_env/CableRobot-v2", seed)
        assert rate == pytest.approx(_release_rate(20.0, 0.035, k, 200.0, (0.5, 0.7)), rel=1e-12)
        assert (seed == 10007) == np.isfinite(rate), (seed, k, rate)
        assert _rate_after_a_step("cdpr_env/CableRobot-v1", seed)[0] == np.inf
        # Residual actions keep Kv = 600, critical above K = 1.3e5: no limit.
        assert _rate_after_a_step("cdpr_env/CableRobotResidual-v2", seed)[0] == np.inf
    # A fixed plant: its own drum inertia (0.7) at both ends.
    d = cdpr_env.robot_description("kntu_planar")
    im = d["true"]["drum_inertia"].min()
    rate, _ = _rate_after_a_step("cdpr_env/CableRobot-v2", 0, randomize_plant=False, stiffness=3e4)
    assert rate == pytest.approx(_release_rate(20.0, 0.035, 3e4, 200.0, (im, im)), rel=1e-12)
    # Same observation space, same first observation: only the law's release differs.
    o1, _ = gym.make("cdpr_env/CableRobot-v1").reset(seed=3)
    o2, _ = v2.reset(seed=3)
    assert np.array_equal(o1, o2)


def test_v2_is_v1_bit_for_bit_where_no_action_can_underdamp_the_cables():
    runs = []
    for env_id in ("cdpr_env/CableRobot-v1", "cdpr_env/CableRobot-v2"):
        env = gym.make(env_id)
        env.reset(seed=10032)  # K = 7.0e3 N/m
        rng = np.random.default_rng(0)
        runs.append([env.step(rng.uniform(-1, 1, 5).astype(np.float32))[:2] for _ in range(100)])
    for (o1, r1), (o2, r2) in zip(*runs):
        assert np.array_equal(o1, o2) and r1 == r2


def test_release_limit_is_checked_and_refused_on_spatial_robots():
    with pytest.raises(cdpr_env.InvalidParameterError, match="release_limit"):
        CableRobotEnvV1(release_limit=1)
    with pytest.raises(cdpr_env.InvalidParameterError, match="release_limit"):
        gym.make("cdpr_env/CableRobot-v2", robot="ipanema2")
    # The spatial env inherits the property and has no limit.
    assert gym.make("cdpr_env/CableRobot-v1", robot="ipanema2").unwrapped.release_rate == np.inf
    with pytest.raises(cdpr_env.InvalidParameterError, match="ctrl.release_rate"):
        cdpr_env.simulate("A", "composite", duration=0.1, settings={"ctrl.release_rate": 0.0})


def test_v1_counterexample_holds_under_v2():
    """Falsification plant 7 (seed 10007, K = 8.9e4 N/m) under the soft corner
    (every gain at its lower end, Kv / 3): in v1 the internal force built up
    by the minimum-jerk move is dropped within a period at its end, the
    cables' common mode (damping ratio about 0.4 here) undershoots and a
    cable goes slack at 1.75 s; in v2 the same episode runs its 20 s."""
    corner = -np.ones(5, np.float32)
    ends = {}
    for env_id in ("cdpr_env/CableRobot-v1", "cdpr_env/CableRobot-v2"):
        env = gym.make(env_id)
        env.reset(seed=10007)
        for _ in range(1000):
            _, _, term, trunc, info = env.step(corner)
            if term or trunc:
                break
        ends[env_id] = (info["time"], info["termination_reason"], term)
    assert ends["cdpr_env/CableRobot-v1"][1] == "cable_slack", ends
    assert ends["cdpr_env/CableRobot-v1"][0] < 3.0, ends
    assert not ends["cdpr_env/CableRobot-v2"][2] and ends["cdpr_env/CableRobot-v2"][0] == pytest.approx(20.0)


def test_falsification_quick_suite_on_v2_terminates_nothing():
    assert "release limit True" in quick_falsify("--release-limit", "on")


def test_evaluate_runs_a_suite_in_v2(tmp_path):
    import json

    ep = {"name": "k1e5", "group": "g", "seed": 10007, "task": "random", "randomize_plant": True,
          "stiffness": None, "plant": {}, "trajectory": None, "episode_seconds": 2.0}
    suite = tmp_path / "suite.json"
    suite.write_text(json.dumps({"episodes": [ep]}))
    for v in (1, 2):
        out = subprocess.run([sys.executable, str(EVALUATE), "--suite", str(suite),
                              "--policy", "paper", "--out", str(tmp_path / f"v{v}"),
                              "--env-version", str(v)], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        res = json.loads((tmp_path / f"v{v}" / "evaluation.json").read_text())
        assert res["env_version"] == v and f"CableRobot-v{v}" in out.stdout
    bad = subprocess.run([sys.executable, str(EVALUATE), "--suite", str(suite), "--policy",
                          "paper", "--out", str(tmp_path / "x"), "--env-version", "9"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "env-version" in bad.stderr
