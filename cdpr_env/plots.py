"""Figures of the paper reproduction (Figs. 3-12 of the seed paper)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cdpr_env.simulation import SimResult

AXES = ("x (m)", "y (m)", "phi (rad)")


def _title(fig, r: SimResult, what: str) -> None:
    tail = f", diverged at t = {r.t_end:.2f} s ({r.reason})" if r.diverged else ""
    fig.suptitle(f"Case {r.case}, {r.controller}: {what}{tail}", fontsize=11)


def _subplots(*args, figsize, **kwargs):
    """Figure and axes on an Agg canvas: no pyplot, the user's backend untouched."""
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(*args, **kwargs)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def pose(r: SimResult, path: Path) -> Path:
    """Pose against the reference (dashed), one panel per axis."""
    fig, axs = _subplots(3, 1, figsize=(7, 6.5), sharex=True)
    for i, ax in enumerate(axs):
        ax.plot(r.t, r.x_ref[:, i], "k--", lw=1.2, label="reference")
        ax.plot(r.t, r.x[:, i], lw=1.2, label="simulated")
        ax.set_ylabel(AXES[i])
        ax.grid(alpha=0.3)
        if r.diverged:
            lo, hi = np.percentile(r.x[:, i], [1, 99])
            span = max(hi - lo, 0.05)
            ax.set_ylim(min(lo, r.x_ref[:, i].min()) - 0.2 * span, max(hi, r.x_ref[:, i].max()) + 0.2 * span)
    axs[0].legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("t (s)")
    _title(fig, r, "pose vs reference")
    return _save(fig, path)


def errors(r: SimResult, path: Path) -> Path:
    fig, axs = _subplots(3, 1, figsize=(7, 6.5), sharex=True)
    e = r.error
    for i, ax in enumerate(axs):
        ax.plot(r.t, e[:, i], lw=1.0)
        ax.set_ylabel("error " + AXES[i])
        ax.grid(alpha=0.3)
        late = r.window(2.0)
        if late.any():
            m = np.abs(e[late, i]).max()
            ax.set_ylim(-1.3 * m, 1.3 * m)
    axs[-1].set_xlabel("t (s)")
    _title(fig, r, "tracking errors (axes scaled to the errors after the first 2 s)")
    return _save(fig, path)


#: Units of rho, those of the drum-side force F (r times a force or a moment).
RHO_UNITS = ("N m", "N m", "N m^2")


def rho(r: SimResult, path: Path) -> Path:
    fig, axs = _subplots(3, 1, figsize=(7, 6.5), sharex=True)
    for i, ax in enumerate(axs):
        ax.plot(r.t, r.rho[:, i], lw=1.2)
        ax.set_ylabel(f"rho_{('x', 'y', 'phi')[i]} ({RHO_UNITS[i]})")
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel("t (s)")
    _title(fig, r, "adaptation of the gains rho")
    return _save(fig, path)


def t_min(r: SimResult) -> float:
    """The internal-force floor of the run (Table 1's 5 N unless set)."""
    for name, v in r.settings or []:
        if name == "ctrl.t_min":
            return float(v[0])
    return 5.0


def _tension_panel(ax, r: SimResult) -> None:
    for i in range(4):
        ax.plot(r.t, r.tension[:, i], lw=1.0, label=f"cable {i + 1}")
    ax.axhline(t_min(r), color="k", ls=":", lw=1.0, label=f"t_min = {t_min(r):g} N")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("tension (N)")
    ax.grid(alpha=0.3)
    # Beside the axes, where it covers no data.
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def tensions(r: SimResult, path: Path) -> Path:
    fig, ax = _subplots(figsize=(8, 3.8))
    _tension_panel(ax, r)
    ax.set_xlabel("t (s)")
    _title(fig, r, "cable tensions")
    return _save(fig, path)


def xy(r: SimResult, path: Path) -> Path:
    """Planar path (a), orientation (b) and position error (c), as the paper's
    Case B figures, with the error on its own scale."""
    fig, (a, b, c) = _subplots(1, 3, figsize=(13, 4.2))
    a.plot(r.x[:, 0], r.x[:, 1], lw=1.0, label="simulated")
    a.plot(r.x_ref[:, 0], r.x_ref[:, 1], "k--", lw=1.2, label="reference", zorder=3)
    if r.diverged:
        # Keep the reference in view: a diverging path would squash it.
        lo, hi = r.x_ref[:, :2].min(axis=0), r.x_ref[:, :2].max(axis=0)
        pad = 0.5 * (hi - lo).max() + 0.05
        a.set_xlim(lo[0] - pad, hi[0] + pad)
        a.set_ylim(lo[1] - pad, hi[1] + pad)
    else:
        a.set_aspect("equal", adjustable="datalim")
    a.set_xlabel("x (m)")
    a.set_ylabel("y (m)")
    a.grid(alpha=0.3)
    a.legend(fontsize=8, loc="upper right")
    b.plot(r.t, r.x[:, 2], lw=1.0, label="simulated")
    b.plot(r.t, r.x_ref[:, 2], "k--", lw=1.2, label="reference", zorder=3)
    b.ticklabel_format(axis="y", useOffset=False)
    lo = min(r.x[:, 2].min(), r.x_ref[:, 2].min())
    hi = max(r.x[:, 2].max(), r.x_ref[:, 2].max())
    if hi - lo < 0.01:
        # Round-off about a constant reference must not look like motion.
        mid = 0.5 * (hi + lo)
        b.set_ylim(mid - 0.01, mid + 0.01)
    b.set_xlabel("t (s)")
    b.set_ylabel(AXES[2])
    b.grid(alpha=0.3)
    c.plot(r.t, 1e3 * np.hypot(r.error[:, 0], r.error[:, 1]), lw=1.0)
    late = r.window(2.0)
    if late.any():
        c.set_ylim(0.0, 1.3e3 * np.hypot(r.error[late, 0], r.error[late, 1]).max())
    c.set_xlabel("t (s)")
    c.set_ylabel("position error |e_xy| (mm)")
    c.grid(alpha=0.3)
    _title(fig, r, "(a) XY path, (b) orientation, (c) position error (scaled after 2 s)")
    return _save(fig, path)


def errors_and_tensions(r: SimResult, path: Path) -> Path:
    fig, (a, b) = _subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for i, name in enumerate(("x", "y")):
        a.plot(r.t, 1e3 * r.error[:, i], lw=1.0, label=f"error {name}")
    late = r.window(2.0)
    if late.any():
        m = 1e3 * np.abs(r.error[late, :2]).max()
        a.set_ylim(-1.3 * m, 1.3 * m)
    a.set_ylabel("error (mm)")
    a.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    a.grid(alpha=0.3)
    _tension_panel(b, r)
    b.set_xlabel("t (s)")
    _title(fig, r, "(a) tracking errors (scaled after 2 s), (b) cable tensions")
    return _save(fig, path)


#: (file name, run key, plot) for the paper's Figures 3 to 12.
PAPER_FIGURES = [
    ("fig03_A_adaptive_robust_pose.png", "A/adaptive_robust", pose),
    ("fig04_A_composite_pid_pose.png", "A/composite_pid", pose),
    ("fig05_A_composite_pose.png", "A/composite", pose),
    ("fig06_A_composite_errors.png", "A/composite", errors),
    ("fig07_A_composite_rho.png", "A/composite", rho),
    ("fig08_A_composite_tensions.png", "A/composite", tensions),
    ("fig09_B_adaptive_robust_xy.png", "B/adaptive_robust", xy),
    ("fig10_B_composite_ctc_xy.png", "B/composite_ctc", xy),
    ("fig11_B_composite_xy.png", "B/composite", xy),
    ("fig12_B_composite_errors_tensions.png", "B/composite", errors_and_tensions),
]
