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


@pytest.mark.parametrize("relay_on_frame", [False, True])
@pytest.mark.parametrize("stranger", [False, True])
def test_bridge_takes_a_column_frame_as_the_pose_frame(relay_on_frame, stranger):
    """One frame to a station's bridge by column and as Poses: the same record (now, or
    with relay_on_frame after the relay), poses and bodies seen; with a body that is no
    boat's (99) the bridge reads the poses and leaves the stranger out, as for any frame."""
    from ground_station.recorder import Record

    class Source:
        def __init__(self, frames):
            self.frames = list(frames)

        def poll(self, timeout_s=0.0):
            return self.frames.pop(0) if self.frames else None

    mission = load_mission("config/missions/tank_experiment.yaml")
    bodies = tuple(b.rigid_body_id for b in mission.boats)
    ids = (99,) + bodies if stranger else bodies
    cols = (ids, [0.5 * k for k in range(len(ids))], [1.0] * len(ids), [0.25] * len(ids))
    column = ColumnFrame(1, 0.5, cols, 0.5)
    plain = Frame(1, 0.5, dict(ColumnFrame(1, 0.5, cols, 0.5).poses), 0.5)
    got = []
    with LockstepWorld(mission, seed=1, agents="host") as world:
        st = world.station
        st.relay_on_frame = relay_on_frame
        for frame in (column, plain):
            st.mocap, st.record, st.poses, st.bodies_seen = Source([frame]), Record(), {}, set()
            st._frame_records = []
            assert st._mocap(1.0) == 1
            got.append((st.record.entries, list(st._frame_records), st.poses, st.bodies_seen))
    assert got[0] == got[1]
    entries, deferred, poses, seen = got[0]
    (fields,) = [f for _t, f in deferred] if relay_on_frame else [f for _tp, _t, f in entries]
    assert fields["boat"] == [b.system_id for b in mission.boats] and fields["valid"] == [True] * 4
    assert set(poses) == set(fields["boat"]) and seen == set(bodies) and 99 not in seen
