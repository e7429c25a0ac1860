"""CableRobot-v2: v1 with the internal force's release rate-limited."""
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import cdpr_env
from cdpr_env.env import CableRobotEnvV1


def _release_rate(t_min, r, k_max, im_min):
    # docs/certified_gains.md: R = t_min w_max / 4, w_max = r sqrt(K_max / Im_min).
    return t_min * r * np.sqrt(k_max / im_min) / 4


def test_v2_is_v1_with_the_release_limit():
    v2 = gym.make("cdpr_env/CableRobot-v2")
    assert v2.spec.kwargs == {"release_limit": True} and v2.spec.max_episode_steps == 1000
    assert v2.unwrapped.release_rate == pytest.approx(_release_rate(20.0, 0.035, 1e5, 0.5), rel=1e-12)
    assert gym.make("cdpr_env/CableRobot-v1").unwrapped.release_rate == np.inf
    res = gym.make("cdpr_env/CableRobotResidual-v2").unwrapped
    assert res.action_mode == "residual" and np.isfinite(res.release_rate)
    # A fixed plant and stiffness: that plant's drum inertia and K.
    d = cdpr_env.robot_description("kntu_planar")
    fixed = CableRobotEnvV1(randomize_plant=False, stiffness=3e4, release_limit=True)
    assert fixed.release_rate == pytest.approx(
        _release_rate(20.0, 0.035, 3e4, d["true"]["drum_inertia"].min()), rel=1e-12)
    # Same observation space, same first observation: only the law's release differs.
    o1, _ = gym.make("cdpr_env/CableRobot-v1").reset(seed=3)
    o2, _ = v2.reset(seed=3)
    assert np.array_equal(o1, o2)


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
    out = subprocess.run([sys.executable, "-m", "cdpr_env.falsify", "--quick", "--release-limit", "on"],
                         capture_output=True, text=True, timeout=300)
    assert "release limit on" in out.stdout, out.stderr
    assert "total terminated: 0 " in out.stdout, out.stdout
