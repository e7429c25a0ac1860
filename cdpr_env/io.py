"""Atomic file writes: a failed run never leaves a half-written file behind."""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np


def _atomic(path: Path, write) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    return path


def write_text(path: Path, text: str) -> Path:
    return _atomic(path, lambda f: f.write(text))


def write_json(path: Path, obj: Any) -> Path:
    return _atomic(path, lambda f: (json.dump(obj, f, indent=2, allow_nan=False), f.write("\n")))


def write_csv(path: Path, header: list[str], data: np.ndarray) -> Path:
    """CSV with NaN written as an empty field."""

    def write(f):
        f.write(",".join(header) + "\n")
        for row in data:
            f.write(",".join("" if np.isnan(v) else repr(float(v)) for v in row) + "\n")

    return _atomic(path, write)
