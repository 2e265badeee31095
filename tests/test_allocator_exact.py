"""Allocator and the rate function, exactly: the first clock and draw against a twin generator,
pinned decision sequences of seeded runs (tests/golden/allocator_decisions.json), the rate
function's values on both sides of the Remark 1 reversal, and EdgeRates' layout and errors.

The statistical tests (tests/test_daemon_allocator.py) check the law; these check the exact
arithmetic in milliseconds, which is what `make mutants-ground` runs per mutant
(docs/mutation.md).
"""

import math
from pathlib import Path

import numpy as np
import pytest

from ground_station.daemon.allocator import Allocator, Decision
from ground_station.daemon.fleet import Fleet
from ground_station.mission.loader import load_mission
from ground_station.model.rates import (EdgeRates, any_reversed, edge_rate_pair, reversal_beta,
                                        reversal_count)
from golden_cases import check

MISSIONS = Path(__file__).resolve().parents[1] / "config" / "missions"
NEVER = dict(stale_s=math.inf, lost_s=math.inf, silent_s=math.inf, silent_lost_s=math.inf)


@pytest.fixture(scope="module")
def tank():
    return load_mission(MISSIONS / "tank_experiment.yaml")


def placed(mission, at, policy="commanded", **kw):
    fleet = Fleet(mission, 0.5, policy=policy, **(kw or NEVER))
    for b, task in enumerate(at):
        fleet.update_pose(b, *mission.tasks[task].position_m, 0.0, 0.0)
        fleet.update_telemetry(b, {"state": 2}, 0.0)
    fleet.tick(0.0)
    return fleet


# ---------------------------------------------------------------- the rate function

def test_edge_rate_pair_plain_and_reversed():
    # a_ij = 0.5*3 - 0.25*3*2 = 0; a_ji = 0.25*2 - 1.5 = -1: the reversal sends j -> i's deficit to i -> j
    assert edge_rate_pair(0.5, 0.25, 0.25, 3.0, 2.0) == (1.0, 0.0)
    # no beta: the gains times the source counts
    assert edge_rate_pair(0.5, 0.25, 0.0, 3.0, 2.0) == (1.5, 0.5)
    # a_ij = 0.5 - 0.25*1*4 = -0.5, a_ji = 0.75*4 - 1 = 2: both flows go j -> i
    assert edge_rate_pair(0.5, 0.75, 0.25, 1.0, 4.0) == (0.0, 2.5)
    # both raw rates negative: each direction gets the other's reversed deficit
    assert edge_rate_pair(0.25, 0.5, 1.0, 1.0, 1.0) == (0.5, 0.75)
    r_ij, r_ji = edge_rate_pair(0.5, 0.25, 0.25, np.array([3.0, 1.0]), np.array([2.0, 4.0]))
    assert r_ij.tolist() == [1.0, 0.0] and r_ji.tolist() == [0.0, 0.5]


def test_any_reversed_is_strict():
    assert not any_reversed(0.5, 0.5, 0.25, 1.0, 2.0)     # a_ij = 0.5 - 0.5 = 0 exactly: not reversed
    assert any_reversed(0.5, 0.5, 0.25, 1.0, 3.0)         # a_ij < 0
    assert any_reversed(0.5, 0.5, 0.25, 3.0, 1.0)         # a_ji < 0
    assert not any_reversed(0.5, 0.5, 0.0, 9.0, 9.0)
    got = any_reversed(0.5, 0.5, 0.25, np.array([1.0, 1.0, 3.0]), np.array([2.0, 3.0, 1.0]))
    assert got.tolist() == [False, True, True]


def test_reversal_count_and_beta():
    assert reversal_count(0.5, 0.25) == 3.0               # floor(2) + 1
    assert reversal_count(0.6, 0.25) == 3.0               # floor(2.4) + 1
    assert reversal_count(0.75, 0.25) == 4.0
    assert reversal_count(0.5, 0.0) == math.inf and reversal_count(0.5, -1.0) == math.inf
    assert isinstance(reversal_count(0.5, 0.25), float)
    assert reversal_beta(0.5, 0.3, 1.0, 2.0) == 0.25      # min(0.5 / 2, 0.3 / 1)
    assert reversal_beta(0.5, 0.3, 2.0, 1.0) == 0.15      # min(0.5 / 1, 0.3 / 2)
    assert reversal_beta(0.5, 0.3, 0.0, 2.0) == math.inf
    assert reversal_beta(0.5, 0.3, 2.0, 0.0) == math.inf
    assert reversal_beta(0.5, 0.3, -1.0, 2.0) == math.inf
    assert isinstance(reversal_beta(1, 1, 1, 1), float)


def _three_tasks(beta=0.25):
    K = np.array([[-0.5, 0.25, 0.0], [0.5, -0.25, 0.125], [0.0, 0.0, -0.125]])
    B = np.zeros((3, 3))
    B[0, 1] = B[1, 0] = beta
    return K, B


def test_edge_rates_layout():
    K, B = _three_tasks()
    er = EdgeRates(K, B, [(1, 0), (2, 1)])
    assert er.edges == ((0, 1), (1, 2)) and er.n_tasks == 3 and er.n_transitions == 4
    assert er.i.tolist() == [0, 1] and er.j.tolist() == [1, 2]
    assert er.k_ji.tolist() == [0.5, 0.0] and er.k_ij.tolist() == [0.25, 0.125]
    assert er.b.tolist() == [0.25, 0.0]
    assert er.src.tolist() == [0, 1, 1, 2] and er.dst.tolist() == [1, 2, 0, 1]
    assert er.jumps.tolist() == [[-1, 1, 0], [0, -1, 1], [1, -1, 0], [0, 1, -1]]
    assert er.rates([3, 2, 4]).tolist() == [1.0, 0.0, 0.0, 0.5]
    batch = er.rates(np.array([[3, 2, 4], [1, 0, 0]]))
    assert batch.shape == (2, 4) and batch[1].tolist() == [0.5, 0.0, 0.0, 0.0]
    assert er.reversal_counts().tolist() == [3.0, math.inf, 2.0, math.inf]
    assert er.reversed_anywhere([3, 2, 4]) and not er.reversed_anywhere([1, 1, 0])
    assert er.reversed_anywhere(np.array([[3, 2, 4], [1, 1, 0]])).tolist() == [True, False]
    K[0, 1] = 9.0                                          # copies, not views of the caller's arrays
    assert er.k_ij.tolist() == [0.25, 0.125]


def test_edge_rates_errors():
    K, B = _three_tasks()
    with pytest.raises(ValueError, match=r"^K and beta must both be 3 x 3, got \(3, 3\) and \(2, 2\)$"):
        EdgeRates(K, B[:2, :2], [(0, 1)])
    with pytest.raises(ValueError, match=r"^K and beta must both be 3 x 3, got \(3, 2\) and \(3, 3\)$"):
        EdgeRates(K[:, :2], B, [(0, 1)])
    with pytest.raises(ValueError, match=r"^the task graph has no edges$"):
        EdgeRates(K, B, [])
    B[1, 0] = 0.125
    with pytest.raises(ValueError, match=r"^beta must be symmetric: one coefficient serves both directions"):
        EdgeRates(K, B, [(0, 1)])


# ---------------------------------------------------------------- the allocator, exactly

def test_first_clock_and_draw_match_a_twin_generator(tank):
    fleet = placed(tank, [0, 0, 1, 3])
    alloc = Allocator(tank, fleet, np.random.default_rng(11), start_s=2.5)
    er = EdgeRates(tank.K, tank.beta, tank.edges)
    want = er.rates([2, 1, 0, 1])
    assert alloc.rates.tolist() == pytest.approx(want.tolist(), rel=1e-15, abs=0)
    assert alloc.total_rate == pytest.approx(want.sum(), rel=1e-15)
    twin = np.random.default_rng(11)
    t1 = 2.5 + twin.standard_exponential() / alloc.total_rate
    assert alloc.next_event_s == t1
    assert alloc.advance(t1 - 1e-9) == [] and alloc.advanced_s == t1 - 1e-9
    u = twin.random() * alloc.total_rate
    tr = int(np.searchsorted(np.cumsum(alloc.rates), u, side="right"))
    src, dst = int(er.src[tr]), int(er.dst[tr])
    eligible = [b for b in range(4) if fleet.counted_at(b) == src]
    k = int(twin.integers(len(eligible)))
    boat = fleet.pick(src, k)
    assert boat in eligible
    (d,) = alloc.advance(t1)
    assert d == Decision(fleet.boats[boat], boat, src, dst, t1)
    assert type(d.boat_index) is int and type(d.src) is int and type(d.t_s) is float
    assert fleet.commanded(boat) == dst and alloc.advanced_s == t1
    x = [0, 0, 0, 0]
    for b in range(4):
        x[fleet.counted_at(b)] += 1
    assert alloc.rates.tolist() == pytest.approx(er.rates(x).tolist(), rel=1e-15, abs=0)
    assert alloc.next_event_s == t1 + twin.standard_exponential() / alloc.total_rate


def test_rates_scale_with_the_eligible_share_and_copy(tank):
    fleet = placed(tank, [0, 0, 2, 2], stale_s=0.1, lost_s=10.0, silent_s=30.0, silent_lost_s=50.0)
    alloc = Allocator(tank, fleet, np.random.default_rng(0))
    er = EdgeRates(tank.K, tank.beta, tank.edges)
    full = er.rates([2, 0, 2, 0])
    for b in (0, 2, 3):                                   # boat 1 (at task 0) goes stale
        fleet.update_pose(b, *tank.tasks[fleet.counted_at(b)].position_m, 0.0, 0.2)
    fleet.tick(0.2)
    share = np.where(er.src == 0, 0.5, 1.0)
    got = alloc.rates
    assert got.tolist() == pytest.approx((full * share).tolist(), rel=1e-15, abs=0)
    got[:] = 99.0
    assert alloc.rates.tolist() != got.tolist()


def test_beta_argument_and_a_fleet_that_cannot_move(tank):
    fleet = placed(tank, [0, 1, 2, 3])
    zero = np.zeros_like(tank.beta)
    alloc = Allocator(tank, fleet, np.random.default_rng(0), beta=zero)
    assert alloc.rates.tolist() == EdgeRates(tank.K, zero, tank.edges).rates([1, 1, 1, 1]).tolist()
    still = Fleet(tank, 0.5, **NEVER)                      # no boat ever heard: X is empty
    alloc = Allocator(tank, still, np.random.default_rng(0), start_s=1.0)
    assert alloc.total_rate == 0.0 and alloc.next_event_s == math.inf
    assert alloc.advance(50.0) == [] and alloc.advanced_s == 50.0
    assert alloc.advance(20.0) == [] and alloc.advanced_s == 50.0
    with pytest.raises(TypeError, match="^rng must be a seeded numpy.random.Generator$"):
        Allocator(tank, fleet, np.random.RandomState(0))


def test_journal_hears_each_change_with_the_last_horizon(tank):
    fleet = placed(tank, [0, 0, 1, 3])
    alloc = Allocator(tank, fleet, np.random.default_rng(5))
    heard = []
    alloc.journal = lambda t_s, advanced_s: heard.append((t_s, advanced_s))
    t_next = alloc.next_event_s
    assert heard == []                                     # nothing changed yet
    alloc.advance(0.25 * t_next)
    fleet.command_sent(3, 2, 0.5 * t_next)
    assert alloc.advance(0.5 * t_next) == []
    assert heard == [(0.5 * t_next, 0.25 * t_next)]
    assert alloc.next_event_s > 0.5 * t_next
    alloc.on_change(0.1)                                   # an older change never moves the clock back
    assert heard[-1] == (0.1, 0.5 * t_next) and alloc.next_event_s >= 0.5 * t_next


def _decisions(mission, at, seed, horizon_s, policy="commanded", transit_aware=False, arrive=True):
    fleet = placed(mission, at, policy)
    alloc = Allocator(mission, fleet, np.random.default_rng(seed), transit_aware=transit_aware)
    out = []
    while (te := alloc.next_event_s) <= horizon_s:
        for d in alloc.advance(te):
            out.append(f"{d.boat} {d.boat_index} {d.src}->{d.dst} at {d.t_s:.9g}")
            if arrive:
                fleet.update_pose(d.boat_index, *mission.tasks[d.dst].position_m, 0.0, te)
        fleet.tick(te)
    return out


def test_seeded_runs_give_the_pinned_decisions(tank):
    nobeta = load_mission(MISSIONS / "tank_experiment_nobeta.yaml")
    runs = [
        ("tank", _decisions(tank, [0, 0, 0, 0], 1, 600.0)),
        ("tank arrivals", _decisions(tank, [0, 1, 1, 3], 2, 600.0, policy="arrivals")),
        ("tank transit-aware, no arrivals", _decisions(tank, [0, 0, 3, 3], 3, 600.0, transit_aware=True,
                                                      arrive=False)),
        ("tank no arrivals", _decisions(tank, [0, 0, 0, 0], 4, 600.0, arrive=False)),
        ("nobeta", _decisions(nobeta, [0, 0, 0, 0], 5, 600.0)),
    ]
    cases = [(f"{name} #{k}", d) for name, ds in runs for k, d in enumerate(ds)]
    assert all(len(ds) >= 4 for _, ds in runs), [len(ds) for _, ds in runs]
    check("allocator_decisions", cases + [(f"{name} count", str(len(ds))) for name, ds in runs])


def test_transit_aware_draws_only_settled_boats_at_a_mixed_task(tank):
    # task 1 holds two settled boats (2, 3) and boat 0, commanded there and still in transit
    for seed in range(40):
        fleet = placed(tank, [0, 0, 1, 1])
        fleet.command_sent(0, 1, 0.0)
        alloc = Allocator(tank, fleet, np.random.default_rng(seed), transit_aware=True)
        while True:
            (d,) = alloc.advance(alloc.next_event_s)
            if d.src == 1:
                break
        assert d.boat_index in (2, 3), (seed, d)


def test_a_decision_is_journalled_as_the_allocators(tank):
    fleet = placed(tank, [0, 0, 1, 3])
    heard = []
    fleet.journal = lambda by, t_s, *rest: heard.append(by)
    alloc = Allocator(tank, fleet, np.random.default_rng(2))
    (d,) = alloc.advance(alloc.next_event_s)
    assert heard == ["decision"]


def test_integer_gains_still_give_float_rates():
    er = EdgeRates([[-1, 2], [1, -2]], [[0, 0], [0, 0]], [(0, 1)])
    assert er.k_ji.dtype == np.float64 and er.b.dtype == np.float64 and er.jumps.dtype == np.int64
    assert er.rates([3, 1]).tolist() == [3.0, 2.0]
    half = EdgeRates([[-1, 2], [1, -2]], [[0, 0.5], [0.5, 0]], [(0, 1)])
    assert half.b.tolist() == [0.5] and half.rates([1, 1]).tolist() == [0.5, 1.5]


def test_transit_aware_picks_from_the_settled_list_not_the_eligible_one(tank):
    # boat 0 is sent to task 1 and boat 2 away from it: task 1's eligible list is then
    # [boat 0 (in transit), boat 3] and its settled list [boat 3]; task 0's [boat 1, boat 2]
    # and [boat 1]. The k-th settled boat is not the k-th eligible one, so each first
    # decision must name a settled boat of its source task.
    for seed in range(10):
        fleet = placed(tank, [0, 0, 1, 1])
        fleet.command_sent(0, 1, 0.0)
        fleet.command_sent(2, 0, 0.0)
        assert fleet.eligible(1) == ["boat1", "boat4"] and fleet.eligible(1, True) == ["boat4"]
        assert fleet.eligible(0) == ["boat2", "boat3"] and fleet.eligible(0, True) == ["boat2"]
        alloc = Allocator(tank, fleet, np.random.default_rng(seed), transit_aware=True)
        (d,) = alloc.advance(alloc.next_event_s)
        assert d.src in (0, 1) and d.boat == {0: "boat2", 1: "boat4"}[d.src], (seed, d)


def test_beta_auto_takes_the_designed_betas_of_the_mission(monkeypatch):
    # a `beta: auto` mission: the allocator asks design_beta for this mission's betas and
    # uses them (the design itself takes seconds: here it is stood in for by betas of 0.25)
    from types import SimpleNamespace

    from ground_station.model import beta_design

    mission = load_mission(MISSIONS / "paper_table1_n16_auto.yaml")
    assert mission.beta_auto
    m = len(mission.task_names)
    fixed = np.full((m, m), 0.25) - 0.25 * np.eye(m)
    asked = []
    monkeypatch.setattr(beta_design, "design_beta",
                        lambda mis, **kw: asked.append(mis) or SimpleNamespace(beta=fixed))
    fleet = placed(mission, [0] * mission.n_robots)
    alloc = Allocator(mission, fleet, np.random.default_rng(1))
    assert asked == [mission]
    assert alloc.edge_rates.b.tolist() == [0.25] * len(alloc.edge_rates.edges)
