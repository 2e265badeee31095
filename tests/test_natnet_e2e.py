"""Client <-> virtual NatNet server over UDP on 127.0.0.1, every supported version."""

import math
import socket
import time

import pytest

from drivers.mocap import open_mocap
from drivers.natnet import client as client_module
from drivers.natnet.client import NatNetClient, NatNetError, NatNetTimeout
from drivers.natnet.frame import parse_frame
from drivers.natnet.messages import pack_connect, split_packet
from drivers.natnet.server import BodyState, VirtualNatNetServer

VERSIONS = ["3.0", "3.1", "4.0", "4.1"]
NAMES = {1: "boat1", 2: "boat2", 5: "buoy"}


def tank_poses(t_s):
    """Boat 1 moves along x at 0.5 m/s heading 30 deg; boat 2 fixed, lost; buoy still."""
    return {1: BodyState.from_tank(0.5 * t_s, 0.75, math.radians(30)),
            2: BodyState.from_tank(2.0, -1.0, math.radians(-120), tracking_valid=False),
            5: BodyState.from_tank(1.0, 1.0, 0.0)}


def collect(source, n, timeout_s=3.0):
    frames, deadline = [], time.monotonic() + timeout_s
    while len(frames) < n and time.monotonic() < deadline:
        f = source.poll(0.2)
        if f is not None:
            frames.append(f)
    return frames


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("transport", ["unicast", "multicast"])
def test_connect_modeldefs_frames_and_tank_poses(version, transport):
    with VirtualNatNetServer(NAMES, tank_poses, version=version, rate_hz=400, transport=transport) as srv:
        src = open_mocap("natnet", server="127.0.0.1", command_port=srv.command_port,
                         transport=transport, up_axis="y")
        try:
            info = src.connect()
            assert info.version == tuple(int(c) for c in version.split("."))
            assert info.multicast == (transport == "multicast") and info.data_port == srv.data_port
            assert src.rigid_body_names == NAMES
            frames = collect(src, 40)
        finally:
            src.close()
    assert len(frames) == 40
    numbers = [f.frame_number for f in frames]
    assert numbers == sorted(numbers) and len(set(numbers)) == 40
    last = frames[-1]
    p1, p2, p5 = last.poses[1], last.poses[2], last.poses[5]
    assert p1.x_m == pytest.approx(0.5 * last.timestamp_s, abs=1e-5)
    assert p1.y_m == pytest.approx(0.75, abs=1e-6)
    assert math.degrees(p1.yaw_rad) == pytest.approx(30.0, abs=1e-4)
    assert p1.valid and p5.valid and not p2.valid
    assert (p2.x_m, p2.y_m) == pytest.approx((2.0, -1.0), abs=1e-6)
    assert math.degrees(p2.yaw_rad) == pytest.approx(-120.0, abs=1e-4)
    assert src.stats["dropped"] == {}


def test_measured_rate_roughly_matches_the_stream():
    with VirtualNatNetServer(NAMES, tank_poses, version="4.1", rate_hz=250) as srv:
        with NatNetClient(command_port=srv.command_port) as c:
            c.connect()
            c.poll(1.0)
            t0 = time.monotonic()
            n = 0
            while n < 100:
                if c.poll(1.0) is not None:
                    n += 1
            rate = n / (time.monotonic() - t0)
    assert 150 < rate < 350


def test_timeout_names_host_and_port():
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))          # a port that receives and never answers
    port = silent.getsockname()[1]
    try:
        c = NatNetClient(command_port=port)
        t0 = time.monotonic()
        with pytest.raises(NatNetTimeout) as err:
            c.connect(timeout_s=0.3)
        assert time.monotonic() - t0 < 1.5
        msg = str(err.value)
        assert "127.0.0.1" in msg and str(port) in msg and "streaming settings" in msg
        assert "\n" not in msg
        data, _ = silent.recvfrom(1024)
        assert data == pack_connect()       # it did ask, with NAT_CONNECT
    finally:
        silent.close()


def test_transport_mismatch_is_a_clear_error():
    with VirtualNatNetServer(NAMES, tank_poses, transport="unicast") as srv:
        c = NatNetClient(command_port=srv.command_port, transport="multicast")
        with pytest.raises(NatNetError, match="streams unicast but multicast was asked for"):
            c.connect(timeout_s=1.0)


def test_unicast_keepalives_reach_the_server(monkeypatch):
    monkeypatch.setattr(client_module, "KEEPALIVE_PERIOD_S", 0.02)
    with VirtualNatNetServer(NAMES, tank_poses, rate_hz=200) as srv:
        with NatNetClient(command_port=srv.command_port) as c:
            c.connect()
            collect(c, 30)
        time.sleep(0.05)
    assert srv.requests.get("keepalive", 0) >= 2
    assert srv.requests["connect"] == 1 and srv.requests["request_modeldef"] == 1


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_server_stepped_by_hand_with_an_injected_clock():
    clock = FakeClock()
    srv = VirtualNatNetServer(NAMES, tank_poses, version="4.1", clock=clock, client_timeout_s=5.0)
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    probe.settimeout(2.0)
    try:
        probe.sendto(pack_connect(), (srv.host, srv.command_port))
        srv.serve_commands(1.0)
        split_packet(probe.recvfrom(65536)[0])
        clock.t += 0.5
        sent = srv.send_frame()
        mid, body = split_packet(probe.recvfrom(65536)[0])
        got = parse_frame(body, (4, 1))
        assert got == sent and got.timestamp_s == 0.5
        assert got.stamp_camera_mid_exposure == 5_000_000      # 0.5 s of 10 MHz ticks
        assert got.rigid_bodies[0].position_m == pytest.approx((0.25, 0.0, -0.75))
        clock.t += 10.0                                           # silent client: dropped
        srv.send_frame()
        assert srv.clients == {}
    finally:
        probe.close()
        srv.stop()


def test_poll_before_connect_is_an_error():
    with pytest.raises(NatNetError, match="not connected"):
        NatNetClient().poll(0.0)


def test_garbage_on_the_stream_is_counted_not_raised():
    with VirtualNatNetServer(NAMES, tank_poses, rate_hz=200) as srv:
        with NatNetClient(command_port=srv.command_port) as c:
            c.connect()
            local = c._cmd.getsockname()
            junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            for data in (b"\x07", b"\x07\x00\xff\xff", b"\x07\x00\x08\x00" + bytes(8)):
                junk.sendto(data, local)
            junk.close()
            frames = collect(c, 20)
    assert len(frames) == 20
    assert c.dropped_total == 3


def test_changed_models_are_fetched_again():
    """Motive flags 'tracked models changed' (0x02); the client re-reads the descriptions."""
    with VirtualNatNetServer(NAMES, tank_poses, rate_hz=300) as srv:
        with NatNetClient(command_port=srv.command_port) as c:
            c.connect()
            assert c.rigid_body_names == NAMES
            collect(c, 3)
            srv.set_rigid_bodies({1: "renamed", 7: "new"})
            deadline = time.monotonic() + 2.0
            while c.rigid_body_names != {1: "renamed", 7: "new"} and time.monotonic() < deadline:
                c.poll(0.05)
    assert c.rigid_body_names == {1: "renamed", 7: "new"}
    assert srv.requests["request_modeldef"] == 2


def test_shell_server_busy_port_is_one_line_not_a_traceback(capsys):
    from drivers.natnet.__main__ import main
    held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        held.bind(("127.0.0.1", 0))
        busy = held.getsockname()[1]
        assert main(["--command-port", str(busy), "--seconds", "0.1"]) == 1
    finally:
        held.close()
    err = capsys.readouterr().err
    assert f"cannot open UDP port 127.0.0.1:{busy}" in err and err.count("\n") == 1


@pytest.mark.parametrize("argv", [["--rate", "-3"], ["--rate", "0"], ["--bodies", "-1"],
                                  ["--command-port", "70000"], ["--seconds", "-1"],
                                  ["--command-port", "1600", "--data-port", "1600"]])
def test_shell_server_rejects_bad_arguments(argv, capsys):
    from drivers.natnet.__main__ import main
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "error:" in err and "Traceback" not in err


def test_shell_server_streams_an_empty_scene(capsys):
    from drivers.natnet.__main__ import main
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    free = probe.getsockname()[1]
    probe.close()
    assert main(["--bodies", "0", "--command-port", str(free), "--seconds", "0.1"]) == 0
    assert "virtual NatNet 4.1 server" in capsys.readouterr().out
