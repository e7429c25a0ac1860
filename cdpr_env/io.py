"""Atomic file writes: a failed run never leaves a half-written file behind."""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _atomic(path: Path, write, binary: bool = False) -> Path:
    """Regular files (new, existing, or behind a symlink) are replaced
    atomically, with the mode an ordinary ``open`` would give (the existing
    file's, or ``0o666`` less the umask); the symlink itself stays. Anything
    else that exists (a FIFO, a device) is written in place, never replaced."""
    path = Path(path)
    target = Path(os.path.realpath(path))
    if target.exists() and not target.is_file():
        with (open(target, "wb") if binary else open(target, "w", newline="")) as f:
            write(f)
        return path
    target.parent.mkdir(parents=True, exist_ok=True)
    mode = (target.stat().st_mode & 0o7777) if target.exists() else (0o666 & ~_umask())
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, mode)
        with (os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="")) as f:
            write(f)
        os.replace(tmp, target)
    except BaseException:
        os.unlink(tmp)
        raise
    return path


def read_json(path: Path, param: str) -> Any:
    """A JSON file's contents, or a typed error naming ``param`` and the path."""
    from cdpr_env._core import InvalidParameterError

    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InvalidParameterError(f"invalid value for parameter '{param}': {path} does not exist") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise InvalidParameterError(f"invalid value for parameter '{param}': {path}: {exc}") from None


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
