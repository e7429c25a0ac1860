"""Learn gain scheduling for the composite controller with PPO, then compare it
with the paper's fixed gains (zero action) on held-out plants and references.

    .venv/bin/python training/train_gains.py --timesteps 200000 --out results/training

Training draws plants from the paper's uncertainty ranges and references from
the random families (``task="random"``, ``randomize_plant=True``). Evaluation
uses episodes whose plant, stiffness and reference come from seeds never used in
training, plus the paper's Case A and Case B on the paper-mode plant, and runs
the same episodes under both policies.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from cdpr_env.env import CableRobotEnv
from cdpr_env.io import write_json, write_text

#: Seeds of the held-out evaluation episodes (training seeds start at 0 and the
#: vector env uses seed + i for i < num_envs, far below this).
HELD_OUT_SEED = 10_000_000


def episode(env: CableRobotEnv, policy, seed: int, options=None) -> dict:
    """One episode; what it cost and how it ended."""
    obs, _ = env.reset(seed=seed, options=options)
    ret, tracking, steps, reason, min_t = 0.0, 0.0, 0, "", np.inf
    while True:
        obs, r, term, trunc, info = env.step(policy(obs))
        ret += r
        tracking += info["reward_tracking"]
        min_t = min(min_t, info["min_tension"])
        steps += 1
        if term or trunc:
            reason = info["termination_reason"]
            break
    return {"return": ret, "tracking_cost": -tracking / steps, "steps": steps,
            "terminated": reason, "min_tension": min_t}


def evaluate(policy, n_random: int, episode_seconds: float, settings=None) -> dict:
    out = {}
    rand = CableRobotEnv(action_mode="gains", task="random", randomize_plant=True,
                         episode_seconds=episode_seconds, settings=settings)
    out["random (held-out plants)"] = [episode(rand, policy, HELD_OUT_SEED + i) for i in range(n_random)]
    for task in ("case_a", "case_b"):
        env = CableRobotEnv(action_mode="gains", task=task, episode_seconds=episode_seconds,
                            settings=settings)
        out[f"{task} (paper plant)"] = [episode(env, policy, HELD_OUT_SEED)]
    return out


def summarise(results: dict) -> dict:
    s = {}
    for name, eps in results.items():
        s[name] = {
            "episodes": len(eps),
            "mean_return": float(np.mean([e["return"] for e in eps])),
            "mean_tracking_cost": float(np.mean([e["tracking_cost"] for e in eps])),
            "terminated": sum(1 for e in eps if e["terminated"]),
        }
    return s


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--timesteps", type=int, default=200_000)
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--episode-seconds", type=float, default=5.0)
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--eval-seconds", type=float, default=20.0,
                   help="also evaluate on episodes this long (longer than training's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rho-max", type=float, default=None,
                   help="projection bound on rho in training and evaluation (paper: unbounded)")
    p.add_argument("--out", type=Path, default=Path("results/training"))
    a = p.parse_args(argv)

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from cdpr_env.sb3 import CableRobotSB3VecEnv

    settings = {"ctrl.rho_max": a.rho_max} if a.rho_max is not None else None
    venv = VecMonitor(CableRobotSB3VecEnv(a.num_envs, action_mode="gains", task="random",
                                          randomize_plant=True, episode_seconds=a.episode_seconds,
                                          settings=settings))
    venv.seed(a.seed)
    n_steps = max(8, min(256, a.timesteps // a.num_envs))
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=min(1024, n_steps * a.num_envs),
                learning_rate=3e-4, gamma=0.99, seed=a.seed, device="cpu", verbose=0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=a.timesteps)
    train_s = time.perf_counter() - t0

    def learned(obs):
        return model.predict(obs, deterministic=True)[0]

    def paper(obs):
        return np.zeros(5, np.float32)

    res, summary = {}, {}
    for seconds in sorted({a.episode_seconds, a.eval_seconds}):
        for name, pol in (("paper gains (zero action)", paper), ("learned gain schedule", learned)):
            key = f"{name}, {seconds:g} s episodes"
            res[key] = evaluate(pol, a.eval_episodes, seconds, settings)
            summary[key] = summarise(res[key])
    report = {"timesteps": a.timesteps, "train_seconds": train_s, "num_envs": a.num_envs,
              "rho_max": a.rho_max,
              "episode_seconds": a.episode_seconds, "summary": summary, "episodes": res}
    a.out.mkdir(parents=True, exist_ok=True)
    write_json(a.out / "evaluation.json", report)
    bound = f", rho_max = {a.rho_max:g}" if a.rho_max is not None else ""
    lines = [f"# Gain scheduling vs the paper's gains ({a.timesteps} PPO steps, {train_s:.0f} s{bound})", "",
             "| episodes | policy | mean return | mean tracking cost per step | terminated |",
             "|---|---|---|---|---|"]
    for set_name in next(iter(summary.values())):
        for policy in summary:
            r = summary[policy][set_name]
            lines.append(f"| {set_name} ({r['episodes']}) | {policy} | {r['mean_return']:.1f} | "
                         f"{r['mean_tracking_cost']:.3f} | {r['terminated']} |")
    text = "\n".join(lines) + "\n"
    write_text(a.out / "evaluation.md", text)
    print(text)
    model.save(a.out / "ppo_gains")
    return 0


if __name__ == "__main__":
    sys.exit(main())
