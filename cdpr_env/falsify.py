"""Falsification suite for ``CableRobot-v1``: try to break the certified loop.

Families, each over ``--plants`` plants (and stiffnesses) drawn from the env's
own ranges, one native vector env per family:

- ``corners``: every one of the ``2^d`` constant corner actions (``--corner-seconds``);
- ``bang_bang``: each corner against its opposite, switched every 0.1, 1 and 5 s;
- ``random``: i.i.d. uniform actions every step;
- ``adversary``: CMA-ES over piecewise-constant action sequences (8
  segments, population 10), maximising the peak tracking error (and any
  termination) on the plants, ``--adversary-generations`` generations;
- ``zero_plants``: the zero action on ``--zero-plants`` further plants and
  references (seeds after the suite's), a search over the plant box rather
  than over actions.

Goal: no episode ends diverged, slack or outside the workspace. Also reports
the fraction of steps in which some observation entry lies beyond the
squashing knee (``|obs| > 10 tanh(1)``) and the fraction in which some scaled
entry is beyond v0's clip level (``|raw| > 10``; the same steps unless the
observation is v3's symlog).

    python -m cdpr_env.falsify [--quick] [--action-mode gains|residual] [--robot NAME|FILE]
        [--families corners,bang_bang,random,adversary,zero_plants] [--fast-term-floor on|off]
        [--env-version 1|2|3|4] [--release-limit off|on|energy|peak] [--json FILE]

On a spatial robot (``--robot ipanema2``) the env is ``CableRobot-v1`` with
that robot (certified wherever its robot file has a ``[certified]`` table),
its plants and stiffnesses drawn from the robot file's ``[randomize]`` ranges.
"""
from __future__ import annotations

import argparse
import itertools
import json
import sys
import time

import numpy as np

from cdpr_env._core import CdprError
from cdpr_env.env import OBS_CLIP, TERMINATION_REASONS, VERSION_KWARGS
from cdpr_env.vector import CableRobotVectorEnvV1

KNEE = OBS_CLIP * np.tanh(1.0)
#: Observation entries v3's symlog applies to (pose error to reference rate).
OBS_PHYSICAL = 26
FAMILIES = ("corners", "bang_bang", "random", "adversary", "zero_plants")


def beyond_limits(dim: int, symlog: bool) -> np.ndarray:
    """Per entry, the observation beyond which the scaled entry is beyond v0's
    clip level (``|raw| > 10``): the knee, or with ``symlog`` (v3) the squash
    of ``symlog(10) = ln(11)`` for the physical entries 0-25."""
    limit = np.full(dim, KNEE)
    if symlog:
        limit[:OBS_PHYSICAL] = OBS_CLIP * np.tanh(np.log(11.0) / OBS_CLIP)
    return limit


def run_family(actions_fn, n_plants: int, n_actions: int, act_dim: int, seconds: float,
               seed: int, env_kwargs: dict) -> dict:
    """Run ``n_actions`` action schedules on each of ``n_plants`` plants.
    ``actions_fn(step, rng) -> (n_actions, act_dim)``. Returns counts."""
    n = n_plants * n_actions
    env = CableRobotVectorEnvV1(n, episode_seconds=seconds, copy=False, **env_kwargs)
    # Sub-env j * n_actions + i: plant j (seed + j), schedule i.
    env.reset(seed=[seed + j for j in range(n_plants) for _ in range(n_actions)])
    rng = np.random.default_rng(seed)
    done = np.zeros(n, bool)
    reason = np.zeros(n, int)
    peak = np.zeros(n)
    saturated = beyond = 0
    steps = 0
    limit = beyond_limits(env.single_observation_space.shape[0], env_kwargs.get("symlog_obs", False))
    for k in range(int(round(seconds / 0.02))):
        a = np.tile(actions_fn(k, rng), (n_plants, 1))
        obs, _, term, trunc, info = env.step(a)
        live = ~done
        saturated += int((np.abs(obs[live]) > KNEE).any(axis=1).sum())
        beyond += int((np.abs(obs[live]) > limit).any(axis=1).sum())
        steps += int(live.sum())
        peak[live] = np.maximum(peak[live], -info["reward_tracking"][live])
        newly = term & live
        reason[newly] = info["termination"][newly].astype(int)
        done |= term | trunc
        if done.all():
            break
    counts = {r: int((reason == i).sum()) for i, r in enumerate(TERMINATION_REASONS) if r}
    return {"episodes": n, "terminated": int((reason > 0).sum()), **counts,
            "saturated_fraction": saturated / max(steps, 1),
            "beyond_scale_fraction": beyond / max(steps, 1), "peak_tracking": float(peak.max()),
            "per_episode_peak": peak, "per_episode_terminated": reason > 0}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m cdpr_env.falsify", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="a short version (make test)")
    p.add_argument("--action-mode", default="gains", choices=["gains", "residual"])
    p.add_argument("--plants", type=int, default=50)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--corner-seconds", type=float, default=60.0)
    p.add_argument("--adversary-generations", type=int, default=10)
    p.add_argument("--seed", type=int, default=10_000)
    p.add_argument("--zero-plants", type=int, default=1000,
                   help="plants (and references) the zero action runs on, after the suite's")
    p.add_argument("--robot", default=None, help="a robot name or file (default: the planar paper robot)")
    p.add_argument("--json", help="write the counts here")
    p.add_argument("--fast-term-floor", choices=["default", "on", "off"], default="default",
                   help="the speed-dependent tension floor (default: the env's, on for robot files "
                        "beyond the planar core)")
    p.add_argument("--env-version", type=int, choices=sorted(VERSION_KWARGS), default=1,
                   help="the planar env's version (2: v2's release limit; 3: v2's and symlog "
                        "observations; 4: v3's and the widened boundary layer)")
    p.add_argument("--release-limit", choices=["off", "on", "energy", "peak"], default=None,
                   help="rate-limit the internal force's release (on, energy: v2's energy bound; "
                        "peak: the exact peak bound; planar robots); overrides --env-version's")
    p.add_argument("--families", default=",".join(FAMILIES),
                   help=f"comma-separated, of {','.join(FAMILIES)} (default: all)")
    args = p.parse_args(argv)
    if args.quick:
        args.plants, args.seconds, args.corner_seconds, args.adversary_generations = 4, 4.0, 8.0, 2
        args.zero_plants = 32
    chosen = [f.strip() for f in args.families.split(",") if f.strip()]
    unknown = [f for f in chosen if f not in FAMILIES]
    if unknown or not chosen:
        print(f"cdpr-falsify: error: invalid value for parameter 'families': {args.families!r} "
              f"(expected some of {','.join(FAMILIES)})", file=sys.stderr)
        return 2
    kw = {"action_mode": args.action_mode}
    if args.fast_term_floor != "default":
        kw["fast_term_floor"] = args.fast_term_floor == "on"
    kw.update(VERSION_KWARGS[args.env_version])
    if args.release_limit is not None:
        kw["release_limit"] = {"off": False, "on": True}.get(args.release_limit, args.release_limit)
    if args.robot is not None:
        kw["robot"] = args.robot
    try:
        probe = CableRobotVectorEnvV1(1, episode_seconds=0.02, **kw)
    except CdprError as exc:
        print(f"cdpr-falsify: error: {exc}", file=sys.stderr)
        return 2
    d = probe.single_action_space.shape[0]
    probe.close()
    corners = np.array(list(itertools.product([-1.0, 1.0], repeat=d)))
    results = {}
    t0 = time.perf_counter()
    if "corners" in chosen:
        results["corners"] = run_family(lambda k, r: corners, args.plants, len(corners), d,
                                        args.corner_seconds, args.seed, kw)
    for period in (0.1, 1.0, 5.0) if "bang_bang" in chosen else ():
        per = max(1, int(round(period / 0.02)))
        results[f"bang_bang_{period:g}s"] = run_family(
            lambda k, r, per=per: corners if (k // per) % 2 == 0 else -corners,
            args.plants, len(corners), d, args.seconds, args.seed, kw)
    n_random = 8
    if "random" in chosen:
        results["random"] = run_family(lambda k, r: r.uniform(-1, 1, (n_random, d)),
                                       args.plants, n_random, d, args.seconds, args.seed, kw)
    if "adversary" in chosen:
        results["adversary"] = adversary(args, d, kw)
    if "zero_plants" in chosen and args.zero_plants > 0:
        results["zero_plants"] = run_family(lambda k, r: np.zeros((1, d)), args.zero_plants, 1, d,
                                            args.seconds, args.seed + args.plants, kw)
    wall = time.perf_counter() - t0
    total = sum(r["terminated"] for r in results.values())
    print(f"{'family':<16} {'episodes':>8} {'terminated':>10} {'diverged':>8} {'slack':>6} "
          f"{'left_ws':>7} {'saturated':>9} {'beyond 10':>9} {'peak cost':>9}")
    for name, r in results.items():
        print(f"{name:<16} {r['episodes']:>8} {r['terminated']:>10} {r['diverged']:>8} "
              f"{r['cable_slack']:>6} {r['left_workspace']:>7} {100 * r['saturated_fraction']:>8.2f}% "
              f"{100 * r['beyond_scale_fraction']:>8.2f}% {r['peak_tracking']:>9.2f}")
    print(f"total terminated: {total} ({wall:.1f} s, {args.plants} plants, action mode {args.action_mode}, "
          f"robot {args.robot or 'kntu_planar (paper mode)'}, release limit "
          f"{kw.get('release_limit', False)}, symlog observations {kw.get('symlog_obs', False)}, "
          f"widened layer {kw.get('widen_layer', False)})")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({k: {kk: vv for kk, vv in v.items() if not kk.startswith("per_episode")}
                       for k, v in results.items()}, f, indent=2)
    return 0 if total == 0 else 1


def adversary(args, d: int, kw: dict) -> dict:
    """CMA-ES (the ``cmaes`` package, bounded to the action box) over 8-segment
    piecewise-constant sequences in [-1, 1]^d, started at the zero action with
    step 0.5; fitness: peak tracking cost over the plants, plus 1e6 per
    termination (maximised). Returns the counts summed over every generation."""
    from cmaes import CMA

    segs, pop = 8, 10
    steps = int(round(args.seconds / 0.02))
    seg_len = max(1, steps // segs)
    dim = segs * d
    opt = CMA(mean=np.zeros(dim), sigma=0.5, bounds=np.tile([-1.0, 1.0], (dim, 1)),
              seed=args.seed + 1, population_size=pop)
    total = {"episodes": 0, "terminated": 0, "diverged": 0, "cable_slack": 0, "left_workspace": 0}
    sat_num, beyond_num, sat_den, peak_all = 0.0, 0.0, 0, 0.0
    for _ in range(args.adversary_generations):
        xs = np.array([opt.ask() for _ in range(opt.population_size)])
        cand = xs.reshape(pop, segs, d)
        r = run_family(lambda k, _r: cand[:, min(k // seg_len, segs - 1)], args.plants, pop, d,
                       args.seconds, args.seed + 2, kw)
        peaks = r["per_episode_peak"].reshape(args.plants, pop).max(axis=0)
        ends = r["per_episode_terminated"].reshape(args.plants, pop).sum(axis=0)
        fitness = peaks + 1e6 * ends
        opt.tell([(x, -float(f)) for x, f in zip(xs, fitness)])
        for key in total:
            total[key] += r[key]
        sat_num += r["saturated_fraction"] * r["episodes"]
        beyond_num += r["beyond_scale_fraction"] * r["episodes"]
        sat_den += r["episodes"]
        peak_all = max(peak_all, r["peak_tracking"])
    return {**total, "saturated_fraction": sat_num / max(sat_den, 1),
            "beyond_scale_fraction": beyond_num / max(sat_den, 1), "peak_tracking": peak_all}


if __name__ == "__main__":
    sys.exit(main())
