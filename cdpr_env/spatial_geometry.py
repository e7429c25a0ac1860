"""Small geometric helpers for drawing spatial robots."""
from __future__ import annotations

import numpy as np


def rotation(q) -> np.ndarray:
    """Rotation matrix of a quaternion ``(qw, qx, qy, qz)`` (normalised here)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def cable_points(anchors, attach, pose) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(A_i, B_i)`` for every cable at ``pose`` (``x, y, z, qw, qx, qy, qz``)."""
    pose = np.asarray(pose, dtype=np.float64)
    R = rotation(pose[3:])
    return [(np.asarray(a), pose[:3] + R @ np.asarray(b)) for a, b in zip(anchors, attach)]
