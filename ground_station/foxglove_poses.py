"""Boat poses in Foxglove's own message schemas, so a run's MCAP opens in Foxglove as it is.

Foxglove recognises a JSON-encoded channel by its schema *name*
(``foxglove.FrameTransforms``, ``foxglove.PosesInFrame``; docs.foxglove.dev,
"Message schemas"). The schemas below are written here from the field tables
of those pages (a time is ``{sec, nsec}``, a vector ``{x, y, z}``, a
quaternion ``{x, y, z, w}``, a pose ``{position, orientation}``); only the
required fields are declared.

Up to 30 ``/mocap/frame`` records a second (one motion-capture frame, every
boat in it; all of them stay in the record) become two messages holding
their valid poses:

* ``/foxglove/tf`` (``foxglove.FrameTransforms``): a transform from the
  ``tank`` frame (x along the long side, y to the left, z up, metres) to a
  frame named for each boat, so the 3D panel shows every boat's axes;
* ``/foxglove/poses`` (``foxglove.PosesInFrame``): the same poses in the
  ``tank`` frame (arrows in the 3D panel).

A HIL run's ``/truth/pose`` records of one instant become one message of
transforms to ``BOAT/truth``.
Yaw (radians, counter-clockwise about z) is the rotation about z: the
quaternion (0, 0, sin(yaw/2), cos(yaw/2)).
"""

from __future__ import annotations

import json
import math

TANK_FRAME = "tank"
TF_TOPIC = "/foxglove/tf"
POSES_TOPIC = "/foxglove/poses"
POSE_TOPICS = frozenset(("/mocap/frame", "/truth/pose"))   # record topics that carry poses
FOXGLOVE_RATE_HZ = 30.0          # mocap frames a second shown in Foxglove (all are in /mocap/frame)

_TIME = {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                          "nsec": {"type": "integer", "minimum": 0,
                                                   "maximum": 999_999_999}}}


def _numbers(title, names):
    return {"title": title, "type": "object", "required": list(names),
            "properties": {n: {"type": "number"} for n in names}}


_VECTOR3 = _numbers("foxglove.Vector3", "xyz")
_QUATERNION = _numbers("foxglove.Quaternion", "xyzw")
_POSE = {"title": "foxglove.Pose", "type": "object", "required": ["position", "orientation"],
         "properties": {"position": _VECTOR3, "orientation": _QUATERNION}}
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
    "foxglove.PosesInFrame": {
        "title": "foxglove.PosesInFrame", "type": "object",
        "required": ["timestamp", "frame_id", "poses"],
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                       "poses": {"type": "array", "items": _POSE}},
    },
}
SCHEMA_BYTES = {name: json.dumps(s, sort_keys=True).encode() for name, s in SCHEMAS.items()}


def _stamp(t_us):
    sec, usec = divmod(max(int(t_us), 0), 1_000_000)
    return f'{{"sec": {sec}, "nsec": {usec * 1000}}}'


def _pose_parts(x, y, yaw):
    """JSON of the position and orientation of a pose in the tank plane."""
    return (f'{{"x": {float(x)!r}, "y": {float(y)!r}, "z": 0.0}}',
            f'{{"x": 0.0, "y": 0.0, "z": {math.sin(0.5 * yaw)!r}, "w": {math.cos(0.5 * yaw)!r}}}')


def _transform(stamp, child, x, y, yaw):
    pos, rot = _pose_parts(x, y, yaw)
    return (f'{{"timestamp": {stamp}, "parent_frame_id": "{TANK_FRAME}", '
            f'"child_frame_id": {json.dumps(child)}, "translation": {pos}, "rotation": {rot}}}')


class FoxgloveView:
    """The Foxglove messages of a stream of record entries.

    ``name_of``: boat system id -> frame name. ``rate_hz``: at most this many
    ``/mocap/frame`` entries a second become Foxglove messages (every pose stays
    in ``/mocap/frame``; a viewer needs no more, and 50 boats at 120 Hz would
    double the file). A ``/mocap/frame`` entry (columns ``boat``, ``x_m``,
    ``y_m``, ``yaw_rad``, ``valid``) gives one ``foxglove.FrameTransforms`` on
    ``/foxglove/tf`` and one ``foxglove.PosesInFrame`` on ``/foxglove/poses``,
    each with the frame's valid poses in its boat order; the ``/truth/pose``
    entries of one instant (one a boat) one ``FrameTransforms`` to
    ``BOAT/truth``. Written as text: the values are finite floats, whose
    ``repr`` is JSON.
    """

    def __init__(self, name_of, rate_hz=FOXGLOVE_RATE_HZ):
        self.name_of = name_of
        self.period_us = int(round(1e6 / rate_hz))
        self._next_us = None
        self._truth_t = None
        self._truth = []

    def entry(self, topic, t_us, msg):
        """``[(topic, schema name, JSON bytes, t_us)]`` due with this entry."""
        out = []
        if self._truth and (topic != "/truth/pose" or t_us != self._truth_t):
            out.append(self._truth_message())
        if topic == "/mocap/frame":
            due = self._next_us
            if due is None or t_us >= due:
                # on the 30 Hz grid, unless the frames stopped for longer than a period
                self._next_us = due + self.period_us if due is not None and t_us < due + self.period_us \
                    else t_us + self.period_us
                out.extend(self._frame(t_us, msg))
        elif topic == "/truth/pose" and msg.get("x_m") is not None and msg.get("yaw_rad") is not None:
            self._truth_t = t_us
            self._truth.append(_transform(_stamp(t_us), self.name_of(msg["boat"]) + "/truth",
                                          msg["x_m"], msg["y_m"], msg["yaw_rad"]))
        return out

    def flush(self):
        """What is held back (the truth poses of the last instant)."""
        return [self._truth_message()] if self._truth else []

    def _truth_message(self):
        data = f'{{"transforms": [{", ".join(self._truth)}]}}'.encode()
        self._truth = []
        return TF_TOPIC, "foxglove.FrameTransforms", data, self._truth_t

    def _frame(self, t_us, msg):
        stamp, name_of = _stamp(t_us), self.name_of
        tfs, poses = [], []
        for b, x, y, yaw, ok in zip(msg["boat"], msg["x_m"], msg["y_m"], msg["yaw_rad"], msg["valid"]):
            if not ok or x is None or y is None or yaw is None:
                continue
            tfs.append(_transform(stamp, name_of(b), x, y, yaw))
            pos, rot = _pose_parts(x, y, yaw)
            poses.append(f'{{"position": {pos}, "orientation": {rot}}}')
        if not tfs:
            return ()
        return ((TF_TOPIC, "foxglove.FrameTransforms", f'{{"transforms": [{", ".join(tfs)}]}}'.encode(), t_us),
                (POSES_TOPIC, "foxglove.PosesInFrame",
                 f'{{"timestamp": {stamp}, "frame_id": "{TANK_FRAME}", "poses": [{", ".join(poses)}]}}'.encode(),
                 t_us))
