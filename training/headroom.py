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
    return population_costs([action], 1, eps, env_kwargs)[0]


def tune(start, eps, generations: int, env_kwargs=None) -> tuple[np.ndarray, float]:
    from cmaes import CMA

    opt = CMA(mean=np.array(start, float), sigma=0.3, bounds=np.tile([-1.0, 1.0], (5, 1)),
              seed=0, population_size=8)
    best_x, best = np.array(start, float), cost(start, eps, env_kwargs)
    for _ in range(generations):
        xs = [opt.ask() for _ in range(opt.population_size)]
        vs = population_costs(xs, 1, eps, env_kwargs)
        opt.tell(list(zip(xs, vs)))
        i = int(np.argmin(vs))
        if vs[i] < best:
            best_x, best = xs[i], vs[i]
    return best_x, best


#: Observation entry of the episode phase ``t / T`` (v1 layout, squashed by
#: ``10 tanh(x / 10)``).
PHASE = 27


def penalised(results) -> list[float]:
    return [r["tracking_cost"] + (10.0 if r["terminated"] else 0.0) for r in results]


def schedules(actions: np.ndarray) -> policies.Policy:
    """Row ``i`` of a batch follows the piecewise-constant schedule
    ``actions[i]`` (``(S, 5)``: one action per ``1 / S`` of the episode)."""
    actions = np.asarray(actions, dtype=np.float32)
    n, segs = actions.shape[:2]

    def act(obs: np.ndarray) -> np.ndarray:
        phase = policies.unsquash(obs[:, PHASE])
        seg = np.clip(np.floor(phase * segs + 1e-6).astype(int), 0, segs - 1)
        return actions[np.arange(n), seg]

    return policies.Policy("schedules", "gains", act, meta={"kind": "schedule"})


def population_costs(xs, segs: int, eps, env_kwargs=None) -> list[float]:
    """Mean penalised cost over ``eps`` of each flat ``segs``-span schedule in
    ``xs``, every candidate and episode in one batch."""
    batch = [{**ep, "name": f"{ep['name']}#{i}"} for i in range(len(xs)) for ep in eps]
    acts = np.clip(np.reshape(xs, (len(xs), segs, 5)), -1.0, 1.0)
    res = evaluation.run_policy(schedules(np.repeat(acts, len(eps), axis=0)), batch,
                                env_kwargs=env_kwargs)
    return np.reshape(penalised(res), (len(xs), len(eps))).mean(axis=1).tolist()


def tune_schedule(start, segs: int, ep, generations: int, sigma: float) -> tuple[np.ndarray, float]:
    """CMA-ES over ``segs`` actions for one episode; the start (every span at
    ``start``) is scored too, so the result is never worse than it."""
    from cmaes import CMA

    x0 = np.tile(np.asarray(start, float), segs)
    opt = CMA(mean=np.clip(x0, -0.999, 0.999), sigma=sigma,
              bounds=np.tile([-1.0, 1.0], (5 * segs, 1)), seed=0)
    best_x, best = x0, population_costs([x0], segs, [ep])[0]
    for _ in range(generations):
        xs = [opt.ask() for _ in range(opt.population_size)]
        vs = population_costs(xs, segs, [ep])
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
    p.add_argument("--segments", type=int, default=4,
                   help="spans of the per-episode time schedule (0: skip it)")
    p.add_argument("--schedule-generations", type=int, default=40)
    p.add_argument("--skip-families", action="store_true")
    a = p.parse_args(argv)
    if a.segments < 0:
        print(f"error: invalid value for parameter '--segments': {a.segments} (expected >= 0)",
              file=sys.stderr)
        return 2
    base = policies.resolve(a.constant, HERE / "policies")
    start = np.array(base.meta["action"])
    t0 = time.perf_counter()
    suite = evaluation.load_suite(a.suite)
    picked = []
    for g in sorted({e["group"] for e in suite if e["group"].startswith("K=")}):
        picked += [e for e in suite if e["group"] == g][: a.per_group]
    print("| episode | tuned constant | best constant for the episode | gain |")
    print("|---|---|---|---|")
    tot_c, tot_b, best_x = [], [], []
    for ep in picked:
        c = cost(start, [ep])
        x, b = tune(start, [ep], a.generations)
        tot_c.append(c)
        tot_b.append(b)
        best_x.append(x if b < c else start)
        print(f"| {ep['name']} | {c:.3f} | {b:.3f} | {100 * (1 - b / c):.0f}% |", flush=True)
    print(f"| mean | {np.mean(tot_c):.3f} | {np.mean(tot_b):.3f} | "
          f"{100 * (1 - np.mean(tot_b) / np.mean(tot_c)):.0f}% |\n")

    if a.segments:
        print(f"| episode | tuned constant | best constant for the episode | best {a.segments}-span "
              "schedule for the episode | gain over the tuned constant | over the episode's constant |")
        print("|---|---|---|---|---|---|")
        tot_s = []
        for ep, c, b, x in zip(picked, tot_c, tot_b, best_x):
            _, sch = tune_schedule(x, a.segments, ep, a.schedule_generations, 0.3)
            sch = min(sch, b)
            tot_s.append(sch)
            print(f"| {ep['name']} | {c:.3f} | {b:.3f} | {sch:.3f} | {100 * (1 - sch / c):.0f}% | "
                  f"{100 * (1 - sch / b):.0f}% |", flush=True)
        mc, mb, ms = np.mean(tot_c), np.mean(tot_b), np.mean(tot_s)
        print(f"| mean | {mc:.3f} | {mb:.3f} | {ms:.3f} | {100 * (1 - ms / mc):.0f}% | "
              f"{100 * (1 - ms / mb):.0f}% |\n", flush=True)
    if a.skip_families:
        print(f"({time.perf_counter() - t0:.0f} s)")
        return 0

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
