"""Episodes and runs as animated GIFs, with no video library to install
(Pillow, which matplotlib already needs, writes them).

- :func:`save_gif` writes ``rgb_array`` frames (any source) as a looping GIF;
- :func:`record_episode` runs one env episode under a policy and saves the
  env's own ``render()`` frames;
- :func:`spatial_frame` draws a spatial robot in 3-D (anchors, cables
  coloured by tension, slack cables dashed, the platform, the reference path)
  and :func:`animate_run` turns a :class:`cdpr_env.robot.RobotResult` into a
  GIF of such frames.

``gymnasium.wrappers.RecordVideo`` works too where moviepy is installed;
these helpers need nothing beyond the package's dependencies.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from cdpr_env import _core
from cdpr_env.render import CMAP

#: Longest GIF written (frames): a guard against a run of hours at 50 fps.
MAX_FRAMES = 5000


def save_gif(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float = 25.0) -> Path:
    """``frames`` (``(H, W, 3)`` uint8 arrays of one size) as a looping GIF at
    ``fps`` frames per second; written atomically (a temporary file moved
    into place)."""
    from PIL import Image

    from cdpr_env.io import _atomic

    if not (isinstance(fps, (int, float)) and not isinstance(fps, bool) and 0.1 <= fps <= 100):
        raise _core.InvalidParameterError(f"invalid value for parameter 'fps': {fps!r} (in [0.1, 100])")
    frames = list(frames)
    if not 1 <= len(frames) <= MAX_FRAMES:
        raise _core.InvalidParameterError(
            f"invalid value for parameter 'frames': {len(frames)} frames (1 to {MAX_FRAMES})")
    shape = np.shape(frames[0])
    if len(shape) != 3 or shape[2] != 3 or any(np.shape(f) != shape for f in frames):
        raise _core.InvalidParameterError(
            "invalid value for parameter 'frames': expected (H, W, 3) arrays of one size")
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)).convert("P", palette=Image.ADAPTIVE, colors=64)
              for f in frames]
    # GIF delays are in hundredths of a second.
    delay = max(2, int(round(100.0 / fps))) * 10

    def write(f):
        images[0].save(f, format="GIF", save_all=True, append_images=images[1:], duration=delay,
                       loop=0, optimize=False)

    return _atomic(Path(path), write, binary=True)


def record_episode(env, path: str | os.PathLike, policy: Callable[[np.ndarray], np.ndarray] | None = None,
                   *, seed: int | None = None, max_steps: int = 1000, every: int = 1,
                   fps: float | None = None) -> Path:
    """Run one episode of ``env`` (made with ``render_mode="rgb_array"``)
    under ``policy(obs) -> action`` (default: the zero action, e.g. the
    paper's gains) and save every ``every``-th frame as a GIF at ``fps``
    (default: the env's ``render_fps / every``)."""
    if getattr(env, "render_mode", None) != "rgb_array":
        raise _core.InvalidParameterError(
            "invalid value for parameter 'env': make it with render_mode='rgb_array'")
    for name, v in (("max_steps", max_steps), ("every", every)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise _core.InvalidParameterError(f"invalid value for parameter '{name}': {v!r} (an integer >= 1)")
    obs, _ = env.reset(seed=seed)
    zero = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    frames = [env.render()]
    for k in range(max_steps):
        action = zero if policy is None else policy(obs)
        obs, _, terminated, truncated, _ = env.step(action)
        if (k + 1) % every == 0:
            frames.append(env.render())
        if terminated or truncated:
            break
    if fps is None:
        fps = env.metadata.get("render_fps", 50) / every
    return save_gif(frames[:MAX_FRAMES], path, fps=min(max(fps, 0.1), 100.0))


def spatial_frame(anchors: np.ndarray, pose: np.ndarray, attach: np.ndarray, tension: np.ndarray,
                  reference: np.ndarray | None = None, t: float | None = None,
                  tension_scale: float | None = None, size=(5.6, 4.4)) -> np.ndarray:
    """One ``(H, W, 3)`` uint8 frame of a spatial robot: ``anchors`` and
    ``attach`` ``(m, 3)`` (world and platform frame), ``pose`` ``x, y, z, qw,
    qx, qy, qz``, ``tension`` ``(m,)`` N (slack cables dashed grey),
    ``reference`` an optional ``(k, 3)`` path."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    anchors, attach = np.asarray(anchors, float), np.asarray(attach, float)
    pose, tension = np.asarray(pose, float), np.asarray(tension, float)
    p, q = pose[:3], pose[3:7] / np.linalg.norm(pose[3:7])
    w, x, y, z = q
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    points = p + attach @ rot.T
    scale = float(tension_scale or max(float(tension.max()), 1.0))
    fig = Figure(figsize=size, dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_axes([0.0, 0.0, 0.84, 1.0], projection="3d")
    cax = fig.add_axes([0.86, 0.15, 0.03, 0.7])
    cmap = matplotlib.colormaps[CMAP]
    if reference is not None and len(reference):
        r = np.asarray(reference, float)
        ax.plot(r[:, 0], r[:, 1], r[:, 2], "--", color="0.55", lw=1.0)
    for i in range(len(anchors)):
        slack = tension[i] <= 0.0
        ax.plot(*np.column_stack([anchors[i], points[i]]), "--" if slack else "-", lw=1.6,
                color="0.7" if slack else cmap(min(tension[i] / scale, 1.0)))
    # The platform as the hull edges of its attachment points' box.
    lo, hi = attach.min(axis=0), attach.max(axis=0)
    box = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])])
    world = p + box @ rot.T
    for i in range(8):
        for j in range(i + 1, 8):
            if np.count_nonzero(box[i] != box[j]) == 1:
                ax.plot(*world[[i, j]].T, color="k", lw=1.4)
    ax.scatter(anchors[:, 0], anchors[:, 1], anchors[:, 2], c="k", marker="s", s=14)
    a_lo, a_hi = anchors.min(axis=0), anchors.max(axis=0)
    # The frame as the anchors' bounding box, on plain axes (no panes or
    # grid: lighter frames that compress well).
    frame = np.array([[a, b, c] for a in (a_lo[0], a_hi[0]) for b in (a_lo[1], a_hi[1])
                      for c in (a_lo[2], a_hi[2])])
    for i in range(8):
        for j in range(i + 1, 8):
            if np.count_nonzero(frame[i] != frame[j]) == 1:
                ax.plot(*frame[[i, j]].T, color="0.8", lw=0.8)
    ax.set_axis_off()
    ax.set_xlim(a_lo[0], a_hi[0])
    ax.set_ylim(a_lo[1], a_hi[1])
    ax.set_zlim(a_lo[2], a_hi[2])
    ax.set_box_aspect(np.maximum(a_hi - a_lo, 1e-3))
    if t is not None:
        ax.set_title(f"t = {t:.2f} s", fontsize=9)
    bar = fig.colorbar(ScalarMappable(Normalize(0.0, scale), cmap), cax=cax)
    bar.set_label("cable tension (N); dashed: slack", fontsize=8)
    bar.ax.tick_params(labelsize=7)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()


def animate_run(run, path: str | os.PathLike, fps: float = 20.0, speed: float = 1.0,
                size=(5.6, 4.4)) -> Path:
    """A :class:`cdpr_env.robot.RobotResult` (a spatial run) as a GIF: one
    frame every ``speed / fps`` simulated seconds, the reference path drawn
    whole; ``size`` in inches at 100 dpi."""
    from cdpr_env.robot import robot_description

    if not (isinstance(speed, (int, float)) and 0.01 <= speed <= 100):
        raise _core.InvalidParameterError(f"invalid value for parameter 'speed': {speed!r} (in [0.01, 100])")
    if not (isinstance(fps, (int, float)) and 0.1 <= fps <= 100):
        raise _core.InvalidParameterError(f"invalid value for parameter 'fps': {fps!r} (in [0.1, 100])")
    d = robot_description(run.robot)
    body = d["true"]
    dt = float(run.t[1] - run.t[0]) if len(run.t) > 1 else 1e-3
    stride = max(1, int(round(speed / fps / dt)))
    idx = np.arange(0, len(run.t), stride)[:MAX_FRAMES]
    scale = max(float(run.tension.max()), 1.0)
    frames = [spatial_frame(body["anchors"], run.pose[k], body["attach"], run.tension[k],
                            reference=run.pose_ref[:, :3], t=float(run.t[k]), tension_scale=scale,
                            size=size)
              for k in idx]
    return save_gif(frames, path, fps=fps)
