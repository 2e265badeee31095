"""The ``mock`` mocap backend: deterministic poses from a function, no sockets.

Frame n has timestamp ``n / rate_hz`` seconds; ``pose_fn(t_s)`` returns
{rigid_body_id: (x_m, y_m, yaw_rad)} or {id: (x_m, y_m, yaw_rad, valid)}.
``poll`` never sleeps: it returns the next frame at once, or None after
``max_frames``.
"""

from .base import Frame, MocapSource, Pose


def _still(t_s):
    return {1: (0.0, 0.0, 0.0)}


class MockSource(MocapSource):
    def __init__(self, pose_fn=_still, rate_hz=120.0, names=None, max_frames=None, **_mission_extras):
        self.pose_fn = pose_fn
        self.rate_hz = float(rate_hz)
        self.names = dict(names) if names is not None else None
        self.max_frames = max_frames
        self._n = 0
        self._open = False
        self._stats = {"frames": 0, "dropped": {}}

    def connect(self):
        self._open = True

    def poll(self, timeout_s=0.1):
        if not self._open or (self.max_frames is not None and self._n >= self.max_frames):
            return None
        t = self._n / self.rate_hz
        poses = {}
        for rb_id, p in self.pose_fn(t).items():
            valid = bool(p[3]) if len(p) > 3 else True
            poses[rb_id] = Pose(float(p[0]), float(p[1]), float(p[2]), t, valid)
        frame = Frame(self._n, t, poses, t)
        self._n += 1
        self._stats["frames"] += 1
        return frame

    def close(self):
        self._open = False

    @property
    def rigid_body_names(self):
        if self.names is not None:
            return dict(self.names)
        return {rb_id: f"body{rb_id}" for rb_id in self.pose_fn(0.0)}

    @property
    def stats(self):
        return self._stats
