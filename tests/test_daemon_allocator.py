"""Allocator: the exact law of the model on a frozen fleet, replay, uniform choice, transit, lost boats."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chisquare, t as student_t

from ground_station.daemon.allocator import Allocator
from ground_station.daemon.fleet import Fleet
from ground_station.mission.loader import load_mission
from ground_station.mission.synthetic import ring_mission
from ground_station.model.gains import convergence_rate
from ground_station.model.master import MasterEquation, enumerate_states
from ground_station.model.rates import EdgeRates

MISSIONS = Path(__file__).resolve().parents[1] / "config" / "missions"
Z99 = 2.5758293035489
CAPTURE_M = 0.5
NEVER = dict(stale_s=math.inf, lost_s=math.inf, silent_s=math.inf, silent_lost_s=math.inf)


@pytest.fixture(scope="module")
def tank():
    return load_mission(MISSIONS / "tank_experiment.yaml")


@pytest.fixture(scope="module")
def nobeta():
    return load_mission(MISSIONS / "tank_experiment_nobeta.yaml")


def lopsided(tank):
    """The tank mission with unequal gains round the ring (a mean far from uniform, and K != K')."""
    flows = {(0, 1): 0.03, (1, 0): 0.01, (1, 2): 0.02, (2, 1): 0.01,
             (2, 3): 0.01, (3, 2): 0.02, (3, 0): 0.01, (0, 3): 0.02}  # (src, dst): 1/s
    K = np.zeros((4, 4))
    for (s, d), k in flows.items():
        K[d, s] = k
    K -= np.diag(K.sum(axis=0))
    return dataclasses.replace(tank, K=K, name="lopsided")


def exact(mission, n_robots=None):
    me = MasterEquation(EdgeRates(mission.K, mission.beta, mission.edges), n_robots or mission.n_robots)
    return me, me.point_mass(mission.initial) if n_robots is None else None


def task_xy(mission, task):
    return mission.tasks[task].position_m


def placed_fleet(mission, at, policy="commanded", boats=None, **kw):
    """A fleet whose boats sit at tasks ``at`` (one per boat), heard at t = 0."""
    fleet = Fleet(mission, CAPTURE_M, policy=policy, boats=boats, **(kw or NEVER))
    for b, task in enumerate(at):
        fleet.update_pose(b, *task_xy(mission, task), 0.0, 0.0)
        fleet.update_telemetry(b, {"state": 2}, 0.0)
    fleet.tick(0.0)
    return fleet


def initial_places(mission):
    return [t for t, c in enumerate(mission.initial) for _ in range(c)]


def frozen_run(mission, seed, horizon_s, after_s=0.0, policy="commanded", transit_aware=False):
    """Decisions applied at once as arrivals (no transit). Returns decisions, time means of X and X**2."""
    fleet = placed_fleet(mission, initial_places(mission), policy)
    alloc = Allocator(mission, fleet, np.random.default_rng(seed), transit_aware=transit_aware)
    m = mission.n_tasks
    area, area2, t, x = np.zeros(m), np.zeros(m), 0.0, fleet.counts()
    decisions = []

    def hold(until):
        lo = max(t, after_s)
        if until > lo:
            area[:] += x * (until - lo)
            area2[:] += x * x * (until - lo)

    while (te := alloc.next_event_s) <= horizon_s:
        hold(te)
        t = te
        for d in alloc.advance(te):
            fleet.update_pose(d.boat_index, *task_xy(mission, d.dst), 0.0, te)
            decisions.append(d)
        fleet.tick(te)
        x = fleet.counts()
    hold(horizon_s)
    span = horizon_s - after_s
    return decisions, area / span, area2 / span


@pytest.mark.parametrize("seed_base, which", [(1, "tank"), (2, "nobeta"), (3, "lopsided")])
def test_long_run_time_average_matches_the_exact_stationary_law(tank, nobeta, seed_base, which):
    mission = {"tank": tank, "nobeta": nobeta, "lopsided": lopsided(tank)}[which]
    me, p0 = exact(mission)
    pi = me.stationary(p0)
    mean = me.mean(pi)
    second = (me.states.astype(float) ** 2 * pi[:, None]).sum(axis=0)   # E[X_i^2]
    tau_s = 1.0 / convergence_rate(mission.K)
    runs, burn_s, window_s = 40, 8 * tau_s, 60 * tau_s
    got = [frozen_run(mission, 1000 * seed_base + r, burn_s + window_s, after_s=burn_s)[1:] for r in range(runs)]
    m1 = np.array([g[0] for g in got])
    m2 = np.array([g[1] for g in got])
    # each replica's time average is one sample; 99 % for the family of 2 x 4 figures (Bonferroni),
    # so about one seed base in a hundred fails by chance (seeds 100..139 put the tank's task 4 at 3.7 t)
    q99 = student_t.ppf(1 - 0.01 / (2 * 2 * mission.n_tasks), runs - 1)
    for est, ref in ((m1, mean), (m2, second)):
        centre, se = est.mean(axis=0), est.std(axis=0, ddof=1) / math.sqrt(runs)
        assert np.all(np.abs(centre - ref) <= q99 * se), (which, centre, ref, se)


@pytest.mark.parametrize("which, policy, transit_aware", [
    ("tank", "commanded", False), ("nobeta", "commanded", False), ("tank", "arrivals", True)])
def test_mean_switches_over_240_s_match_the_exact_expectation(tank, nobeta, which, policy, transit_aware):
    mission = {"tank": tank, "nobeta": nobeta}[which]
    me, p0 = exact(mission)
    want = me.expected_switches(p0, mission.duration_s)   # 11.66 with beta, 19.2 without
    runs = 600
    n = np.array([len(frozen_run(mission, 5000 + r, mission.duration_s, policy=policy,
                                 transit_aware=transit_aware)[0]) for r in range(runs)], dtype=float)
    half = Z99 * n.std(ddof=1) / math.sqrt(runs)
    assert abs(n.mean() - want) <= half, (which, n.mean(), want, half)


def framed_run(mission, seed, horizon_s, frame_s=1.0, transit_s=10.0):
    """The daemon's loop on a coarse frame clock: advance(t), then the frame's poses and tick(t).

    A boat reaches its new task ``transit_s`` after the command (poses at its old task until then),
    so X, eligibility and arrivals change at frame times between events.
    """
    fleet = placed_fleet(mission, initial_places(mission))
    alloc = Allocator(mission, fleet, np.random.default_rng(seed))
    sits_at = dict(enumerate(initial_places(mission)))
    due = {}                                           # boat -> (arrival time s, task)
    decisions, n_frames = [], int(round(horizon_s / frame_s))
    for f in range(1, n_frames + 1):
        t = f * frame_s
        for d in alloc.advance(t):
            assert t - frame_s < d.t_s <= t            # due in this frame, stamped when it fell due
            decisions.append(d)
            due[d.boat_index] = (d.t_s + transit_s, d.dst)
        for b, (t_arr, task) in list(due.items()):
            if t_arr <= t:
                sits_at[b] = task
                del due[b]
        for b, task in sits_at.items():
            fleet.update_pose(b, *task_xy(mission, task), 0.0, t)
        fleet.tick(t)
    return decisions


def test_switches_in_the_framed_daemon_loop_are_poisson_at_the_constant_total_rate(nobeta):
    # without beta the total rate is 2 k N = 0.08/s in every state, all boats eligible (not transit-aware):
    # however X moves between frames, the count over 240 s is Poisson with mean 19.2
    runs = 300
    got = [framed_run(nobeta, 9000 + r, nobeta.duration_s) for r in range(runs)]
    n = np.array([len(d) for d in got], dtype=float)
    on_frames = sum(d.t_s == round(d.t_s) for ds in got for d in ds)
    assert on_frames == 0                              # the event's own time, not the frame's
    want = 2 * 0.01 * nobeta.n_robots * nobeta.duration_s
    assert abs(n.mean() - want) <= Z99 * math.sqrt(want / runs), (n.mean(), want)


def test_the_same_seed_gives_the_same_decisions_and_another_seed_others(tank):
    a = frozen_run(tank, 42, 600.0)[0]
    b = frozen_run(tank, 42, 600.0)[0]
    c = frozen_run(tank, 43, 600.0)[0]
    assert len(a) > 10 and a == b and a != c


def test_the_boat_is_chosen_uniformly_among_the_eligible(tank):
    names = [f"b{k}" for k in range(12)]
    chosen = np.zeros(12)
    for seed in range(3000):
        fleet = placed_fleet(tank, [0] * 12, boats=names)
        alloc = Allocator(tank, fleet, np.random.default_rng(seed))
        first = alloc.advance(alloc.next_event_s)
        assert len(first) == 1 and first[0].src == 0
        chosen[first[0].boat_index] += 1
    assert chisquare(chosen).pvalue > 1e-3, chosen


@pytest.mark.parametrize("which", ["tank", "lopsided"])
def test_scheduler_rates_are_the_model_rates_in_every_state(tank, which):
    mission = tank if which == "tank" else lopsided(tank)
    model = EdgeRates(mission.K, mission.beta, mission.edges)
    for x in enumerate_states(4, 4):                     # beta 0.005 reverses rates (Remark 1) in some
        fleet = placed_fleet(mission, [t for t, c in enumerate(x) for _ in range(c)])
        alloc = Allocator(mission, fleet, np.random.default_rng(0))
        assert np.allclose(alloc.rates, model.rates(x), rtol=1e-12, atol=0), x


def test_scheduler_rates_are_the_model_rates_scaled_by_the_eligible_share(tank):
    fleet = placed_fleet(tank, [0, 0, 1, 2], boats=["a", "b", "c", "d"], stale_s=0.1, lost_s=1.0,
                         silent_s=3.0, silent_lost_s=5.0)
    alloc = Allocator(tank, fleet, np.random.default_rng(0))
    model = EdgeRates(tank.K, tank.beta, tank.edges)
    assert np.allclose(alloc.rates, model.rates([2, 1, 1, 0]))
    for b in "bcd":                                      # "a" goes stale at t1: 1 of 2 eligible there
        fleet.update_pose(b, *task_xy(tank, fleet.counted_at(b)), 0.0, 0.15)
    fleet.tick(0.15)
    assert fleet.state("a") == "stale"
    share = np.where(model.src == 0, 0.5, 1.0)
    assert np.allclose(alloc.rates, model.rates([2, 1, 1, 0]) * share)


def test_transit_aware_never_draws_a_boat_in_transit(tank):
    def setup(transit_aware):
        fleet = placed_fleet(tank, [0, 0, 0, 0])
        fleet.command_sent("boat3", 1, 0.0)              # commanded to t2, still sitting at t1: in transit
        fleet.command_sent("boat4", 1, 0.0)
        return fleet, Allocator(tank, fleet, np.random.default_rng(7), transit_aware=transit_aware)

    fleet, alloc = setup(True)
    assert fleet.counts().tolist() == [2, 2, 0, 0]
    model = EdgeRates(tank.K, tank.beta, tank.edges)
    want = model.rates([2, 2, 0, 0])
    assert np.all(alloc.rates[model.src == 1] == 0) and want[model.src == 1].sum() > 0
    assert np.allclose(alloc.rates[model.src != 1], want[model.src != 1])
    got = alloc.advance(1e6)                             # nobody ever arrives (frozen, no poses)
    assert {d.boat for d in got} <= {"boat1", "boat2"} and len(got) <= 2
    assert alloc.next_event_s == math.inf                # every boat in transit: nothing can switch

    fleet, alloc = setup(False)
    got = alloc.advance(1e4)
    assert {"boat3", "boat4"} & {d.boat for d in got} and any(d.src == 1 for d in got)


def test_a_lost_boat_leaves_x_is_never_drawn_and_comes_back(tank):
    live = dict(stale_s=0.1, lost_s=1.0, silent_s=3.0, silent_lost_s=5.0)
    fleet = placed_fleet(tank, [0, 1, 2, 3], **live)
    alloc = Allocator(tank, fleet, np.random.default_rng(3))
    model = EdgeRates(tank.K, tank.beta, tank.edges)
    decisions, t = [], 0.0
    # boat4 stops answering at t = 0; the others report every 10 ms, poses and telemetry
    while t < 400.0:
        decisions += alloc.advance(t)
        t = round(t + 0.01, 6)
        for b in range(3):
            fleet.update_pose(b, *task_xy(tank, fleet.commanded(b) if fleet.commanded(b) is not None
                                          else fleet.counted_at(b)), 0.0, t)
            fleet.update_telemetry(b, {"state": 2}, t)
        fleet.tick(t)
        if t == 1.5:
            assert fleet.state("boat4") == "lost" and fleet.team_size == 3
    assert fleet.team_size == 3 and fleet.counted_at("boat4") is None
    assert np.allclose(alloc.rates, model.rates(fleet.counts())), "the gains stay; only X shrinks"
    assert decisions and all(d.boat != "boat4" for d in decisions)
    fleet.update_pose("boat4", *task_xy(tank, 3), 0.0, t)
    fleet.update_telemetry("boat4", {"state": 2}, t)
    fleet.tick(t)
    assert fleet.team_size == 4 and fleet.counted_at("boat4") == 3
    assert np.allclose(alloc.rates, model.rates(fleet.counts()))


def test_a_change_at_one_task_recomputes_only_its_edges(tank, monkeypatch):
    mission = ring_mission(tank, 100, 1000)
    fleet = placed_fleet(mission, [b % 100 for b in range(1000)])
    alloc = Allocator(mission, fleet, np.random.default_rng(1))
    calls = []
    real = Allocator._edge
    monkeypatch.setattr(Allocator, "_edge", lambda self, e: (calls.append(e), real(self, e)))
    t0_s = alloc.next_event_s
    for f in (0.2, 0.4, 0.6):                            # frames with nothing due, nothing changed
        assert alloc.advance(f * t0_s) == []
    assert calls == []
    fleet.command_sent(5, 50, 0.8 * t0_s)                # boat 5 moves t6 -> t51 (tasks 5 and 50)
    assert alloc.advance(0.8 * t0_s) == []
    assert sorted(calls) == sorted(alloc._incident[5] + alloc._incident[50])
