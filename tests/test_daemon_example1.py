"""Paper Example 1 at its own scale: 30 boats run by the daemon in the HIL (host agents).

config/missions/example1_30.yaml: the paper's ring, gains, betas, X0 and target in a
9 m x 7 m simulated pool. Each boat is re-tasked about 1.5 times a second and
needs tens of seconds to cross, so the boats are nearly always in transit; with
the commanded counting policy (the paper's) X is still the model's chain. The
time-averaged mean and variance per task of one seeded 30 s run must lie in the
model's range for one run over the same window from the same X0 (exact SSA
replicas, bench/daemon_trials.py ``model``). Eight quantities and the switch
count are checked at once, so each range is the central 1 - 0.05/9 of the
replicas (Bonferroni): jointly a 95% interval. The long version (three 120 s
runs at 95% each) is in bench/daemon_trials.py and docs/daemon_trials.md.
"""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("daemon_trials", ROOT / "bench" / "daemon_trials.py")
trials = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(trials)

MISSION = ROOT / "config" / "missions" / "example1_30.yaml"
DURATION_S = 30.0
CHECKS = 9                     # 4 means, 4 variances, the switch count
LEVEL = 1 - 0.05 / CHECKS


@pytest.fixture(scope="module")
def run_and_model():
    r = trials.trial(MISSION, "host", seed=1, duration_s=DURATION_S)
    m = trials.model(MISSION, runs=4000, seed=7, duration_s=r["duration_s"], level=LEVEL)
    return r, m


def test_thirty_boats_hold_the_models_mean_and_variance(run_and_model):
    r, m = run_and_model
    assert r["duration_s"] == pytest.approx(DURATION_S, abs=0.02)
    assert sum(r["final_counts"].values()) == 30
    outside = []
    for task, ta in r["time_average"].items():
        for q in ("mean", "variance"):
            lo, hi = m[f"time_average_{q}_range"][task]
            if not lo <= ta[q] <= hi:
                outside.append(f"{task} {q} {ta[q]:.3f} not in [{lo:.3f}, {hi:.3f}]")
    lo, hi = m["switches_one_trial_range"]
    if not lo <= r["switches"] <= hi:
        outside.append(f"switches {r['switches']} not in [{lo:g}, {hi:g}]")
    assert not outside, outside


def test_the_boats_are_re_tasked_in_transit_and_every_command_lands(run_and_model):
    """The scale's point: at 30 boats the radio carries ~17 go commands a second and
    almost no boat reaches its task before the next one; none is lost."""
    r, _ = run_and_model
    t = r["travel"]
    assert t["transits"] == r["switches"]
    assert t["retasked_in_transit"] > 0.5 * r["switches"]
    assert t["transit_fraction"] > 0.5
    assert r["commands"]["failed"] == 0
