"""training/headroom.py: the batched costs and the time schedules its oracle tunes."""
import subprocess
import sys
from pathlib import Path

import numpy as np

from cdpr_env import evaluation, policies

TRAINING = Path(__file__).resolve().parents[1] / "training"
sys.path.insert(0, str(TRAINING))
import headroom  # noqa: E402

EP = evaluation.check_episode({"name": "e", "group": "g", "seed": 5_000_003,
                               "episode_seconds": 2.0}, "test")


def test_a_batch_of_candidates_costs_what_each_costs_alone():
    a, b = np.array([0.5, -0.2, 0.9, 0.1, -0.3]), np.zeros(5)
    batched = headroom.population_costs([a, b], 1, [EP])
    for x, c in zip((a, b), batched):
        r = evaluation.run_policy(policies.constant("c", x), [EP])[0]
        assert c == r["tracking_cost"] + (10.0 if r["terminated"] else 0.0)
    assert batched[0] != batched[1]


def test_a_two_span_schedule_switches_gains_at_half_time():
    a, b = np.zeros(5), np.array([0.0, 0.0, 0.0, 0.0, 0.6])
    same = headroom.population_costs([np.concatenate([a, a])], 2, [EP])[0]
    assert same == headroom.population_costs([a], 1, [EP])[0]
    run = evaluation.run_policy(headroom.schedules(np.array([[a, b]])), [EP], trace="e")[0]
    cols = run["trace"]["columns"]
    rows = np.array(run["trace"]["rows"])
    t, kv = rows[:, 0], rows[:, cols.index("Kv")]
    # Step k acts on the phase at its start: the first span ends at t = 1 s.
    first = kv[t <= 1.0 + 1e-9]
    assert np.all(first == first[0]), first
    assert kv[-1] > first[0] * 1.5, (kv[-1], first[0])  # Kv x 3^0.6 once the rate limit is through


def test_bad_segments_is_refused():
    out = subprocess.run([sys.executable, str(TRAINING / "headroom.py"), "--segments", "-1"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "'--segments'" in out.stderr and out.stderr.count("\n") == 1
