"""The mocap seam: factory, mock backend, the interface contract."""

import math

import pytest

from drivers.mocap import BACKENDS, Frame, MocapBackendError, MocapSource, Pose, open_mocap
from drivers.mocap.mock import MockSource
from drivers.mocap.natnet import NatNetSource
from drivers.natnet.server import BodyState, VirtualNatNetServer


def circle(t_s):
    return {3: (math.cos(t_s), math.sin(t_s), t_s + math.pi / 2), 4: (0.0, 0.0, 0.0, False)}


def test_factory_knows_its_backends_and_rejects_others():
    assert set(BACKENDS) == {"natnet", "mock", "hil"}
    assert isinstance(open_mocap("mock", pose_fn=circle), MockSource)
    assert isinstance(open_mocap("natnet", server="127.0.0.1"), NatNetSource)
    with pytest.raises(MocapBackendError, match="unknown mocap backend 'vicon'"):
        open_mocap("vicon")


def test_interface_is_abstract():
    with pytest.raises(TypeError):
        MocapSource()


def test_mock_is_deterministic_and_frame_timed():
    def run():
        with open_mocap("mock", pose_fn=circle, rate_hz=50, max_frames=5) as src:
            return [src.poll() for _ in range(7)]
    a, b = run(), run()
    assert a == b
    assert a[5] is None and a[6] is None
    f = a[4]
    assert isinstance(f, Frame) and f.frame_number == 4 and f.timestamp_s == pytest.approx(0.08)
    assert f.poses[3] == Pose(math.cos(0.08), math.sin(0.08), 0.08 + math.pi / 2, 0.08, True)
    assert f.poses[4].valid is False


def test_mock_names_and_closed_source():
    src = open_mocap("mock", pose_fn=circle, names={3: "boat3"})
    assert src.poll() is None          # not connected yet
    src.connect()
    assert src.rigid_body_names == {3: "boat3"}
    assert open_mocap("mock", pose_fn=circle).rigid_body_names == {3: "body3", 4: "body4"}
    src.close()
    assert src.poll() is None


def test_natnet_backend_takes_a_mission_mocap_section():
    """The mission's mocap dict (with rate_hz, pose_timeout_s) passes straight in."""
    names = {1: "boat1"}
    with VirtualNatNetServer(names, lambda t: {1: BodyState.from_tank(1.0, 2.0, 0.25, up_axis="z")},
                             rate_hz=300, transport="multicast") as srv:
        section = {"server": "127.0.0.1", "transport": "multicast", "multicast_group": "239.255.42.99",
                   "command_port": srv.command_port, "data_port": 1511, "rate_hz": 120.0,
                   "up_axis": "z", "pose_timeout_s": 1.0}
        with open_mocap("natnet", **section) as src:
            assert src.server_info.data_port == srv.data_port
            frame = None
            while frame is None:
                frame = src.poll(1.0)
            assert src.rigid_body_names == names
    p = frame.poses[1]
    assert (p.x_m, p.y_m) == pytest.approx((1.0, 2.0)) and p.yaw_rad == pytest.approx(0.25)
