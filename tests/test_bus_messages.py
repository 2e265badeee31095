"""Wire schema of the bus: round trips, exact layout, rejection of bad input, decoder fuzz."""

import math
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.bus import messages as m
from drivers.bus.errors import DecodeError, EncodeError

finite = st.floats(allow_nan=False, allow_infinity=False)
u32 = st.integers(0, 2**32 - 1)
label = st.from_regex(r"[a-z0-9_]{1,32}", fullmatch=True)

poses = st.builds(m.Pose, body_id=st.integers(-2**31, 2**31 - 1), x_m=finite, y_m=finite,
                  yaw_rad=finite, valid=st.booleans())
frames = st.builds(m.MocapFrame, t_s=finite, frame_number=u32,
                   poses=st.lists(poses, max_size=40).map(tuple))
allocs = st.builds(m.AllocationState, t_s=finite,
                   counts=st.lists(st.integers(0, 65535), max_size=64).map(tuple))
commands = st.builds(m.Command, seq=u32, task=st.integers(0, 65535), x_m=finite, y_m=finite,
                     radius_m=st.floats(min_value=1e-9, max_value=1e6))
counters = st.dictionaries(label, u32, max_size=m.MAX_COUNTERS).map(lambda d: tuple(d.items()))
telemetry = st.builds(m.Telemetry, t_s=finite, state=label, task=st.integers(-1, 32767),
                      last_seq=u32, counters=counters)
name = st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True)
line = st.text(st.characters(blacklist_categories=("Cc", "Cs", "Zl", "Zp")), max_size=60).filter(
    str.isprintable)
requests = st.builds(m.CtlRequest, request_id=u32, action=label, target=name,
                     sender=line.filter(lambda t: 1 <= len(t.encode()) <= 255), pid=u32,
                     sent_unix_s=finite, timeout_s=st.floats(min_value=1e-6, max_value=1e6))
outcomes = st.builds(m.BoatOutcome, boat=name, outcome=label, after_s=finite)
replies = st.builds(m.CtlReply, request_id=u32, status=label, t_s=finite, detail=line,
                    boats=st.lists(outcomes, max_size=20).map(tuple))
heartbeats = st.builds(m.Heartbeat, t_s=finite, seq=u32, ready=st.booleans())
orders = st.builds(m.Order, seq=u32, kind=st.sampled_from(m.ORDER_KINDS))
op_orders = st.builds(m.OperatorOrder, action_id=u32, t_s=finite,
                      kind=st.sampled_from(m.OPERATOR_ORDER_KINDS), target=name)
op_outcomes = st.builds(m.OperatorOutcome, action_id=u32, t_s=finite, boat=name, outcome=label)
edges = st.builds(m.SwitchEdge, i=st.integers(0, 255), j=st.integers(0, 255), k_ji=finite,
                  k_ij=finite, beta=finite)
setups = st.builds(m.SwitchingSetup, config=st.integers(1, 255), seed=u32, clockwise=st.booleans(),
                   radius_m=st.floats(min_value=1e-9, max_value=1e6),
                   tasks=st.lists(st.tuples(finite, finite), max_size=12).map(tuple),
                   edges=st.lists(edges, max_size=12).map(tuple))
switch_counts = st.builds(m.SwitchingCounts, t_s=finite, epoch=st.integers(0, 65535),
                          config=st.integers(1, 255), enabled=st.booleans(), settled_only=st.booleans(),
                          counts=st.lists(st.integers(0, 65535), max_size=40).map(tuple))
reports = st.builds(m.SwitchReport, t_s=finite, time_boot_ms=u32, switches=st.integers(0, 65535),
                    epoch=st.integers(0, 65535), src=st.integers(0, 255), dst=st.integers(0, 255))
any_message = st.one_of(frames, allocs, commands, telemetry, requests, replies, heartbeats, orders,
                        op_orders, op_outcomes, setups, switch_counts, reports)


def example_messages():
    return [
        m.MocapFrame(12.5, 7, (m.Pose(1, 1.0, 0.75, -3.0, True), m.Pose(2, -0.5, 2.25, 0.1, False))),
        m.MocapFrame(0.0, 0, ()),
        m.AllocationState(3.25, (1, 2, 0, 1)),
        m.Command(seq=9, task=2, x_m=1.5, y_m=0.75, radius_m=0.25),
        m.Telemetry(4.0, "circling", 2, 9, (("rx", 10), ("crc_errors", 1))),
        m.Telemetry(4.0, "idle", -1, 0, ()),
        m.CtlRequest(7, "estop", "all", "ana@tank-pc", 4242, 1.75e9, 5.0),
        m.CtlReply(7, "done", 12.5, "every boat confirmed",
                   (m.BoatOutcome("boat1", "confirmed", 0.04), m.BoatOutcome("Boat-2", "timeout", 4.7))),
        m.CtlReply(8, "refused", 0.0, "unknown boat 'boat9' — é", ()),
        m.Heartbeat(5.5, 12, True),
        m.Order(10, "hold"),
        m.OperatorOrder(3, 12.25, "estop", "all"),
        m.OperatorOutcome(3, 12.3, "boat2", "confirmed"),
        m.SwitchingSetup(17, 123456789, False, 0.25, ((0.5, 0.5), (2.5, 0.5)),
                         (m.SwitchEdge(0, 1, 0.009999999776482582, 0.01, 0.005),)),
        m.SwitchingCounts(20.0, 65535, 17, True, False, (2, 1, 0, 1)),
        m.SwitchReport(33.5, 4_000_000_000, 65535, 7, 0, 3),
    ]


@pytest.mark.parametrize("msg", example_messages(), ids=lambda x: type(x).__name__)
def test_round_trip_examples(msg):
    data = m.encode(msg)
    assert data[:2] == b"FB" and data[2] == m.SCHEMA_VERSION
    assert m.decode(data) == msg


@settings(max_examples=300)
@given(any_message)
def test_round_trip_generated(msg):
    assert m.decode(m.encode(msg)) == msg


def test_every_type_has_a_round_trip_example():
    assert {type(x) for x in example_messages()} == {m.MocapFrame, m.AllocationState,
                                                     m.Command, m.Telemetry, m.CtlRequest, m.CtlReply,
                                                     m.Heartbeat, m.Order, m.OperatorOrder,
                                                     m.OperatorOutcome, m.SwitchingSetup,
                                                     m.SwitchingCounts, m.SwitchReport}
    assert {m.encode(x)[3] for x in example_messages()} == set(m.MessageType)


def test_layout_is_the_documented_one():
    data = m.encode(m.Command(seq=258, task=3, x_m=1.0, y_m=-2.0, radius_m=0.5))
    assert data == b"FB\x01\x03" + struct.pack("<IHddd", 258, 3, 1.0, -2.0, 0.5)
    frame = m.MocapFrame(1.0, 5, tuple(m.Pose(i, 0.0, 0.0, 0.0, True) for i in range(16)))
    assert len(m.encode(frame)) == 4 + 14 + 16 * 29
    assert m.encode(m.AllocationState(2.0, (4, 0))) == (
        b"FB\x01\x02" + struct.pack("<dH", 2.0, 2) + struct.pack("<HH", 4, 0))
    assert m.encode(m.CtlRequest(9, "hold", "boat2", "a@b", 77, 1.5, 5.0)) == (
        b"FB\x01\x05" + struct.pack("<I", 9) + b"\x04hold" + b"\x05boat2" + b"\x03a@b"
        + struct.pack("<Idd", 77, 1.5, 5.0))
    assert m.encode(m.CtlReply(9, "done", 2.0, "ok", (m.BoatOutcome("boat2", "held", 0.25),))) == (
        b"FB\x01\x06" + struct.pack("<I", 9) + b"\x04done" + struct.pack("<d", 2.0)
        + struct.pack("<H", 2) + b"ok" + b"\x01" + b"\x05boat2" + b"\x04held" + struct.pack("<d", 0.25))


@pytest.mark.parametrize("data, words", [
    (b"", "truncated"),
    (b"FB", "truncated"),
    (b"XX\x01\x03" + bytes(30), "bad magic"),
    (b"FB\x02\x03" + bytes(30), "unknown schema version 2"),
    (b"FB\x01\x63", "unknown message type 99"),
    (b"FB\x01\x09" + struct.pack("<Id", 1, 0.0) + b"\x04jump\x03all", "kind 'jump' is not one of hold"),
    (b"FB\x01\x0b" + struct.pack("<BIBd", 0, 1, 0, 0.25) + b"\x00\x00", "config 0"),
    (b"FB\x01\x0b" + struct.pack("<BIBd", 1, 1, 2, 0.25) + b"\x00\x00", "clockwise is 2"),
    (b"FB\x01\x0b" + struct.pack("<BIBd", 1, 1, 0, 0.0) + b"\x00\x00", "radius_m"),
    (b"FB\x01\x0b" + struct.pack("<BIBd", 1, 1, 0, 0.25) + b"\x02" + struct.pack("<dd", 0, 0),
     "truncated"),
    (b"FB\x01\x0c" + struct.pack("<dHBB", 0.0, 1, 1, 4) + b"\x00", "flags 0x04"),
    (b"FB\x01\x0c" + struct.pack("<dHBB", 0.0, 1, 0, 1) + b"\x00", "config 0"),
    (b"FB\x01\x0d" + struct.pack("<dIHHB", 0.0, 1, 1, 1, 0), "truncated"),
    (b"FB\x01\x03" + bytes(10), "truncated"),
    (m.encode(m.Command(1, 0, 0.0, 0.0, 1.0)) + b"\x00", "trailing"),
    (b"FB\x01\x03" + struct.pack("<IHddd", 1, 0, math.nan, 0.0, 1.0), "not finite"),
    (b"FB\x01\x03" + struct.pack("<IHddd", 1, 0, 0.0, 0.0, 0.0), "radius_m"),
    (b"FB\x01\x01" + struct.pack("<dIH", 0.0, 0, 1) + struct.pack("<idddB", 1, 0, 0, 0, 2),
     "valid is 2"),
    (b"FB\x01\x01" + struct.pack("<dIH", 0.0, 0, 5000), "at most"),
    (b"FB\x01\x07" + struct.pack("<dIB", 1.0, 3, 2), "ready is 2"),
    (b"FB\x01\x08" + struct.pack("<I", 3) + b"\x04jump", "not one of hold"),
    (b"FB\x01\x04" + struct.pack("<d", 0.0) + b"\x03AB!", "not a label"),
    (bytes(m.MAX_MESSAGE_BYTES + 1), "exceeds"),
    (b"FB\x01\x05" + struct.pack("<I", 1) + b"\x04hold" + b"\x05boat/" + b"\x01a"
     + struct.pack("<Idd", 1, 0.0, 1.0), "target .* is not a bus name"),
    (b"FB\x01\x05" + struct.pack("<I", 1) + b"\x04hold" + b"\x03all" + b"\x00"
     + struct.pack("<Idd", 1, 0.0, 1.0), "sender of 0 bytes"),
    (b"FB\x01\x05" + struct.pack("<I", 1) + b"\x04hold" + b"\x03all" + b"\x02a\n"
     + struct.pack("<Idd", 1, 0.0, 1.0), "sender is not one line"),
    (b"FB\x01\x05" + struct.pack("<I", 1) + b"\x04hold" + b"\x03all" + b"\x01a"
     + struct.pack("<Idd", 1, 0.0, 0.0), "timeout_s"),
    (b"FB\x01\x06" + struct.pack("<I", 1) + b"\x04done" + struct.pack("<d", 0.0)
     + struct.pack("<H", 2) + b"\xff\xfe" + b"\x00", "detail is not UTF-8"),
    (b"FB\x01\x06" + struct.pack("<I", 1) + b"\x04done" + struct.pack("<d", 0.0)
     + struct.pack("<H", 0) + b"\x02" + b"\x05boat1" + b"\x02ok" + struct.pack("<d", 0.0),
     "truncated"),
])
def test_decode_rejects_with_a_clear_reason(data, words):
    with pytest.raises(DecodeError, match=words):
        m.decode(data)


def test_decode_rejects_non_bytes():
    with pytest.raises(DecodeError, match="not bytes"):
        m.decode("FB\x01\x03")
    with pytest.raises(DecodeError):
        m.decode(None)


@pytest.mark.parametrize("msg, words", [
    (m.Command(-1, 0, 0.0, 0.0, 1.0), "seq"),
    (m.Command(1, 70000, 0.0, 0.0, 1.0), "task"),
    (m.Command(1, 0, math.inf, 0.0, 1.0), "x_m"),
    (m.Command(1, 0, 0.0, 0.0, -1.0), "radius_m"),
    (m.Command(1.5, 0, 0.0, 0.0, 1.0), "seq"),
    (m.AllocationState(0.0, (1, -1)), r"counts\[1\]"),
    (m.Telemetry(0.0, "Bad State", 0, 0), "state"),
    (m.Telemetry(0.0, "ok", -2, 0), "task"),
    (m.Telemetry(0.0, "ok", 0, 0, (("rx", 1), ("rx", 2))), "duplicate"),
    (m.MocapFrame(0.0, 0, (m.Pose(2**31, 0, 0, 0, True),)), "body_id"),
    (m.MocapFrame(0.0, 0, ("not a pose",)), "Pose"),
    (m.MocapFrame(0.0, 0, (m.Pose(1, 0.0, 10**400, 0.0, True),)), r"poses\[0\].y_m"),
    (m.MocapFrame(0.0, 0, (m.Pose(1, 0.0, 0.0, math.nan, True),)), r"poses\[0\].yaw_rad"),
    (m.MocapFrame(0.0, 0, (m.Pose(True, 0.0, 0.0, 0.0, True),)), "body_id"),
    (m.Command(1, 0, 0.0, 10**400, 1.0), "y_m"),
    (m.Order(1, "jump"), "kind"),
    (m.Heartbeat(0.0, 1, 1), "ready"),
    (m.OperatorOrder(1, 0.0, "pause", "all"), "kind"),
    (m.OperatorOrder(1, 0.0, "hold", "all/x"), "target"),
    (m.OperatorOutcome(1, 0.0, "boat1", "Held"), "outcome"),
    (m.SwitchingSetup(0, 1, False, 0.25), "config"),
    (m.SwitchingSetup(1, 1, 0, 0.25), "clockwise"),
    (m.SwitchingSetup(1, 1, False, -0.25), "radius_m"),
    (m.SwitchingSetup(1, 1, False, 0.25, ((0.0,),)), r"tasks\[0\]"),
    (m.SwitchingSetup(1, 1, False, 0.25, (), ((0, 1, 0.1, 0.1, 0.0),)), "SwitchEdge"),
    (m.SwitchingSetup(1, 1, False, 0.25, (), (m.SwitchEdge(0, 256, 0.1, 0.1, 0.0),)), r"edges\[0\].j"),
    (m.SwitchingCounts(0.0, 65536, 1, True, False), "epoch"),
    (m.SwitchingCounts(0.0, 1, 1, 1, False), "enabled"),
    (m.SwitchReport(0.0, 0, 1, 1, 0, 300), "dst"),
    ("not a message", "not a bus message"),
    (m.CtlRequest(1, "Hold", "all", "a@b", 1, 0.0, 1.0), "action"),
    (m.CtlRequest(1, "hold", "boat 2", "a@b", 1, 0.0, 1.0), "target"),
    (m.CtlRequest(1, "hold", "all", "", 1, 0.0, 1.0), "sender: 0 bytes"),
    (m.CtlRequest(1, "hold", "all", "a\nb", 1, 0.0, 1.0), "sender.*one line"),
    (m.CtlRequest(1, "hold", "all", "x" * 256, 1, 0.0, 1.0), "256 bytes"),
    (m.CtlRequest(1, "hold", "all", "a@b", -1, 0.0, 1.0), "pid"),
    (m.CtlRequest(1, "hold", "all", "a@b", 1, 0.0, 0.0), "timeout_s"),
    (m.CtlReply(1, "done", 0.0, "d" * 1025), "detail: 1025 bytes"),
    (m.CtlReply(1, "done", 0.0, "", (("boat1", "ok", 0.0),)), "BoatOutcome"),
    (m.CtlReply(1, "done", 0.0, "", (m.BoatOutcome("boat1", "ok", math.nan),)), "after_s"),
])
def test_encode_rejects_unrepresentable(msg, words):
    with pytest.raises(EncodeError, match=words):
        m.encode(msg)


def _only_decode_error(data):
    try:
        msg = m.decode(data)
    except DecodeError:
        return None
    # Whatever decodes must re-encode to the same bytes: nothing is misread silently.
    assert m.encode(msg) == bytes(data)
    return msg


@settings(max_examples=500, deadline=200)
@given(st.binary(max_size=600))
def test_fuzz_random_bytes(data):
    _only_decode_error(data)


@settings(max_examples=500, deadline=200)
@given(st.sampled_from(list(m.MessageType)),
       st.binary(max_size=300))
def test_fuzz_valid_header_random_body(mtype, body):
    _only_decode_error(b"FB\x01" + bytes([mtype]) + body)


@settings(max_examples=500, deadline=200, suppress_health_check=[HealthCheck.too_slow])
@given(any_message, st.data())
def test_fuzz_mutated_valid_messages(msg, data):
    raw = bytearray(m.encode(msg))
    n_flips = data.draw(st.integers(1, 4))
    for _ in range(n_flips):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(raw)))
    tail = data.draw(st.binary(max_size=8))
    _only_decode_error(bytes(raw))
    _only_decode_error(bytes(raw[:cut]))
    _only_decode_error(bytes(raw) + tail)


LIST_FIELDS = {"MocapFrame": ["poses"], "AllocationState": ["counts"], "CtlReply": ["boats"],
               "SwitchingCounts": ["counts"], "SwitchingSetup": ["tasks", "edges"]}


@pytest.mark.parametrize("bad", [None, 5, 2.5, object()], ids=["None", "int", "float", "object"])
def test_a_list_field_that_is_no_sequence_is_an_encode_error_naming_it(bad):
    import dataclasses

    checked = 0
    for msg in example_messages():
        for field in LIST_FIELDS.get(type(msg).__name__, []):
            with pytest.raises(EncodeError, match=rf"^{field}: .* is not a sequence"):
                m.encode(dataclasses.replace(msg, **{field: bad}))
            checked += 1
    assert checked == 8
