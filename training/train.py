"""Train PPO or SAC on CableRobot-v1 (or v3) through the native vector env, select the
checkpoint on the validation suite, and ship it as a policy directory.

    .venv/bin/python training/train.py --algo ppo --action-mode gains --seed 0

Hyperparameters come from ``training/hyperparams/<algo>.yml`` (rl-zoo3's
layout, keyed by env ID: ``cdpr_env/CableRobot-v1`` for gain actions,
``cdpr_env/CableRobotResidual-v1`` for residual ones; ``-v3`` with
``--env-version 3``). Every ``--eval-every``
steps the deterministic policy runs the validation suite
(``training/suites/validation.json``: neither the training seeds nor the test
suite); the checkpoint with the lowest validation score (mean tracking cost +
10 x fraction terminated) is kept. Writes TensorBoard logs and
``validation.csv`` under ``--run-dir`` and the selected policy to
``training/policies/<algo>_<action mode>_seed<k>/`` (model, observation
statistics, config, revision, timings).
"""
from __future__ import annotations

import argparse
import ast
import csv
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))

from tune_fixed import TERMINATION_COST, revision  # noqa: E402

from cdpr_env import evaluation, policies  # noqa: E402
from cdpr_env.env import (ENV_ID_V1, ENV_ID_V1_RESIDUAL, ENV_ID_V3, ENV_ID_V3_RESIDUAL,  # noqa: E402
                          ENV_ID_V4, ENV_ID_V4_RESIDUAL, VERSION_KWARGS)
from cdpr_env.io import write_json  # noqa: E402

#: Env IDs per version and action mode (v2 shares v1's observations; train on v1, v3 or v4).
ENV_IDS = {1: {"gains": ENV_ID_V1, "residual": ENV_ID_V1_RESIDUAL},
           3: {"gains": ENV_ID_V3, "residual": ENV_ID_V3_RESIDUAL},
           4: {"gains": ENV_ID_V4, "residual": ENV_ID_V4_RESIDUAL}}
#: Training seeds: sub-env i of seed k starts from seed 1000 k + i (below every suite's).
SEED_STRIDE = 1000


def _literal(node: ast.AST) -> Any:
    """A literal, or a ``dict(...)`` call of literals: what rl-zoo3 configs write
    in ``policy_kwargs`` and ``normalize`` (parsed, never evaluated)."""
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" \
            and not node.args:
        return {kw.arg: _literal(kw.value) for kw in node.keywords}
    if isinstance(node, ast.Dict):
        return {_literal(k): _literal(v) for k, v in zip(node.keys, node.values)}
    if isinstance(node, (ast.List, ast.Tuple)):
        return [_literal(e) for e in node.elts]
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return -_literal(node.operand)
    if isinstance(node, ast.Constant):
        return node.value
    raise ValueError(f"unsupported expression {ast.dump(node)}")


def parse_kwargs(value: Any, name: str) -> Any:
    if not isinstance(value, str):
        return value
    try:
        return _literal(ast.parse(value, mode="eval").body)
    except (SyntaxError, ValueError) as exc:
        raise SystemExit(f"error: invalid value for parameter '{name}': {value!r} ({exc})") from None


def load_hyperparams(path: Path, env_id: str) -> dict[str, Any]:
    import yaml

    with open(path) as f:
        conf = yaml.safe_load(f)
    if env_id not in conf:
        raise SystemExit(f"error: invalid value for parameter 'config': {path} has no entry for {env_id}")
    hp = dict(conf[env_id])
    hp["policy_kwargs"] = parse_kwargs(hp.get("policy_kwargs", {}), "policy_kwargs")
    norm = hp.get("normalize", False)
    hp["normalize"] = parse_kwargs(norm, "normalize") if isinstance(norm, str) else norm
    for key in ("learning_rate",):
        v = hp.get(key)
        if isinstance(v, str) and v.startswith("lin_"):
            start = float(v[4:])
            hp[key] = lambda progress, s=start: progress * s
    return hp


def score(summary: dict[str, Any]) -> float:
    return summary["tracking_cost"] + TERMINATION_COST * summary["terminated"] / summary["episodes"]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=("ppo", "sac"), default="ppo")
    p.add_argument("--action-mode", choices=("gains", "residual"), default="gains")
    p.add_argument("--env-version", type=int, choices=tuple(ENV_IDS), default=1,
                   help="CableRobot-v1, v3 (v2's release limit, symlog observations) or v4 (v3 "
                        "with the widened boundary layer)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timesteps", type=float, default=None, help="override n_timesteps")
    p.add_argument("--n-envs", type=int, default=None, help="override n_envs")
    p.add_argument("--config", type=Path, default=None, help="default: training/hyperparams/<algo>.yml")
    p.add_argument("--validation", type=Path, default=HERE / "suites" / "validation.json")
    p.add_argument("--eval-every", type=float, default=50_000, help="env steps between validations")
    p.add_argument("--run-dir", type=Path, default=None, help="default: training/runs/<name>")
    p.add_argument("--policy-dir", type=Path, default=None, help="default: training/policies/<name>")
    p.add_argument("--threads", type=int, default=0, help="simulation threads (0: all cores)")
    p.add_argument("--around", default=None,
                   help="a constant policy (e.g. fixed_gains): the agent's action is added to it")
    p.add_argument("--name", default=None, help="policy name (default: <algo>_<action mode>_seed<k>)")
    a = p.parse_args(argv)

    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor, VecNormalize

    from cdpr_env.sb3 import CableRobotSB3VecEnvV1

    offset = None
    if a.around is not None:
        base = policies.resolve(a.around, HERE / "policies")
        if base.meta.get("kind") != "constant" or base.action_mode != a.action_mode:
            raise SystemExit(f"error: invalid value for parameter '--around': {a.around} is not a "
                             f"constant {a.action_mode} policy")
        offset = np.asarray(base.meta["action"], np.float32)
    env_id = ENV_IDS[a.env_version][a.action_mode]
    version_kwargs = dict(VERSION_KWARGS[a.env_version])
    suffix = f"_v{a.env_version}" if a.env_version > 1 else ""
    name = a.name or f"{a.algo}_{a.action_mode}{suffix}_seed{a.seed}"
    config = a.config or HERE / "hyperparams" / f"{a.algo}.yml"
    hp = load_hyperparams(config, env_id)
    n_envs = int(a.n_envs or hp.pop("n_envs", 1))
    hp.pop("n_envs", None)
    timesteps = int(a.timesteps or hp.pop("n_timesteps"))
    hp.pop("n_timesteps", None)
    # rl-zoo3's env_kwargs: only agent_dt (the policy runs under it at evaluation too).
    env_kwargs = parse_kwargs(hp.pop("env_kwargs", None) or {}, "env_kwargs")
    if set(env_kwargs) - {"agent_dt"}:
        raise SystemExit(f"error: invalid value for parameter 'env_kwargs': only agent_dt is "
                         f"supported, got {sorted(env_kwargs)}")
    agent_dt = float(env_kwargs.get("agent_dt", 0.02))
    norm = hp.pop("normalize", False)
    norm = {"norm_obs": True, "norm_reward": True} if norm is True else (norm or None)
    policy = hp.pop("policy", "MlpPolicy")
    run_dir = a.run_dir or HERE / "runs" / name
    policy_dir = a.policy_dir or HERE / "policies" / name
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)  # the simulator takes the other core

    venv = VecMonitor(CableRobotSB3VecEnvV1(n_envs, action_mode=a.action_mode, num_threads=a.threads,
                                            agent_dt=agent_dt, **version_kwargs))
    venv.seed(SEED_STRIDE * a.seed)

    class OffsetActions(VecEnvWrapper):
        def reset(self):
            return self.venv.reset()

        def step_async(self, actions):
            self.venv.step_async(np.clip(offset + actions, -1.0, 1.0))

        def step_wait(self):
            return self.venv.step_wait()

    if offset is not None:
        venv = OffsetActions(venv)
    if norm:
        venv = VecNormalize(venv, gamma=hp.get("gamma", 0.99), **norm)
    algo = {"ppo": PPO, "sac": SAC}[a.algo]
    model = algo(policy, venv, seed=a.seed, device="cpu", verbose=0,
                 tensorboard_log=str(run_dir / "tensorboard"), **hp)
    val = evaluation.load_suite(a.validation)

    class Validate(BaseCallback):
        def __init__(self):
            super().__init__()
            self.next_at, self.best, self.rows, self.eval_s = 0, np.inf, [], 0.0

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_at:
                self.next_at += a.eval_every
                self.validate()
            return True

        def validate(self):
            t0 = time.perf_counter()
            pol = _current_policy(model, a.action_mode, venv if norm else None, offset)
            pol.agent_dt = agent_dt
            s = evaluation.summarise(evaluation.run_policy(pol, val, num_threads=a.threads,
                                                           env_kwargs=version_kwargs))["all"]
            sc = score(s)
            self.rows.append([self.num_timesteps, s["tracking_cost"], s["terminated"], s["return"], sc])
            self.logger.record("validation/tracking_cost", s["tracking_cost"])
            self.logger.record("validation/terminated", s["terminated"])
            if sc < self.best:
                self.best = sc
                policies.save_sb3(policy_dir, model, a.algo, a.action_mode,
                                  venv if norm else None, **meta(self.num_timesteps, s))
            self.eval_s += time.perf_counter() - t0
            print(f"{name}: {self.num_timesteps} steps, validation tracking {s['tracking_cost']:.4f}, "
                  f"terminated {s['terminated']}, best score {self.best:.4f}", flush=True)

    def meta(step, s):
        return {"env_id": env_id, "seed": a.seed, "selected_at_step": int(step),
                "validation": {"suite": a.validation.name, **s}, "config": str(config.name),
                "hyperparams": {k: (v if not callable(v) else "schedule") for k, v in hp.items()},
                "n_envs": n_envs, "timesteps": timesteps, "normalize": norm, "revision": revision(),
                "action_offset": None if offset is None else offset.tolist(), "around": a.around,
                "agent_dt": agent_dt}

    cb = Validate()
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps, callback=cb, tb_log_name=name)
    if not cb.rows or cb.rows[-1][0] != model.num_timesteps:
        cb.validate()
    wall = time.perf_counter() - t0
    learn_s = wall - cb.eval_s
    with open(run_dir / "validation.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["timesteps", "tracking_cost", "terminated", "return", "score"])
        w.writerows(cb.rows)
    # Timings beside the selected policy.
    meta_path = policy_dir / policies.POLICY_FILE
    import json

    m = json.loads(meta_path.read_text())
    m["training"] = {"wall_s": wall, "learn_s": learn_s, "validation_s": cb.eval_s,
                     "env_steps_per_s": model.num_timesteps / learn_s,
                     "total_timesteps": int(model.num_timesteps)}
    write_json(meta_path, m)
    (policy_dir / "validation.csv").write_text((run_dir / "validation.csv").read_text())
    import yaml

    with open(config) as f:
        entry = yaml.safe_load(f)[env_id]
    (policy_dir / "config.yml").write_text(yaml.safe_dump({env_id: entry}))
    print(f"{name}: {model.num_timesteps} steps in {wall:.0f} s ({model.num_timesteps / learn_s:.0f} "
          f"env-steps/s while learning); selected the step-{m['selected_at_step']} checkpoint "
          f"(validation score {cb.best:.4f}) into {policy_dir}")
    return 0


def _current_policy(model, action_mode: str, vecnorm, offset) -> policies.Policy:
    """The model as it is now, with the normalisation it trains with."""
    norm = None
    if vecnorm is not None and vecnorm.norm_obs:
        norm = {"mean": vecnorm.obs_rms.mean.copy(), "var": vecnorm.obs_rms.var.copy(),
                "epsilon": vecnorm.epsilon, "clip": vecnorm.clip_obs}
    return policies.Policy("current", action_mode, policies.predictor(model, norm, offset))


if __name__ == "__main__":
    sys.exit(main())
