"""The ground station's decoders as fuzz targets: valid seeds, and what must hold for any input.

A target is ``(seeds, check)``: ``seeds()`` gives valid inputs to mutate,
``check(data)`` feeds one input and raises :class:`Violation` (or any
exception the decoder was not allowed to raise) when an invariant breaks:

* only the decoder's own error type may come out (``ParseError``,
  ``DecodeError``, ``MissionError``), never an IndexError or a struct.error;
* streaming decoders hold at most one frame's worth of bytes;
* they resynchronise: a valid frame sent after any garbage still decodes.
"""

import hashlib
import os
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KEY = hashlib.sha256(b"fuzz key").digest()
T0 = 1.8e9


class Violation(AssertionError):
    """An invariant of a decoder failed for one input."""


def _clock():
    return T0


# --------------------------------------------------------------------- MAVLink (station side)

def _mavlink_frames(key):
    from drivers.mavlink import messages as M
    from drivers.mavlink.link import MavlinkEndpoint

    tx = MavlinkEndpoint(255, 190, key, clock=_clock)
    poses = {s: (0.3 * s, 0.2 * s, 0.1 * s) for s in range(1, 12)}
    msgs = M.pose_relay_messages(poses, 3) + [M.gcs_heartbeat(), M.go_command(2, 1, 1.0, 2.0, 0.25),
                                              M.estop_command(), M.boat_status(5, 1, 2, 3, 1)]
    return [bytes(tx.encode(m)) for m in msgs]


def mavlink_seeds():
    return _mavlink_frames(KEY) + _mavlink_frames(None)


_GOOD = {}


def mavlink_check(data):
    from drivers.mavlink import messages as M
    from drivers.mavlink.link import MAX_FRAME, MavlinkEndpoint

    for key, unsigned_ok in ((KEY, False), (None, True)):
        rx = MavlinkEndpoint(1, 1, key, accept_unsigned=unsigned_ok, clock=_clock)
        for i in range(0, len(data), 61):
            rx.feed(data[i:i + 61])
            if rx.buffered >= MAX_FRAME:
                raise Violation(f"holds {rx.buffered} bytes, more than a frame")
        # a fresh, valid frame (a timestamp later than anything the seeds carry) must come through
        if key not in _GOOD:
            later = MavlinkEndpoint(255, 191, key, clock=lambda: T0 + 10.0)
            _GOOD[key] = bytes(later.encode(M.gcs_heartbeat()))
        good = _GOOD[key]
        # zeros first: a signed frame cut short at the end of the input takes its 13 signature
        # bytes from whatever follows (MAVLink's CRC does not cover them), which a keyless
        # endpoint cannot check; a line that goes quiet for a frame's worth of bytes ends it
        got = rx.feed(bytes(MAX_FRAME) + good + bytes(MAX_FRAME))
        if not any(bytes(m.get_msgbuf()) == good for m in got):
            raise Violation("a valid frame after this input did not decode (no resync)")


# --------------------------------------------------------------------- XBee API frames

def xbee_seeds():
    from drivers.xbee import frames as xf

    datas = [xf.tx64_request(1, 0x0013A20040A1B2C1, b"\x7e\x7d\x11\x13 payload"),
             xf.rx64_packet(0x0013A20040A1B2C2, bytes(range(40))),
             xf.rx_packet(0x0013A20040A1B2C3, b"zigbee \x7e"),
             xf.at_command(2, "CH"), xf.at_response(2, "CH", 0, b"\x0c"),
             xf.tx_status_802(3, 0), xf.tx_status(4), xf.modem_status(0)]
    return [xf.encode_frame(d, escaped) for d in datas for escaped in (True, False)]


def xbee_check(data):
    from drivers.xbee import frames as xf
    from drivers.xbee.decoder import FrameDecoder

    good_data = xf.rx64_packet(0x0013A20040A1B2C9, b"after the garbage")
    for escaped, limit in ((True, 120), (False, 120), (True, xf.MAX_FRAME_DATA)):
        # a small limit (an 802.15.4 payload's worth) so that inputs can exceed it
        dec = FrameDecoder(escaped=escaped, max_frame_data=limit)
        for i in range(0, len(data), 37):
            dec.feed(data[i:i + 37])
            if dec.buffered > dec.max_frame_data + 8:
                raise Violation(f"holds {dec.buffered} bytes, more than a frame")
        dec.flush()
        got = dec.feed(xf.encode_frame(good_data, escaped))
        if not any(getattr(f, "payload", None) == b"after the garbage" for f in got):
            raise Violation(f"a valid frame after this input did not decode (escaped={escaped})")


# --------------------------------------------------------------------- NatNet

VERSIONS = [(3, 0), (3, 1), (4, 0), (4, 1)]


def natnet_seeds():
    import math

    from drivers.natnet.frame import pack_frame
    from drivers.natnet.messages import pack_server_info
    from drivers.natnet.modeldef import pack_model_defs
    from drivers.natnet.server import BodyState, VirtualNatNetServer

    out = []
    for v in VERSIONS:
        srv = VirtualNatNetServer({1: "boat1", 2: "boat2"},
                                  lambda t: {1: BodyState.from_tank(1.0, 0.5, math.radians(30)),
                                             2: BodyState.from_tank(2.0, 1.5, -1.0, tracking_valid=False)},
                                  version=f"{v[0]}.{v[1]}")
        try:
            out.append(pack_frame(srv.make_frame(1.25), v))
            out.append(pack_model_defs(srv.model_defs(), v))
            out.append(pack_server_info(srv.server_info))
        finally:
            srv.stop()
    return out


def natnet_check(data):
    from drivers.natnet.client import NatNetClient
    from drivers.natnet.frame import parse_frame
    from drivers.natnet.messages import (NAT_FRAMEOFDATA, NAT_MODELDEF, pack_packet, parse_connect,
                                         parse_server_info, split_packet)
    from drivers.natnet.modeldef import parse_model_defs
    from drivers.natnet.wire import ParseError

    for v in VERSIONS:
        for parse in (lambda b: parse_frame(b, v), lambda b: parse_model_defs(b, v)):
            try:
                parse(data)
            except ParseError:
                pass
    for parse in (parse_server_info, parse_connect, split_packet):
        try:
            parse(data)
        except ParseError:
            pass
    client = NatNetClient()          # what a packet off the socket goes through
    for v in VERSIONS:
        client.version = v
        client._handle(data)
        client._handle(pack_packet(NAT_FRAMEOFDATA, data[:65535]))
        client._handle(pack_packet(NAT_MODELDEF, data[:65535]))


# --------------------------------------------------------------------- the bus schema

def bus_seeds():
    from drivers.bus import messages as m

    examples = [
        m.MocapFrame(12.5, 7, (m.Pose(1, 1.0, 0.75, -3.0, True), m.Pose(2, -0.5, 2.25, 0.1, False))),
        m.AllocationState(3.25, (1, 2, 0, 1)),
        m.Command(seq=9, task=2, x_m=1.5, y_m=0.75, radius_m=0.25),
        m.Telemetry(4.0, "circling", 2, 9, (("rx", 10), ("crc_errors", 1))),
        m.CtlRequest(7, "estop", "all", "ana@tank-pc", 4242, 1.75e9, 5.0),
        m.CtlReply(7, "done", 12.5, "every boat confirmed", (m.BoatOutcome("boat1", "confirmed", 0.04),)),
        m.Heartbeat(5.5, 12, True),
        m.Order(10, "hold"),
        m.OperatorOrder(3, 12.25, "estop", "all"),
        m.OperatorOutcome(3, 12.3, "boat2", "confirmed"),
        m.SwitchingSetup(17, 123456789, False, 0.25, ((0.5, 0.5), (2.5, 0.5)),
                         (m.SwitchEdge(0, 1, 0.01, 0.01, 0.005),)),
        m.SwitchingCounts(20.0, 65535, 17, True, False, (2, 1, 0, 1)),
        m.SwitchReport(33.5, 4_000_000_000, 65535, 7, 0, 3),
    ]
    return [m.encode(x) for x in examples]


def bus_check(data):
    from drivers.bus import messages as m
    from drivers.bus.errors import DecodeError

    try:
        msg = m.decode(data)
    except DecodeError:
        return
    if m.encode(msg) != bytes(data):      # what decodes re-encodes to the same bytes
        again = m.decode(m.encode(msg))
        if again != msg:
            raise Violation("decode(encode(decode(x))) differs from decode(x)")


# --------------------------------------------------------------------- mission files

def mission_seeds():
    return [p.read_bytes() for p in sorted((ROOT / "config" / "missions").glob("*.yaml"))]


_MISSION_DIR = []


def mission_check(data):
    from drivers.errors import FlotillaError
    from ground_station.mission.loader import load_mission

    if not _MISSION_DIR:
        _MISSION_DIR.append(tempfile.mkdtemp(prefix="flotilla-fuzz-"))
    path = os.path.join(_MISSION_DIR[0], "m.yaml")
    with open(path, "wb") as fh:
        fh.write(data)
    try:
        load_mission(path)
    except FlotillaError as err:
        text = str(err)
        if "\n" in text or not text.startswith(path):
            raise Violation(f"error is not one line naming the file: {text[:200]!r}")


TARGETS = {
    "mavlink": (mavlink_seeds, mavlink_check),
    "xbee": (xbee_seeds, xbee_check),
    "natnet": (natnet_seeds, natnet_check),
    "bus": (bus_seeds, bus_check),
    "mission": (mission_seeds, mission_check),
}
