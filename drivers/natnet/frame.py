"""NAT_FRAMEOFDATA: one frame of motion-capture data, NatNet 3.0-4.1.

Payload, in order (counts are int32; in 4.1+ every list count is followed by
the int32 byte size of the list's contents):

  frame number                int32
  marker sets                 count, [size], {name\\0, int32 n, n x 3 float}
  legacy (unlabeled) markers  count, [size], n x 3 float
  rigid bodies                count, [size], {int32 id, 3 float pos (m),
                              4 float quat qx qy qz qw, float mean error (m),
                              int16 params (bit 0x01: tracking valid)}
  skeletons                   count, [size], {int32 id, count, rigid bodies}
  assets (4.1+)               count, [size], {int32 id, count, {int32 id, pos,
                              quat, float error, int16 params}, count,
                              {int32 id, pos, float size, int16 params, float residual}}
  labeled markers             count, [size], {int32 id, pos, float size,
                              int16 params, float residual}
  force plates                count, [size], {int32 id, count channels,
                              {count frames, n float}}
  devices                     same layout as force plates
  suffix                      uint32 timecode, uint32 timecode subframe,
                              double timestamp (s), uint64 camera mid-exposure,
                              uint64 camera data received, uint64 transmit
                              (host clock ticks), [4.1+: uint32 precision
                              timestamp s, uint32 fraction], int16 params,
                              int32 end-of-data tag (0)

In 4.1+ each list is read inside the window its byte size declares, so a list
longer than its size is malformed and bytes a newer server appends to a list
are skipped.
"""

import math
import struct
from dataclasses import dataclass

from .messages import NAT_FRAMEOFDATA, pack_packet
from .wire import ParseError, Reader, Writer, has_list_sizes

RB_TRACKING_VALID = 0x01
# Fixed-layout records, read with one bounds check each (the per-frame hot path).
_RIGID_BODY = struct.Struct("<i3f4ffh")      # id, pos (m), quat x y z w, mean error (m), params
_LABELED_MARKER = struct.Struct("<i3ffhf")   # id, pos (m), size (m), params, residual
_COUNT_AND_SIZE = struct.Struct("<ii")       # 4.1+: list count, list byte size
_SUFFIX_3 = struct.Struct("<IIdQQQ")         # timecode, subframe, timestamp (s), 3 host stamps
_SUFFIX_41 = struct.Struct("<IIdQQQII")      # ... + precision timestamp s, fraction (4.1+)
RIGID_BODY_BYTES = _RIGID_BODY.size          # 38
LABELED_MARKER_BYTES = _LABELED_MARKER.size  # 26


@dataclass(frozen=True)
class RigidBodySample:
    """One rigid body as Motive streams it (Motive's axes, metres)."""

    id: int
    position_m: tuple            # (x, y, z)
    orientation: tuple           # (qx, qy, qz, qw)
    mean_error_m: float = 0.0
    params: int = RB_TRACKING_VALID

    @property
    def tracking_valid(self):
        return bool(self.params & RB_TRACKING_VALID)


@dataclass(frozen=True)
class LabeledMarker:
    id: int
    position_m: tuple
    size_m: float = 0.014
    params: int = 0
    residual: float = 0.0


@dataclass(frozen=True)
class Asset:
    id: int
    rigid_bodies: tuple = ()     # of RigidBodySample
    markers: tuple = ()          # of LabeledMarker


@dataclass(frozen=True)
class AnalogDevice:
    """A force plate or device: channels of analog sub-frames."""

    id: int
    channels: tuple = ()         # of tuples of float


@dataclass(frozen=True)
class FrameOfData:
    frame_number: int
    rigid_bodies: tuple = ()
    marker_sets: tuple = ()      # of (name, tuple of (x, y, z))
    legacy_markers: tuple = ()   # of (x, y, z)
    skeletons: tuple = ()        # of (id, tuple of RigidBodySample)
    assets: tuple = ()           # of Asset (4.1+)
    labeled_markers: tuple = ()
    force_plates: tuple = ()     # of AnalogDevice
    devices: tuple = ()          # of AnalogDevice
    timecode: int = 0
    timecode_sub: int = 0
    timestamp_s: float = 0.0
    stamp_camera_mid_exposure: int = 0   # host clock ticks (ServerInfo.clock_frequency_hz)
    stamp_data_received: int = 0
    stamp_transmit: int = 0
    precision_timestamp_s: int = None    # 4.1+ (PTP seconds; 0 when absent)
    precision_timestamp_frac: int = None
    params: int = 0              # 0x01 recording, 0x02 tracked models changed

    @property
    def tracked_models_changed(self):
        return bool(self.params & 0x02)


# ---------------------------------------------------------------- parsing

def _list(r, sized, min_item_bytes, what):
    """(count, reader for the items): in 4.1+ (``sized``) the window of the declared size
    (an empty list: its declared bytes skipped, no window; the reader is None). The error
    texts are built only on an error (eight lists a frame, 120 frames a second)."""
    if not sized:
        return r.count(min_item_bytes, f"{what} count"), r
    pos = r.pos
    if pos + 8 > r.end:
        r._need(8, f"{what} count and byte size")
    n, size = _COUNT_AND_SIZE.unpack_from(r.data, pos)
    pos += 8
    if n < 0:
        raise ParseError("malformed", f"negative {what} count {n}")
    if size < 0:
        raise ParseError("malformed", f"negative byte size of {what}")
    if pos + size > r.end:
        r.pos = pos
        r._need(size, f"{what} of declared size {size}")
    r.pos = pos + size
    if n == 0:               # most lists of a frame: nothing to read
        return 0, None
    if n * min_item_bytes > size:
        raise ParseError("bad_count", f"{n} {what} cannot fit in {size} bytes")
    return n, Reader(r.data, pos, pos + size)


def _rigid_body(r):
    rb_id, x, y, z, qx, qy, qz, qw, err, params = r.record(_RIGID_BODY, "rigid body")
    return RigidBodySample(rb_id, (x, y, z), (qx, qy, qz, qw), err, params)


def _rigid_bodies(r, n):
    """``n`` rigid bodies in a row (one bounds check for all: the per-frame hot path)."""
    r.skip(n * RIGID_BODY_BYTES, "rigid bodies")
    data, pos, unpack = r.data, r.pos - n * RIGID_BODY_BYTES, _RIGID_BODY.unpack_from
    out = []
    for k in range(n):
        rb_id, x, y, z, qx, qy, qz, qw, err, params = unpack(data, pos + k * RIGID_BODY_BYTES)
        out.append(RigidBodySample(rb_id, (x, y, z), (qx, qy, qz, qw), err, params))
    return tuple(out)


def _labeled_marker(r):
    m_id, x, y, z, size, params, residual = r.record(_LABELED_MARKER, "labeled marker")
    return LabeledMarker(m_id, (x, y, z), size, params, residual)


def _analog(r, what):
    d_id = r.i32(f"{what} id")
    channels = []
    for _ in range(r.count(4, f"{what} channel count")):
        channels.append(r.floats(r.count(4, f"{what} frame count"), f"{what} samples"))
    return AnalogDevice(d_id, tuple(channels))


def parse_frame(payload, version):
    """Decode a NAT_FRAMEOFDATA payload (no header); ParseError when malformed."""
    if version[0] < 3:
        raise ParseError("unsupported_version", f"NatNet {version[0]}.{version[1]} frames")
    r = Reader(payload)
    sized = has_list_sizes(version)
    frame_number = r.i32("frame number")

    n, sub = _list(r, sized, 5, "marker sets")
    marker_sets = []
    for _ in range(n):
        name = sub.cstring("marker set name")
        marker_sets.append((name, tuple(sub.vec3("marker") for _ in range(sub.count(12, "markers")))))

    n, sub = _list(r, sized, 12, "legacy markers")
    legacy = tuple(sub.vec3("legacy marker") for _ in range(n))

    n, sub = _list(r, sized, RIGID_BODY_BYTES, "rigid bodies")
    rigid = _rigid_bodies(sub, n) if n else ()

    n, sub = _list(r, sized, 8, "skeletons")
    skeletons = []
    for _ in range(n):
        sk_id = sub.i32("skeleton id")
        bones = tuple(_rigid_body(sub) for _ in range(sub.count(RIGID_BODY_BYTES, "bones")))
        skeletons.append((sk_id, bones))

    assets = []
    if sized:
        n, sub = _list(r, sized, 12, "assets")
        for _ in range(n):
            a_id = sub.i32("asset id")
            bodies = tuple(_rigid_body(sub) for _ in range(sub.count(RIGID_BODY_BYTES, "asset bodies")))
            markers = tuple(_labeled_marker(sub) for _ in range(sub.count(LABELED_MARKER_BYTES, "asset markers")))
            assets.append(Asset(a_id, bodies, markers))

    n, sub = _list(r, sized, LABELED_MARKER_BYTES, "labeled markers")
    labeled = tuple(_labeled_marker(sub) for _ in range(n))

    n, sub = _list(r, sized, 8, "force plates")
    plates = tuple(_analog(sub, "force plate") for _ in range(n))

    n, sub = _list(r, sized, 8, "devices")
    devices = tuple(_analog(sub, "device") for _ in range(n))

    prec_s = prec_frac = None
    if sized:
        timecode, timecode_sub, timestamp, mid, received, transmit, prec_s, prec_frac = \
            r.record(_SUFFIX_41, "frame suffix (timecode, timestamps)")
    else:
        timecode, timecode_sub, timestamp, mid, received, transmit = \
            r.record(_SUFFIX_3, "frame suffix (timecode, timestamps)")
    params = r.i16("frame params")
    # The end-of-data tag (int32 0) follows in Motive's packets; not required.
    if not math.isfinite(timestamp):
        raise ParseError("malformed", "timestamp is not finite")
    return FrameOfData(frame_number, rigid, tuple(marker_sets), legacy, tuple(skeletons),
                       tuple(assets), labeled, plates, devices, timecode, timecode_sub, timestamp,
                       mid, received, transmit, prec_s, prec_frac, params)


# ---------------------------------------------------------------- packing

def _pack_rigid_body(w, rb):
    w.i32(rb.id).vec3(rb.position_m).quat(rb.orientation).f32(rb.mean_error_m).i16(rb.params)


def _pack_labeled_marker(w, m):
    w.i32(m.id).vec3(m.position_m).f32(m.size_m).i16(m.params).f32(m.residual)


def _pack_analog(w, dev):
    w.i32(dev.id).i32(len(dev.channels))
    for ch in dev.channels:
        w.i32(len(ch)).floats(list(ch))


def _pack_list(w, version, items, pack_item):
    body = Writer()
    for item in items:
        pack_item(body, item)
    w.i32(len(items))
    w.sized(version, body.bytes())


def pack_frame(frame, version):
    """A full NAT_FRAMEOFDATA packet (header included) for NatNet ``version``."""
    if version[0] < 3:
        raise ValueError("only NatNet 3.0 and later are packed")
    w = Writer().i32(frame.frame_number)

    def marker_set(b, ms):
        b.cstring(ms[0]).i32(len(ms[1]))
        for p in ms[1]:
            b.vec3(p)

    def skeleton(b, sk):
        b.i32(sk[0]).i32(len(sk[1]))
        for rb in sk[1]:
            _pack_rigid_body(b, rb)

    def asset(b, a):
        b.i32(a.id).i32(len(a.rigid_bodies))
        for rb in a.rigid_bodies:
            _pack_rigid_body(b, rb)
        b.i32(len(a.markers))
        for m in a.markers:
            _pack_labeled_marker(b, m)

    _pack_list(w, version, frame.marker_sets, marker_set)
    _pack_list(w, version, frame.legacy_markers, lambda b, p: b.vec3(p))
    _pack_list(w, version, frame.rigid_bodies, _pack_rigid_body)
    _pack_list(w, version, frame.skeletons, skeleton)
    if has_list_sizes(version):
        _pack_list(w, version, frame.assets, asset)
    _pack_list(w, version, frame.labeled_markers, _pack_labeled_marker)
    _pack_list(w, version, frame.force_plates, _pack_analog)
    _pack_list(w, version, frame.devices, _pack_analog)
    w.u32(frame.timecode).u32(frame.timecode_sub).f64(frame.timestamp_s)
    w.u64(frame.stamp_camera_mid_exposure).u64(frame.stamp_data_received).u64(frame.stamp_transmit)
    if has_list_sizes(version):
        w.u32(frame.precision_timestamp_s or 0).u32(frame.precision_timestamp_frac or 0)
    w.i16(frame.params).i32(0)
    return pack_packet(NAT_FRAMEOFDATA, w.bytes())
