"""The best constant gain action on CableRobot-v1's training distribution, by
CMA-ES (Optuna's CmaEsSampler), shipped as ``training/policies/fixed_gains/``.

    .venv/bin/python training/tune_fixed.py --generations 25 --popsize 8

Each trial runs one constant action on ``--episodes`` training episodes
(randomised plants and references, stiffness log-uniform in 1e3-1e5; seeds
``--seed-base`` onwards, below every suite's) and scores

    objective = mean tracking cost + 10 x (fraction of episodes terminated)

(``--objective return`` minimises minus the mean v1 return instead). The
tracking cost is the one the held-out table reports, so the tuned constant is
the strongest fixed baseline on that table's own metric.

The study lives in Optuna storage (``--storage``, an SQLite file by default;
any database URL Optuna accepts lets several processes or machines share the
study): rerunning the command resumes it, and workers started with the same
``--study`` and ``--storage`` split the trials.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from cdpr_env import evaluation, policies
from cdpr_env.io import write_json

HERE = Path(__file__).parent
TERMINATION_COST = 10.0


def training_episodes(n: int, seed_base: int, seconds: float,
                      stiffness: float | None = None) -> list[dict]:
    return [evaluation.check_episode({"name": f"train-{i}", "group": "train", "seed": seed_base + i,
                                      "episode_seconds": seconds, "stiffness": stiffness},
                                     "training episodes")
            for i in range(n)]


def score(action, episodes, objective: str, threads: int) -> tuple[float, dict]:
    res = evaluation.run_policy(policies.constant("candidate", action), episodes, num_threads=threads)
    s = evaluation.summarise(res)["all"]
    value = (-s["return"] if objective == "return"
             else s["tracking_cost"] + TERMINATION_COST * s["terminated"] / s["episodes"])
    return value, s


def revision() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             cwd=HERE, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, cwd=HERE, check=True).stdout.strip()
        return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--generations", type=int, default=25)
    p.add_argument("--popsize", type=int, default=8)
    p.add_argument("--episodes", type=int, default=48, help="training episodes per trial")
    p.add_argument("--episode-seconds", type=float, default=20.0)
    p.add_argument("--seed-base", type=int, default=0, help="seed of the first training episode")
    p.add_argument("--stiffness", type=float, default=None,
                   help="tune at this cable stiffness (N/m) instead of the env's log-uniform range")
    p.add_argument("--objective", choices=("tracking", "return"), default="tracking")
    p.add_argument("--seed", type=int, default=0, help="sampler seed")
    p.add_argument("--study", default="fixed_gains", help="Optuna study name")
    p.add_argument("--storage", default=None,
                   help="Optuna storage URL (default: the SQLite file training/runs/tune_fixed.db)")
    p.add_argument("--out", type=Path, default=HERE / "policies" / "fixed_gains")
    p.add_argument("--threads", type=int, default=0)
    a = p.parse_args(argv)
    for name in ("generations", "popsize", "episodes"):
        if getattr(a, name) < 1:
            print(f"error: invalid value for parameter '--{name}': must be >= 1", file=sys.stderr)
            return 2

    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = a.storage
    if storage is None:
        runs = HERE / "runs"
        runs.mkdir(exist_ok=True)
        storage = f"sqlite:///{(runs / 'tune_fixed.db').resolve()}"
    names = [f"a_{g}" for g in ("Lambda", "k", "eps", "Gamma", "Kv")]
    # Optuna's defaults start CMA-ES at the box's centre (the paper's gains)
    # with a step of 1/6 of its width (1/3 in action units).
    sampler = optuna.samplers.CmaEsSampler(seed=a.seed, popsize=a.popsize)
    study = optuna.create_study(study_name=a.study, storage=storage, sampler=sampler,
                                direction="minimize", load_if_exists=True)
    eps = training_episodes(a.episodes, a.seed_base, a.episode_seconds, a.stiffness)

    def objective(trial):
        x = np.array([trial.suggest_float(n, -1.0, 1.0) for n in names])
        value, s = score(x, eps, a.objective, a.threads)
        trial.set_user_attr("tracking_cost", s["tracking_cost"])
        trial.set_user_attr("terminated", s["terminated"])
        return value

    total = a.generations * a.popsize
    done = len([t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE])
    t0 = time.perf_counter()
    if done == 0:
        # The paper's gains as the first trial: the baseline every generation must beat.
        study.enqueue_trial({n: 0.0 for n in names})
    for g in range(done // a.popsize, a.generations):
        todo = min(a.popsize, total - len([t for t in study.trials
                                           if t.state == optuna.trial.TrialState.COMPLETE]))
        if todo <= 0:
            break
        study.optimize(objective, n_trials=todo)
        b = study.best_trial
        print(f"generation {g + 1}/{a.generations}: best objective {b.value:.4f} "
              f"(tracking {b.user_attrs['tracking_cost']:.4f}, terminated {b.user_attrs['terminated']}) "
              f"at {[round(b.params[n], 3) for n in names]} [{time.perf_counter() - t0:.0f} s]",
              flush=True)
    b = study.best_trial
    action = [b.params[n] for n in names]
    paper_value, paper_s = score(np.zeros(5), eps, a.objective, a.threads)
    a.out.mkdir(parents=True, exist_ok=True)
    write_json(a.out / policies.POLICY_FILE, {
        "kind": "constant", "action_mode": "gains", "action": action,
        "objective": a.objective, "value": b.value,
        "tracking_cost": b.user_attrs["tracking_cost"], "terminated": b.user_attrs["terminated"],
        "paper_value": paper_value, "paper_tracking_cost": paper_s["tracking_cost"],
        "trials": len(study.trials), "popsize": a.popsize,
        "episodes": a.episodes, "episode_seconds": a.episode_seconds, "seed_base": a.seed_base,
        "stiffness": a.stiffness,
        "env": "cdpr_env/CableRobot-v1 (defaults)", "study": a.study, "revision": revision(),
        "command": "training/tune_fixed.py " + " ".join(argv if argv is not None else sys.argv[1:]),
    })
    print(f"best constant action {np.round(action, 4).tolist()}: objective {b.value:.4f} "
          f"against {paper_value:.4f} for the paper's gains; wrote {a.out / policies.POLICY_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
