"""The tank trials of bench/daemon_trials.py, short: one 30 s trial per agent kind.

The long version (five 240 s trials per setting on the firmware and MicroPython
agents, docs/daemon_trials.md) is ``make trials``. Here the tank experiment
without beta runs with its gains raised five-fold (k = 0.05 both ways on every
edge) so that 30 s hold enough switches to test: every boat then leaves at
2 k = 0.1/s whatever X is, so while the boats stay eligible the switches of a
run are Poisson with the mean the exact model gives for the run's duration
(12 for 30 s). Each trial's count, and the total over the three kinds, must be
inside its Poisson 99.9 % range, and the record's travel must be physical.
"""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import poisson

from ground_station.mission.loader import load_mission
from ground_station.model.master import MasterEquation
from ground_station.model.rates import EdgeRates

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("daemon_trials", ROOT / "bench" / "daemon_trials.py")
trials = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(trials)

NOBETA = ROOT / "config" / "missions" / "tank_experiment_nobeta.yaml"
KINDS = {"host": 11, "micropython": 12, "firmware": 13}   # kind: seed (independent decisions)
DURATION_S = 30.0
GAIN = 0.05
ALPHA = 0.001
MAX_SPEED_MPS = 1.0           # far above the hull's top speed (about 0.3 m/s)


@pytest.fixture(scope="module")
def fast_tank(tmp_path_factory):
    text = NOBETA.read_text().replace(": 0.01", f": {GAIN}")
    assert text.count(f": {GAIN}") == 8
    path = tmp_path_factory.mktemp("trials") / "tank_fast.yaml"
    path.write_text(text.replace("name: tank_experiment_nobeta", "name: tank_fast"))
    return path


def expected_switches(path, duration_s):
    m = load_mission(path)
    me = MasterEquation(EdgeRates(m.K, np.asarray(m.beta, dtype=float), m.edges), m.n_robots)
    return me.expected_switches(me.point_mass(m.initial), duration_s)


def poisson_range(mean, alpha=ALPHA):
    return poisson.ppf(alpha / 2, mean), poisson.ppf(1 - alpha / 2, mean)


@pytest.fixture(scope="module")
def runs(fast_tank):
    return {kind: trials.trial(fast_tank, kind, seed, duration_s=DURATION_S) for kind, seed in KINDS.items()}


@pytest.mark.parametrize("kind", list(KINDS))
def test_one_trial_switches_like_the_model(runs, fast_tank, kind):
    r = runs[kind]
    assert r["agents"] == kind and r["duration_s"] == pytest.approx(DURATION_S, abs=0.02)
    mean = expected_switches(fast_tank, r["duration_s"])
    assert mean == pytest.approx(4 * 2 * GAIN * DURATION_S, rel=1e-3)     # 2k per boat, every X
    lo, hi = poisson_range(mean)
    assert lo <= r["switches"] <= hi, (kind, r["switches"], mean)
    assert sum(r["switches_per_boat"].values()) == r["switches"]
    # X always sums to the team, and every decision reached its boat
    assert sum(v["mean"] for v in r["time_average"].values()) == pytest.approx(4.0, abs=1e-6)
    assert sum(r["final_counts"].values()) == 4
    assert r["commands"]["failed"] == 0 and r["commands"]["acked"] >= 4 + r["switches"]


@pytest.mark.parametrize("kind", list(KINDS))
def test_travel_in_the_record_is_physical(runs, fast_tank, kind):
    """Each arrival takes at least the straight distance between the capture circles at a
    speed no hull reaches; a switch comes either after the boat's arrival or before it
    (re-tasked in transit), never both."""
    r, m = runs[kind], load_mission(fast_tank)
    t = r["travel"]
    assert t["transits"] == r["switches"]
    assert t["arrived"] + t["retasked_in_transit"] <= t["transits"]
    assert t["arrived"] > 0
    xy = np.array([task.position_m for task in m.tasks])
    shortest = min(math.dist(xy[i], xy[j]) for i, j in m.edges)
    capture = m.circle_radius_m + trials.capture_margin_m(m)
    assert t["transit_s"]["mean"] >= (shortest - 2 * capture) / MAX_SPEED_MPS
    assert 0 < t["transit_fraction"] < 1


def test_pooled_switches_like_the_model(runs, fast_tank):
    total = sum(r["switches"] for r in runs.values())
    mean = sum(expected_switches(fast_tank, r["duration_s"]) for r in runs.values())
    lo, hi = poisson_range(mean)
    assert lo <= total <= hi, (total, mean)
