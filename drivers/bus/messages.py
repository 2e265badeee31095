"""Versioned wire schema of the Flotilla bus messages.

Every payload is ``header + body``, little-endian, fixed-width fields:

    header  magic  2 bytes  b"FB"
            version u8      SCHEMA_VERSION (1)
            type    u8      MessageType

Body per type (``f64`` IEEE double, ``str`` = u8 length + ASCII bytes):

    MOCAP_FRAME (1)       t_s f64, frame_number u32, n u16,
                          n x (body_id i32, x_m f64, y_m f64, yaw_rad f64, valid u8)
    ALLOCATION_STATE (2)  t_s f64, n u16, n x count u16
    COMMAND (3)           seq u32, task u16, x_m f64, y_m f64, radius_m f64
    TELEMETRY (4)         t_s f64, state str, task i16 (-1 = none), last_seq u32,
                          n u8, n x (name str, value u32)
    CTL_REQUEST (5)       request_id u32, action str, target str, sender text8,
                          pid u32, sent_unix_s f64, timeout_s f64
    CTL_REPLY (6)         request_id u32, status str, t_s f64, detail text16,
                          n u8, n x (boat str, outcome str, after_s f64)

``str`` is a label ``[a-z0-9_]{1,32}`` except ``target`` and ``boat``, which
are bus names ``[A-Za-z0-9_-]{1,64}`` (a boat or ``all``); ``text8`` / ``text16``
are a u8 / u16 byte length + UTF-8, one line (no control characters), at most
255 / 1024 bytes. Types 5 and 6 were added without a version change: no
existing layout changed, and a reader of version 1 that predates them refuses
them as an unknown type.

    HEARTBEAT (7)         t_s f64, seq u32, ready u8 (0 or 1)
    ORDER (8)             seq u32, kind str (hold, continue, resume, estop)

Types 7 and 8 (the daemon's components) were added the same way.

    OPERATOR_ORDER (9)    action_id u32, t_s f64, kind str (hold, estop, release),
                          target name (a boat or ``all``)
    OPERATOR_OUTCOME (10) action_id u32, t_s f64, boat name, outcome str
    SWITCHING_SETUP (11)  config u8 (1..255), seed u32, clockwise u8 (0 or 1),
                          radius_m f64 (> 0), n u8, n x (x_m f64, y_m f64),
                          e u8, e x (i u8, j u8, k_ji f64, k_ij f64, beta f64)
    SWITCHING_COUNTS (12) t_s f64, epoch u16, config u8 (1..255), flags u8
                          (1 enabled, 2 settled only; no other bit), n u8, n x count u16
    SWITCH_REPORT (13)    t_s f64, time_boot_ms u32, switches u16, epoch u16, src u8, dst u8

Types 9 and 10 (operator actions to the radio bridges and their outcomes per
boat) and 11 to 13 (onboard switching between the allocation and the radio
bridges) were added the same way.

Why binary and not JSON: the mocap frame is the hot message (120 Hz, every
boat); a 16-boat frame is 18 + 16 * 29 = 482 bytes here against 1.5-2 kB as
JSON (full-precision doubles), decoding is a few ``struct`` calls with exact length checks, and the
schema is pinned by this docstring rather than by whatever keys a producer
happens to write. Doubles (not float32) so that what is sent is exactly what
is received. Times ``t_s`` are seconds of the publisher's clock.

Decoding is total: any bytes either give a message or raise
:class:`DecodeError` (bad magic, unknown version, unknown type, truncation,
trailing bytes, out-of-range or non-finite values). A new incompatible layout
gets a new SCHEMA_VERSION; old readers then reject it with a clear error
instead of misreading it.
"""

import enum
import math
import re
import struct
from dataclasses import dataclass
from math import isfinite
from typing import NamedTuple

from .errors import DecodeError, EncodeError
from .keys import NAME_PATTERN

MAGIC = b"FB"
SCHEMA_VERSION = 1
MAX_MESSAGE_BYTES = 65536
MAX_POSES = 1024
MAX_TASKS = 1024
MAX_COUNTERS = 32
MAX_SENDER_BYTES = 255
MAX_DETAIL_BYTES = 1024
MAX_OUTCOMES = 255
_LABEL = re.compile(r"[a-z0-9_]{1,32}")
_NAME = NAME_PATTERN

_HEADER = struct.Struct("<2sBB")
_FRAME_HEAD = struct.Struct("<dIH")
_POSE = struct.Struct("<idddB")
_ALLOC_HEAD = struct.Struct("<dH")
_COMMAND = struct.Struct("<IHddd")
_HEARTBEAT = struct.Struct("<dIB")
_U8 = struct.Struct("<B")
_U16 = struct.Struct("<H")
_I16 = struct.Struct("<h")
_U32 = struct.Struct("<I")
_F64 = struct.Struct("<d")
_CTL_TAIL = struct.Struct("<Idd")
_ID_TIME = struct.Struct("<Id")
_SETUP_HEAD = struct.Struct("<BIBd")
_XY = struct.Struct("<dd")
_EDGE = struct.Struct("<BBddd")
_COUNTS_HEAD = struct.Struct("<dHBB")
_REPORT = struct.Struct("<dIHHBB")
COUNTS_FLAG_ENABLED = 1
COUNTS_FLAG_SETTLED_ONLY = 2
MAX_SWITCH_TASKS = 255
MAX_SWITCH_EDGES = 255


class MessageType(enum.IntEnum):
    MOCAP_FRAME = 1
    ALLOCATION_STATE = 2
    COMMAND = 3
    TELEMETRY = 4
    CTL_REQUEST = 5
    CTL_REPLY = 6
    HEARTBEAT = 7
    ORDER = 8
    OPERATOR_ORDER = 9
    OPERATOR_OUTCOME = 10
    SWITCHING_SETUP = 11
    SWITCHING_COUNTS = 12
    SWITCH_REPORT = 13


class Pose(NamedTuple):
    """One rigid body in the tank frame: metres, radians CCW from +x.

    A NamedTuple rather than a dataclass: a frame carries one per boat at
    120 Hz, and tuples are several times cheaper to build.
    """

    body_id: int      # Motive rigid-body id (int32)
    x_m: float
    y_m: float
    yaw_rad: float
    valid: bool       # tracked in this frame


@dataclass(frozen=True)
class MocapFrame:
    t_s: float              # capture time, seconds
    frame_number: int       # Motive frame number (uint32)
    poses: tuple = ()       # of Pose


@dataclass(frozen=True)
class AllocationState:
    t_s: float
    counts: tuple           # robots per task, task order (uint16 each)


@dataclass(frozen=True)
class Command:
    """Go to task ``task`` at (x_m, y_m) and circle it at ``radius_m``."""

    seq: int                # uint32, increases per boat
    task: int               # task index (uint16)
    x_m: float
    y_m: float
    radius_m: float         # > 0


@dataclass(frozen=True)
class Telemetry:
    t_s: float
    state: str              # short label, [a-z0-9_]{1,32}, e.g. "circling"
    task: int               # current task index, -1 when none
    last_seq: int           # seq of the last command the boat accepted (uint32)
    counters: tuple = ()    # of (label, uint32) pairs, e.g. (("rx", 12), ("crc_errors", 0))

    def counter(self, name, default=None):
        return dict(self.counters).get(name, default)


@dataclass(frozen=True)
class CtlRequest:
    """An operator's request to the daemon (``flotilla ctl``, the dashboard): who, what, when."""

    request_id: int         # uint32, chosen by the sender; every reply carries it
    action: str             # label: pause, resume, hold, estop, release (the daemon checks)
    target: str             # a boat name or "all" ([A-Za-z0-9_-]{1,64})
    sender: str             # who: "user@host", one line of UTF-8, 1..255 bytes
    pid: int                # uint32, the sender's process id
    sent_unix_s: float      # when, on the sender's clock (Unix seconds)
    timeout_s: float        # how long the sender waits for the last reply, seconds (> 0)


class BoatOutcome(NamedTuple):
    """What became of one boat of an action: ``outcome`` label, ``after_s`` seconds after it was applied."""

    boat: str               # [A-Za-z0-9_-]{1,64}
    outcome: str            # label: confirmed, held, released, denied, failed, timeout ...
    after_s: float


@dataclass(frozen=True)
class CtlReply:
    """The daemon's answer to a CtlRequest; ``status`` accepted means a final reply follows."""

    request_id: int         # uint32, the request's
    status: str             # label: accepted, done, incomplete, refused
    t_s: float              # the daemon's clock when it answered, seconds
    detail: str = ""        # one line of UTF-8, at most 1024 bytes
    boats: tuple = ()       # of BoatOutcome


@dataclass(frozen=True)
class Heartbeat:
    """A component's sign of life, several times a second (its node is in the key)."""

    t_s: float              # the publisher's clock, seconds
    seq: int                # uint32, +1 per heartbeat
    ready: bool = False     # the component's own readiness (the radio bridge: its fleet checks)


ORDER_KINDS = ("hold", "continue", "resume", "estop")


@dataclass(frozen=True)
class Order:
    """A command without a destination for one boat: hold (motors off, task kept),
    continue, resume (clear an e-stop) or estop."""

    seq: int                # uint32, the same counter as the boat's Command seq
    kind: str               # one of ORDER_KINDS


OPERATOR_ORDER_KINDS = ("hold", "estop", "release")


@dataclass(frozen=True)
class OperatorOrder:
    """An operator action for the radio bridges (from the operator desk): each bridge
    takes it for its own boats, ``target`` one boat's name or ``all``."""

    action_id: int          # uint32, the desk's; every outcome carries it
    t_s: float              # the desk's clock when it applied the action, seconds
    kind: str               # one of OPERATOR_ORDER_KINDS
    target: str             # a boat name or "all"


@dataclass(frozen=True)
class OperatorOutcome:
    """What became of one boat of an OperatorOrder, as its radio bridge saw it."""

    action_id: int          # uint32, the order's
    t_s: float              # the radio bridge's clock, seconds
    boat: str               # [A-Za-z0-9_-]{1,64}
    outcome: str            # label: held, confirmed, released, denied, failed, superseded ...


class SwitchEdge(NamedTuple):
    """One undirected edge of the onboard switching table: gains in 1/s, beta in 1/(s*robot)."""

    i: int                  # task index (u8)
    j: int
    k_ji: float             # K[j, i]: rate i -> j
    k_ij: float             # K[i, j]: rate j -> i
    beta: float


@dataclass(frozen=True)
class SwitchingSetup:
    """The onboard switching configuration the radio bridges broadcast to their boats."""

    config: int             # 1..255, every counts message of this configuration carries it
    seed: int               # uint32, the boats' generators
    clockwise: bool
    radius_m: float         # circle radius, > 0
    tasks: tuple = ()       # of (x_m, y_m) task centres, tank frame
    edges: tuple = ()       # of SwitchEdge


@dataclass(frozen=True)
class SwitchingCounts:
    """The live counts X for the boats to draw their own switches on (FLOTILLA_COUNTS)."""

    t_s: float              # the allocation's clock, seconds
    epoch: int              # uint16, + 1 on every change of X
    config: int             # 1..255, the SwitchingSetup's
    enabled: bool           # switching on (clear while paused and after the end)
    settled_only: bool      # transit-aware: a boat in transit does not draw
    counts: tuple = ()      # robots per task, task order (uint16 each)


@dataclass(frozen=True)
class SwitchReport:
    """A boat's report of a switch it drew itself (FLOTILLA_SWITCH), as its radio bridge heard it."""

    t_s: float              # the radio bridge's clock when heard, seconds
    time_boot_ms: int       # uint32, the boat's clock at the switch
    switches: int           # uint16, the boat's switch counter since boot
    epoch: int              # uint16, of the counts it drew on
    src: int                # u8, task left
    dst: int                # u8, task it goes to


_TYPE_OF = {MocapFrame: MessageType.MOCAP_FRAME, AllocationState: MessageType.ALLOCATION_STATE,
            Command: MessageType.COMMAND, Telemetry: MessageType.TELEMETRY,
            CtlRequest: MessageType.CTL_REQUEST, CtlReply: MessageType.CTL_REPLY,
            Heartbeat: MessageType.HEARTBEAT, Order: MessageType.ORDER,
            OperatorOrder: MessageType.OPERATOR_ORDER, OperatorOutcome: MessageType.OPERATOR_OUTCOME,
            SwitchingSetup: MessageType.SWITCHING_SETUP, SwitchingCounts: MessageType.SWITCHING_COUNTS,
            SwitchReport: MessageType.SWITCH_REPORT}


# ---------------------------------------------------------------- encoding

def _finite(value, field):
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise EncodeError(f"{field}: {value!r} is not a number") from None
    if not math.isfinite(v):
        raise EncodeError(f"{field}: {value!r} is not finite")
    return v


def _uint(value, bits, field, low=0):
    if isinstance(value, bool) or not isinstance(value, int):
        raise EncodeError(f"{field}: {value!r} is not an integer")
    high = (1 << bits) - 1 if low == 0 else (1 << (bits - 1)) - 1
    if not low <= value <= high:
        raise EncodeError(f"{field}: {value} outside [{low}, {high}]")
    return value


def _label(value, field):
    if not isinstance(value, str) or not _LABEL.fullmatch(value):
        raise EncodeError(f"{field}: {value!r} is not a label ([a-z0-9_]{{1,32}})")
    raw = value.encode("ascii")
    return _U8.pack(len(raw)) + raw


def _name(value, field):
    if not isinstance(value, str) or not _NAME.fullmatch(value):
        raise EncodeError(f"{field}: {value!r} is not a bus name ([A-Za-z0-9_-]{{1,64}})")
    return _U8.pack(len(value)) + value.encode("ascii")


def _text(value, field, size, low, high):
    if not isinstance(value, str) or not value.isprintable():
        raise EncodeError(f"{field}: {value!r} is not one line of text")
    raw = value.encode("utf-8")
    if not low <= len(raw) <= high:
        raise EncodeError(f"{field}: {len(raw)} bytes of UTF-8, allowed {low}..{high}")
    return size.pack(len(raw)) + raw


def _seq(value, field):
    """A list field as a tuple; a value that is no sequence (None, a number) is an
    EncodeError naming the field, not a TypeError from deep inside."""
    try:
        return tuple(value)
    except TypeError:
        raise EncodeError(f"{field}: {value!r} is not a sequence of items") from None


def _pack_poses(poses):
    # Fast path for well-formed poses; anything odd goes through the checks that name it.
    try:
        out = []
        for p in poses:
            if type(p) is not Pose or type(p.body_id) is not int \
                    or not (isfinite(p.x_m) and isfinite(p.y_m) and isfinite(p.yaw_rad)):
                raise ValueError
            out.append(_POSE.pack(p.body_id, p.x_m, p.y_m, p.yaw_rad, 1 if p.valid else 0))
        return b"".join(out)
    except (ValueError, TypeError, OverflowError, struct.error):
        pass
    out = []
    for i, p in enumerate(poses):
        if not isinstance(p, Pose):
            raise EncodeError(f"poses[{i}]: not a Pose")
        out.append(_POSE.pack(_uint(p.body_id, 32, f"poses[{i}].body_id", low=-(1 << 31)),
                              _finite(p.x_m, f"poses[{i}].x_m"),
                              _finite(p.y_m, f"poses[{i}].y_m"),
                              _finite(p.yaw_rad, f"poses[{i}].yaw_rad"),
                              1 if p.valid else 0))
    return b"".join(out)


def encode(msg):
    """The wire bytes of ``msg`` (one of the message dataclasses); EncodeError if unrepresentable."""
    mtype = _TYPE_OF.get(type(msg))
    if mtype is None:
        raise EncodeError(f"not a bus message: {type(msg).__name__}")
    parts = [_HEADER.pack(MAGIC, SCHEMA_VERSION, mtype)]
    if mtype is MessageType.MOCAP_FRAME:
        poses = _seq(msg.poses, "poses")
        if len(poses) > MAX_POSES:
            raise EncodeError(f"poses: {len(poses)} poses, at most {MAX_POSES}")
        parts.append(_FRAME_HEAD.pack(_finite(msg.t_s, "t_s"),
                                      _uint(msg.frame_number, 32, "frame_number"), len(poses)))
        parts.append(_pack_poses(poses))
    elif mtype is MessageType.ALLOCATION_STATE:
        counts = _seq(msg.counts, "counts")
        if len(counts) > MAX_TASKS:
            raise EncodeError(f"counts: {len(counts)} tasks, at most {MAX_TASKS}")
        parts.append(_ALLOC_HEAD.pack(_finite(msg.t_s, "t_s"), len(counts)))
        parts.extend(_U16.pack(_uint(c, 16, f"counts[{i}]")) for i, c in enumerate(counts))
    elif mtype is MessageType.COMMAND:
        radius = _finite(msg.radius_m, "radius_m")
        if radius <= 0:
            raise EncodeError(f"radius_m: {radius} is not > 0")
        parts.append(_COMMAND.pack(_uint(msg.seq, 32, "seq"), _uint(msg.task, 16, "task"),
                                   _finite(msg.x_m, "x_m"), _finite(msg.y_m, "y_m"), radius))
    elif mtype is MessageType.CTL_REQUEST:
        timeout = _finite(msg.timeout_s, "timeout_s")
        if timeout <= 0:
            raise EncodeError(f"timeout_s: {timeout} is not > 0")
        parts += [_U32.pack(_uint(msg.request_id, 32, "request_id")), _label(msg.action, "action"),
                  _name(msg.target, "target"), _text(msg.sender, "sender", _U8, 1, MAX_SENDER_BYTES),
                  _CTL_TAIL.pack(_uint(msg.pid, 32, "pid"), _finite(msg.sent_unix_s, "sent_unix_s"),
                                 timeout)]
    elif mtype is MessageType.CTL_REPLY:
        boats = _seq(msg.boats, "boats")
        if len(boats) > MAX_OUTCOMES:
            raise EncodeError(f"boats: {len(boats)} outcomes, at most {MAX_OUTCOMES}")
        parts += [_U32.pack(_uint(msg.request_id, 32, "request_id")), _label(msg.status, "status"),
                  _F64.pack(_finite(msg.t_s, "t_s")), _text(msg.detail, "detail", _U16, 0, MAX_DETAIL_BYTES),
                  _U8.pack(len(boats))]
        for i, b in enumerate(boats):
            if not isinstance(b, BoatOutcome):
                raise EncodeError(f"boats[{i}]: not a BoatOutcome")
            parts += [_name(b.boat, f"boats[{i}].boat"), _label(b.outcome, f"boats[{i}].outcome"),
                      _F64.pack(_finite(b.after_s, f"boats[{i}].after_s"))]
    elif mtype is MessageType.HEARTBEAT:
        if not isinstance(msg.ready, bool):
            raise EncodeError(f"ready: {msg.ready!r} is not a bool")
        parts.append(_HEARTBEAT.pack(_finite(msg.t_s, "t_s"), _uint(msg.seq, 32, "seq"),
                                     1 if msg.ready else 0))
    elif mtype is MessageType.ORDER:
        if msg.kind not in ORDER_KINDS:
            raise EncodeError(f"kind: {msg.kind!r} is not one of {', '.join(ORDER_KINDS)}")
        parts.append(_U32.pack(_uint(msg.seq, 32, "seq")))
        parts.append(_label(msg.kind, "kind"))
    elif mtype is MessageType.OPERATOR_ORDER:
        if msg.kind not in OPERATOR_ORDER_KINDS:
            raise EncodeError(f"kind: {msg.kind!r} is not one of {', '.join(OPERATOR_ORDER_KINDS)}")
        parts += [_ID_TIME.pack(_uint(msg.action_id, 32, "action_id"), _finite(msg.t_s, "t_s")),
                  _label(msg.kind, "kind"), _name(msg.target, "target")]
    elif mtype is MessageType.OPERATOR_OUTCOME:
        parts += [_ID_TIME.pack(_uint(msg.action_id, 32, "action_id"), _finite(msg.t_s, "t_s")),
                  _name(msg.boat, "boat"), _label(msg.outcome, "outcome")]
    elif mtype is MessageType.SWITCHING_SETUP:
        parts += _encode_setup(msg)
    elif mtype is MessageType.SWITCHING_COUNTS:
        counts = _seq(msg.counts, "counts")
        if len(counts) > MAX_SWITCH_TASKS:
            raise EncodeError(f"counts: {len(counts)} tasks, at most {MAX_SWITCH_TASKS}")
        for f in ("enabled", "settled_only"):
            if not isinstance(getattr(msg, f), bool):
                raise EncodeError(f"{f}: {getattr(msg, f)!r} is not a bool")
        flags = (COUNTS_FLAG_ENABLED if msg.enabled else 0) | \
            (COUNTS_FLAG_SETTLED_ONLY if msg.settled_only else 0)
        parts.append(_COUNTS_HEAD.pack(_finite(msg.t_s, "t_s"), _uint(msg.epoch, 16, "epoch"),
                                       _config(msg.config), flags))
        parts.append(_U8.pack(len(counts)))
        parts.extend(_U16.pack(_uint(c, 16, f"counts[{i}]")) for i, c in enumerate(counts))
    elif mtype is MessageType.SWITCH_REPORT:
        parts.append(_REPORT.pack(_finite(msg.t_s, "t_s"), _uint(msg.time_boot_ms, 32, "time_boot_ms"),
                                  _uint(msg.switches, 16, "switches"), _uint(msg.epoch, 16, "epoch"),
                                  _uint(msg.src, 8, "src"), _uint(msg.dst, 8, "dst")))
    else:
        counters = _seq(msg.counters, "counters")
        if len(counters) > MAX_COUNTERS:
            raise EncodeError(f"counters: {len(counters)} counters, at most {MAX_COUNTERS}")
        parts.append(_F64.pack(_finite(msg.t_s, "t_s")))
        parts.append(_label(msg.state, "state"))
        parts.append(_I16.pack(_uint(msg.task, 16, "task", low=-1)))
        parts.append(_U32.pack(_uint(msg.last_seq, 32, "last_seq")))
        parts.append(_U8.pack(len(counters)))
        names = set()
        for i, pair in enumerate(counters):
            try:
                name, value = pair
            except (TypeError, ValueError):
                raise EncodeError(f"counters[{i}]: not a (label, value) pair") from None
            if name in names:
                raise EncodeError(f"counters[{i}]: duplicate label {name!r}")
            names.add(name)
            parts.append(_label(name, f"counters[{i}].name"))
            parts.append(_U32.pack(_uint(value, 32, f"counters[{i}].value")))
    return b"".join(parts)


def _config(value):
    _uint(value, 8, "config")
    if value == 0:
        raise EncodeError("config: 0 outside [1, 255]")
    return value


def _encode_setup(msg):
    if not isinstance(msg.clockwise, bool):
        raise EncodeError(f"clockwise: {msg.clockwise!r} is not a bool")
    radius = _finite(msg.radius_m, "radius_m")
    if radius <= 0:
        raise EncodeError(f"radius_m: {radius} is not > 0")
    tasks, edges = _seq(msg.tasks, "tasks"), _seq(msg.edges, "edges")
    if len(tasks) > MAX_SWITCH_TASKS:
        raise EncodeError(f"tasks: {len(tasks)} tasks, at most {MAX_SWITCH_TASKS}")
    if len(edges) > MAX_SWITCH_EDGES:
        raise EncodeError(f"edges: {len(edges)} edges, at most {MAX_SWITCH_EDGES}")
    parts = [_SETUP_HEAD.pack(_config(msg.config), _uint(msg.seed, 32, "seed"),
                              1 if msg.clockwise else 0, radius), _U8.pack(len(tasks))]
    for k, t in enumerate(tasks):
        try:
            x, y = t
        except (TypeError, ValueError):
            raise EncodeError(f"tasks[{k}]: not an (x_m, y_m) pair") from None
        parts.append(_XY.pack(_finite(x, f"tasks[{k}].x_m"), _finite(y, f"tasks[{k}].y_m")))
    parts.append(_U8.pack(len(edges)))
    for k, e in enumerate(edges):
        if not isinstance(e, SwitchEdge):
            raise EncodeError(f"edges[{k}]: not a SwitchEdge")
        parts.append(_EDGE.pack(_uint(e.i, 8, f"edges[{k}].i"), _uint(e.j, 8, f"edges[{k}].j"),
                                *(_finite(getattr(e, f), f"edges[{k}].{f}")
                                  for f in ("k_ji", "k_ij", "beta"))))
    return parts


# ---------------------------------------------------------------- decoding

class _Reader:
    """Bounds-checked cursor over a payload; every failure is a DecodeError."""

    def __init__(self, data, what):
        self.data = data
        self.pos = 0
        self.what = what

    def take(self, st, field):
        end = self.pos + st.size
        if end > len(self.data):
            raise DecodeError(f"{self.what}: truncated at {field} "
                              f"(needs {end} bytes, has {len(self.data)})")
        values = st.unpack_from(self.data, self.pos)
        self.pos = end
        return values

    def f64(self, field):
        (v,) = self.take(_F64, field)
        return _check_finite(v, self.what, field)

    def label(self, field):
        (n,) = self.take(_U8, field)
        end = self.pos + n
        if end > len(self.data):
            raise DecodeError(f"{self.what}: truncated in {field}")
        raw = bytes(self.data[self.pos:end])
        self.pos = end
        try:
            text = raw.decode("ascii")
        except UnicodeDecodeError:
            text = None
        if text is None or not _LABEL.fullmatch(text):
            raise DecodeError(f"{self.what}: {field} {raw!r} is not a label")
        return text

    def name(self, field):
        (n,) = self.take(_U8, field)
        raw = self.raw(n, field)
        text = raw.decode("ascii", "replace")
        if not _NAME.fullmatch(text):
            raise DecodeError(f"{self.what}: {field} {raw!r} is not a bus name")
        return text

    def text(self, size, field, low, high):
        (n,) = self.take(size, field)
        if not low <= n <= high:
            raise DecodeError(f"{self.what}: {field} of {n} bytes, allowed {low}..{high}")
        raw = self.raw(n, field)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise DecodeError(f"{self.what}: {field} is not UTF-8") from None
        if not text.isprintable():
            raise DecodeError(f"{self.what}: {field} is not one line of text")
        return text

    def raw(self, n, field):
        end = self.pos + n
        if end > len(self.data):
            raise DecodeError(f"{self.what}: truncated in {field}")
        raw = bytes(self.data[self.pos:end])
        self.pos = end
        return raw

    def finish(self):
        if self.pos != len(self.data):
            raise DecodeError(f"{self.what}: {len(self.data) - self.pos} trailing bytes")


def _check_finite(v, what, field):
    if not math.isfinite(v):
        raise DecodeError(f"{what}: {field} is not finite")
    return v


def decode(data):
    """The message in ``data`` (bytes-like); DecodeError for anything else."""
    try:
        data = memoryview(data).cast("B")
    except TypeError:
        raise DecodeError(f"payload is {type(data).__name__}, not bytes") from None
    if len(data) > MAX_MESSAGE_BYTES:
        raise DecodeError(f"payload of {len(data)} bytes exceeds {MAX_MESSAGE_BYTES}")
    r = _Reader(data, "message")
    magic, version, mtype = r.take(_HEADER, "header")
    if magic != MAGIC:
        raise DecodeError(f"bad magic {bytes(magic)!r}, expected {MAGIC!r}: not a Flotilla bus message")
    if version != SCHEMA_VERSION:
        raise DecodeError(f"unknown schema version {version} (this build reads {SCHEMA_VERSION})")
    try:
        mtype = MessageType(mtype)
    except ValueError:
        raise DecodeError(f"unknown message type {mtype}") from None
    r.what = mtype.name.lower()
    if mtype is MessageType.MOCAP_FRAME:
        t_s, frame_number, n = r.take(_FRAME_HEAD, "frame header")
        _check_finite(t_s, r.what, "t_s")
        if n > MAX_POSES:
            raise DecodeError(f"{r.what}: {n} poses, at most {MAX_POSES}")
        end = r.pos + n * _POSE.size
        if end > len(data):
            raise DecodeError(f"{r.what}: truncated in poses ({n} announced, "
                              f"{(len(data) - r.pos) // _POSE.size} present)")
        poses = []
        for i, (body_id, x, y, yaw, valid) in enumerate(_POSE.iter_unpack(data[r.pos:end])):
            if not (isfinite(x) and isfinite(y) and isfinite(yaw)):
                bad = next(f for f, v in (("x_m", x), ("y_m", y), ("yaw_rad", yaw))
                           if not isfinite(v))
                raise DecodeError(f"{r.what}: poses[{i}].{bad} is not finite")
            if valid > 1:
                raise DecodeError(f"{r.what}: poses[{i}].valid is {valid}, not 0 or 1")
            poses.append(Pose(body_id, x, y, yaw, valid == 1))
        r.pos = end
        msg = MocapFrame(t_s, frame_number, tuple(poses))
    elif mtype is MessageType.ALLOCATION_STATE:
        t_s, n = r.take(_ALLOC_HEAD, "header")
        _check_finite(t_s, r.what, "t_s")
        if n > MAX_TASKS:
            raise DecodeError(f"{r.what}: {n} tasks, at most {MAX_TASKS}")
        counts = tuple(r.take(_U16, f"counts[{i}]")[0] for i in range(n))
        msg = AllocationState(t_s, counts)
    elif mtype is MessageType.COMMAND:
        seq, task, x, y, radius = r.take(_COMMAND, "body")
        for field, v in (("x_m", x), ("y_m", y), ("radius_m", radius)):
            _check_finite(v, r.what, field)
        if radius <= 0:
            raise DecodeError(f"{r.what}: radius_m {radius} is not > 0")
        msg = Command(seq, task, x, y, radius)
    elif mtype is MessageType.CTL_REQUEST:
        (request_id,) = r.take(_U32, "request_id")
        action, target = r.label("action"), r.name("target")
        sender = r.text(_U8, "sender", 1, MAX_SENDER_BYTES)
        pid, sent, timeout = r.take(_CTL_TAIL, "pid, sent_unix_s, timeout_s")
        _check_finite(sent, r.what, "sent_unix_s")
        if not (math.isfinite(timeout) and timeout > 0):
            raise DecodeError(f"{r.what}: timeout_s {timeout} is not a finite number > 0")
        msg = CtlRequest(request_id, action, target, sender, pid, sent, timeout)
    elif mtype is MessageType.CTL_REPLY:
        (request_id,) = r.take(_U32, "request_id")
        status, t_s = r.label("status"), r.f64("t_s")
        detail = r.text(_U16, "detail", 0, MAX_DETAIL_BYTES)
        (n,) = r.take(_U8, "outcome count")
        boats = tuple(BoatOutcome(r.name(f"boats[{i}].boat"), r.label(f"boats[{i}].outcome"),
                                  r.f64(f"boats[{i}].after_s")) for i in range(n))
        msg = CtlReply(request_id, status, t_s, detail, boats)
    elif mtype is MessageType.HEARTBEAT:
        t_s, seq, ready = r.take(_HEARTBEAT, "body")
        _check_finite(t_s, r.what, "t_s")
        if ready > 1:
            raise DecodeError(f"{r.what}: ready is {ready}, not 0 or 1")
        msg = Heartbeat(t_s, seq, ready == 1)
    elif mtype is MessageType.ORDER:
        (seq,) = r.take(_U32, "seq")
        kind = r.label("kind")
        if kind not in ORDER_KINDS:
            raise DecodeError(f"{r.what}: kind {kind!r} is not one of {', '.join(ORDER_KINDS)}")
        msg = Order(seq, kind)
    elif mtype in (MessageType.OPERATOR_ORDER, MessageType.OPERATOR_OUTCOME):
        action_id, t_s = r.take(_ID_TIME, "action_id, t_s")
        _check_finite(t_s, r.what, "t_s")
        if mtype is MessageType.OPERATOR_ORDER:
            kind, target = r.label("kind"), r.name("target")
            if kind not in OPERATOR_ORDER_KINDS:
                raise DecodeError(f"{r.what}: kind {kind!r} is not one of "
                                  f"{', '.join(OPERATOR_ORDER_KINDS)}")
            msg = OperatorOrder(action_id, t_s, kind, target)
        else:
            msg = OperatorOutcome(action_id, t_s, r.name("boat"), r.label("outcome"))
    elif mtype is MessageType.SWITCHING_SETUP:
        config, seed, clockwise, radius = r.take(_SETUP_HEAD, "header")
        if config == 0:
            raise DecodeError(f"{r.what}: config 0 is not in 1..255")
        if clockwise > 1:
            raise DecodeError(f"{r.what}: clockwise is {clockwise}, not 0 or 1")
        if not (math.isfinite(radius) and radius > 0):
            raise DecodeError(f"{r.what}: radius_m {radius} is not a finite number > 0")
        (n,) = r.take(_U8, "task count")
        tasks = []
        for k in range(n):
            x, y = r.take(_XY, f"tasks[{k}]")
            _check_finite(x, r.what, f"tasks[{k}].x_m")
            _check_finite(y, r.what, f"tasks[{k}].y_m")
            tasks.append((x, y))
        (e,) = r.take(_U8, "edge count")
        edges = []
        for k in range(e):
            i, j, k_ji, k_ij, beta = r.take(_EDGE, f"edges[{k}]")
            for f, v in (("k_ji", k_ji), ("k_ij", k_ij), ("beta", beta)):
                _check_finite(v, r.what, f"edges[{k}].{f}")
            edges.append(SwitchEdge(i, j, k_ji, k_ij, beta))
        msg = SwitchingSetup(config, seed, clockwise == 1, radius, tuple(tasks), tuple(edges))
    elif mtype is MessageType.SWITCHING_COUNTS:
        t_s, epoch, config, flags = r.take(_COUNTS_HEAD, "header")
        _check_finite(t_s, r.what, "t_s")
        if config == 0:
            raise DecodeError(f"{r.what}: config 0 is not in 1..255")
        if flags & ~(COUNTS_FLAG_ENABLED | COUNTS_FLAG_SETTLED_ONLY):
            raise DecodeError(f"{r.what}: flags {flags:#04x} has bits other than enabled, settled only")
        (n,) = r.take(_U8, "task count")
        counts = tuple(r.take(_U16, f"counts[{i}]")[0] for i in range(n))
        msg = SwitchingCounts(t_s, epoch, config, bool(flags & COUNTS_FLAG_ENABLED),
                              bool(flags & COUNTS_FLAG_SETTLED_ONLY), counts)
    elif mtype is MessageType.SWITCH_REPORT:
        t_s, boot_ms, switches, epoch, src, dst = r.take(_REPORT, "body")
        _check_finite(t_s, r.what, "t_s")
        msg = SwitchReport(t_s, boot_ms, switches, epoch, src, dst)
    else:
        t_s = r.f64("t_s")
        state = r.label("state")
        (task,) = r.take(_I16, "task")
        if task < -1:
            raise DecodeError(f"{r.what}: task {task} < -1")
        (last_seq,) = r.take(_U32, "last_seq")
        (n,) = r.take(_U8, "counter count")
        if n > MAX_COUNTERS:
            raise DecodeError(f"{r.what}: {n} counters, at most {MAX_COUNTERS}")
        counters = []
        for i in range(n):
            name = r.label(f"counters[{i}].name")
            (value,) = r.take(_U32, f"counters[{i}].value")
            counters.append((name, value))
        if len({name for name, _ in counters}) != n:
            raise DecodeError(f"{r.what}: duplicate counter labels")
        msg = Telemetry(t_s, state, task, last_seq, tuple(counters))
    r.finish()
    return msg
