"""The mocap bridge: a MocapSource's frames onto ``flotilla/<site>/mocap``.

In: any :class:`drivers.mocap.MocapSource` (the NatNet client on the Motive
PC, the HIL's virtual OptiTrack). Out: one :class:`drivers.bus.MocapFrame`
per frame, every rigid body the source reports (tracked or not), times in
the mocap's own clock (``t_s``: the frame timestamp, seconds). It decides
nothing; the radio bridge relays the poses and the allocation places the
boats from them. Publishing drops rather than blocks when the link is
congested: the newest frame is the one that matters.
"""

from __future__ import annotations

import math

from drivers.bus import keys as K
from drivers.bus.messages import MocapFrame, Pose

from .liveness import Presence

NODE = "mocap"


def _untracked(body_id, p):
    """An untracked body's pose: its last values when finite, else zeros (the wire carries
    only finite numbers; ``valid`` False says they are not a measurement)."""
    xyz = [v if math.isfinite(v) else 0.0 for v in (p.x_m, p.y_m, p.yaw_rad)]
    return Pose(int(body_id), *xyz, False)


class MocapBridge:
    def __init__(self, bus, source, clock, node=NODE):
        self.source = source
        self.clock = clock
        self.pub = bus.publisher(K.mocap(bus.site), drop_when_congested=True)
        self.presence = Presence(bus, node)
        self.frames = 0

    def step(self):
        now = self.clock.monotonic()
        new, P = tuple.__new__, Pose        # the hot path: a frame of every body at 120 Hz
        while True:
            frame = self.source.poll(0.0)
            if frame is None:
                break
            self.pub.put(MocapFrame(float(frame.timestamp_s), int(frame.frame_number) & 0xFFFFFFFF,
                                    tuple([new(P, (b, p.x_m, p.y_m, p.yaw_rad, True)) if p.valid
                                           else _untracked(b, p) for b, p in frame.poses.items()])))
            self.frames += 1
        self.presence.step(now, ready=self.frames > 0)

    def close(self):
        self.presence.close()
