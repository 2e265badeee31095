"""Fleet state: counts under both policies and through transit, stale/lost/silent/e-stop on a fake clock."""

import math
from pathlib import Path

import numpy as np
import pytest

from ground_station.daemon.fleet import Fleet
from ground_station.mission.loader import load_mission

MISSIONS = Path(__file__).resolve().parents[1] / "config" / "missions"
CAPTURE_M = 0.5
FRAME_S = 1 / 120
CIRCLING = {"state": 2}  # FLOTILLA_BOAT_STATE CIRCLE


@pytest.fixture(scope="module")
def tank():
    return load_mission(MISSIONS / "tank_experiment.yaml")


def xy(mission, task, dx=0.0, dy=0.0):
    x, y = mission.tasks[task].position_m
    return x + dx, y + dy


class Clock:
    """The one time source of a test: frames of 1/120 s, every boat's pose and telemetry fed."""

    def __init__(self, fleet, mission, places):
        self.fleet, self.mission, self.t_s = fleet, mission, 0.0
        self.where = dict(places)        # boat -> (x, y) it sits at
        self.silent_boats, self.hidden = set(), set()
        self.next_tel_s = 0.0

    def run(self, until_s):
        while self.t_s < until_s - 1e-12:
            self.t_s = min(self.t_s + FRAME_S, until_s)
            for b, (x, y) in self.where.items():
                self.fleet.update_pose(b, x, y, 0.0, self.t_s, valid=b not in self.hidden)
            if self.t_s >= self.next_tel_s - 1e-9:
                for b in self.where:
                    if b not in self.silent_boats:
                        self.fleet.update_telemetry(b, CIRCLING, self.t_s)
                self.next_tel_s += 1.0
            self.fleet.tick(self.t_s)


def start(mission, policy="commanded", at=None, **kw):
    fleet = Fleet(mission, CAPTURE_M, policy=policy, **kw)
    at = at or {b: 0 for b in fleet.boats}
    clock = Clock(fleet, mission, {b: xy(mission, t) for b, t in at.items()})
    clock.run(0.5)
    return fleet, clock


def test_boats_are_found_at_their_tasks_and_counted(tank):
    fleet, _ = start(tank, at={"boat1": 0, "boat2": 0, "boat3": 2, "boat4": 3})
    assert fleet.counts().tolist() == [2, 0, 1, 1]
    assert set(fleet.states.values()) == {"at_task"}
    assert sorted(fleet.eligible(0)) == ["boat1", "boat2"]
    assert sorted(fleet.eligible(0, settled_only=True)) == ["boat1", "boat2"]


def test_a_boat_away_from_every_task_counts_nowhere_until_it_reaches_one(tank):
    fleet, clock = start(tank, at={"boat1": 0, "boat2": 0, "boat3": 0})
    clock.where["boat4"] = (2.25, 1.5)  # the tank's centre, far from all four tasks
    clock.run(1.0)
    assert fleet.counts().tolist() == [3, 0, 0, 0]
    assert fleet.state("boat4") == "transit" and fleet.counted_at("boat4") is None
    clock.where["boat4"] = xy(tank, 2, 0.3, 0.0)
    clock.run(1.1)
    assert fleet.counts().tolist() == [3, 0, 1, 0]


def test_commanded_policy_counts_at_the_destination_from_the_command(tank):
    fleet, clock = start(tank)
    fleet.command_sent("boat1", 1, clock.t_s)
    # at once, without a tick: the allocator's next draw in the same frame sees it
    assert fleet.counts().tolist() == [3, 1, 0, 0]
    assert fleet.state("boat1") == "transit" and fleet.commanded("boat1") == 1
    assert "boat1" in fleet.eligible(1) and "boat1" not in fleet.eligible(1, settled_only=True)
    clock.where["boat1"] = xy(tank, 1, -1.0, 0.0)        # on the way, 1 m short
    clock.run(1.0)
    assert fleet.state("boat1") == "transit" and fleet.counts().tolist() == [3, 1, 0, 0]
    clock.where["boat1"] = xy(tank, 1, -0.3, 0.3)        # 0.42 m from t2: captured
    clock.run(1.1)
    assert fleet.state("boat1") == "at_task"
    assert "boat1" in fleet.eligible(1, settled_only=True)
    assert fleet.counts().tolist() == [3, 1, 0, 0]


def test_arrivals_policy_counts_at_the_source_until_the_boat_arrives(tank):
    fleet, clock = start(tank, policy="arrivals")
    fleet.command_sent("boat1", 1, clock.t_s)
    assert fleet.counts().tolist() == [4, 0, 0, 0]
    assert fleet.state("boat1") == "transit"
    assert "boat1" in fleet.eligible(0) and "boat1" not in fleet.eligible(0, settled_only=True)
    clock.where["boat1"] = xy(tank, 2)                  # passing through t3 is not arriving at t2
    clock.run(1.0)
    assert fleet.counts().tolist() == [4, 0, 0, 0] and fleet.state("boat1") == "transit"
    clock.where["boat1"] = xy(tank, 1, 0.51, 0.0)       # just outside the capture radius (0.5 m)
    clock.run(1.05)
    assert fleet.counts().tolist() == [4, 0, 0, 0] and fleet.state("boat1") == "transit"
    clock.where["boat1"] = xy(tank, 1, 0.49, 0.0)       # just inside
    clock.run(1.1)
    assert fleet.counts().tolist() == [3, 1, 0, 0] and fleet.state("boat1") == "at_task"


def test_re_tasked_in_transit_counts_at_the_newest_command(tank):
    fleet, clock = start(tank)
    fleet.command_sent("boat1", 1, clock.t_s)
    fleet.command_sent("boat1", 3, clock.t_s)
    assert fleet.counts().tolist() == [3, 0, 0, 1]
    clock.where["boat1"] = xy(tank, 1)                  # reaching the old destination changes nothing
    clock.run(1.0)
    assert fleet.state("boat1") == "transit" and fleet.counts().tolist() == [3, 0, 0, 1]


def test_stale_then_lost_then_back_on_the_fake_clock(tank):
    fleet, clock = start(tank, at={"boat1": 0, "boat2": 1, "boat3": 2, "boat4": 3})
    clock.hidden.add("boat2")                          # from the next frame: poses invalid
    hidden_from = clock.t_s
    clock.run(hidden_from + 0.09)
    assert fleet.state("boat2") == "at_task"
    clock.run(hidden_from + 0.11)                      # > 100 ms without a valid pose
    assert fleet.state("boat2") == "stale"
    assert fleet.counts().tolist() == [1, 1, 1, 1] and fleet.eligible(1) == []
    clock.run(hidden_from + 0.99)
    assert fleet.state("boat2") == "stale"
    clock.run(hidden_from + 1.01)                      # > 1 s: lost, out of X
    assert fleet.state("boat2") == "lost"
    assert fleet.counts().tolist() == [1, 0, 1, 1] and fleet.team_size == 3
    clock.hidden.clear()
    clock.run(clock.t_s + FRAME_S)
    assert fleet.state("boat2") == "at_task" and fleet.counts().tolist() == [1, 1, 1, 1]
    assert fleet.eligible(1) == ["boat2"]


def test_silent_then_lost_then_answering_again(tank):
    fleet, clock = start(tank, at={"boat1": 0, "boat2": 1, "boat3": 2, "boat4": 3})
    last = clock.next_tel_s - 1.0                      # the last telemetry time (s)
    clock.silent_boats.add("boat3")
    clock.run(last + 2.99)
    assert fleet.state("boat3") == "at_task"
    clock.run(last + 3.01)                             # > 3 s without telemetry
    assert fleet.state("boat3") == "silent"
    assert fleet.counts().tolist() == [1, 1, 1, 1] and fleet.eligible(2) == []
    clock.run(last + 5.01)                             # > 5 s: stops answering -> lost
    assert fleet.state("boat3") == "lost" and fleet.counts().tolist() == [1, 1, 0, 1]
    clock.silent_boats.clear()
    clock.run(clock.next_tel_s + FRAME_S)
    assert fleet.state("boat3") == "at_task" and fleet.counts().tolist() == [1, 1, 1, 1]


def test_estop_leaves_x_and_resume_returns(tank):
    fleet, clock = start(tank, at={"boat1": 0, "boat2": 1, "boat3": 2, "boat4": 3})
    fleet.update_telemetry("boat4", {"state": 4}, clock.t_s)
    fleet.tick(clock.t_s)
    assert fleet.state("boat4") == "estopped" and fleet.counts().tolist() == [1, 1, 1, 0]
    fleet.update_telemetry("boat4", {"state": "IDLE"}, clock.t_s)
    fleet.tick(clock.t_s)
    assert fleet.state("boat4") == "at_task" and fleet.counts().tolist() == [1, 1, 1, 1]


def test_a_lost_boat_comes_back_at_its_commanded_task_in_transit(tank):
    fleet, clock = start(tank)
    fleet.command_sent("boat2", 2, clock.t_s)
    clock.hidden.add("boat2")
    clock.run(clock.t_s + 1.2)
    assert fleet.state("boat2") == "lost" and fleet.counts().tolist() == [3, 0, 0, 0]
    clock.hidden.clear()
    clock.where["boat2"] = xy(tank, 1)                 # reappears elsewhere, still short of t3
    clock.run(clock.t_s + FRAME_S)
    assert fleet.state("boat2") == "transit" and fleet.counts().tolist() == [3, 0, 1, 0]


def test_a_boat_never_heard_is_lost_and_a_bad_policy_is_refused(tank):
    fleet = Fleet(tank, CAPTURE_M)
    fleet.tick(0.0)
    assert set(fleet.states.values()) == {"lost"} and fleet.counts().tolist() == [0, 0, 0, 0]
    with pytest.raises(ValueError, match="policy"):
        Fleet(tank, CAPTURE_M, policy="arrival")
    with pytest.raises(ValueError, match="task"):
        fleet.command_sent("boat1", 4, 0.0)


def test_batch_poses_match_single_poses(tank):
    a, _ = start(tank)
    b, _ = start(tank)
    for f in (a, b):
        f.command_sent(1, 1, 0.5)
    pts = [xy(tank, 0), xy(tank, 1, 0.2, 0.0), xy(tank, 0), xy(tank, 0)]
    for i, (x, y) in enumerate(pts):
        a.update_pose(i, x, y, 0.0, 0.6, valid=i != 3)
    b.update_poses(np.arange(4), [p[0] for p in pts], [p[1] for p in pts], 0.6, valid=[1, 1, 1, 0])
    a.tick(0.71)
    b.tick(0.71)
    assert a.states == b.states and a.counts().tolist() == b.counts().tolist()


@pytest.mark.parametrize("policy", ["commanded", "arrivals"])
def test_incremental_counts_and_sets_equal_a_recount_through_random_histories(tank, policy):
    rng = np.random.default_rng(11)
    names = [f"b{k}" for k in range(12)]
    fleet = Fleet(tank, CAPTURE_M, policy=policy, boats=names)
    t, seen = 0.0, set()
    for step in range(600):
        t += float(rng.choice([0.005, 0.05, 0.5]))
        for b in range(12):
            if rng.random() < 0.9:
                task = int(rng.integers(4))
                jitter = rng.normal(0.0, 0.3, 2)
                fleet.update_pose(b, *xy(tank, task, *jitter), 0.0, t, valid=rng.random() < 0.95)
            if rng.random() < 0.3:
                fleet.update_telemetry(b, {"state": int(rng.choice([1, 2, 4], p=[0.45, 0.45, 0.1]))}, t)
            if rng.random() < 0.05:
                fleet.command_sent(b, int(rng.integers(4)), t)
        fleet.tick(t)
        seen |= set(fleet.states.values())
        recount = np.zeros(4, dtype=int)
        for b in names:
            if fleet.counted_at(b) is not None:
                recount[fleet.counted_at(b)] += 1
        assert fleet.counts().tolist() == recount.tolist()
        for task in range(4):
            elig = [b for b in names if fleet.counted_at(b) == task and fleet.state(b) in ("at_task", "transit")]
            settled = [b for b in elig if fleet.state(b) == "at_task"]
            assert sorted(fleet.eligible(task)) == sorted(elig)
            assert sorted(fleet.eligible(task, settled_only=True)) == sorted(settled)
    assert seen >= {"at_task", "transit", "stale", "estopped", "lost"}


def test_every_change_bumps_the_version_and_names_its_tasks(tank):
    fleet, clock = start(tank)
    fleet.take_dirty()
    v = fleet.version
    clock.run(clock.t_s + 0.1)
    assert fleet.version == v and fleet.take_dirty() == set()
    fleet.command_sent("boat3", 3, clock.t_s)
    assert fleet.version == v + 1 and fleet.changed_s == clock.t_s
    assert fleet.take_dirty() == {0, 3}
    assert math.isclose(fleet.changed_s, clock.t_s)


def test_a_whole_bus_frame_goes_into_the_fleet_in_one_call(tank):
    """The allocation's intake (frame_to_fleet): the bus frame's pose tuples land on the boats
    their rigid bodies name; an untracked pose, an unknown body and a negative id change nothing."""
    from drivers.bus.messages import Pose
    from ground_station.daemon.components.allocation import body_lut, frame_to_fleet

    fleet = Fleet(tank, CAPTURE_M)
    lut = body_lut(tank.boats)
    ids = {b.name: b.rigid_body_id for b in tank.boats}
    x0, y0 = xy(tank, 0)
    x2, y2 = xy(tank, 2)
    poses = (Pose(ids["boat1"], x0, y0, 0.0, True), Pose(ids["boat3"], x2, y2, 1.0, True),
             Pose(ids["boat2"], x2, y2, 0.0, False),            # untracked: no pose taken
             Pose(999, x2, y2, 0.0, True), Pose(-1, x2, y2, 0.0, True))
    frame_to_fleet(fleet, lut, poses, 0.5)
    frame_to_fleet(fleet, lut, (), 0.5)                          # an empty frame: nothing
    for b in fleet.boats:
        fleet.update_telemetry(b, CIRCLING, 0.5)
    fleet.tick(0.5)
    assert fleet.counted_at("boat1") == 0 and fleet.counted_at("boat3") == 2
    assert fleet.counted_at("boat2") is None and fleet.counted_at("boat4") is None
    assert fleet.counts().tolist() == [1, 0, 1, 0]
    fleet.tick(0.65)                     # 150 ms on: boat1's and boat3's poses are stale
    assert fleet.state("boat1") == "stale" and fleet.state("boat3") == "stale"
