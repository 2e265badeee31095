"""XBeeSerialLink end to end through pyserial on pseudo-terminals.

Two kinds of far end: a bare pty (we read and write the raw bytes ourselves and
compare them with digi-xbee's packet classes), and the virtual XBee module
attached to a virtual air with in-process radios.
"""

import os
import select
import time

import pytest
from digi.xbee.models.address import XBee64BitAddress
from digi.xbee.packets.raw import RX64Packet, TX64Packet

from drivers.xbee import frames as fr
from drivers.xbee.link import RadioError, open_radio
from drivers.xbee.serial_link import PortAbsentError, PortBusyError, XBeeSerialLink
from drivers.xbee.virtual import VirtualAir, VirtualRadioLink
from drivers.xbee.virtual_module import VirtualXBeeModule

GS = 0x0013A20040A1B2C1
BOAT1 = 0x0013A20040000001
BOAT2 = 0x0013A20040000002


def read_master(fd, n, timeout_s=2.0):
    out = b""
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.05)
        if ready:
            out += os.read(fd, 4096)
    return out


@pytest.fixture
def raw_pty():
    master, slave = os.openpty()
    path = os.ttyname(slave)
    yield master, path
    for fd in (master, slave):
        try:
            os.close(fd)
        except OSError:
            pass


@pytest.mark.parametrize("escaped", [False, True])
def test_bytes_on_the_wire_match_digi(raw_pty, escaped):
    master, path = raw_pty
    payload = b"\x7e\x7d\x11\x13 mavlink"
    with XBeeSerialLink(path, 57600, api_mode=2 if escaped else 1) as link:
        fid = link.send(BOAT1, payload)
        expected = bytes(TX64Packet(fid, XBee64BitAddress(bytearray(BOAT1.to_bytes(8, "big"))), 0,
                                    rf_data=bytearray(payload)).output(escaped=escaped))
        assert read_master(master, len(expected)) == expected
        # The module answers with bytes digi-xbee built: status, then a packet.
        os.write(master, fr.encode_frame(fr.tx_status_802(fid, 0), escaped))
        os.write(master, bytes(RX64Packet(XBee64BitAddress(bytearray(BOAT2.to_bytes(8, "big"))),
                                          0x2A, 0, rf_data=bytearray(b"pong\x7e")).output(escaped=escaped)))
        report = link.delivery(fid, timeout_s=2.0)
        assert report is not None and report.delivered and report.frame_id == fid
        assert link.receive(timeout_s=2.0) == (BOAT2, b"pong\x7e", -0x2A)


def test_garbage_and_unknown_16bit_source_do_not_block(raw_pty):
    master, path = raw_pty
    with XBeeSerialLink(path, 57600, api_mode=2) as link:
        os.write(master, b"\x00\xff\x7dnoise" + fr.encode_frame(fr.rx16_packet(0x1234, b"a"), True)
                 + fr.encode_frame(fr.rx64_packet(BOAT1, b"b"), True))
        first = link.receive(timeout_s=2.0)
        second = link.receive(timeout_s=2.0)
        assert first == (None, b"a", -40)
        assert second == (BOAT1, b"b", -40)
        assert link.decoder.stats.garbage_bytes == 8
        stats = link.stats()
        assert (stats["garbage_bytes"], stats["frames"], stats["rx_overflow"]) == (8, 2, 0)


def test_receive_queue_is_bounded(raw_pty):
    master, path = raw_pty
    with XBeeSerialLink(path, 57600, rx_queue=5) as link:
        os.write(master, b"".join(fr.encode_frame(fr.rx64_packet(BOAT1, bytes([i])), True)
                                  for i in range(12)))
        deadline = time.monotonic() + 2.0
        while link.rx_overflow < 7 and time.monotonic() < deadline:
            time.sleep(0.01)
        got = [link.receive(timeout_s=0.5).payload for _ in range(5)]
        assert got == [bytes([i]) for i in range(7, 12)]
        assert link.rx_overflow == 7
        assert link.receive(timeout_s=0.05) is None


@pytest.mark.parametrize("api_mode", [1, 2])
@pytest.mark.parametrize("module", ["xbee-802.15.4", "xbee-zigbee"])
def test_link_through_virtual_module_and_air(api_mode, module):
    air = VirtualAir()
    with VirtualXBeeModule(GS, module=module, api_mode=api_mode, air=air) as vm, \
            XBeeSerialLink(vm.port, 57600, api_mode=api_mode, module=module) as link, \
            VirtualRadioLink(air, BOAT1, module=module) as boat1, \
            VirtualRadioLink(air, BOAT2, module=module) as boat2:
        assert link.read_address() == GS
        # unicast ground station -> boat1, acknowledged
        fid = link.send(BOAT1, b"\x7e go to t2")
        assert boat1.receive(timeout_s=2.0) == (GS, b"\x7e go to t2",
                                                -40 if module == "xbee-802.15.4" else None)
        report = link.delivery(fid, timeout_s=2.0)
        assert report.delivered and report.status == 0
        # unicast to nobody: the module reports the failure
        fid = link.send(0x0013A200400000FF, b"anyone?")
        report = link.delivery(fid, timeout_s=2.0)
        assert not report.delivered
        assert report.status == (0x01 if module == "xbee-802.15.4" else 0x21)
        # broadcast reaches both boats
        link.broadcast(b"poses")
        assert boat1.receive(timeout_s=2.0).payload == b"poses"
        assert boat2.receive(timeout_s=2.0).payload == b"poses"
        # boat -> ground station
        boat2.send(GS, b"heartbeat")
        got = link.receive(timeout_s=2.0)
        assert (got.source64, got.payload) == (BOAT2, b"heartbeat")
        frame_types = {type(f) for f in vm.host_frames}
        assert (fr.Tx64Request if module == "xbee-802.15.4" else fr.TxRequest) in frame_types


def test_frame_ids_wrap_and_skip_zero(raw_pty):
    _, path = raw_pty
    with XBeeSerialLink(path, 57600) as link:
        ids = [link.send(BOAT1, b"") for _ in range(300)]
        assert 0 not in ids and set(ids) == set(range(1, 256))
        assert ids[255] == 1
        assert link.send(BOAT1, b"", ack=False) == 0


def test_payload_limit(raw_pty):
    _, path = raw_pty
    with XBeeSerialLink(path, 57600, module="xbee-802.15.4") as link:
        link.send(BOAT1, bytes(100))
        with pytest.raises(RadioError, match="exceeds the 100-byte"):
            link.send(BOAT1, bytes(101))


def test_at_command_silent_returns_none(raw_pty):
    _, path = raw_pty
    with XBeeSerialLink(path, 57600) as link:
        assert link.at_command("SH", timeout_s=0.2) is None


def test_port_absent_busy_and_bad_arguments(raw_pty):
    _, path = raw_pty
    with pytest.raises(PortAbsentError, match="no such device"):
        XBeeSerialLink("/dev/ttyFLOTILLA-none", 57600)
    with XBeeSerialLink(path, 57600):
        with pytest.raises(PortBusyError, match="busy"):
            XBeeSerialLink(path, 57600)
    with pytest.raises(RadioError, match="api_mode"):
        XBeeSerialLink(path, 57600, api_mode=0)
    with pytest.raises(RadioError, match="module"):
        XBeeSerialLink(path, 57600, module="lora")
    with pytest.raises(RadioError, match="baud"):
        XBeeSerialLink(path, -5)
    with pytest.raises(RadioError, match="2147483648 baud is not a rate"):
        XBeeSerialLink(path, 2**31)     # pyserial raised OverflowError here


def test_directory_regular_file_and_empty_path_are_named(tmp_path):
    plain = tmp_path / "not-a-tty"
    plain.write_bytes(b"")
    for port in (str(tmp_path), str(plain)):
        with pytest.raises(RadioError) as err:
            XBeeSerialLink(port, 57600)
        text = str(err.value)
        assert text.startswith(f"serial port {port}: not a serial port (") and "Errno" not in text
    with pytest.raises(PortAbsentError, match="no path given"):
        XBeeSerialLink("", 57600)


def test_far_end_vanishing_is_reported():
    vm = VirtualXBeeModule()
    link = open_radio("xbee", port=vm.port, baud=57600, api_mode=2)
    try:
        vm.close()
        with pytest.raises(RadioError, match="read failed"):
            for _ in range(40):
                link.receive(timeout_s=0.05)
    finally:
        link.close()
