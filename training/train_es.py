"""Learn a gain schedule for CableRobot-v1 by evolution strategies (CMA-ES in
parameter space), select it on the validation suite, and ship it as a policy
directory.

    .venv/bin/python training/train_es.py --seed 0

The schedule is ``cdpr_env.policies.linear``: the gain action is
``tanh(atanh(center) + W @ features(obs))``, linear in 15 features of the
observation (reference speed, error sizes, stiffness, adaptive gains, tension
shortfall, cable stretch rate and the gains in force; the list is
``cdpr_env.policies.SCHEDULE_FEATURES``), started at the tuned constant
(``--start``, zero weights). CMA-ES (the ``cmaes`` package) searches
``center`` (as an offset of its ``atanh``) and the columns of ``W`` for the
features in ``--features`` (the others stay zero):

- every generation draws ``--episodes`` fresh training episodes (randomised
  plants, references and stiffness; seeds from 1,000,000 + 100,000 x
  ``--seed``, below every suite's and above the constant tuning's), and every
  candidate of the generation runs on the same ones;
- a candidate's score is ``cost(candidate) / cost(start)`` on them, with
  ``cost = mean tracking cost + 10 x fraction terminated`` (the held-out
  table's metric), so that easy and hard batches weigh alike;
- the policy is deterministic: exploration is in the parameters, not in the
  actions, so no exploration noise reaches the plant.

Every ``--eval-every`` generations the CMA-ES mean runs the validation suite;
the mean with the lowest validation cost (the start included, as generation
0) is shipped to ``training/policies/es_gains_seed<k>/``.
``--constant-only`` tunes ``center`` alone (no features) by the same
procedure and budget and ships a constant policy (``es_constant_seed<k>``):
the fixed-gain baseline on the same footing. ``--env-version 4`` (or 2, 3)
tunes on that version of the env (``es_constant_v4_seed<k>``); the linear
schedule's features read v1's observations, so a later version needs
``--constant-only``.
"""
from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))

from tune_fixed import TERMINATION_COST, revision, training_episodes  # noqa: E402

from cdpr_env import evaluation, policies  # noqa: E402
from cdpr_env.env import VERSION_KWARGS  # noqa: E402
from cdpr_env.io import write_json  # noqa: E402

SEED_BASE, SEED_STRIDE = 1_000_000, 100_000
NF = len(policies.SCHEDULE_FEATURES)
#: Features searched by default (indices into SCHEDULE_FEATURES): the
#: reference, the errors, the stiffness, the phase, the tension shortfall and
#: the stretch rate. Left out: |S| (the errors again), ln(rho) and the gains
#: in force, which feed the schedule's own output back into it.
DEFAULT_FEATURES = (0, 1, 2, 3, 5, 7, 8, 9)


def cost(policy, episodes, threads: int, env_kwargs=None) -> tuple[float, dict]:
    s = evaluation.summarise(evaluation.run_policy(policy, episodes, num_threads=threads,
                                                   env_kwargs=env_kwargs))["all"]
    return s["tracking_cost"] + TERMINATION_COST * s["terminated"] / s["episodes"], s


def decode(theta: np.ndarray, z0: np.ndarray, features) -> tuple[np.ndarray, np.ndarray]:
    """CMA-ES parameters to ``(center, weights)``: 5 centre offsets, then a
    5 x len(features) block of weights (none for a constant)."""
    center = np.clip(np.tanh(z0 + theta[:5]), -0.999, 0.999)
    w = np.zeros((5, NF))
    if features:
        w[:, list(features)] = theta[5:].reshape(5, len(features))
    return center, w


def to_policy(name: str, center: np.ndarray, w: np.ndarray, constant_only: bool):
    return policies.constant(name, center) if constant_only else policies.linear(name, center, w)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--generations", type=int, default=80)
    p.add_argument("--popsize", type=int, default=16)
    p.add_argument("--episodes", type=int, default=48, help="fresh training episodes per generation")
    p.add_argument("--episode-seconds", type=float, default=20.0)
    p.add_argument("--sigma", type=float, default=0.1, help="initial CMA-ES step")
    p.add_argument("--start", default="fixed_gains", help="constant policy to start from")
    p.add_argument("--constant-only", action="store_true", help="tune a constant (no features)")
    p.add_argument("--features", default=",".join(map(str, DEFAULT_FEATURES)),
                   help="indices into cdpr_env.policies.SCHEDULE_FEATURES the schedule may use "
                        f"(default {','.join(map(str, DEFAULT_FEATURES))}; 'all' for every one)")
    p.add_argument("--eval-every", type=int, default=5)
    p.add_argument("--validation", type=Path, default=HERE / "suites" / "validation.json")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--run-dir", type=Path, default=None)
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--env-version", type=int, choices=sorted(VERSION_KWARGS), default=1,
                   help="CableRobot-vN to tune on (after v1: --constant-only)")
    a = p.parse_args(argv)
    for name in ("generations", "popsize", "episodes", "eval_every"):
        if getattr(a, name) < 1:
            print(f"error: invalid value for parameter '--{name.replace('_', '-')}': must be >= 1",
                  file=sys.stderr)
            return 2
    if a.seed < 0 or a.seed >= 100:
        print("error: invalid value for parameter '--seed': expected 0 .. 99", file=sys.stderr)
        return 2
    if not (a.sigma > 0):
        print("error: invalid value for parameter '--sigma': must be > 0", file=sys.stderr)
        return 2
    try:
        features = tuple(range(NF)) if a.features == "all" else tuple(
            sorted({int(v) for v in a.features.split(",")}))
        if not features or not all(0 <= f < NF for f in features):
            raise ValueError
    except ValueError:
        print(f"error: invalid value for parameter '--features': {a.features!r} "
              f"(comma-separated indices in 0 .. {NF - 1}, or 'all')", file=sys.stderr)
        return 2
    if a.env_version > 1 and not a.constant_only:
        print("error: invalid value for parameter '--env-version': a linear schedule reads v1's "
              "observations; use --constant-only for a later version", file=sys.stderr)
        return 2
    if a.constant_only:
        features = ()
    env_kwargs = dict(VERSION_KWARGS[a.env_version])
    from cmaes import CMA

    suffix = f"_v{a.env_version}" if a.env_version > 1 else ""
    tag = f"es_{'constant' if a.constant_only else 'gains'}{suffix}_seed{a.seed}"
    out = a.out or HERE / "policies" / tag
    run_dir = a.run_dir or HERE / "runs" / tag
    run_dir.mkdir(parents=True, exist_ok=True)
    start = policies.resolve(a.start, HERE / "policies")
    if start.meta.get("kind") != "constant" or start.action_mode != "gains":
        print(f"error: invalid value for parameter '--start': {a.start!r} is not a constant "
              f"gains-mode policy", file=sys.stderr)
        return 2
    z0 = np.arctanh(np.clip(np.asarray(start.meta["action"], float), -0.999, 0.999))
    validation = evaluation.load_suite(a.validation)
    dim = 5 + 5 * len(features)
    opt = CMA(mean=np.zeros(dim), sigma=a.sigma, population_size=a.popsize, seed=a.seed)

    t0 = time.perf_counter()
    learn_s, periods = 0.0, 0
    best_val, _ = cost(start, validation, a.threads, env_kwargs)
    best = (0, *decode(np.zeros(dim), z0, features))
    rows = [{"generation": 0, "episodes_seen": 0, "train_ratio": 1.0, "validation_cost": best_val}]
    print(f"generation 0 (start {a.start}): validation cost {best_val:.4f}", flush=True)
    for g in range(1, a.generations + 1):
        t1 = time.perf_counter()
        eps = training_episodes(a.episodes, SEED_BASE + SEED_STRIDE * a.seed + a.episodes * (g - 1),
                                a.episode_seconds)
        ref, _ = cost(start, eps, a.threads, env_kwargs)
        told = []
        for _ in range(opt.population_size):
            x = opt.ask()
            v, _ = cost(to_policy("candidate", *decode(x, z0, features), a.constant_only),
                        eps, a.threads, env_kwargs)
            told.append((x, v / ref))
        opt.tell(told)
        learn_s += time.perf_counter() - t1
        periods += (opt.population_size + 1) * a.episodes * round(a.episode_seconds * 1000)
        ratios = sorted(v for _, v in told)
        row = {"generation": g, "episodes_seen": g * a.episodes, "train_ratio": ratios[len(ratios) // 2],
               "validation_cost": ""}
        if g % a.eval_every == 0 or g == a.generations:
            center, w = decode(opt.mean, z0, features)
            v, _ = cost(to_policy("mean", center, w, a.constant_only), validation, a.threads,
                        env_kwargs)
            row["validation_cost"] = v
            if v < best_val:
                best_val, best = v, (g, center, w)
            print(f"generation {g}/{a.generations}: median ratio to the start {row['train_ratio']:.3f}, "
                  f"validation cost {v:.4f} (best {best_val:.4f} at generation {best[0]}) "
                  f"[{time.perf_counter() - t0:.0f} s]", flush=True)
        rows.append(row)
    with open(run_dir / "validation.csv", "w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=list(rows[0]))
        wr.writeheader()
        wr.writerows(rows)

    gen, center, w = best
    out.mkdir(parents=True, exist_ok=True)
    meta = {"action_mode": "gains", "agent_dt": start.agent_dt}
    if a.constant_only:
        meta.update(kind="constant", action=center.tolist())
    else:
        meta.update(kind="linear", features="v1", center=center.tolist(), weights=w.tolist(),
                    features_used=list(features))
    wall = time.perf_counter() - t0
    write_json(out / policies.POLICY_FILE, {
        **meta, "algo": "cma-es (parameter space)", "start": a.start, "seed": a.seed,
        "selected_generation": gen, "validation_cost": best_val,
        "training": {"wall_s": wall, "learn_s": learn_s,
                     "control_periods_per_s": periods / learn_s if learn_s else None,
                     "episodes_simulated": (opt.population_size + 1) * a.episodes * a.generations,
                     "generations": a.generations, "popsize": a.popsize,
                     "episodes_per_generation": a.episodes, "sigma": a.sigma},
        "env": f"cdpr_env/CableRobot-v{a.env_version} (defaults)", "revision": revision(),
        "command": "training/train_es.py " + " ".join(argv if argv is not None else sys.argv[1:]),
    })
    (out / "validation.csv").write_text((run_dir / "validation.csv").read_text())
    print(f"selected generation {gen} (validation cost {best_val:.4f}); wrote {out} "
          f"[{wall:.0f} s]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
