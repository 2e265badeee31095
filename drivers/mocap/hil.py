"""The ``hil`` mocap backend: lockstep frames from the HIL's virtual motion capture.

``open_mocap("hil", mocap=VirtualMocap(...), **mission.mocap)``: ``mocap`` is
a ``hil_tests.mocap.VirtualMocap`` (or anything with ``pop_due()``, which
returns the oldest frame delivered by the simulated time, or None, and
``names``). Nothing here imports ``hil_tests``. The mission's other mocap
keys (server, ports, transport, ...) are ignored: there is no network.

``poll(timeout_s)`` never waits on the wall clock, whatever ``timeout_s``:
in lockstep, time moves only when the world advances, so waiting could only
hang. ``Frame.received_s`` is the simulated delivery time (seconds).
"""

from . import MocapBackendError
from .base import MocapSource


class HilSource(MocapSource):
    def __init__(self, mocap=None, **_mission_extras):
        if mocap is None or not hasattr(mocap, "pop_due"):
            raise MocapBackendError("mocap backend 'hil' needs mocap=VirtualMocap(...) "
                                    "(the HIL world builds it; see hil_tests/mocap.py)")
        self.mocap = mocap
        self._open = False
        self._stats = {"frames": 0, "dropped": {}}

    def connect(self):
        self._open = True

    def poll(self, timeout_s=0.1):
        if not self._open:
            raise MocapBackendError("hil mocap source is not connected (call connect first)")
        frame = self.mocap.pop_due()
        if frame is not None:
            self._stats["frames"] += 1
        return frame

    def close(self):
        self._open = False

    @property
    def rigid_body_names(self):
        return dict(self.mocap.names)

    @property
    def stats(self):
        return self._stats
