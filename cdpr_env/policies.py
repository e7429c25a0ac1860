"""Gain policies as evaluation sees them: the paper's gains, a tuned constant,
a trained stable-baselines3 agent, or one of the core's fixed-gain controllers.

A policy directory holds ``policy.json``::

    {"kind": "constant", "action_mode": "gains", "action": [a0, ..., a4], ...}
    {"kind": "sb3", "algo": "ppo", "action_mode": "gains", "model": "model.zip",
     "obs_normalization": "obs_normalization.npz" or null,
     "action_offset": [b0, ..., b4] or null, ...}

plus, for ``sb3``, the model file and the observation statistics (mean, var,
epsilon, clip) that ``VecNormalize`` kept during training, stored as arrays
rather than a pickle so that loading runs no code from the file. With an
``action_offset`` (an agent trained around a constant, e.g. the tuned gains)
the env's action is ``clip(offset + model action, -1, 1)``. Other keys
(``revision``, ``config``, ``created``) record where the policy came from.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from cdpr_env._core import InvalidParameterError, UnknownParameterError
from cdpr_env.io import read_json
from cdpr_env.simulation import CONTROLLERS

#: Action length per action mode.
ACTION_DIMS = {"gains": 5, "residual": 3}
POLICY_FILE = "policy.json"


@dataclass
class Policy:
    """``act(obs)`` maps a batch of observations ``(n, obs_dim)`` to actions
    ``(n, act_dim)``; ``action_mode``, ``controller`` and ``agent_dt`` (s
    between actions; the controller runs at 1 kHz whatever it is) are the env
    arguments it runs under."""

    name: str
    action_mode: str
    act: Callable[[np.ndarray], np.ndarray]
    controller: str = "composite"
    meta: dict[str, Any] = field(default_factory=dict)
    agent_dt: float = 0.02


def constant(name: str, action, action_mode: str = "gains", controller: str = "composite") -> Policy:
    a = np.asarray(action, dtype=np.float32)
    if action_mode not in ACTION_DIMS:
        raise InvalidParameterError(
            f"invalid value for parameter 'action_mode': {action_mode!r} (expected gains or residual)")
    if a.shape != (ACTION_DIMS[action_mode],) or not np.all(np.isfinite(a)) or np.any(np.abs(a) > 1):
        raise InvalidParameterError(
            f"invalid value for parameter 'action': {action!r} is not a {ACTION_DIMS[action_mode]}-vector in [-1, 1]")
    return Policy(name, action_mode, lambda obs: np.broadcast_to(a, (len(obs), a.size)),
                  controller, {"kind": "constant", "action": a.tolist()})


def paper() -> Policy:
    """The zero gain action: Table 1's gains (bounded adaptation in v1)."""
    return constant("paper", np.zeros(5), "gains")


def controller(name: str) -> Policy:
    """One of the core's controllers with its own fixed gains, in the loop
    under a zero residual action (same plant, stiffness, reference, rewards)."""
    if name not in CONTROLLERS:
        raise UnknownParameterError(
            f"unknown controller '{name}' (expected one of: {', '.join(CONTROLLERS)})")
    return constant(f"controller:{name}", np.zeros(3), "residual", name)


def _read_json(path: Path) -> dict[str, Any]:
    meta = read_json(path, "policy")
    if not isinstance(meta, dict):
        raise InvalidParameterError(f"invalid value for parameter 'policy': {path} is not a JSON object")
    return meta


def load_dir(path: str | Path, name: str | None = None) -> Policy:
    """A policy directory (see the module docstring)."""
    path = Path(path)
    meta = _read_json(path / POLICY_FILE)
    name = name or path.name
    kind, mode = meta.get("kind"), meta.get("action_mode")
    if mode not in ACTION_DIMS:
        raise InvalidParameterError(
            f"invalid value for parameter 'action_mode' in {path / POLICY_FILE}: {mode!r}")
    if kind == "constant":
        p = constant(name, meta.get("action"), mode)
    elif kind == "sb3":
        p = _load_sb3(path, meta, name)
    else:
        raise InvalidParameterError(
            f"invalid value for parameter 'kind' in {path / POLICY_FILE}: {kind!r} (expected constant or sb3)")
    p.meta = {**meta, **p.meta}
    dt = meta.get("agent_dt", 0.02)
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (0 < dt <= 100):
        raise InvalidParameterError(
            f"invalid value for parameter 'agent_dt' in {path / POLICY_FILE}: {dt!r} (seconds, in (0, 100])")
    p.agent_dt = float(dt)
    return p


def _load_sb3(path: Path, meta: dict[str, Any], name: str) -> Policy:
    import stable_baselines3 as sb3

    algos = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3, "a2c": sb3.A2C}
    algo = str(meta.get("algo", "")).lower()
    if algo not in algos:
        raise InvalidParameterError(
            f"invalid value for parameter 'algo' in {path / POLICY_FILE}: {algo!r} (expected one of {sorted(algos)})")
    model = algos[algo].load(path / meta.get("model", "model.zip"), device="cpu")
    norm = None
    if meta.get("obs_normalization"):
        with np.load(path / meta["obs_normalization"]) as z:
            norm = {k: z[k] for k in ("mean", "var", "epsilon", "clip")}

    offset = meta.get("action_offset")
    if offset is not None:
        offset = np.asarray(offset, dtype=np.float32)
        if offset.shape != (ACTION_DIMS[meta["action_mode"]],) or not np.all(np.abs(offset) <= 1):
            raise InvalidParameterError(
                f"invalid value for parameter 'action_offset' in {path / POLICY_FILE}: {meta['action_offset']!r}")

    return Policy(name, meta["action_mode"], predictor(model, norm, offset))


def predictor(model, norm: dict[str, Any] | None = None, offset: np.ndarray | None = None):
    """``act(obs)`` of a trained SB3 model: deterministic, with the observation
    normalisation it trained with (``mean``, ``var``, ``epsilon``, ``clip``,
    as ``VecNormalize`` keeps them) and the action offset it was trained around."""

    def act(obs: np.ndarray) -> np.ndarray:
        if norm is not None:
            obs = np.clip((obs - norm["mean"]) / np.sqrt(norm["var"] + norm["epsilon"]),
                          -norm["clip"], norm["clip"]).astype(np.float32)
        a = model.predict(obs, deterministic=True)[0]
        return a if offset is None else np.clip(offset + a, -1.0, 1.0)

    return act


def save_sb3(path: str | Path, model, algo: str, action_mode: str, vecnormalize=None,
             **extra: Any) -> Path:
    """Write a trained model as a policy directory (``extra`` goes into policy.json)."""
    from cdpr_env.io import write_json

    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    model.save(path / "model.zip")
    norm_file = None
    if vecnormalize is not None and vecnormalize.norm_obs:
        rms = vecnormalize.obs_rms
        norm_file = "obs_normalization.npz"
        np.savez(path / norm_file, mean=rms.mean, var=rms.var,
                 epsilon=np.float64(vecnormalize.epsilon), clip=np.float64(vecnormalize.clip_obs))
    write_json(path / POLICY_FILE, {"kind": "sb3", "algo": algo, "action_mode": action_mode,
                                    "model": "model.zip", "obs_normalization": norm_file, **extra})
    return path


def resolve(spec: str, policies_dir: str | Path | None = None) -> Policy:
    """``paper``, ``controller:NAME``, a directory, or the name of a directory
    under ``policies_dir``."""
    if spec == "paper":
        return paper()
    if spec.startswith("controller:"):
        return controller(spec.split(":", 1)[1])
    p = Path(spec)
    if not (p / POLICY_FILE).exists() and policies_dir is not None:
        q = Path(policies_dir) / spec
        if (q / POLICY_FILE).exists():
            p = q
    if not (p / POLICY_FILE).exists():
        raise InvalidParameterError(
            f"invalid value for parameter 'policy': {spec!r} is neither 'paper', 'controller:NAME' "
            f"nor a directory with {POLICY_FILE}")
    return load_dir(p)
