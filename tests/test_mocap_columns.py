"""The HIL mocap's frames by column (drivers.mocap.base.ColumnFrame) and the radio bridge's
column path: the same poses, the same record, to the bit, as frames of Pose dicts."""

import pytest

import hil_tests.mocap as M
from drivers.mocap.base import ColumnFrame, Frame, Pose
from ground_station.daemon.radio_bridge import RadioBridge
from ground_station.mission.loader import load_mission
from hil_tests.world import LockstepWorld


def test_column_frame_poses_are_the_frame_poses():
    f = ColumnFrame(7, 0.25, ((3, 1), [1.5, 2.5], [0.5, 0.75], [0.1, -3.0]), 0.255)
    want = {3: Pose(1.5, 0.5, 0.1, 0.25, True), 1: Pose(2.5, 0.75, -3.0, 0.25, True)}
    assert f.poses == want and list(f.poses) == [3, 1]
    assert f.poses is f.poses                                   # made once
    assert f == Frame(7, 0.25, want, 0.255) and Frame(7, 0.25, want, 0.255) == f
    assert f != Frame(7, 0.25, {3: want[3]}, 0.255)
    assert isinstance(f, Frame) and f.frame_number == 7 and f.received_s == 0.255


def _run(mission, seconds, plain, monkeypatch):
    """The record's digest, the station's last poses and bodies seen, and how many frames
    the bridge took by column."""
    taken = []
    column_boats = RadioBridge._column_boats

    def spy(self, ids):
        sids = column_boats(self, ids)
        taken.append(sids is not None)
        return sids

    with monkeypatch.context() as mp:
        mp.setattr(RadioBridge, "_column_boats", spy)
        if plain:      # what the mocap made before: a dict of Poses in a Frame
            mp.setattr(M, "ColumnFrame", lambda n, t, cols, rec: Frame(n, t, dict(ColumnFrame(
                n, t, cols, rec).poses), rec))
        with LockstepWorld(mission, seed=5, agents="host") as world:
            world.run(seconds)
            st = world.station
            return (world.record.digest(), dict(st.poses), set(st.bodies_seen)), sum(taken)


@pytest.mark.parametrize("mission, seconds", [("config/missions/tank_experiment.yaml", 6.0),
                                              ("config/missions/hil_fleet50.yaml", 1.5)])
def test_bridge_records_columns_as_it_records_poses(mission, seconds, monkeypatch):
    """4 boats (the mocap's plain-float path) and 50 (numpy): every frame goes by column
    and the record is the one of Pose frames."""
    m = load_mission(mission)
    got, by_column = _run(m, seconds, False, monkeypatch)
    want, none = _run(m, seconds, True, monkeypatch)
    assert none == 0 and by_column >= 100 * seconds             # 120 Hz, all by column
    assert got == want


def test_a_body_that_is_no_boat_takes_the_pose_path(monkeypatch):
    """A ColumnFrame with a body the mission has no boat for: the bridge reads its poses,
    records the boats' and leaves the stranger out, as for any frame."""
    from ground_station.recorder import Record

    class Clock:
        now_us = 1_000_000

        def monotonic(self):
            return 1.0

    class Source:
        def __init__(self, frames):
            self.frames = list(frames)

        def poll(self, timeout_s=0.0):
            return self.frames.pop(0) if self.frames else None

    mission = load_mission("config/missions/tank_experiment.yaml")
    bodies = [b.rigid_body_id for b in mission.boats]
    ids = (99,) + tuple(bodies)
    cols = (ids, [0.5 * k for k in range(len(ids))], [1.0] * len(ids), [0.0] * len(ids))
    recs = []
    for frame in (ColumnFrame(1, 0.5, cols, 0.5), Frame(1, 0.5, dict(ColumnFrame(1, 0.5, cols, 0.5).poses), 0.5)):
        bridge = RadioBridge.__new__(RadioBridge)
        bridge.mocap, bridge.clock, bridge.record = Source([frame]), Clock(), Record()
        bridge.by_body = {b.rigid_body_id: b for b in mission.boats}
        bridge.bodies_seen, bridge.poses, bridge._columns_for = set(), {}, (None, None)

        class Stats:
            def mocap_frame(self, n):
                pass
        bridge.stats = Stats()
        assert bridge._mocap(1.0) == 1
        recs.append((bridge.record.entries, bridge.poses, bridge.bodies_seen))
    assert recs[0] == recs[1]
    (_, _, fields), = recs[0][0]
    assert fields["boat"] == [b.system_id for b in mission.boats] and 99 not in recs[0][2]
