"""Python API: results, determinism, trajectories, settings."""
import numpy as np
import pytest

import cdpr_env
from cdpr_env import parameter_names, simulate


def test_public_api_is_exported():
    for name in cdpr_env.__all__:
        assert hasattr(cdpr_env, name)
    assert issubclass(cdpr_env.CdprError, ValueError)
    for sub in ("InvalidParameterError", "UnknownParameterError", "SingularGeometryError"):
        assert issubclass(getattr(cdpr_env, sub), cdpr_env.CdprError)


def test_same_inputs_bit_identical():
    a = simulate("B", "composite", duration=1.0)
    b = simulate("B", "composite", duration=1.0)
    for field in ("t", "state", "x_ref", "tension", "u", "rho"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


def test_one_sample_per_control_period_from_zero():
    r = simulate("A", "composite", duration=0.5)
    assert len(r.t) == 501
    assert r.t[0] == 0.0 and r.t[-1] == pytest.approx(0.5)
    assert r.state.shape == (501, 14) and r.tension.shape == (501, 4)


def test_settings_change_the_run():
    base = simulate("A", "composite", duration=1.0)
    soft = simulate("A", "composite", duration=1.0, settings={"ctrl.Kv": 300.0})
    assert not np.array_equal(base.state, soft.state)
    per_axis = simulate("A", "composite", duration=1.0, settings=[("ctrl.Lambda", [10, 10, 10])])
    np.testing.assert_array_equal(base.state, per_axis.state)


def test_stiffness_argument_overrides_case():
    r = simulate("A", "composite", duration=0.2, stiffness=5000.0)
    s0, _ = cdpr_env.initial_condition(5000.0)
    np.testing.assert_array_equal(r.state[0], s0)


def test_rho_projection_bounds_the_gains():
    r = simulate("A", "composite", duration=15.0, settings={"ctrl.rho_max": 1.0})
    assert r.rho.max() <= 1.0
    assert not r.diverged


@pytest.mark.parametrize("traj,params", [
    ("setpoint", {"pose": [0.1, -0.1, 0.05]}),
    ("circle", {"centre": [0.0, 0.0, 0.0], "radius": 0.1, "period": 8.0}),
    ("lissajous", {"amp": [0.1, 0.1, 0.05], "freq": [0.1, 0.2, 0.1]}),
    ("minjerk", {"goal": [0.2, 0.1, 0.0], "duration": 2.0}),
])
def test_other_trajectories_are_tracked(traj, params):
    r = simulate(None, "composite", trajectory=traj, trajectory_params=params,
                 duration=6.0, stiffness=10000.0)
    assert not r.diverged
    late = r.window(4.0)
    assert np.abs(r.error[late, :2]).max() < 0.02


def test_parameter_names_cover_the_gains():
    names = set(parameter_names())
    for n in ("ctrl.Kv", "ctrl.Lambda", "ctrl.k", "ctrl.eps", "ctrl.Gamma", "plant.K", "plant.m"):
        assert n in names


def test_friction_and_disturbance_affect_the_plant():
    base = simulate("B", "composite", duration=1.0)
    for settings in ({"plant.Fd": 2.0}, {"plant.Fs": 1.0}, {"plant.Td": [2.0, 0.0, 0.0]},
                     {"plant.damping": 10.0}):
        r = simulate("B", "composite", duration=1.0, settings=settings)
        assert not np.array_equal(base.state, r.state), settings
        assert not r.diverged


def test_bilateral_cables_option():
    r = simulate("A", "composite", duration=1.0, settings={"plant.bilateral": 1})
    assert not r.diverged


def test_stubs_name_every_public_core_function():
    # The hand-kept _core.pyi must not drift from the extension.
    import ast
    from pathlib import Path

    from cdpr_env import _core

    tree = ast.parse((Path(cdpr_env.__file__).parent / "_core.pyi").read_text())
    stubbed = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    stubbed |= {t.id for n in tree.body if isinstance(n, ast.AnnAssign) for t in [n.target]}
    public = {n for n in dir(_core) if not n.startswith("__")}
    assert public <= stubbed, sorted(public - stubbed)


def test_progress_callback_reports_simulated_time_and_can_interrupt():
    import cdpr_env

    seen = []
    r = cdpr_env.simulate("B", duration=70.0, progress=seen.append)
    assert not r.diverged and seen == [20.0, 40.0, 60.0]

    def stop(t):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        cdpr_env.simulate("B", duration=70.0, progress=stop)
