"""The motion-capture seam: one small interface every backend implements.

Poses are in the mission's tank frame (see ``drivers.mocap.pose``): x, y in
metres, yaw in radians (counter-clockwise from +x), ``t_s`` the mocap system's
own frame timestamp in seconds, ``valid`` whether the system tracked the body
in that frame.
"""

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import NamedTuple


class Pose(NamedTuple):
    """Immutable like a frozen dataclass; a named tuple because a 120 Hz frame of
    50 bodies makes 6,000 of them a second and a frozen dataclass costs several
    times more to build (``bench/hil_mocap.py``)."""
    x_m: float
    y_m: float
    yaw_rad: float
    t_s: float
    valid: bool


@dataclass(frozen=True)
class Frame:
    frame_number: int
    timestamp_s: float          # mocap clock, seconds
    poses: dict = field(default_factory=dict)   # rigid_body_id -> Pose
    received_s: float = 0.0     # local clock when it arrived, seconds


class ColumnFrame(Frame):
    """A Frame in which every body was tracked, held by column: ``columns`` is
    ``(rigid_body_ids, xs_m, ys_m, yaws_rad)``, one value per body in each. Its
    ``poses`` (valid, stamped ``timestamp_s``) are made when first read, so a reader
    that takes the columns (the radio bridge: one record a frame, by column) never
    builds the 6,000 Pose tuples a second of 50 bodies at 120 Hz (the HIL's mocap)."""

    def __init__(self, frame_number, timestamp_s, columns, received_s=0.0):
        for name, value in (("frame_number", frame_number), ("timestamp_s", timestamp_s),
                            ("received_s", received_s), ("columns", columns), ("_poses", None)):
            object.__setattr__(self, name, value)

    def __eq__(self, other):        # equal to a Frame of the same poses (dataclass eq is per class)
        if not isinstance(other, Frame):
            return NotImplemented
        return ((self.frame_number, self.timestamp_s, self.poses, self.received_s)
                == (other.frame_number, other.timestamp_s, other.poses, other.received_s))

    __hash__ = None

    @property
    def poses(self):
        poses = self._poses
        if poses is None:
            new, t = tuple.__new__, self.timestamp_s    # Pose(...) without its keyword-taking __new__
            ids, xs, ys, yaws = self.columns
            poses = {rb: new(Pose, (x, y, yaw, t, True)) for rb, x, y, yaw in zip(ids, xs, ys, yaws)}
            object.__setattr__(self, "_poses", poses)
        return poses


class MocapSource(ABC):
    """connect(), then poll() frames until close(). Also a context manager."""

    @abstractmethod
    def connect(self):
        """Open the source; raises a FlotillaError subclass when it cannot."""

    @abstractmethod
    def poll(self, timeout_s=0.1):
        """The next Frame, waiting at most ``timeout_s`` seconds; None if none."""

    @abstractmethod
    def close(self):
        """Release sockets or other resources (idempotent)."""

    @property
    @abstractmethod
    def rigid_body_names(self):
        """{rigid_body_id: name} as the source describes its bodies."""

    def filenos(self):
        """File descriptors that turn readable when a frame may be waiting (the sockets
        of a network source), so an event loop can wait on them and call ``poll(0)``;
        empty (the default): only ``poll(timeout_s)`` waits for frames."""
        return ()

    @property
    def stats(self):
        """Counters: frames received, dropped by reason."""
        return {"frames": 0, "dropped": {}}

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc):
        self.close()
