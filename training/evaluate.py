"""Evaluate policies on a suite of fixed held-out episodes of CableRobot-v1 (or v2).

    .venv/bin/python training/evaluate.py --suite training/suites/test.json \
        --policy paper --policy fixed_gains --policy controller:composite_ctc \
        --policy controller:composite_pid --out results/evaluation [--env-version 1|2|3|4]

``--policy``: ``paper`` (the zero action: Table 1's gains), ``controller:NAME``
(one of the core's controllers with its own fixed gains, zero residual), or a
policy directory (a path, or a name under ``training/policies/``). Writes
``DIR/evaluation.json``, ``DIR/evaluation.md`` (tables) and the figures
``error_distributions.png`` and ``rollout.png`` (the ``--trace`` episode).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from cdpr_env import evaluation, policies
from cdpr_env._core import CdprError
from cdpr_env.env import VERSION_KWARGS
from cdpr_env.io import write_json, write_text

POLICIES_DIR = Path(__file__).parent / "policies"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", type=Path, required=True, help="suite JSON file")
    p.add_argument("--policy", action="append", required=True,
                   help="paper | controller:NAME | policy directory (repeatable)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--trace", default=None,
                   help="episode whose gains over time go into rollout.png (default: the suite's first)")
    p.add_argument("--threads", type=int, default=0, help="worker threads (0: all cores)")
    p.add_argument("--env-version", type=int, choices=sorted(VERSION_KWARGS), default=1,
                   help="CableRobot-v1, v2 (v1 with the internal force's release rate-limited), "
                        "v3 (v2's release rate and symlog observations) or v4 (v3 with the "
                        "widened boundary layer)")
    a = p.parse_args(argv)
    env_kwargs = dict(VERSION_KWARGS[a.env_version])
    try:
        eps = evaluation.load_suite(a.suite)
        pols = [policies.resolve(s, POLICIES_DIR) for s in a.policy]
        a.out.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        res = evaluation.evaluate(pols, eps, trace=a.trace or eps[0]["name"], num_threads=a.threads,
                                  env_kwargs=env_kwargs)
    except (CdprError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    res["suite"] = str(a.suite)
    res["env_version"] = a.env_version
    res["wall_s"] = time.perf_counter() - t0
    write_json(a.out / "evaluation.json", res)
    text = (f"# Evaluation on {a.suite.name}, CableRobot-v{a.env_version} "
            f"({len(eps)} episodes, {res['wall_s']:.1f} s)\n\n"
            + evaluation.markdown(res))
    write_text(a.out / "evaluation.md", text)
    evaluation.figures(res, a.out)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
