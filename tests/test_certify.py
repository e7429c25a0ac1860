"""The certified gain set: the core's linearisation against an independent
NumPy one, and the shipped table against a fresh computation."""
import numpy as np
import pytest

from cdpr_env import _core, certify
from numpy_reference import Composite, Plant, Robot

ORIGIN = (np.zeros(3), np.zeros(3), np.zeros(3))


class FrozenComposite(Composite):
    """The reference law with Lambda, Kv and (k + rho) scaled, rho frozen."""

    def __init__(self, model, lam, kv, gain):
        super().__init__(model)
        self.Lam = self.Lam * lam
        self.Kv = self.Kv * kv
        self.rho = (self.k + self.rho) * gain
        self.k = np.zeros(3)

    def __call__(self, s, ref, dt):
        rho = self.rho.copy()
        u = super().__call__(s, ref, dt)
        self.rho = rho
        return u


def numpy_radius(K, lam, kv, gain):
    plant = Plant(Robot(3.0, 0.04, 0.7, 2.2, 2.2), K)
    ctl = FrozenComposite(Robot(2.5, 0.03, 0.6, 2.0, 2.0), lam, kv, gain)
    n = 10  # 0.1 ms RK4 substeps (the core picks its own step: agreement to ~1e-6)
    h = 1e-3 / n

    def period(s):
        u = ctl(s, ORIGIN, 1e-3)
        for _ in range(n):
            k1 = plant.f(s, u)
            k2 = plant.f(s + 0.5 * h * k1, u)
            k3 = plant.f(s + 0.5 * h * k2, u)
            k4 = plant.f(s + h * k3, u)
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return s

    def jac(x):
        J = np.zeros((14, 14))
        for i in range(14):
            e = np.zeros(14)
            e[i] = 1e-7 * max(1.0, abs(x[i]))
            J[:, i] = (period(x + e) - period(x - e)) / (2 * e[i])
        return J

    x = plant.initial_state()
    for _ in range(8):
        r = period(x) - x
        if np.linalg.norm(r) < 1e-12:
            break
        x = x - np.linalg.solve(jac(x) - np.eye(14), r)
    return np.max(np.abs(np.linalg.eigvals(jac(x))))


@pytest.mark.parametrize("K,lam,kv,gain", [(1e3, 1, 1, 1), (1e4, 3, 1 / 3, 1), (1e4, 1, 1, 4)])
def test_core_linearisation_matches_numpy_reference(K, lam, kv, gain):
    core = _core.hold_spectral_radius(K, [], lam, kv, gain)
    ref = numpy_radius(K, lam, kv, gain)
    assert abs(core - ref) < 1e-4, (core, ref)
    assert (core < 1) == (ref < 1)


def test_shipped_table_is_the_computed_one():
    lo, hi = certify.compute_table()
    assert certify.same_table(lo, _core.CERTIFIED_LO)
    assert certify.same_table(hi, _core.CERTIFIED_HI)
    assert not certify.same_table(lo, np.array(_core.CERTIFIED_LO) * (1 + 1e-9))
    centre = len(certify.ACTION_GRID) // 2
    assert lo[centre, centre] <= 1.0 <= hi[centre, centre]  # Table 1's gains inside
    assert hi[-1, 0] == 0.0  # Lambda x3 with Kv /3: no stable gain


def test_bad_multipliers_are_refused_by_name():
    from cdpr_env import InvalidParameterError

    with pytest.raises(InvalidParameterError, match="kv_mult"):
        _core.hold_spectral_radius(1e3, [], 1.0, -1.0, 1.0)
