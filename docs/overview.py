"""Draws docs/overview.png, the README's picture:

    .venv/bin/python docs/overview.py

Left: the paper's planar robot tracking Case B under the composite law (paper
mode). Right: the spatial IPAnema 2 tracking Case S under the composite law,
its anchors and cables at t = 10 s.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import cdpr_env
from cdpr_env.spatial_geometry import cable_points

OUT = Path(__file__).with_name("overview.png")


def main() -> None:
    fig = Figure(figsize=(10, 4.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 2, 1)
    r = cdpr_env.simulate("B", "composite")
    d = cdpr_env.robot_description("kntu_planar")["true"]
    a = np.asarray(d["anchors"])
    k = int(10.0 / (r.t[1] - r.t[0]))
    x = r.x[k]
    c, s = np.cos(x[2]), np.sin(x[2])
    b = np.asarray(d["attach"]) @ np.array([[c, s], [-s, c]]) + x[:2]
    for i in range(4):
        ax.plot([a[i, 0], b[i, 0]], [a[i, 1], b[i, 1]], color="tab:gray", lw=1.0)
    ax.plot(*np.vstack([b[[0, 1]], b[[0]]]).T, color="k", lw=3)
    ax.plot(r.x_ref[:, 0], r.x_ref[:, 1], "k--", lw=1.0, label="reference (Case B)")
    ax.plot(r.x[:, 0], r.x[:, 1], lw=1.2, label="composite law")
    ax.plot(a[:, 0], a[:, 1], "ks", ms=6)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("planar robot of the paper, 4 elastic cables", fontsize=10)
    ax.legend(fontsize=8, loc="upper center")
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    rs = cdpr_env.simulate("S", "composite", robot="ipanema2")
    ds = cdpr_env.robot_description("ipanema2")["true"]
    A = np.asarray(ds["anchors"])
    k = int(10.0 / (rs.t[1] - rs.t[0]))
    for i, (p, q) in enumerate(cable_points(A, np.asarray(ds["attach"]), rs.pose[k])):
        ax3.plot(*np.vstack([p, q]).T, color="tab:gray", lw=0.8)
    ax3.plot(*rs.pose_ref[:, :3].T, "k--", lw=1.0)
    ax3.plot(*rs.pose[:, :3].T, lw=1.2)
    ax3.scatter(*A.T, c="k", marker="s", s=12)
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax3.set_title("spatial IPAnema 2, 8 elastic cables (Case S)", fontsize=10)
    fig.tight_layout()
    fig.savefig(OUT, dpi=100)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
