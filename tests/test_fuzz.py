"""Fuzzing the public entry points: every call ends in finite numbers or one of
the project's typed errors (never a panic, an abort, another exception, or a
NaN). Deterministic and bounded in ``make test``; for a longer hunt:

    CDPR_FUZZ_EXAMPLES=5000 .venv/bin/python -m pytest tests/test_fuzz.py
"""
from __future__ import annotations

import os

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import cdpr_env
from cdpr_env import CdprError
from cdpr_env.env import CableRobotEnvV1

EXAMPLES = int(os.environ.get("CDPR_FUZZ_EXAMPLES", "60"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=EXAMPLES <= 60,
                suppress_health_check=[HealthCheck.too_slow])

#: Numbers that break naive code: zero, signs, denormals, huge, non-finite.
nasty = st.one_of(
    st.sampled_from([0.0, -0.0, 1.0, -1.0, 5e-324, -5e-324, 1e-300, 1e300, 1e308, -1e308,
                     float("inf"), float("-inf"), float("nan"), 1e-3, 1e3, 1e6, 1e9]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-10, max_value=10),
)


def finite(*arrays) -> bool:
    return all(np.all(np.isfinite(np.asarray(a, dtype=np.float64))) for a in arrays)


@FUZZ
@given(name=st.sampled_from(cdpr_env.parameter_names()), value=nasty,
       controller=st.sampled_from(cdpr_env.CONTROLLERS))
def test_fuzz_simulate_settings(name, value, controller):
    try:
        r = cdpr_env.simulate("B", controller, duration=0.05, settings={name: value})
    except CdprError:
        return
    n = int(np.searchsorted(r.t, r.t_end, side="right"))
    assert finite(r.t[:n], r.state[:n], r.x_ref[:n])
    if not r.diverged:
        assert finite(r.tension, r.u)


@FUZZ
@given(traj=st.sampled_from(["circle", "lissajous", "minjerk", "setpoint"]),
       key=st.sampled_from(["centre", "radius", "period", "phase", "amp", "freq", "start",
                            "goal", "t0", "duration", "pose"]),
       value=nasty)
def test_fuzz_trajectories(traj, key, value):
    try:
        r = cdpr_env.simulate(None, trajectory=traj, trajectory_params={key: value}, duration=0.05)
    except CdprError:
        return
    assert finite(r.x_ref)


@FUZZ
@given(kw=st.dictionaries(
    st.sampled_from(["stiffness", "obs_noise", "disturbance", "w_tension", "w_overload", "t_max",
                     "w_vibration", "w_chatter", "termination_penalty", "reset_noise_scale",
                     "agent_dt", "episode_seconds"]),
    nasty, max_size=3),
    action=st.lists(nasty, min_size=5, max_size=5))
def test_fuzz_env_arguments_and_actions(kw, action):
    try:
        env = CableRobotEnvV1(**kw)
        obs, _ = env.reset(seed=0)
    except CdprError:
        return
    assert finite(obs)
    for a in (np.zeros(5), np.asarray(action)):
        try:
            obs, r, term, trunc, info = env.step(a)
        except CdprError:
            continue
        assert finite(obs, [r]), (kw, a)
        if term or trunc:
            break


@FUZZ
@given(stiffness=st.one_of(st.none(), nasty),
       plant=st.dictionaries(st.sampled_from(["plant.m", "plant.Iz", "plant.Im", "plant.Fd", "plant.K",
                                              "sim.dt", "ctrl.Kv", "plant.nope"]), nasty, max_size=2),
       trajectory=st.one_of(st.none(), st.sampled_from(["circle", "lissajous", "minjerk", "setpoint",
                                                        "case_b", "spiral"]),
                            st.fixed_dictionaries({"name": st.sampled_from(["circle", "minjerk"]),
                                                   "period": nasty})))
def test_fuzz_reset_options(stiffness, plant, trajectory):
    """Any reset options: a reset to finite observations, or a typed error after
    which the env still resets and steps."""
    env = CableRobotEnvV1(episode_seconds=0.2)
    opts = {"plant": plant}
    if stiffness is not None:
        opts["stiffness"] = stiffness
    if trajectory is not None:
        opts["trajectory"] = trajectory
    try:
        obs, _ = env.reset(seed=1, options=opts)
    except CdprError:
        obs, _ = env.reset(seed=1)
    assert finite(obs)
    obs, r, *_ = env.step(np.zeros(5, np.float32))
    assert finite(obs, [r])


@FUZZ
@given(flips=st.lists(st.tuples(st.integers(min_value=0), st.integers(min_value=0, max_value=255)),
                      min_size=1, max_size=4))
def test_fuzz_pickled_bytes(flips):
    """A pickled env's state with bytes changed: a typed error, or an env that
    steps to finite numbers."""
    import pickle

    from cdpr_env import _core

    env = CableRobotEnvV1(episode_seconds=1.0)
    env.reset(seed=0)
    env.step(np.full(5, 0.3, np.float32))
    raw = bytearray(pickle.loads(pickle.dumps(env.unwrapped._core)).__reduce__()[1][0])
    for pos, value in flips:
        raw[pos % len(raw)] = value
    try:
        e = _core._env_from_bytes(bytes(raw))
    except CdprError:
        return
    try:
        e.step(np.zeros(5))
        dim = 5
    except CdprError:                 # the bytes switched it to residual actions
        dim = 3
    for _ in range(3):
        obs, r, term, trunc, _ = e.step(np.zeros(dim))
        assert finite(obs, [r])
        if term or trunc:
            break
