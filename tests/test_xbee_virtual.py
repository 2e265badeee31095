"""In-process virtual radios (open_radio("virtual")) and the virtual module's AT behaviour."""

import os
import numpy as np
import pytest

from drivers.xbee import frames as fr
from drivers.xbee.link import RadioError, RadioLink, open_radio
from drivers.xbee.serial_link import XBeeSerialLink
from drivers.xbee.virtual import VirtualAir, virtual_pair
from drivers.xbee.virtual_module import VirtualXBeeModule

A = 0x0013A20040000001
B = 0x0013A20040000002
C = 0x0013A20040000003


def test_pair_unicast_broadcast_and_reports():
    a, b, air = virtual_pair(A, B)
    assert isinstance(a, RadioLink) and a.address64 == A
    fid = a.send(B, b"hello")
    assert b.receive(timeout_s=1.0) == (A, b"hello", -40)
    report = a.delivery(fid, timeout_s=1.0)
    assert report.delivered and report.frame_id == fid and report.status_text == "success"
    assert a.delivery(fid) is None  # fetched once
    a.broadcast(b"all")
    assert b.receive(timeout_s=1.0).payload == b"all"
    assert a.receive() is None  # a broadcast is not heard by its sender
    fid = a.send("0013A200400000FF", b"nobody")
    assert [r.delivered for r in a.deliveries()] == [False]
    b.close()
    fid = a.send(B, b"gone")
    assert not a.delivery(fid, timeout_s=0.5).delivered


def test_zigbee_reports_use_0x8b_status():
    a, b, _ = virtual_pair(A, B, module="xbee-zigbee")
    fid = a.send(C, b"x")
    report = a.delivery(fid, timeout_s=1.0)
    assert (report.delivered, report.status, report.retries) == (False, 0x21, 2)
    a.send(B, b"y")
    assert b.receive(timeout_s=1.0) == (A, b"y", None)
    assert a.max_payload == 84
    assert a.stats() == {"rx_overflow": 0}


def test_payload_limits_per_module_and_cast():
    z, zb, _ = virtual_pair(A, B, module="xbee-zigbee")
    z.broadcast(bytes(92))                       # Zigbee broadcast: 92 B
    assert zb.receive(timeout_s=1.0).payload == bytes(92)
    with pytest.raises(RadioError, match="93 bytes exceeds the 92-byte"):
        z.broadcast(bytes(93))
    with pytest.raises(RadioError, match="85 bytes exceeds the 84-byte"):
        z.send(B, bytes(85))                     # Zigbee unicast: 84 B
    s, _, _ = virtual_pair(A, B, module="xbee-802.15.4")
    s.send(B, bytes(100))
    with pytest.raises(RadioError, match="101 bytes exceeds the 100-byte"):
        s.broadcast(bytes(101))


def test_seeded_loss_is_reproducible():
    def run(seed):
        air = VirtualAir(rng=np.random.default_rng(seed), loss=0.3)
        a = open_radio("virtual", air=air, address64=A)
        b = open_radio("virtual", air=air, address64=B)
        delivered = [a.delivery(a.send(B, bytes([i]))).delivered for i in range(200)]
        got = []
        while (r := b.receive()) is not None:
            got.append(r.payload[0])
        return delivered, got

    d1, g1 = run(7)
    d2, g2 = run(7)
    assert (d1, g1) == (d2, g2)
    assert g1 == [i for i, ok in enumerate(d1) if ok]
    assert 30 < d1.count(False) < 90  # about 30 % of 200


def test_air_errors():
    air = VirtualAir()
    open_radio("virtual", air=air, address64=A)
    with pytest.raises(RadioError, match="already in use"):
        open_radio("virtual", air=air, address64=A)
    with pytest.raises(RadioError, match="broadcast address"):
        open_radio("virtual", air=air, address64=fr.BROADCAST64)
    with pytest.raises(RadioError, match="seeded"):
        VirtualAir(loss=0.1)
    with pytest.raises(RadioError, match="radio kind"):
        open_radio("lora")


def test_factory_opens_serial_kind():
    with VirtualXBeeModule() as vm:
        link = open_radio("xbee", port=vm.port, baud=57600, api_mode=2, module="xbee-802.15.4")
        try:
            assert isinstance(link, XBeeSerialLink)
            assert link.read_address() == vm.address64
        finally:
            link.close()


def test_virtual_module_at_set_and_errors():
    with VirtualXBeeModule(node_id="GS") as vm, XBeeSerialLink(vm.port) as link:
        assert link.at_command("NI").data == b"GS"
        assert link.at_command("NI", b"BOAT7").ok
        assert link.at_command("NI").data == b"BOAT7"
        assert link.at_command("SH", b"\x00").status == 3      # read-only
        assert link.at_command("Q9").status_text == "invalid command"
        assert link.at_command("WR").ok


def test_virtual_module_switches_api_mode_after_answer():
    with VirtualXBeeModule(api_mode=2) as vm:
        with XBeeSerialLink(vm.port, api_mode=2) as link:
            assert link.at_command("AP", b"\x01").ok
        assert vm.api_mode == 1
        with XBeeSerialLink(vm.port, api_mode=1) as link:
            assert link.at_command("AP").data == b"\x01"


def test_virtual_module_ignores_wrong_baud_and_transparent_mode():
    with VirtualXBeeModule(baud=9600) as vm:
        with XBeeSerialLink(vm.port, baud=57600) as link:
            assert link.at_command("SH", timeout_s=0.2) is None
        with XBeeSerialLink(vm.port, baud=9600) as link:
            assert link.at_command("SH", timeout_s=1.0).ok
    with VirtualXBeeModule(api_mode=0) as vm, XBeeSerialLink(vm.port) as link:
        assert link.at_command("SH", timeout_s=0.2) is None


def test_radio_kwargs_from_mission_section():
    from drivers.xbee.link import radio_kwargs
    section = {"port": "/dev/ttyUSB0", "baud": 57600, "api_mode": 2, "module": "xbee-802.15.4",
               "pose_rate_hz": 20, "heartbeat_hz": 1, "signing": True}
    assert radio_kwargs(section) == {"port": "/dev/ttyUSB0", "baud": 57600, "api_mode": 2,
                                     "module": "xbee-802.15.4"}
    with VirtualXBeeModule() as vm:
        with open_radio("xbee", **radio_kwargs(dict(section, port=vm.port))) as link:
            assert link.read_address() == vm.address64


def test_pty_module_and_lockstep_module_share_one_core():
    """The same AT answers from the wall-clock pty module and the lockstep HIL module."""
    from drivers.xbee.decoder import FrameDecoder
    from hil_tests.air import Air

    commands = ["SH", "SL", "MY", "NI", "ID", "CH", "AP", "BD", "VR", "HV", "MM", "RR", "NP", "Q9"]
    air = Air(rng=np.random.default_rng(0))
    lock = air.add_module(A, node_id="SAME", my16=0x0005, channel=0x0F)
    lock.host_write(0, b"".join(fr.encode_frame(fr.at_command(i + 1, c), True)
                                for i, c in enumerate(commands)))
    air.advance(200_000)
    locked = [(f.command, f.status, f.data) for f in FrameDecoder().feed(lock.host_read(200_000))]
    with VirtualXBeeModule(A, node_id="SAME", my16=0x0005, channel=0x0F) as vm, \
            XBeeSerialLink(vm.port) as link:
        pty = [(c, r.status, r.data) for c in commands for r in [link.at_command(c)]]
    assert locked == pty and len(pty) == len(commands)


def test_transparent_pty_module_sends_host_bytes_raw_on_the_air():
    air = VirtualAir()
    listener = open_radio("virtual", air=air, address64=B)
    with VirtualXBeeModule(A, api_mode=0, air=air) as vm:
        fd = os.open(vm.port, os.O_RDWR | os.O_NOCTTY)
        try:
            api = fr.encode_frame(fr.tx64_request(1, B, b"hi"), True)
            os.write(fd, api)
            got = listener.receive(timeout_s=2.0)
        finally:
            os.close(fd)
    assert got is not None and got.payload == api     # the API frame went out as data to DH:DL
