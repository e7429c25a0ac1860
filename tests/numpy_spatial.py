"""An independent, plain-NumPy implementation of the spatial plant (a rigid
platform on elastic cables and motor drums, docs/spatial_mode.md), written
from the documented equations rather than the Rust code. A test oracle only.

Deliberately different numerics where a choice exists: rotation matrices via
Rodrigues' formula of the quaternion's axis and angle, angular momentum written
with ``np.cross``, the state as one flat vector, and the minimum-norm static
tensions by ``np.linalg.lstsq`` on the free cables with an explicit KKT check.
"""
from __future__ import annotations

import itertools

import numpy as np


def rot(q):
    q = np.asarray(q, float) / np.linalg.norm(q)
    w, v = q[0], q[1:]
    s = np.linalg.norm(v)
    if s < 1e-300:
        return np.eye(3)
    axis, angle = v / s, 2.0 * np.arctan2(s, w)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


class Spatial:
    """``d`` is a robot description as ``cdpr_env.robot_description`` returns it."""

    def __init__(self, d, section="true"):
        b = d[section]
        self.A, self.b = np.asarray(b["anchors"]), np.asarray(b["attach"])
        self.m, self.I = b["mass"], np.asarray(b["inertia"])
        self.r, self.Im = b["drum_radius"], np.asarray(b["drum_inertia"])
        self.K, self.c = np.asarray(b["stiffness"]), np.asarray(b["damping"])
        self.g, self.home = d["gravity"], np.asarray(d["home"], float)
        self.n = len(self.A)
        self.L0 = self.lengths(self.home, np.array([1.0, 0, 0, 0]))[0]

    def lengths(self, p, q):
        R = rot(q)
        L, J = np.zeros(self.n), np.zeros((self.n, 6))
        for i in range(self.n):
            e = R @ self.b[i]
            d = p + e - self.A[i]
            L[i] = np.linalg.norm(d)
            s = d / L[i]
            J[i, :3] = s
            J[i, 3:] = R.T @ np.cross(e, s)
        return L, J

    def unpack(self, x):
        n = self.n
        return x[:3], x[3:7], x[7:10], x[10:13], x[13:13 + n], x[13 + n:]

    def tensions(self, x):
        p, q, v, w, th, thd = self.unpack(x)
        L, J = self.lengths(p, q)
        e = L - (self.r * th + self.L0)
        ed = J @ np.concatenate([v, w]) - self.r * thd
        t = np.where(e > 0, np.maximum(self.K * e + self.c * ed, 0.0), 0.0)
        return t, J

    def deriv(self, x, u):
        p, q, v, w, th, thd = self.unpack(x)
        t, J = self.tensions(x)
        wrench = -J.T @ t
        force = wrench[:3] + np.array([0.0, 0.0, -self.m * self.g])
        moment = wrench[3:]
        wd = np.linalg.solve(self.I, moment - np.cross(w, self.I @ w))
        # dq/dt = q (x) (0, w) / 2, the Hamilton product written out.
        qw, qv = q[0], q[1:]
        qd = 0.5 * np.concatenate([[-qv @ w], qw * w + np.cross(qv, w)])
        thdd = (u + self.r * t) / self.Im
        return np.concatenate([v, qd, force / self.m, wd, thd, thdd])

    def rk4(self, x, u, h):
        k1 = self.deriv(x, u)
        k2 = self.deriv(x + 0.5 * h * k1, u)
        k3 = self.deriv(x + 0.5 * h * k2, u)
        k4 = self.deriv(x + h * k3, u)
        y = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        y[3:7] /= np.linalg.norm(y[3:7])
        return y


def min_norm_tensions(W, f, lo):
    """min |t| s.t. W t = f, t >= lo, by trying every set of cables held at
    ``lo`` (lstsq on the rest) and keeping the feasible KKT point."""
    m = W.shape[1]
    best = None
    for k in range(m - W.shape[0] + 1):
        for fixed in itertools.combinations(range(m), k):
            free = [i for i in range(m) if i not in fixed]
            t = np.full(m, lo, float)
            rhs = f - W[:, list(fixed)] @ t[list(fixed)] if fixed else f
            sol, *_ = np.linalg.lstsq(W[:, free], rhs, rcond=None)
            t[free] = sol
            if np.linalg.norm(W @ t - f) > 1e-8 * max(1.0, np.linalg.norm(f)) or t.min() < lo - 1e-9:
                continue
            if best is None or np.linalg.norm(t) < np.linalg.norm(best) - 1e-12:
                best = t
    return best
