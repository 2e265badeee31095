"""The Flotilla dialect through pymavlink: every message encoded, sent as bytes, parsed back."""

import math
import re
from pathlib import Path

import pytest

from drivers.mavlink import DIALECT_XML, dialect
from drivers.mavlink import messages as M
from drivers.mavlink import switching as SW
from drivers.mavlink.codegen import pymavlink_dialect_dir
from drivers.mavlink.link import MavlinkEndpoint

KEY = bytes(range(32))
CLOCK = lambda: 1.8e9  # noqa: E731


def _pymavlink_parser(signing_key=None):
    """A plain pymavlink parser of the generated dialect (pymavlink's own decode path)."""
    d = dialect()
    mav = d.MAVLink(None, 0, 0)
    if signing_key is not None:
        mav.signing.secret_key = signing_key
        mav.signing.timestamp = 0
    return mav


def _all_messages():
    d = dialect()
    poses = {s: (0.1 * s, -0.05 * s, 0.4 * s) for s in (1, 2, 3, 5, 8, 9, 17)}
    return (
        [M.gcs_heartbeat(), M.boat_heartbeat(d.FLOTILLA_BOAT_STATE_CIRCLE, 3),
         M.boat_heartbeat(d.FLOTILLA_BOAT_STATE_ESTOP, 1, d.FLOTILLA_FAILSAFE_GCS_LOST),
         M.go_command(7, 2, 3.5, 2.25, 0.25, clockwise=True, speed_m_s=0.2),
         M.go_command(7, 0, -1.25, 0.001, 0.25),
         M.estop_command(), M.resume_command(4), M.hold_command(2), M.continue_command(2),
         M.command_ack(d.MAV_CMD_NAV_LOITER_UNLIM, d.MAV_RESULT_ACCEPTED, 200),
         M.boat_status(123456, d.FLOTILLA_BOAT_STATE_GO, 1, 17, d.FLOTILLA_FAILSAFE_POSE_LOST, 1200,
                       3, 4, 5, -1000, 1000),
         M.boat_status(0, d.FLOTILLA_BOAT_STATE_IDLE)]
        + M.pose_relay_messages(poses, 70001)
        + SW.setup_messages([(1.0, 0.75), (3.5, 2.25), (-2.0, 0.0)], 0.25, False, 99,
                            [(0, 1, 0.5, 0.25, 0.125), (1, 2, 0.375, 0.0, 0.0), (0, 2, 1.5, 0.0625, 0.75)], 42)
        + [SW.counts_message(300, [2, 1, 0], 42), SW.switch_message(5000, 3, 300, 1, 2)]
    )


def _same(a, b):
    assert a.get_type() == b.get_type()
    for name in a.get_fieldnames():
        va, vb = getattr(a, name), getattr(b, name)
        if isinstance(va, float) and math.isnan(va):
            assert math.isnan(vb), name
        elif isinstance(va, float):
            assert vb == pytest.approx(va, rel=1e-6), name
        else:
            assert list(va) == list(vb) if isinstance(va, list) else va == vb, name


@pytest.mark.parametrize("signed", [False, True])
def test_every_message_round_trips_through_pymavlink(signed):
    tx = MavlinkEndpoint(M.GCS_SYSTEM_ID, M.GCS_COMPONENT_ID, KEY if signed else None, clock=CLOCK)
    msgs = _all_messages()
    wire = [tx.encode(m) for m in msgs]
    parser = _pymavlink_parser(KEY if signed else None)
    got = parser.parse_buffer(b"".join(wire))
    assert len(got) == len(msgs)
    for sent, back, raw in zip(msgs, got, wire):
        _same(sent, back)
        assert back.get_signed() is signed
        assert back.get_srcSystem() == M.GCS_SYSTEM_ID and back.get_srcComponent() == M.GCS_COMPONENT_ID
        assert raw[0] == 0xFD and bool(raw[2] & 1) is signed
    # and through our endpoint's own framer
    rx = MavlinkEndpoint(1, 1, KEY if signed else None, clock=CLOCK)
    ours = rx.feed(b"".join(wire))
    assert [m.get_type() for m in ours] == [m.get_type() for m in msgs]
    for sent, back in zip(msgs, ours):
        _same(sent, back)
    assert rx.stats.frames_received == len(msgs) and rx.stats.bad_signature == 0


def test_signed_frames_fail_under_another_key():
    tx = MavlinkEndpoint(1, 1, KEY, clock=CLOCK)
    wire = b"".join(tx.encode(m) for m in _all_messages())
    parser = _pymavlink_parser(bytes(32))
    parser.robust_parsing = True
    got = parser.parse_buffer(wire)
    assert got and all(m.get_type() == "BAD_DATA" for m in got)


def test_crc_extra_of_dialect_messages_matches_the_xml_and_the_c_headers(tmp_path):
    from pymavlink.generator import mavparse

    from drivers.mavlink.codegen import generate_c

    d = dialect()
    xml = mavparse.MAVXML(str(DIALECT_XML), "2.0")
    ours = {m.name: m for m in xml.message}
    assert set(ours) == {"FLOTILLA_POSE_RELAY", "FLOTILLA_BOAT_STATUS", "FLOTILLA_SWITCH_TASKS",
                         "FLOTILLA_SWITCH_EDGES", "FLOTILLA_COUNTS", "FLOTILLA_SWITCH"}
    generate_c(tmp_path)
    for name, m in ours.items():
        cls = d.mavlink_map[m.id]
        assert cls.msgname == name
        assert cls.crc_extra == m.crc_extra
        header = (tmp_path / "flotilla" / f"mavlink_msg_{name.lower()}.h").read_text()
        assert re.search(rf"#define MAVLINK_MSG_ID_{name}_CRC {m.crc_extra}\b", header)
        assert re.search(rf"#define MAVLINK_MSG_ID_{name} {m.id}\b", header)


def test_dialect_ids_clash_with_no_shipped_dialect():
    ours = set(int(i) for i in re.findall(r'<message id="(\d+)"', DIALECT_XML.read_text()))
    taken = set()
    for xml in Path(pymavlink_dialect_dir()).glob("*.xml"):
        taken |= set(int(i) for i in re.findall(r'<message id="(\d+)"', xml.read_text()))
    assert ours and not ours & taken
    assert all(40000 <= i <= 0xFFFFFF for i in ours)  # dialect range of common.xml's comment


def test_pose_relay_packs_sixteen_boats_in_two_messages_that_fit_an_xbee_payload():
    poses = {s: (s * 0.25, 3.0 - s * 0.1, -3.0 + 0.4 * s) for s in range(1, 17)}
    msgs = M.pose_relay_messages(poses, 65537)
    assert [m.sysid_base for m in msgs] == [1, 9]
    assert all(m.frame == 1 for m in msgs)
    tx = MavlinkEndpoint(255, 190, KEY, clock=CLOCK)
    sizes = [len(tx.encode(m)) for m in msgs]
    assert sizes == [10 + 51 + 2 + 13] * 2 and max(sizes) <= 84  # fits 802.15.4 (100) and Zigbee (84)
    back = {s: (x, y, yaw) for m in msgs for s, x, y, yaw in M.pose_relay_entries(m)}
    assert set(back) == set(poses)
    for s, (x, y, yaw) in poses.items():
        bx, by, byaw = back[s]
        assert abs(bx - x) <= 0.0005 and abs(by - y) <= 0.0005
        assert abs(math.remainder(byaw - yaw, 2 * math.pi)) <= 0.5e-4 + 1e-12


def test_pose_relay_windows_and_empty_slots():
    msgs = M.pose_relay_messages({3: (1, 1, 0), 10: (2, 2, 0), 11: (0, 0, 7.0), 40: (0, 0, 0)}, 5)
    assert [m.sysid_base for m in msgs] == [3, 11, 40]
    first = msgs[0]
    assert [e[0] for e in M.pose_relay_entries(first)] == [3, 10]
    assert first.x[1] == M.POSE_EMPTY
    # yaw 7 rad wraps into [-pi, pi]
    assert M.pose_relay_entries(msgs[1])[0][3] == pytest.approx(math.remainder(7.0, 2 * math.pi), abs=1e-4)
    with pytest.raises(M.ProtocolError, match="outside"):
        M.pose_relay_messages({1: (33.0, 0.0, 0.0)}, 0)
    with pytest.raises(M.ProtocolError, match="1..254"):
        M.pose_relay_messages({255: (0.0, 0.0, 0.0)}, 0)


def test_go_command_fields_follow_the_documented_scaling():
    d = dialect()
    cmd = M.go_command(5, 3, 1.2345, -0.5, 0.25)
    assert cmd.command == d.MAV_CMD_NAV_LOITER_UNLIM and cmd.frame == d.MAV_FRAME_LOCAL_ENU
    assert (cmd.x, cmd.y) == (12345, -5000)           # metres * 1e4
    assert cmd.param1 == 3 and cmd.param3 == -0.25    # counter-clockwise by default
    assert M.go_command(5, 3, 0, 0, 0.25, clockwise=True).param3 == 0.25
    assert (cmd.target_system, cmd.target_component) == (5, 1)
    assert M.estop_command().target_system == 0 and M.estop_command().param1 == 1
    with pytest.raises(M.ProtocolError):
        M.go_command(5, 3, 0, 0, 0.0)


def test_boat_heartbeat_carries_state_task_and_failsafe():
    d = dialect()
    hb = M.boat_heartbeat(d.FLOTILLA_BOAT_STATE_GO, 2, d.FLOTILLA_FAILSAFE_POSE_LOST)
    assert hb.type == d.MAV_TYPE_SURFACE_BOAT
    assert M.decode_custom_mode(hb.custom_mode) == (d.FLOTILLA_BOAT_STATE_GO, 2, d.FLOTILLA_FAILSAFE_POSE_LOST)
    assert hb.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED and hb.base_mode & d.MAV_MODE_FLAG_GUIDED_ENABLED
    es = M.boat_heartbeat(d.FLOTILLA_BOAT_STATE_ESTOP)
    assert not es.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED and es.system_status == d.MAV_STATE_EMERGENCY


def test_trailing_zero_truncation_is_what_goes_on_the_wire():
    tx = MavlinkEndpoint(1, 1, None, clock=CLOCK)
    # failsafe (the last wire byte) zero: 19 payload bytes instead of 20
    assert len(tx.encode(M.boat_status(1, 2, 1, 3, 0))) == 10 + 19 + 2
    assert len(tx.encode(M.boat_status(1, 2, 1, 3, 1))) == 10 + 20 + 2


@pytest.mark.parametrize("pose", [(math.nan, 0.0, 0.0), (0.0, math.inf, 0.0), (0.0, 0.0, math.nan),
                                  (0.0, 0.0, -math.inf)])
def test_pose_relay_refuses_non_finite_poses_with_a_protocol_error(pose):
    # A lost rigid body (zero quaternion -> NaN yaw) must be left out by the caller; if it
    # is not, the error names the boat instead of int()'s "cannot convert float NaN".
    with pytest.raises(M.ProtocolError, match="not finite"):
        M.pose_relay_messages({3: pose}, 1)


@pytest.mark.parametrize("kw", [dict(x_m=math.nan), dict(y_m=math.inf), dict(x_m=3e5),
                                dict(radius_m=math.inf), dict(radius_m=math.nan), dict(radius_m=0.0),
                                dict(speed_m_s=math.nan), dict(speed_m_s=-0.1)])
def test_go_command_refuses_what_a_boat_would_deny(kw):
    # The boats deny an infinite radius; the station must not build one (nor NaN/inf positions,
    # which int() turned into a ValueError/OverflowError).
    args = dict(target_system=1, task_index=2, x_m=1.0, y_m=0.5, radius_m=0.3, speed_m_s=0.0)
    args.update(kw)
    with pytest.raises(M.ProtocolError):
        M.go_command(**args)
