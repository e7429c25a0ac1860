"""How much a gain schedule could gain over the tuned constant: oracle bounds.

    .venv/bin/python training/headroom.py [--per-group 2] [--generations 12]

- **Per episode**: CMA-ES (the ``cmaes`` package, started at the tuned
  constant, step 0.3, population 8) tunes one constant action for each of the
  first ``--per-group`` episodes of every stiffness group of the test suite,
  on that episode itself. No policy can know the episode this well from its
  observations, so the gain is an upper bound on what choosing a constant per
  episode (plant, stiffness and reference) can buy.
- **Per reference family**: a constant tuned on ``--episodes`` training
  episodes whose references are all circles (Lissajous curves, minimum-jerk
  moves), scored on as many held-out episodes of that family (seeds from
  5000), against the tuned constant on the same episodes.

The per-stiffness bound comes from ``tune_fixed.py --stiffness K`` (see
docs/training.md). Scores are the held-out table's: mean tracking cost, plus
10 per terminated episode.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from cdpr_env import evaluation, policies

HERE = Path(__file__).parent


def cost(action, eps, env_kwargs=None) -> float:
    res = evaluation.run_policy(policies.constant("c", action), eps, env_kwargs=env_kwargs)
    return float(np.mean([r["tracking_cost"] + (10.0 if r["terminated"] else 0.0) for r in res]))


def tune(start, eps, generations: int, env_kwargs=None) -> tuple[np.ndarray, float]:
    from cmaes import CMA

    opt = CMA(mean=np.array(start, float), sigma=0.3, bounds=np.tile([-1.0, 1.0], (5, 1)),
              seed=0, population_size=8)
    best_x, best = np.array(start, float), cost(start, eps, env_kwargs)
    for _ in range(generations):
        xs = [opt.ask() for _ in range(opt.population_size)]
        vs = [cost(x, eps, env_kwargs) for x in xs]
        opt.tell(list(zip(xs, vs)))
        i = int(np.argmin(vs))
        if vs[i] < best:
            best_x, best = xs[i], vs[i]
    return best_x, best


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", type=Path, default=HERE / "suites" / "test.json")
    p.add_argument("--constant", default="fixed_gains")
    p.add_argument("--per-group", type=int, default=2)
    p.add_argument("--episodes", type=int, default=24, help="per family, training and held-out each")
    p.add_argument("--generations", type=int, default=12)
    a = p.parse_args(argv)
    base = policies.resolve(a.constant, HERE / "policies")
    start = np.array(base.meta["action"])
    t0 = time.perf_counter()
    suite = evaluation.load_suite(a.suite)
    picked = []
    for g in sorted({e["group"] for e in suite if e["group"].startswith("K=")}):
        picked += [e for e in suite if e["group"] == g][: a.per_group]
    print("| episode | tuned constant | best constant for the episode | gain |")
    print("|---|---|---|---|")
    tot_c, tot_b = [], []
    for ep in picked:
        c = cost(start, [ep])
        _, b = tune(start, [ep], a.generations)
        tot_c.append(c)
        tot_b.append(b)
        print(f"| {ep['name']} | {c:.3f} | {b:.3f} | {100 * (1 - b / c):.0f}% |", flush=True)
    print(f"| mean | {np.mean(tot_c):.3f} | {np.mean(tot_b):.3f} | "
          f"{100 * (1 - np.mean(tot_b) / np.mean(tot_c)):.0f}% |\n")

    def fam_eps(seed0: int):
        return [evaluation.check_episode({"name": f"e{i}", "group": "g", "seed": seed0 + i}, "headroom")
                for i in range(a.episodes)]

    print("| family | tuned constant (held out) | constant tuned on the family (held out) | gain |")
    print("|---|---|---|---|")
    for fam in ("circle", "lissajous", "minjerk"):
        kw = {"reference_families": (fam,)}
        x, _ = tune(start, fam_eps(0), a.generations, kw)
        c, b = cost(start, fam_eps(5000), kw), cost(x, fam_eps(5000), kw)
        print(f"| {fam} | {c:.3f} | {b:.3f} | {100 * (1 - b / c):.0f}% |", flush=True)
    print(f"\n({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
