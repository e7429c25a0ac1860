"""CableRobot-v4: v3 with the certified boundary-layer gain kept by widening
the layer instead of capping the robust term."""
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import cdpr_env
from cdpr_env.env import CableRobotEnv, CableRobotEnvV1
from cdpr_env.policies import observation_layout
from conftest import quick_falsify

V3, V4 = "cdpr_env/CableRobot-v3", "cdpr_env/CableRobot-v4"
V3R, V4R = "cdpr_env/CableRobotResidual-v3", "cdpr_env/CableRobotResidual-v4"


def _run(env_id, seed, actions, **kw):
    env = gym.make(env_id, **kw)
    o, _ = env.reset(seed=seed)
    out = [(o, 0.0, False)]
    for a in actions:
        o, r, term, trunc, info = env.step(a)
        out.append((o, r, term))
        if term or trunc:
            break
    return out, info


def test_v4_registers_v3s_arguments_and_the_widened_layer():
    spec = gym.spec(V4)
    assert spec.kwargs == {"release_limit": True, "symlog_obs": True, "widen_layer": True}
    assert spec.max_episode_steps == gym.spec(V3).max_episode_steps
    assert gym.make(V4).observation_space == gym.make(V3).observation_space


def test_v4_is_v3_where_the_cap_does_not_bind():
    """The zero action keeps the paper's gains, whose rho stays below v3's
    bound over the first second: the widened layer never opens, so v4 is v3 bit
    for bit; residual actions bypass the mapping, so residual v4 is residual v3."""
    zero = [np.zeros(5, np.float32)] * 50
    a, _ = _run(V3, 10007, zero)
    b, _ = _run(V4, 10007, zero)
    assert len(a) == len(b) == 51
    for (o3, r3, _), (o4, r4, _) in zip(a, b):
        assert r3 == r4 and np.array_equal(o3, o4)
    rng = np.random.default_rng(1)
    res = [rng.uniform(-1, 1, 3).astype(np.float32) for _ in range(50)]
    a, _ = _run(V3R, 10038, res)
    b, _ = _run(V4R, 10038, res)
    for (o3, r3, _), (o4, r4, _) in zip(a, b):
        assert r3 == r4 and np.array_equal(o3, o4)


def test_v4_holds_the_corner_that_slackens_a_cable_on_v3():
    """Falsification plant 38 (seed 10038, K = 3.2e4 N/m), corner Lambda x3,
    k /4, eps /4, Gamma /10, Kv /3 for 60 s. v3 caps k + rho at hi g0 eps, a
    quarter of what eps x4 allows: the held internal force's push through the
    anchor error twists the platform until a cable goes slack at 45 s. v4
    keeps the same slope and lets the force grow: no termination."""
    corner = [np.array([1, -1, -1, -1, -1], np.float32)] * 3000
    ends = {}
    for env_id in (V3, V4):
        steps, info = _run(env_id, 10038, corner, episode_seconds=60.0, max_episode_steps=3000)
        phi = [abs(10 * np.arctanh(o[2] / 10)) for o, _, _ in steps]  # symlog(e_phi / 0.01 rad)
        ends[env_id] = (info["time"], info["termination_reason"], max(phi))
    assert ends[V3][1] == "cable_slack" and ends[V3][0] < 50.0, ends
    assert ends[V4][1] == "" and ends[V4][0] == pytest.approx(60.0), ends
    assert ends[V4][2] < ends[V3][2], ends


def test_v4_arguments_are_checked():
    with pytest.raises(cdpr_env.InvalidParameterError, match="widen_layer"):
        CableRobotEnvV1(widen_layer=1)
    with pytest.raises(cdpr_env.InvalidParameterError, match="widen_layer"):
        CableRobotEnvV1(robot="ipanema2", widen_layer=True)
    with pytest.raises(cdpr_env.InvalidParameterError, match="env.widen_layer"):
        CableRobotEnv(_env_settings=[("env.widen_layer", [2.0])])


def test_the_observation_layout_follows_the_env_version():
    """Symlog from v3 on, by the version number rather than one version's name."""
    cases = {V4: "v3", V3: "v3", "cdpr_env/CableRobot-v12": "v3", "cdpr_env/CableRobot-v1": "v1",
             "cdpr_env/CableRobotResidual-v2": "v1", "cdpr_env/CableRobot-v1 (defaults)": "v1",
             None: "v1"}
    for env_id, layout in cases.items():
        assert observation_layout(env_id) == layout, env_id


def test_falsification_quick_suite_on_v4_terminates_nothing():
    assert "symlog observations True, widened layer True" in quick_falsify("--env-version", "4")


def test_train_es_tunes_a_constant_on_v4_and_refuses_a_linear_schedule_there(tmp_path):
    import json
    from pathlib import Path

    train_es = Path(__file__).resolve().parents[1] / "training" / "train_es.py"
    suite = tmp_path / "suite.json"
    suite.write_text(json.dumps({"episodes": [{"name": "e", "group": "g", "seed": 5_000_002,
                                               "episode_seconds": 1.0}]}))
    common = ["--generations", "1", "--popsize", "2", "--episodes", "1", "--episode-seconds", "1",
              "--eval-every", "1", "--validation", str(suite), "--env-version", "4",
              "--run-dir", str(tmp_path / "run")]
    bad = subprocess.run([sys.executable, str(train_es), *common, "--out", str(tmp_path / "lin")],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "'--env-version'" in bad.stderr and bad.stderr.count("\n") == 1
    assert not (tmp_path / "lin").exists()
    ok = subprocess.run([sys.executable, str(train_es), *common, "--constant-only",
                         "--out", str(tmp_path / "c4")], capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    meta = json.loads((tmp_path / "c4" / "policy.json").read_text())
    assert meta["kind"] == "constant" and meta["env"] == "cdpr_env/CableRobot-v4 (defaults)"
