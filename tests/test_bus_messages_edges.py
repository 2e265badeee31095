"""Bus schema at its edges: every field of every message type set to the values at and past
its limits (encode), every example's bytes truncated and each byte set to edge values (decode).

Each outcome is pinned exactly (tests/golden/bus_*.json: the one-line error, or that the
message went through); a decoded message must also encode back to the same bytes. These are
what `make mutants-ground` found unguarded (docs/mutation.md): a bound one off, a field name
in an error, a check that only the fuzz tests reached without looking at its message.
"""

import dataclasses
import enum
import math
import struct

import pytest

from drivers.bus import messages as m
from drivers.bus.errors import DecodeError, EncodeError
from golden_cases import check

EXAMPLES = [
    m.MocapFrame(12.5, 7, (m.Pose(1, 1.0, 0.75, -3.0, True), m.Pose(-2, -0.5, 2.25, 0.1, False))),
    m.AllocationState(3.25, (1, 2, 0, 65535)),
    m.Command(seq=9, task=2, x_m=1.5, y_m=0.75, radius_m=0.25),
    m.Telemetry(4.0, "circling", 2, 9, (("rx", 10), ("crc_errors", 1))),
    m.CtlRequest(7, "estop", "all", "ana@tank-pc", 4242, 1.75e9, 5.0),
    m.CtlReply(7, "done", 12.5, "all ok", (m.BoatOutcome("boat1", "confirmed", 0.04),)),
    m.Heartbeat(5.5, 12, True),
    m.Order(10, "hold"),
    m.OperatorOrder(3, 12.25, "estop", "all"),
    m.OperatorOutcome(3, 12.3, "boat2", "confirmed"),
    m.SwitchingSetup(17, 123456789, True, 0.25, ((0.5, 0.5),), (m.SwitchEdge(0, 1, 0.01, 0.02, 0.005),)),
    m.SwitchingCounts(20.0, 65535, 17, True, True, (2, 1)),
    m.SwitchReport(33.5, 4_000_000_000, 65535, 7, 0, 3),
]

PROBES = [None, True, False, -2**31 - 1, -2**31, -2, -1, 0, 1, 2, 254, 255, 256, 1023, 1024, 1025,
          32767, 32768, 65535, 65536, 2**31 - 1, 2**31, 2**32 - 1, 2**32, 0.0, -0.0, 0.5, -0.5,
          1e-300, math.nan, math.inf, -math.inf, 10**400, "", "a", "A", "a" * 32, "a" * 33,
          "A" * 64, "A" * 65, "x-y", "x y", "é", "a\nb", "\x00", "hold", "estop", "release",
          "continue", "resume", "all", b"ab", (), (1, 2), (1, 2, 3), ("rx", 1)]


def _outcome_encode(msg):
    try:
        data = m.encode(msg)
    except EncodeError as err:
        return f"EncodeError: {err}"
    except Exception as err:   # noqa: BLE001 - pinned: which inputs escape as another error
        return f"{type(err).__name__}"
    try:
        back = m.decode(data)
    except DecodeError as err:
        return f"encoded {len(data)} bytes; DecodeError: {err}"
    return f"ok {len(data)} bytes" + ("" if m.encode(back) == data else " (re-encodes differently)")


def _field_variants(msg):
    """(description, message) with one field set to each probe, nested poses/edges/counters too."""
    for f in dataclasses.fields(msg):
        for v in PROBES:
            if isinstance(getattr(msg, f.name), tuple) and not isinstance(v, (tuple, str, bytes)):
                continue   # a list field that is not iterable is a TypeError today (not pinned)
            yield f"{type(msg).__name__}.{f.name}={v!r:.40}", dataclasses.replace(msg, **{f.name: v})
    for name, items in (("poses", "poses"), ("boats", "boats"), ("edges", "edges")):
        seq = getattr(msg, items, None)
        if not seq:
            continue
        first = seq[0]
        for k in range(len(first)):
            for v in PROBES:
                item = first._replace(**{first._fields[k]: v})
                yield (f"{type(msg).__name__}.{name}[0].{first._fields[k]}={v!r:.40}",
                       dataclasses.replace(msg, **{items: (item,) + tuple(seq[1:])}))
        yield f"{type(msg).__name__}.{name}[0]=tuple", dataclasses.replace(msg, **{items: (tuple(first),)})
    if isinstance(msg, m.Telemetry):
        for pair in (("rx",), ("rx", 1, 2), "rx", ("rx", 1), ("tx", 2**32), ("Rx", 1), ("rx", -1)):
            yield f"Telemetry.counters+={pair!r}", dataclasses.replace(msg, counters=msg.counters + (pair,))
    if isinstance(msg, m.SwitchingSetup):
        for t in ((1.0,), (1.0, 2.0, 3.0), 5, (math.nan, 0.0), (0.0, math.inf)):
            yield f"SwitchingSetup.tasks+={t!r}", dataclasses.replace(msg, tasks=msg.tasks + (t,))


def _sized(msg):
    """Lists at their size limits and one past."""
    limits = {m.MocapFrame: ("poses", m.MAX_POSES, m.Pose(1, 0.0, 0.0, 0.0, True)),
              m.AllocationState: ("counts", m.MAX_TASKS, 1),
              m.Telemetry: ("counters", m.MAX_COUNTERS, None),
              m.CtlReply: ("boats", m.MAX_OUTCOMES, m.BoatOutcome("b", "ok", 0.0)),
              m.SwitchingCounts: ("counts", m.MAX_SWITCH_TASKS, 1)}
    if type(msg) in limits:
        field, n, item = limits[type(msg)]
        for k in (n, n + 1):
            items = tuple((f"c{i}", i) for i in range(k)) if item is None else (item,) * k
            yield f"{type(msg).__name__}.{field} x{k}", dataclasses.replace(msg, **{field: items})
    if isinstance(msg, m.SwitchingSetup):
        for k in (m.MAX_SWITCH_TASKS, m.MAX_SWITCH_TASKS + 1):
            yield f"tasks x{k}", dataclasses.replace(msg, tasks=((0.0, 0.0),) * k)
            yield f"edges x{k}", dataclasses.replace(msg, edges=(m.SwitchEdge(0, 1, 0.0, 0.0, 0.0),) * k)
    if isinstance(msg, m.CtlRequest):
        for k in (255, 256):
            yield f"sender {k} bytes", dataclasses.replace(msg, sender="s" * k)
    if isinstance(msg, m.CtlReply):
        for k in (1024, 1025):
            yield f"detail {k} bytes", dataclasses.replace(msg, detail="d" * k)
        yield "detail 2-byte chars", dataclasses.replace(msg, detail="é" * 512)
        yield "detail 2-byte chars past", dataclasses.replace(msg, detail="é" * 513)


def test_encode_edges_golden():
    cases = [("example", _outcome_encode(msg)) for msg in EXAMPLES]
    for msg in EXAMPLES:
        cases += [(d, _outcome_encode(v)) for d, v in _field_variants(msg)]
        cases += [(d, _outcome_encode(v)) for d, v in _sized(msg)]
    cases.append(("not a message", _outcome_encode(object())))
    cases.append(("a Pose alone", _outcome_encode(m.Pose(1, 0.0, 0.0, 0.0, True))))
    check("bus_encode", cases)


def _outcome_decode(data):
    try:
        msg = m.decode(data)
    except DecodeError as err:
        return f"DecodeError: {err}"
    except Exception as err:   # noqa: BLE001 - would be a bug: pinned so a mutant cannot hide it
        return f"{type(err).__name__}"
    again = m.encode(msg)
    return f"ok {type(msg).__name__}" + ("" if again == bytes(data) else f" re-encodes to {again.hex()}")


BYTE_VALUES = (0x00, 0x01, 0x02, 0x7F, 0x80, 0xFE, 0xFF)


def _byte_variants(data):
    yield "whole", data
    for n in range(len(data)):
        yield f"first {n} bytes", data[:n]
    yield "one trailing byte", data + b"\x00"
    for pos in range(len(data)):
        for v in sorted({*BYTE_VALUES, data[pos] ^ 0x20, (data[pos] + 1) & 0xFF, (data[pos] - 1) & 0xFF}):
            if v != data[pos]:
                yield f"byte {pos}={v:#04x}", data[:pos] + bytes([v]) + data[pos + 1:]


def test_decode_edges_golden():
    cases = []
    for msg in EXAMPLES:
        data = m.encode(msg)
        cases += [(f"{type(msg).__name__} {d}", _outcome_decode(v)) for d, v in _byte_variants(data)]
    big = m.encode(m.AllocationState(0.0, (1,) * m.MAX_TASKS))
    cases.append(("allocation at MAX_TASKS", _outcome_decode(big)))
    cases.append(("payload over the limit", _outcome_decode(bytes(m.MAX_MESSAGE_BYTES + 1))))
    cases.append(("payload at the limit", _outcome_decode(b"FB\x01\x02" + bytes(m.MAX_MESSAGE_BYTES - 4))))
    cases.append(("a str", _outcome_decode("FB")))
    cases.append(("memoryview of u16", _outcome_decode(memoryview(m.encode(EXAMPLES[6])[:12]).cast("H"))))
    for n in (m.MAX_POSES, m.MAX_POSES + 1):
        head = b"FB\x01\x01" + bytes(8) + bytes(4) + n.to_bytes(2, "little")
        cases.append((f"frame announcing {n} poses, none present", _outcome_decode(head)))
        cases.append((f"frame with {n} zero poses", _outcome_decode(head + bytes(29 * n))))
    for n in (m.MAX_COUNTERS, m.MAX_COUNTERS + 1):
        head = m.encode(m.Telemetry(0.0, "s", -1, 0, ()))[:-1] + bytes([n])
        body = b"".join(bytes([2]) + f"{i:02d}".encode() + bytes(4) for i in range(n))
        cases.append((f"telemetry with {n} counters", _outcome_decode(head + body)))
    dup = m.encode(m.Telemetry(0.0, "s", -1, 0, (("a", 1), ("b", 2))))
    cases.append(("duplicate counters", _outcome_decode(dup.replace(b"\x01b", b"\x01a"))))
    check("bus_decode", cases)


def test_telemetry_counter_lookup():
    t = m.Telemetry(4.0, "circling", 2, 9, (("rx", 10), ("crc_errors", 0)))
    assert t.counter("rx") == 10
    assert t.counter("crc_errors", 5) == 0
    assert t.counter("tx") is None
    assert t.counter("tx", 7) == 7


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda x: type(x).__name__)
def test_examples_round_trip_exactly(msg):
    assert m.decode(m.encode(msg)) == msg


def test_doubles_set_to_nan_and_infinity_anywhere_golden():
    cases = []
    for msg in EXAMPLES:
        data = m.encode(msg)
        for k in range(4, len(data) - 7):
            for name, v in (("nan", math.nan), ("inf", math.inf), ("-inf", -math.inf)):
                bad = data[:k] + struct.pack("<d", v) + data[k + 8:]
                cases.append((f"{type(msg).__name__} {name} at {k}", _outcome_decode(bad)))
    check("bus_decode_nonfinite", cases)


class _Body(enum.IntEnum):
    BOAT = 3


class _TaggedPose(m.Pose):
    """A Pose subclass: not the fast path's exact type."""


def test_poses_off_the_fast_path_encode_the_same():
    # an int subclass for the id, a Pose subclass: the checked path must give the fast path's bytes
    plain = m.MocapFrame(1.0, 2, (m.Pose(3, 0.5, -0.25, 1.0, True), m.Pose(-4, 2.0, 0.0, -1.0, False)))
    typed = m.MocapFrame(1.0, 2, (m.Pose(_Body.BOAT, 0.5, -0.25, 1.0, True),
                                  _TaggedPose(-4, 2.0, 0.0, -1.0, False)))
    assert m.encode(typed) == m.encode(plain)
    assert m.decode(m.encode(typed)) == plain


def test_list_items_one_past_their_range_and_a_task_of_minus_two():
    # the probes set whole lists: one count of 65536 inside a list, a counters field that is
    # no sequence, and a decoded task of -2 (two bytes changed from -1) are checked here
    for msg in (m.AllocationState(3.25, (1, 65536)), m.SwitchingCounts(20.0, 65535, 17, True, True, (2, 65536))):
        with pytest.raises(EncodeError, match=r"^counts\[1\]: 65536 outside \[0, 65535\]$"):
            m.encode(msg)
    with pytest.raises(EncodeError, match=r"^counters: None is not a sequence of items$"):
        m.encode(m.Telemetry(4.0, "circling", 2, 9, None))
    data = m.encode(m.Telemetry(4.0, "circling", -1, 9, ()))
    assert m.decode(data).task == -1 and data.count(b"\xff\xff") == 1
    with pytest.raises(DecodeError) as err:
        m.decode(data.replace(b"\xff\xff", b"\xfe\xff"))
    assert str(err.value) == "telemetry: task -2 < -1"
