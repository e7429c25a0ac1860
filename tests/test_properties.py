"""Property tests: whatever valid-looking input, a typed error or finite output;
never a panic, never a NaN."""
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cdpr_env import CdprError, simulate
from cdpr_env.env import CableRobotEnv

finite = dict(allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    m=st.floats(0.5, 10, **finite), iz=st.floats(0.005, 0.2, **finite),
    im=st.floats(0.05, 2.0, **finite), k=st.floats(100.0, 1e6, **finite),
    xa=st.floats(0.5, 4.0, **finite), kv=st.floats(0.0, 2000.0, **finite),
    lam=st.floats(0.1, 50.0, **finite), eps=st.floats(1e-3, 1.0, **finite),
    controller=st.sampled_from(["composite", "adaptive_robust", "composite_pid", "composite_ctc"]),
    case=st.sampled_from(["A", "B"]),
)
def test_any_plant_and_gains_give_finite_results_or_a_typed_error(
        m, iz, im, k, xa, kv, lam, eps, controller, case):
    try:
        r = simulate(case, controller, duration=0.3, stiffness=k, settings={
            "plant.m": m, "plant.Iz": iz, "plant.Im": im, "plant.xA": xa,
            "ctrl.Kv": kv, "ctrl.Lambda": lam, "ctrl.eps": eps})
    except CdprError:
        return
    for a in (r.state, r.tension, r.u, r.x_ref):
        assert np.isfinite(a).all()
    assert (r.tension >= 0).all()
    m = r.metrics()
    assert np.isfinite(m["min_tension"]) and np.isfinite(m["max_tension"])


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31), mode=st.sampled_from(["gains", "residual"]),
       actions=st.lists(st.lists(st.floats(-1, 1, **finite), min_size=5, max_size=5),
                        min_size=1, max_size=60))
def test_any_action_sequence_keeps_observations_finite(seed, mode, actions):
    env = CableRobotEnv(action_mode=mode, task="random", randomize_plant=True,
                        episode_seconds=0.5)
    obs, _ = env.reset(seed=seed)
    n = env.action_space.shape[0]
    for a in actions:
        obs, r, term, trunc, info = env.step(np.asarray(a[:n], np.float32))
        assert np.isfinite(obs).all() and np.isfinite(r)
        assert env.observation_space.contains(obs)
        if term or trunc:
            obs, _ = env.reset()
