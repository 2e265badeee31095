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
