"""Held-out evaluation: every policy on the same fixed episodes of
``CableRobot-v1``, batched through the native vector env.

A suite file is JSON::

    {"episodes": [{"name": "k1e3-00", "group": "K=1e3", "seed": 20000000,
                   "task": "random", "randomize_plant": true, "stiffness": 1000.0,
                   "plant": {}, "trajectory": null, "episode_seconds": 20.0}, ...]}

``task``, ``randomize_plant`` and ``episode_seconds`` are the env's constructor
arguments; ``stiffness``, ``plant`` and ``trajectory`` its reset options. With
``randomize_plant`` the plant is drawn from ``seed`` and then ``plant``
overrides it. Episode ``e`` is what a single ``CableRobotEnvV1`` gives after
``reset(seed=e["seed"], options=...)``; the batched run equals it bit for bit.

Per episode: ``tracking_cost`` is the mean over control periods of
``|e_xy| / 1 cm + |e_phi| / 0.1 rad`` (v0's tracking term, comparable across
versions), ``rms_error_after_5s`` the RMS pose error per axis over the control
periods after 5 s (m, m, rad), ``terminated`` the termination reason (empty
if none), ``return`` the sum of the v1 rewards.
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from cdpr_env import _core
from cdpr_env._core import InvalidParameterError
from cdpr_env.env import TERMINATION_REASONS, parse_reset_options
from cdpr_env.io import read_json
from cdpr_env.policies import Policy
from cdpr_env.vector import CableRobotVectorEnvV1, core_seeds

#: Metrics on the error skip the transient, as the paper's do.
TRANSIENT_S = 5.0
EPISODE_DEFAULTS: dict[str, Any] = {
    "task": "random", "randomize_plant": True, "stiffness": None, "plant": {},
    "trajectory": None, "episode_seconds": 20.0,
}
EPISODE_KEYS = ("name", "group", "seed", *EPISODE_DEFAULTS)


def _bad(where: str, field: str, why: str) -> InvalidParameterError:
    return InvalidParameterError(f"invalid value for parameter '{field}' in {where}: {why}")


def check_episode(ep: Any, where: str) -> dict[str, Any]:
    """One suite entry with defaults filled in; a clear error naming the field otherwise."""
    if not isinstance(ep, dict):
        raise _bad(where, "episodes", "each episode must be a JSON object")
    unknown = set(ep) - set(EPISODE_KEYS)
    if unknown:
        raise _bad(where, sorted(unknown)[0], f"unknown key (expected some of {list(EPISODE_KEYS)})")
    for key in ("name", "group", "seed"):
        if key not in ep:
            raise _bad(where, key, "missing")
    out = {**EPISODE_DEFAULTS, **ep}
    if not isinstance(out["name"], str) or not isinstance(out["group"], str):
        raise _bad(where, "name", "name and group must be strings")
    if isinstance(out["seed"], bool) or not isinstance(out["seed"], int) or out["seed"] < 0:
        raise _bad(where, "seed", f"expected a non-negative integer, got {out['seed']!r}")
    if not isinstance(out["randomize_plant"], bool):
        raise _bad(where, "randomize_plant", f"expected true or false, got {out['randomize_plant']!r}")
    for key in ("stiffness", "episode_seconds"):
        v = out[key]
        if v is None and key == "stiffness":
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and math.isfinite(v)):
            raise _bad(where, key, f"expected a positive number, got {v!r}")
        out[key] = float(v)
    if not isinstance(out["plant"], dict):
        raise _bad(where, "plant", "expected {setting: value}")
    if not all(str(k).startswith("plant.") for k in out["plant"]):
        raise _bad(where, "plant", "only plant.* settings belong here")
    traj = out["trajectory"]
    if traj is not None and not isinstance(traj, (str, dict)):
        raise _bad(where, "trajectory", "expected null, a name or {\"name\": ..., params}")
    return out


def load_suite(path: str | Path) -> list[dict[str, Any]]:
    """The episodes of a suite file, checked (names must be unique)."""
    path = Path(path)
    data = read_json(path, "suite")
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), list) or not data["episodes"]:
        raise _bad(str(path), "episodes", "expected {\"episodes\": [ ... ]} with at least one episode")
    eps = [check_episode(e, f"{path} episode {i}") for i, e in enumerate(data["episodes"])]
    names = [e["name"] for e in eps]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise _bad(str(path), "name", f"duplicate episode names {sorted(dup)}")
    return eps


def _options(ep: dict[str, Any]) -> dict[str, Any]:
    opts: dict[str, Any] = {}
    if ep["stiffness"] is not None:
        opts["stiffness"] = ep["stiffness"]
    if ep["plant"]:
        opts["plant"] = ep["plant"]
    if ep["trajectory"] is not None:
        opts["trajectory"] = ep["trajectory"]
    return opts


def run_policy(policy: Policy, episodes: Sequence[dict[str, Any]], *, trace: str | None = None,
               num_threads: int = 0, env_kwargs: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """Every episode under ``policy``; results in the suite's order. ``trace``
    names an episode whose per-step time, gains and tracking cost are kept."""
    results: dict[str, dict[str, Any]] = {}
    # One vector env per set of constructor arguments; reset options per sub-env.
    batches: dict[tuple, list[dict[str, Any]]] = {}
    for ep in episodes:
        batches.setdefault((ep["task"], ep["randomize_plant"], ep["episode_seconds"]), []).append(ep)
    for (task, randomize, seconds), eps in batches.items():
        for r in _run_batch(policy, eps, task, randomize, seconds, trace, num_threads, env_kwargs or {}):
            results[r["name"]] = r
    return [results[ep["name"]] for ep in episodes]


def _run_batch(policy, eps, task, randomize, seconds, trace, num_threads, env_kwargs):
    n = len(eps)
    venv = CableRobotVectorEnvV1(
        n, num_threads=num_threads, copy=False, action_mode=policy.action_mode, task=task,
        randomize_plant=randomize, episode_seconds=seconds, controller=policy.controller,
        **{"agent_dt": policy.agent_dt, **env_kwargs})
    core = venv._core
    core.seed(core_seeds([ep["seed"] for ep in eps], n))
    plants = []
    for i, ep in enumerate(eps):
        core.reset_one(i, venv._obs[i], parse_reset_options(_options(ep)))
        plants.append(dict(core.env(i).episode_plant()))
    cols = {name: j for j, name in enumerate(_core.INFO_COLUMNS)}
    gain_cols = [cols[f"gain_{g}"] for g in _core.GAIN_NAMES]
    ret = np.zeros(n)
    tracking = np.zeros(n)
    steps = np.zeros(n, np.int64)
    mse_sum = np.zeros((n, 3))
    mse_steps = np.zeros(n, np.int64)
    t_lo = np.full(n, np.inf)
    t_hi = np.full(n, -np.inf)
    reason = [""] * n
    done = np.zeros(n, bool)
    traced = next((i for i, ep in enumerate(eps) if ep["name"] == trace), None)
    rows: list[list[float]] = []
    obs = venv._obs
    max_steps = core.env(0).max_steps
    for _ in range(max_steps):
        action = np.asarray(policy.act(obs), dtype=np.float32).reshape(n, -1)
        obs, r, term, trunc, info = venv.step(action)
        live = ~done
        info_mat = venv._info
        ret[live] += r[live]
        tracking[live] -= info_mat[live, cols["reward_tracking"]]
        steps[live] += 1
        t_lo[live] = np.minimum(t_lo[live], info_mat[live, cols["min_tension"]])
        t_hi[live] = np.maximum(t_hi[live], info_mat[live, cols["max_tension"]])
        # Steps that start at or after the transient (time is the step's end).
        step_start = info_mat[:, cols["time"]] - seconds / max_steps
        late = live & (step_start >= TRANSIENT_S - 1e-9)
        mse_sum[late] += info_mat[late][:, [cols["mse_x"], cols["mse_y"], cols["mse_phi"]]]
        mse_steps[late] += 1
        for i in np.flatnonzero(live & term):
            reason[i] = TERMINATION_REASONS[int(info_mat[i, cols["termination"]])]
        if traced is not None and live[traced]:
            rows.append([info_mat[traced, cols["time"]], -info_mat[traced, cols["reward_tracking"]],
                         *info_mat[traced, gain_cols]])
        done |= term | trunc
        if done.all():
            break
    venv.close()
    out = []
    for i, ep in enumerate(eps):
        rms = (np.sqrt(mse_sum[i] / mse_steps[i]).tolist() if mse_steps[i] else None)
        res = {
            "name": ep["name"], "group": ep["group"], "seed": ep["seed"],
            "stiffness": plants[i]["plant.K"], "plant": plants[i],
            "tracking_cost": float(tracking[i] / max(steps[i], 1)),
            "rms_error_after_5s": rms,
            "terminated": reason[i],
            "min_tension": float(t_lo[i]), "max_tension": float(t_hi[i]),
            "return": float(ret[i]), "steps": int(steps[i]),
        }
        if i == traced:
            res["trace"] = {"columns": ["time", "tracking_cost", *_core.GAIN_NAMES], "rows": rows}
        out.append(res)
    return out


def summarise(episodes: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per-group (and ``all``) means, spreads and termination counts."""
    groups: dict[str, list[dict[str, Any]]] = {"all": list(episodes)}
    for e in episodes:
        groups.setdefault(e["group"], []).append(e)
    out = {}
    for g, eps in groups.items():
        cost = np.array([e["tracking_cost"] for e in eps])
        out[g] = {
            "episodes": len(eps),
            "tracking_cost": float(cost.mean()),
            "tracking_cost_std": float(cost.std()),
            "terminated": sum(1 for e in eps if e["terminated"]),
            "return": float(np.mean([e["return"] for e in eps])),
            "min_tension": float(min(e["min_tension"] for e in eps)),
            "max_tension": float(max(e["max_tension"] for e in eps)),
        }
    return out


def evaluate(policies: Sequence[Policy], episodes: Sequence[dict[str, Any]], *,
             trace: str | None = None, num_threads: int = 0,
             env_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """``{"policies": {name: {"episodes": [...], "groups": {...}}}}``;
    ``env_kwargs`` go to every episode's env (``{"release_limit": True}``: v2;
    ``env.VERSION_KWARGS[3]``: v3, whose observations only policies trained on v3
    read)."""
    observation = "v3" if (env_kwargs or {}).get("symlog_obs") else "v1"
    for p in policies:
        if p.observation is not None and p.observation != observation:
            raise InvalidParameterError(
                f"invalid value for parameter 'policy': {p.name} reads CableRobot-{p.observation}'s "
                f"observations, and this evaluation's env gives {observation}'s (symlog from v3 on)")
    out: dict[str, Any] = {"policies": {}}
    for p in policies:
        eps = run_policy(p, episodes, trace=trace, num_threads=num_threads, env_kwargs=env_kwargs)
        out["policies"][p.name] = {"action_mode": p.action_mode, "controller": p.controller,
                                   "episodes": eps, "groups": summarise(eps)}
    return out


_SEED = re.compile(r"^(?P<family>.+)_seed\d+$")


def families(result: dict[str, Any]) -> dict[str, list[str]]:
    """Policies named ``<family>_seed<k>`` grouped by family (others alone)."""
    fam: dict[str, list[str]] = {}
    for name in result["policies"]:
        m = _SEED.match(Path(name).name)
        fam.setdefault(m["family"] if m else name, []).append(name)
    return fam


def markdown(result: dict[str, Any]) -> str:
    """Tables: mean tracking cost per group (terminations in brackets), then
    seed families as mean +- std over seeds of the per-seed means."""
    pols = result["policies"]
    groups = list(next(iter(pols.values()))["groups"])
    head = "| policy | " + " | ".join(groups) + " |"
    sep = "|---" * (len(groups) + 1) + "|"
    lines = ["## Mean tracking cost per group (terminated episodes in brackets)", "", head, sep]
    for name, p in pols.items():
        cells = []
        for g in groups:
            s = p["groups"][g]
            cells.append(f"{s['tracking_cost']:.3f}" + (f" ({s['terminated']})" if s["terminated"] else ""))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    fam = {k: v for k, v in families(result).items() if len(v) > 1}
    if fam:
        lines += ["", "## Seed families: mean +- std over seeds", "", head, sep]
        for f, names in fam.items():
            cells = []
            for g in groups:
                m = np.array([pols[n]["groups"][g]["tracking_cost"] for n in names])
                term = sum(pols[n]["groups"][g]["terminated"] for n in names)
                cells.append(f"{m.mean():.3f} +- {m.std():.3f}" + (f" ({term})" if term else ""))
            lines.append(f"| {f} ({len(names)} seeds) | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def figures(result: dict[str, Any], out_dir: str | Path) -> list[Path]:
    """``error_distributions.png`` (tracking cost per policy and group) and,
    when a trace was kept, ``rollout.png`` (gains and tracking cost over time)."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    palette = matplotlib.colormaps["tab20"]

    def colour(j):
        return palette(j % 20)

    out_dir = Path(out_dir)
    pols = result["policies"]
    names = list(pols)
    groups = [g for g in next(iter(pols.values()))["groups"] if g != "all"]
    fig = Figure(figsize=(max(6, 1.6 * len(groups)), 4.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    width = 0.8 / len(names)
    for j, n in enumerate(names):
        data = [[e["tracking_cost"] for e in pols[n]["episodes"] if e["group"] == g] for g in groups]
        pos = np.arange(len(groups)) + (j - (len(names) - 1) / 2) * width
        bp = ax.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True,
                        showfliers=True, manage_ticks=False)
        for b in bp["boxes"]:
            b.set_facecolor(colour(j))
            b.set_alpha(0.7)
        ax.plot([], [], "s", color=colour(j), label=n)
    ax.set_xticks(np.arange(len(groups)), groups, rotation=20)
    ax.set_yscale("log")
    ax.set_ylabel("tracking cost per period")
    ax.grid(alpha=0.3, which="both")
    fig.legend(fontsize=7, ncol=3, loc="lower center")
    fig.tight_layout(rect=(0, 0.06 + 0.03 * ((len(names) + 2) // 3), 1, 1))
    paths = [out_dir / "error_distributions.png"]
    fig.savefig(paths[0], dpi=110)
    traced = [(n, e) for n in names for e in pols[n]["episodes"] if "trace" in e]
    if traced:
        fig = Figure(figsize=(8, 8 + 0.25 * ((len(traced) + 2) // 3)))
        FigureCanvasAgg(fig)
        axs = fig.subplots(len(_core.GAIN_NAMES) + 1, 1, sharex=True)
        for j, (n, e) in enumerate(traced):
            rows = np.array(e["trace"]["rows"])
            if rows.size == 0:
                continue
            axs[0].plot(rows[:, 0], rows[:, 1], lw=1, color=colour(j), label=n)
            for k, g in enumerate(_core.GAIN_NAMES):
                axs[k + 1].plot(rows[:, 0], rows[:, 2 + k], lw=1, color=colour(j))
                axs[k + 1].set_ylabel(g)
        axs[0].set_ylabel("tracking cost")
        axs[0].set_yscale("log")
        fig.legend(fontsize=7, ncol=3, loc="lower center")
        axs[0].set_title(f"episode {traced[0][1]['name']} (K = {traced[0][1]['stiffness']:.3g} N/m)")
        axs[-1].set_xlabel("t (s)")
        for a in axs:
            a.grid(alpha=0.3)
        fig.tight_layout(rect=(0, 0.03 + 0.025 * ((len(traced) + 2) // 3), 1, 1))
        paths.append(out_dir / "rollout.png")
        fig.savefig(paths[-1], dpi=110)
    return paths
