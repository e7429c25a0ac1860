"""``rgb_array`` frames of the env: anchors, cables coloured by tension (with a
colour bar), slack cables dotted, the platform, and the reference path.

Frames are drawn on an Agg canvas without pyplot: the user's matplotlib
backend is left alone and no pyplot figure is opened (25 envs make 25
canvases, not 25 figures in pyplot's registry)."""
from __future__ import annotations

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

#: Tension (N) at the top of the colour scale.
TENSION_SCALE = 150.0
CMAP = "plasma"


def new_figure() -> Figure:
    fig = Figure(figsize=(4.6, 4), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def draw(fig: Figure, core, horizon: np.ndarray) -> np.ndarray:
    anchors, points, tension = core.frame()
    ref = core.reference(np.ascontiguousarray(horizon, dtype=np.float64))
    now = core.reference(np.array([core.time()]))[0]
    fig.clf()
    ax = fig.add_axes([0.02, 0.02, 0.78, 0.96])
    cax = fig.add_axes([0.83, 0.1, 0.04, 0.8])
    cmap = matplotlib.colormaps[CMAP]
    ax.plot(ref[:, 0], ref[:, 1], "--", color="0.6", lw=1.0)
    ax.plot(now[0], now[1], "x", color="0.3", ms=8)
    for i in range(len(tension)):
        slack = tension[i] <= 0.0
        ax.plot([anchors[i, 0], points[i, 0]], [anchors[i, 1], points[i, 1]],
                ":" if slack else "-", lw=2.0,
                color="0.7" if slack else cmap(min(tension[i] / TENSION_SCALE, 1.0)))
    if not hasattr(core, "axes"):  # the planar core's robot: its platform is a bar
        ax.plot(points[[0, 1], 0], points[[0, 1], 1], "-", color="k", lw=5, solid_capstyle="round")
    else:  # the attachment points' outline, by angle about their centre
        c = points[:, :2].mean(axis=0)
        order = np.argsort(np.arctan2(points[:, 1] - c[1], points[:, 0] - c[0]))
        ring = points[np.append(order, order[0]), :2]
        ax.fill(ring[:, 0], ring[:, 1], color="0.2", lw=0)
    ax.plot(anchors[:, 0], anchors[:, 1], "s", color="k", ms=6)
    ax.text(0.5, 0.01, f"t = {core.time():.2f} s", transform=ax.transAxes, ha="center", va="bottom",
            fontsize=9)
    lo, hi = anchors.min(axis=0) - 0.1, anchors.max(axis=0) + 0.1
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.axis("off")
    bar = fig.colorbar(ScalarMappable(Normalize(0.0, TENSION_SCALE), cmap), cax=cax, extend="max")
    bar.set_label("cable tension (N); dotted: slack", fontsize=8)
    bar.ax.tick_params(labelsize=7)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()
