"""NAT_MODELDEF: data descriptions (rigid-body names and ids, and the rest skipped).

Payload: int32 dataset count, then per dataset an int32 type, in 4.1+ an int32
byte size of the description, then the description. Types: 0 marker set,
1 rigid body, 2 skeleton, 3 force plate, 4 device, 5 camera, 6 asset. Rigid
bodies, marker sets and skeletons are decoded; the others are walked over (by
their byte size in 4.1+, by their layout before) and counted.
"""

from dataclasses import dataclass, field

from .messages import NAT_MODELDEF, pack_packet
from .wire import ParseError, Reader, Writer, has_list_sizes, version_at_least

DESC_MARKER_SET = 0
DESC_RIGID_BODY = 1
DESC_SKELETON = 2
DESC_FORCE_PLATE = 3
DESC_DEVICE = 4
DESC_CAMERA = 5
DESC_ASSET = 6
DESC_NAMES = {0: "marker_set", 1: "rigid_body", 2: "skeleton", 3: "force_plate",
              4: "device", 5: "camera", 6: "asset"}


@dataclass(frozen=True)
class RigidBodyMarkerDesc:
    offset_m: tuple         # marker position in the body frame, metres
    active_label: int = 0
    name: str = ""          # 4.0+


@dataclass(frozen=True)
class RigidBodyDescription:
    name: str
    id: int
    parent_id: int = -1
    offset_m: tuple = (0.0, 0.0, 0.0)
    markers: tuple = ()     # of RigidBodyMarkerDesc (3.0+)


@dataclass(frozen=True)
class MarkerSetDescription:
    name: str
    marker_names: tuple = ()


@dataclass(frozen=True)
class SkeletonDescription:
    name: str
    id: int
    bones: tuple = ()       # of RigidBodyDescription


@dataclass(frozen=True)
class OpaqueDescription:
    """A force plate, device, camera or asset description: kept as bytes, not decoded."""

    type: int
    body: bytes


@dataclass(frozen=True)
class ModelDefs:
    rigid_bodies: tuple = ()
    marker_sets: tuple = ()
    skeletons: tuple = ()
    others: tuple = ()      # of OpaqueDescription
    order: tuple = field(default=(), compare=False)  # types in wire order (for packing)

    @property
    def rigid_body_names(self):
        return {rb.id: rb.name for rb in self.rigid_bodies}


# ---------------------------------------------------------------- parsing

def _parse_rigid_body_desc(r, version):
    name = r.cstring("rigid body name")
    rb_id = r.i32("rigid body id")
    parent = r.i32("parent id")
    offset = r.vec3("rigid body offset")
    markers = ()
    if version_at_least(version, 3):
        n = r.count(16, "rigid body marker count")
        positions = [r.vec3("marker offset") for _ in range(n)]
        labels = [r.i32("marker active label") for _ in range(n)]
        names = [r.cstring("marker name") for _ in range(n)] if version_at_least(version, 4) else [""] * n
        markers = tuple(RigidBodyMarkerDesc(p, lab, nm) for p, lab, nm in zip(positions, labels, names))
    return RigidBodyDescription(name, rb_id, parent, offset, markers)


def _parse_marker_set_desc(r, version):
    name = r.cstring("marker set name")
    n = r.count(1, "marker name count")
    return MarkerSetDescription(name, tuple(r.cstring("marker name") for _ in range(n)))


def _parse_skeleton_desc(r, version):
    name = r.cstring("skeleton name")
    sk_id = r.i32("skeleton id")
    n = r.count(21, "bone count")
    return SkeletonDescription(name, sk_id, tuple(_parse_rigid_body_desc(r, version) for _ in range(n)))


def _walk_strings(r, n, what):
    for _ in range(n):
        r.cstring(what)


def _walk_force_plate(r, version):
    r.i32("force plate id")
    r.cstring("force plate serial")
    r.skip(4 * (2 + 3 + 144 + 12), "force plate geometry")  # width, length, origin, cal matrix, corners
    r.i32("plate type")
    r.i32("channel data type")
    _walk_strings(r, r.count(1, "force plate channels"), "channel name")


def _walk_device(r, version):
    r.i32("device id")
    r.cstring("device name")
    r.cstring("device serial")
    r.i32("device type")
    r.i32("channel data type")
    _walk_strings(r, r.count(1, "device channels"), "channel name")


def _walk_camera(r, version):
    r.cstring("camera name")
    r.skip(28, "camera pose")


def _walk_asset(r, version):
    r.cstring("asset name")
    r.i32("asset type")
    r.i32("asset id")
    for _ in range(r.count(21, "asset rigid bodies")):
        _parse_rigid_body_desc(r, version)
    for _ in range(r.count(23, "asset markers")):
        r.cstring("marker name")
        r.skip(4 + 12 + 4 + 2, "asset marker")


_WALKERS = {DESC_FORCE_PLATE: _walk_force_plate, DESC_DEVICE: _walk_device,
            DESC_CAMERA: _walk_camera, DESC_ASSET: _walk_asset}


def parse_model_defs(payload, version):
    """Decode a NAT_MODELDEF payload (no header) for NatNet ``version``."""
    r = Reader(payload)
    n = r.count(4, "dataset count")
    rigid, msets, skels, others, order = [], [], [], [], []
    for _ in range(n):
        kind = r.i32("description type")
        if has_list_sizes(version):
            sub = r.window(r.i32("description size"), f"{DESC_NAMES.get(kind, kind)} description")
        else:
            sub = r
        start = sub.pos
        if kind == DESC_RIGID_BODY:
            rigid.append(_parse_rigid_body_desc(sub, version))
        elif kind == DESC_MARKER_SET:
            msets.append(_parse_marker_set_desc(sub, version))
        elif kind == DESC_SKELETON:
            skels.append(_parse_skeleton_desc(sub, version))
        elif kind in _WALKERS or (has_list_sizes(version) and kind >= 0):
            if has_list_sizes(version):
                sub.pos = sub.end      # the byte size says where it ends
            else:
                _WALKERS[kind](sub, version)
            others.append(OpaqueDescription(kind, bytes(sub.data[start:sub.pos])))
        else:
            raise ParseError("unknown_description", f"description type {kind}")
        order.append(kind)
    return ModelDefs(tuple(rigid), tuple(msets), tuple(skels), tuple(others), tuple(order))


# ---------------------------------------------------------------- packing

def _pack_rigid_body_desc(w, rb, version):
    w.cstring(rb.name).i32(rb.id).i32(rb.parent_id).vec3(rb.offset_m)
    if version_at_least(version, 3):
        w.i32(len(rb.markers))
        for m in rb.markers:
            w.vec3(m.offset_m)
        for m in rb.markers:
            w.i32(m.active_label)
        if version_at_least(version, 4):
            for m in rb.markers:
                w.cstring(m.name)


def _pack_one(kind, item, version):
    w = Writer()
    if kind == DESC_RIGID_BODY:
        _pack_rigid_body_desc(w, item, version)
    elif kind == DESC_MARKER_SET:
        w.cstring(item.name).i32(len(item.marker_names))
        for nm in item.marker_names:
            w.cstring(nm)
    elif kind == DESC_SKELETON:
        w.cstring(item.name).i32(item.id).i32(len(item.bones))
        for bone in item.bones:
            _pack_rigid_body_desc(w, bone, version)
    else:
        w.raw(item.body)
    return w.bytes()


def pack_model_defs(defs, version):
    """A full NAT_MODELDEF packet. Descriptions go in ``defs.order`` when given,
    else marker sets, rigid bodies, skeletons, others."""
    queues = {DESC_RIGID_BODY: list(defs.rigid_bodies), DESC_MARKER_SET: list(defs.marker_sets),
              DESC_SKELETON: list(defs.skeletons)}
    other_q = list(defs.others)
    order = list(defs.order) or ([DESC_MARKER_SET] * len(defs.marker_sets)
                                 + [DESC_RIGID_BODY] * len(defs.rigid_bodies)
                                 + [DESC_SKELETON] * len(defs.skeletons)
                                 + [o.type for o in defs.others])
    w = Writer().i32(len(order))
    for kind in order:
        item = queues[kind].pop(0) if kind in queues else other_q.pop(0)
        w.i32(kind)
        w.sized(version, _pack_one(kind, item, version))
    return pack_packet(NAT_MODELDEF, w.bytes())


# Byte bodies of the opaque description types, for the virtual server and tests.

def force_plate_body(plate_id, serial, channels=("Fz",)):
    w = Writer().i32(plate_id).cstring(serial).floats([0.5, 0.6] + [0.0] * 3 + [0.0] * 144 + [0.0] * 12)
    w.i32(1).i32(1).i32(len(channels))
    for c in channels:
        w.cstring(c)
    return OpaqueDescription(DESC_FORCE_PLATE, w.bytes())


def device_body(device_id, name, serial, channels=("ch0",)):
    w = Writer().i32(device_id).cstring(name).cstring(serial).i32(0).i32(1).i32(len(channels))
    for c in channels:
        w.cstring(c)
    return OpaqueDescription(DESC_DEVICE, w.bytes())


def camera_body(name):
    return OpaqueDescription(DESC_CAMERA, Writer().cstring(name).floats([0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0]).bytes())
