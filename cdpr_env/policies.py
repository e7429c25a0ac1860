"""Gain policies as evaluation sees them: the paper's gains, a tuned constant,
a trained stable-baselines3 agent, or one of the core's fixed-gain controllers.

A policy directory holds ``policy.json``::

    {"kind": "constant", "action_mode": "gains", "action": [a0, ..., a4], ...}
    {"kind": "sb3", "algo": "ppo", "action_mode": "gains", "model": "model.zip",
     "obs_normalization": "obs_normalization.npz" or null,
     "action_offset": [b0, ..., b4] or null, ...}
    {"kind": "linear", "action_mode": "gains", "features": "v1",
     "center": [c0, ..., c4], "weights": [[w00, ...], ...] (5 x 15), ...}

plus, for ``sb3``, the model file and the observation statistics (mean, var,
epsilon, clip) that ``VecNormalize`` kept during training, stored as arrays
rather than a pickle so that loading runs no code from the file. With an
``action_offset`` (an agent trained around a constant, e.g. the tuned gains)
the env's action is ``clip(offset + model action, -1, 1)``. Other keys
(``revision``, ``config``, ``created``) record where the policy came from.

A ``linear`` policy is a gain schedule linear in a few features of the
observation, squashed into the action box:
``a = tanh(atanh(center) + weights @ schedule_features(obs))`` (``center`` is
the action at zero features, so zero weights give that constant exactly).
``training/train_es.py`` learns them by evolution strategies.
"""
from __future__ import annotations

import re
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
    #: The observation layout ``act`` reads: ``"v1"`` (v1's and v2's), ``"v3"``
    #: (symlog), or ``None`` for policies that ignore the observation.
    observation: str | None = None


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


#: The features of a ``linear`` schedule ("v1"), each of order one, from a
#: CableRobot-v1 gains-mode observation (entries unsquashed first).
SCHEDULE_FEATURES = (
    "reference speed |v_d,xy| / 0.2 m/s",
    "reference angular rate |w_d| / 0.2 rad/s",
    "ln(1 + |e_xy| / 1 cm)",
    "ln(1 + |e_phi| / 0.01 rad)",
    "ln(1 + |S| / 0.1)",
    "log10(K / 1e4)",
    "mean ln(rho) / 5",
    "episode phase t / T",
    "tension shortfall max(0, 30 N - min t_i) / 10 N",
    "ln(1 + max |L1dot_i - L2dot_i| / 10 cm/s)",
    "gain action in force: Lambda", "k", "eps", "Gamma", "Kv",
)
#: Largest |center| entry: atanh must stay finite.
_CENTER_MAX = 0.999


def unsquash(obs: np.ndarray) -> np.ndarray:
    """The scaled entries behind v1's observation: the env squashes each by
    ``10 tanh(x / 10)``; float64, the bound itself mapped just inside."""
    return 10.0 * np.arctanh(np.clip(np.asarray(obs, dtype=np.float64) / 10.0,
                                     -0.9999999, 0.9999999))


def schedule_features(obs: np.ndarray) -> np.ndarray:
    """``(n, 15)`` features (:data:`SCHEDULE_FEATURES`) of ``(n, 33)`` planar
    CableRobot-v1 gains-mode observations."""
    obs = np.asarray(obs, dtype=np.float64)
    if obs.ndim != 2 or obs.shape[1] != 33:
        raise InvalidParameterError(
            f"invalid value for parameter 'obs': a linear schedule needs (n, 33) gains-mode "
            f"observations, got shape {obs.shape}")
    o = unsquash(obs)
    f = np.empty((len(o), len(SCHEDULE_FEATURES)))
    f[:, 0] = np.hypot(o[:, 23], o[:, 24]) / 0.2
    f[:, 1] = np.abs(o[:, 25]) / 0.2
    f[:, 2] = np.log1p(np.hypot(o[:, 0], o[:, 1]))
    f[:, 3] = np.log1p(np.abs(o[:, 2]))
    f[:, 4] = np.log1p(np.linalg.norm(o[:, 6:9], axis=1))
    f[:, 5] = o[:, 26]
    f[:, 6] = o[:, 9:12].mean(axis=1)
    f[:, 7] = o[:, 27]
    f[:, 8] = np.maximum(0.0, 30.0 - 300.0 * o[:, 12:16].min(axis=1)) / 10.0
    f[:, 9] = np.log1p(np.abs(o[:, 16:20]).max(axis=1))
    f[:, 10:15] = o[:, 28:33]
    return f


def linear(name: str, center, weights) -> Policy:
    """A gains-mode schedule ``tanh(atanh(center) + weights @ features(obs))``."""
    c = np.asarray(center, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    nf = len(SCHEDULE_FEATURES)
    if c.shape != (5,) or not np.all(np.isfinite(c)) or np.any(np.abs(c) > _CENTER_MAX):
        raise InvalidParameterError(
            f"invalid value for parameter 'center': {center!r} is not a 5-vector in "
            f"[-{_CENTER_MAX}, {_CENTER_MAX}]")
    if w.shape != (5, nf) or not np.all(np.isfinite(w)):
        raise InvalidParameterError(
            f"invalid value for parameter 'weights': expected a finite 5 x {nf} matrix, "
            f"got shape {w.shape}")
    z0 = np.arctanh(c)

    def act(obs: np.ndarray) -> np.ndarray:
        return np.tanh(z0 + schedule_features(obs) @ w.T).astype(np.float32)

    return Policy(name, "gains", act, meta={"kind": "linear", "features": "v1",
                                             "center": c.tolist(), "weights": w.tolist()},
                  observation="v1")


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


def observation_layout(env_id: str | None) -> str:
    """The observation layout (``Policy.observation``) of a policy trained on
    ``env_id``: ``"v3"`` (symlog) for ``CableRobot`` v3 and later, else ``"v1"``
    (also when no env is recorded: policies from before v3)."""
    version = re.search(r"-v(\d+)\b", str(env_id or ""))
    return "v3" if version and int(version.group(1)) >= 3 else "v1"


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
    elif kind == "linear":
        if mode != "gains" or meta.get("features") != "v1":
            raise InvalidParameterError(
                f"invalid value for parameter 'features' in {path / POLICY_FILE}: a linear policy "
                f"needs action_mode 'gains' and features 'v1'")
        p = linear(name, meta.get("center"), meta.get("weights"))
    else:
        raise InvalidParameterError(
            f"invalid value for parameter 'kind' in {path / POLICY_FILE}: {kind!r} "
            f"(expected constant, sb3 or linear)")
    p.meta = {**meta, **p.meta}
    if kind != "constant":
        p.observation = observation_layout(meta.get("env_id") or meta.get("env"))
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
    # The TensorBoard folder is this machine's path, not the policy's: leave it out.
    model.save(path / "model.zip", exclude=["tensorboard_log"])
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
