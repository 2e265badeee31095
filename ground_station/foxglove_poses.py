"""Boat poses in Foxglove's own message schemas, so a run's MCAP opens in Foxglove as it is.

Foxglove recognises a JSON-encoded channel by its schema *name*
(``foxglove.FrameTransforms``, ``foxglove.PoseInFrame``; docs.foxglove.dev,
"Message schemas"). The schemas below are written here from the field tables
of those pages (a time is ``{sec, nsec}``, a vector ``{x, y, z}``, a
quaternion ``{x, y, z, w}``); only the required fields are declared.

Each valid ``/mocap/pose`` record becomes two messages:

* ``/foxglove/tf`` (``foxglove.FrameTransforms``): one transform from the
  ``tank`` frame (x along the long side, y to the left, z up, metres) to a
  frame named for the boat, so the 3D panel shows every boat's axes;
* ``/foxglove/pose/BOAT`` (``foxglove.PoseInFrame``): the same pose in the
  ``tank`` frame, one topic per boat (an arrow in the 3D panel).

A HIL run's ``/truth/pose`` records become transforms to ``BOAT/truth``.
Yaw (radians, counter-clockwise about z) is the rotation about z: the
quaternion (0, 0, sin(yaw/2), cos(yaw/2)).
"""

from __future__ import annotations

import json
import math

TANK_FRAME = "tank"
TF_TOPIC = "/foxglove/tf"
POSE_TOPIC = "/foxglove/pose/"          # + boat name
POSE_TOPICS = frozenset(("/mocap/pose", "/truth/pose"))    # record topics that carry a pose

_TIME = {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                          "nsec": {"type": "integer", "minimum": 0,
                                                   "maximum": 999_999_999}}}


def _numbers(title, names):
    return {"title": title, "type": "object", "required": list(names),
            "properties": {n: {"type": "number"} for n in names}}


_VECTOR3 = _numbers("foxglove.Vector3", "xyz")
_QUATERNION = _numbers("foxglove.Quaternion", "xyzw")
_FRAME_TRANSFORM = {
    "title": "foxglove.FrameTransform", "type": "object",
    "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
    "properties": {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                   "child_frame_id": {"type": "string"}, "translation": _VECTOR3,
                   "rotation": _QUATERNION},
}
SCHEMAS = {
    "foxglove.FrameTransforms": {
        "title": "foxglove.FrameTransforms", "type": "object", "required": ["transforms"],
        "properties": {"transforms": {"type": "array", "items": _FRAME_TRANSFORM}},
    },
    "foxglove.PoseInFrame": {
        "title": "foxglove.PoseInFrame", "type": "object",
        "required": ["timestamp", "frame_id", "pose"],
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                       "pose": {"title": "foxglove.Pose", "type": "object",
                                "required": ["position", "orientation"],
                                "properties": {"position": _VECTOR3,
                                               "orientation": _QUATERNION}}},
    },
}
SCHEMA_BYTES = {name: json.dumps(s, sort_keys=True).encode() for name, s in SCHEMAS.items()}


def _stamp(t_us):
    sec, usec = divmod(max(int(t_us), 0), 1_000_000)
    return {"sec": sec, "nsec": usec * 1000}


def _transform(t_us, child, x, y, yaw):
    return {"timestamp": _stamp(t_us), "parent_frame_id": TANK_FRAME, "child_frame_id": child,
            "translation": {"x": x, "y": y, "z": 0.0},
            "rotation": {"x": 0.0, "y": 0.0, "z": math.sin(0.5 * yaw), "w": math.cos(0.5 * yaw)}}


def derived(topic, t_us, msg, name_of):
    """``[(topic, schema name, JSON bytes)]`` Foxglove messages for one record entry (empty
    for topics without a pose). ``name_of``: boat system id -> frame name."""
    if topic == "/mocap/pose":
        if not msg.get("valid") or msg.get("x_m") is None:
            return ()
        name = name_of(msg["boat"])
        x, y, yaw = msg["x_m"], msg["y_m"], msg["yaw_rad"]
        tf = _transform(t_us, name, x, y, yaw)
        pose = {"timestamp": tf["timestamp"], "frame_id": TANK_FRAME,
                "pose": {"position": tf["translation"], "orientation": tf["rotation"]}}
        return ((TF_TOPIC, "foxglove.FrameTransforms", json.dumps({"transforms": [tf]}).encode()),
                (POSE_TOPIC + name, "foxglove.PoseInFrame", json.dumps(pose).encode()))
    if topic == "/truth/pose":
        if msg.get("x_m") is None:
            return ()
        tf = _transform(t_us, name_of(msg["boat"]) + "/truth", msg["x_m"], msg["y_m"], msg["yaw_rad"])
        return ((TF_TOPIC, "foxglove.FrameTransforms", json.dumps({"transforms": [tf]}).encode()),)
    return ()
