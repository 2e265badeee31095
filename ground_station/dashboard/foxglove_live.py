"""The run live in Foxglove: a Foxglove WebSocket server (``foxglove-sdk``) on 127.0.0.1.

``flotilla run MISSION [--sim] --foxglove [--foxglove-port P]`` (default port
8765). Foxglove (app or web) opens ``ws://127.0.0.1:P`` as a "Foxglove
WebSocket" connection; ``config/foxglove_layout.json`` lays out its panels.
Channels, on the station's clock (seconds since the daemon started, as in the
MCAP recording):

* ``/foxglove/tf`` (``foxglove.FrameTransforms``) and ``/foxglove/poses``
  (``foxglove.PosesInFrame``): the boats' newest valid poses, in the JSON the
  recording writes on the same topics (one code,
  :class:`~ground_station.foxglove_poses.FoxgloveView`), so a layout made on
  a live run opens a recorded one and the other way round; up to 30 a second;
* ``/foxglove/tasks`` (``foxglove.SceneUpdate``, the SDK's own encoding):
  each task's circle (radius ``circle_radius_m``), its capture circle and its
  name with its count and target, once a second and when X changes;
* ``/daemon/switch``: each switch (boat system id, src, dst: 0-based tasks),
  the record's fields, read from each boat's switch counter at the pose rate;
* ``/daemon/counts``: X and the team, as the record's topic of that name,
  plus the targets and the predicted band (robots), on change and twice a
  second, for the Plot panel (``/daemon/counts.x[0]``).

The SDK's server runs on threads of its own (Rust); ``log`` only queues a
message for each subscribed client, so the daemon's loop does not wait for
Foxglove. It is called from the run's progress callback on the daemon's
thread, which alone reads the station.
"""

from __future__ import annotations

import json
import time

from .. import foxglove_poses as fp

DEFAULT_PORT = 8765
POSE_RATE_HZ = fp.FOXGLOVE_RATE_HZ     # pose messages a second of wall time
TASKS_PERIOD_S = 1.0
COUNTS_PERIOD_S = 0.5
TASKS_TOPIC = "/foxglove/tasks"
COUNTS_TOPIC = "/daemon/counts"
SWITCH_TOPIC = "/daemon/switch"
SWITCH_SCHEMA = {"title": "flotilla.daemon.switch", "type": "object",
                 "properties": {"t_s": {"type": "number"}, "boat": {"type": "integer"},
                                "src": {"type": ["integer", "null"]}, "dst": {"type": ["integer", "null"]}}}
COUNTS_SCHEMA = {
    "title": "flotilla.daemon.counts", "type": "object",
    "properties": {"t_s": {"type": "number"}, "x": {"type": "array", "items": {"type": "integer"}},
                   "team": {"type": "integer"},
                   "target": {"type": "array", "items": {"type": "integer"}},
                   "band_low": {"type": "array", "items": {"type": "number"}},
                   "band_high": {"type": "array", "items": {"type": "number"}}},
}
TASK_COLOURS = ((0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
                (0.58, 0.4, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5))


class FoxgloveLive:
    """See the module docstring. ``wall``: the wall clock the rates are kept on (seconds)."""

    def __init__(self, port=DEFAULT_PORT, wall=time.monotonic):
        self.requested_port = int(port)
        self.wall = wall
        self.port = None
        self.published = 0           # pose messages logged
        self._server = None
        self._station = None
        self._view = None
        self._next_pose = self._next_tasks = self._next_counts = 0.0
        self._last_x = None

    def start(self):
        import foxglove
        from foxglove.channels import SceneUpdateChannel

        from ..errors import UsageError

        ctx = self._ctx = foxglove.Context()
        try:
            self._server = foxglove.start_server(name="flotilla", host="127.0.0.1",
                                                 port=self.requested_port, context=ctx)
        except RuntimeError as err:
            raise UsageError(f"--foxglove-port {self.requested_port}: cannot listen on "
                             f"127.0.0.1 ({err}); give another port or 0 for a free one") from None
        self.port = self._server.port

        def json_channel(topic, name, data):
            return foxglove.Channel(topic, schema=foxglove.Schema(name=name, encoding="jsonschema",
                                                                   data=data),
                                    message_encoding="json", context=ctx)

        self._channels = {t: json_channel(t, n, fp.SCHEMA_BYTES[n]) for t, n in
                          ((fp.TF_TOPIC, "foxglove.FrameTransforms"),
                           (fp.POSES_TOPIC, "foxglove.PosesInFrame"))}
        self._counts = json_channel(COUNTS_TOPIC, "flotilla.daemon.counts",
                                    json.dumps(COUNTS_SCHEMA).encode())
        self._switch = json_channel(SWITCH_TOPIC, "flotilla.daemon.switch",
                                    json.dumps(SWITCH_SCHEMA).encode())
        self._tasks = SceneUpdateChannel(TASKS_TOPIC, context=ctx)
        return self

    # --- the daemon's thread --------------------------------------------------------
    def __call__(self, t_s, station):
        now = self.wall()
        if station is not self._station:
            self._attach(station)
        t_us = station.clock.now_us
        x = [int(v) for v in station.fleet.counts()]
        if not self._have_band:
            pred = self._prediction.get(station)
            if pred is not None:
                self._have_band = True
                self._bands.update(band_low=[round(pred.band(i)[0], 3) for i in range(len(x))],
                                   band_high=[round(pred.band(i)[1], 3) for i in range(len(x))])
        if now >= self._next_pose:
            self._next_pose = now + 1.0 / POSE_RATE_HZ
            self._poses(station, t_us)
            self._switches(station, t_us)
        changed = x != self._last_x
        if changed or now >= self._next_counts:
            self._next_counts = now + COUNTS_PERIOD_S
            self._counts.log(json.dumps({"t_s": t_us / 1e6, "x": x, "team": int(station.fleet.team_size),
                                         **self._bands}).encode(), log_time=t_us * 1000)
        if changed or now >= self._next_tasks:
            self._next_tasks = now + TASKS_PERIOD_S
            self._tasks.log(self._scene(station, x, t_us), log_time=t_us * 1000)
        self._last_x = x

    def stats(self):
        return {"foxglove": {"port": self.port, "pose_messages": self.published}}

    def final(self, station):
        self._next_pose = self._next_tasks = self._next_counts = 0.0
        self(None, station)

    def _attach(self, station):
        from .snapshot import LatePrediction

        self._station = station
        names = {link.system_id: name for name, link in station.boats.items()}
        self._view = fp.FoxgloveView(lambda sysid: names.get(sysid, f"boat{sysid}"), rate_hz=1e6)
        m = station.mission
        self._prediction = LatePrediction()
        self._have_band = False
        self._bands = {"target": [int(v) for v in m.target]}     # the band once the model is solved
        self._sysids = [link.system_id for link in station.boats.values()]
        self._sw = dict(station.switches)
        self._cmd = {name: station.fleet.commanded(name) for name in station.boats}

    def _switches(self, station, t_us):
        fleet = station.fleet
        for name, n in station.switches.items():
            cmd = fleet.commanded(name)
            if n != self._sw.get(name, 0):
                self._sw[name] = n
                self._switch.log(json.dumps({"t_s": t_us / 1e6, "boat": station.boats[name].system_id,
                                             "src": self._cmd.get(name), "dst": cmd}).encode(),
                                 log_time=t_us * 1000)
            self._cmd[name] = cmd

    def _poses(self, station, t_us):
        poses = station.poses
        known = [s for s in self._sysids if s in poses]
        if not known:
            return
        msg = {"boat": known, "x_m": [poses[s][0] for s in known], "y_m": [poses[s][1] for s in known],
               "yaw_rad": [poses[s][2] for s in known], "valid": [True] * len(known)}
        for topic, _schema, data, t in self._view.entry("/mocap/frame", t_us, msg):
            self._channels[topic].log(data, log_time=t * 1000)
            self.published += 1

    def _scene(self, station, x, t_us):
        from foxglove.messages import (Color, CylinderPrimitive, Pose, Quaternion, SceneEntity,
                                       SceneUpdate, TextPrimitive, Timestamp, Vector3)

        m = station.mission
        stamp = Timestamp(sec=t_us // 1_000_000, nsec=(t_us % 1_000_000) * 1000)
        flat = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        capture = station.fleet.capture_radius_m
        entities = []
        for i, (name, task) in enumerate(zip(m.task_names, m.tasks)):
            r, g, b = TASK_COLOURS[i % len(TASK_COLOURS)]
            cx, cy = (float(v) for v in task.position_m)
            entities.append(SceneEntity(
                timestamp=stamp, frame_id=fp.TANK_FRAME, id=f"task/{name}",
                cylinders=[
                    CylinderPrimitive(pose=Pose(position=Vector3(x=cx, y=cy, z=0.0), orientation=flat),
                                      size=Vector3(x=2 * capture, y=2 * capture, z=0.005),
                                      bottom_scale=1.0, top_scale=1.0, color=Color(r=r, g=g, b=b, a=0.15)),
                    CylinderPrimitive(pose=Pose(position=Vector3(x=cx, y=cy, z=0.0), orientation=flat),
                                      size=Vector3(x=2 * m.circle_radius_m, y=2 * m.circle_radius_m,
                                                   z=0.01),
                                      bottom_scale=1.0, top_scale=1.0, color=Color(r=r, g=g, b=b, a=0.4))],
                texts=[TextPrimitive(pose=Pose(position=Vector3(x=cx, y=cy, z=0.3), orientation=flat),
                                     billboard=True, font_size=14.0, scale_invariant=True,
                                     color=Color(r=r, g=g, b=b, a=1.0),
                                     text=f"{name}: {x[i]} / {int(m.target[i])}")]))
        return SceneUpdate(entities=entities)

    def close(self):
        if self._server is not None:
            self._server.stop()
            self._server = None
