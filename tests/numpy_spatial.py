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
        self.EA = np.asarray(b.get("axial_stiffness", np.zeros(len(self.K))))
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
        L2 = self.r * th + self.L0
        e = L - L2
        ed = J @ np.concatenate([v, w]) - self.r * thd
        K = np.where(self.EA > 0, self.EA / L2, self.K)   # EA / L2 where the file gives EA
        t = np.where(e > 0, np.maximum(K * e + self.c * ed, 0.0), 0.0)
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


def closed_form_tensions(W, f, lo, hi):
    """Pott's improved closed form, written from its description: the
    pseudo-inverse solution nearest the mid-range tensions; while a tension
    is out of bounds and cables remain beyond the DOF, the worst violator is
    held at its bound and the rest solved again. ``None`` where it fails."""
    m = W.shape[1]
    held = {}
    while True:
        free = [i for i in range(m) if i not in held]
        mid = np.full(len(free), 0.5 * (lo + hi))
        rhs = f - sum((W[:, i] * v for i, v in held.items()), np.zeros(W.shape[0]))
        tf = mid + np.linalg.pinv(W[:, free]) @ (rhs - W[:, free] @ mid)
        viol = np.maximum(lo - tf, tf - hi)
        if viol.max() <= 1e-9 * hi:
            t = np.empty(m)
            t[free] = tf
            for i, v in held.items():
                t[i] = v
            return t
        if len(free) == W.shape[0]:
            return None
        j = int(np.argmax(viol))
        held[free[j]] = lo if tf[j] < lo else hi


def quat_mul(a, b):
    w1, v1 = a[0], np.asarray(a[1:])
    w2, v2 = b[0], np.asarray(b[1:])
    return np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])


def rotvec(q):
    """Rotation vector of a unit quaternion (shortest rotation)."""
    q = q / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    s = np.linalg.norm(q[1:])
    if s < 1e-15:
        return 2.0 * q[1:]
    return 2.0 * np.arctan2(s, q[0]) * q[1:] / s


def case_s(t, home):
    w1, w2 = 0.2 * np.pi, 0.1 * np.pi
    on = 1.0 if t >= 2.5 else 0.0
    psi = 0.1 * np.sin(w1 * t)
    pos = home + np.array([0.5 * np.cos(w1 * t) * on, 0.5 * np.sin(w1 * t), 0.2 * np.sin(w2 * t)])
    vel = np.array([-0.5 * w1 * np.sin(w1 * t) * on, 0.5 * w1 * np.cos(w1 * t), 0.2 * w2 * np.cos(w2 * t)])
    acc = np.array([-0.5 * w1**2 * np.cos(w1 * t) * on, -0.5 * w1**2 * np.sin(w1 * t),
                    -0.2 * w2**2 * np.sin(w2 * t)])
    quat = np.array([np.cos(psi / 2), 0, 0, np.sin(psi / 2)])
    om = np.array([0, 0, 0.1 * w1 * np.cos(w1 * t)])
    al = np.array([0, 0, -0.1 * w1**2 * np.sin(w1 * t)])
    return pos, vel, acc, quat, om, al


class Composite:
    """The composite law on the nominal model, written from docs/spatial_mode.md."""

    def __init__(self, model: Spatial, t_min, kv=70.0, fast=True, t_max=None):
        tr = lambda a, b: np.array([a, a, a, b, b, b], float)  # noqa: E731
        self.md, self.t_min, self.kv, self.fast = model, t_min, kv, fast
        self.t_max = t_max  # with a ceiling: Pott's closed form instead of the minimum norm
        self.lam = np.full(6, 10.0)
        self.k, self.gamma, self.eps = tr(2.0, 1.0), tr(0.25, 0.05), tr(0.05, 0.1)
        self.rho = tr(0.1, 0.01)
        self.rho_min, self.rho_max = 1e-3, 5.0

    def jdot(self, p, q, v, w, h=1e-7):
        """dJ/dt by central differences along the motion (a different route
        from the core's analytic derivative)."""
        qd = 0.5 * np.concatenate([[-q[1:] @ w], q[0] * w + np.cross(q[1:], w)])
        jp = self.md.lengths(p + h * v, q + h * qd)[1]
        jm = self.md.lengths(p - h * v, q - h * qd)[1]
        return (jp - jm) / (2 * h)

    def update(self, x, ref, dt):
        md = self.md
        p, q, v, w, th, thd = md.unpack(x)
        pos, vel, acc, qref, om, al = ref
        R = rot(q)
        _, J = md.lengths(p, q)
        ww = R @ w
        pe, ve = p - pos, v - vel
        er = rotvec(quat_mul(q, qref * np.array([1, -1, -1, -1])))
        we = ww - om
        lp, lo = self.lam[:3], self.lam[3:]
        S = np.concatenate([ve + lp * pe, R.T @ (we + lo * er)])
        vr, ar = vel - lp * pe, acc - lp * ve
        wr = R.T @ (om - lo * er)
        alr = R.T @ (al - lo * we) - np.cross(w, wr)
        xr, xrd = np.concatenate([vr, wr]), np.concatenate([vr * 0 + ar, alr])
        r = md.r
        Mp = np.zeros((6, 6))
        Mp[:3, :3] = md.m * np.eye(3)
        Mp[3:, 3:] = md.I
        Jd = self.jdot(p, q, v, w)
        meq = r * Mp @ xrd + J.T @ (md.Im * (J @ xrd)) / r
        ceq = r * np.concatenate([np.zeros(3), np.cross(xr[3:], md.I @ w)]) + J.T @ (md.Im * (Jd @ xr)) / r
        neq = r * np.array([0, 0, md.m * md.g, 0, 0, 0])
        F = meq + ceq + neq - (self.k + self.rho) * np.tanh(S / self.eps)
        t = (min_norm_tensions(J.T, -F / r, self.t_min) if self.t_max is None
             else closed_form_tensions(J.T, -F / r, self.t_min, self.t_max))
        u = -r * t
        if self.fast:
            u = u + self.kv * (J @ np.concatenate([v, w]) - r * thd)
        a = np.abs(S)
        sgn = np.sign(a - self.eps)
        self.rho = np.clip(self.rho + dt * a * sgn * self.rho / self.gamma, self.rho_min, self.rho_max)
        return u


def closure_by_null_space_angles(W):
    """Wrench closure of an n x (n + 2) structure matrix: full rank, and the
    rows of a null-space basis (2-vectors, one per cable) lie in an open
    half-plane, i.e. the largest angular gap between them exceeds pi (the
    combinatoric null-space test for redundancy two)."""
    u, sv, vt = np.linalg.svd(W)
    if sv.min() < 1e-9 * sv.max():
        return False
    N = vt[W.shape[0]:].T  # m x 2
    ang = np.sort(np.arctan2(N[:, 1], N[:, 0]))
    gaps = np.diff(np.concatenate([ang, [ang[0] + 2 * np.pi]]))
    return gaps.max() > np.pi + 1e-9


def feasible_by_enumeration(W, f, lo, hi):
    """Some t in [lo, hi] with W t = f: try every set of up to m - n cables
    held at a bound, least squares on the rest (the minimum-norm optimum, when
    one exists, is among these candidates)."""
    n, m = W.shape
    for k in range(m - n + 1):
        for fixed in itertools.combinations(range(m), k):
            for at in itertools.product((lo, hi), repeat=k):
                t = np.zeros(m)
                t[list(fixed)] = at
                free = [i for i in range(m) if i not in fixed]
                sol, *_ = np.linalg.lstsq(W[:, free], f - W @ t, rcond=None)
                t[free] = sol
                if (np.linalg.norm(W @ t - f) <= 1e-8 * max(1.0, np.linalg.norm(f))
                        and t.min() >= lo - 1e-7 and t.max() <= hi + 1e-7):
                    return True
    return False
