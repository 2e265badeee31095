"""The ``natnet`` mocap backend: OptiTrack Motive over NatNet, poses in tank frame."""

import math
import time

from drivers.natnet.client import NatNetClient
from drivers.natnet.frame import RB_TRACKING_VALID
from drivers.natnet.messages import DEFAULT_COMMAND_PORT, DEFAULT_DATA_PORT, DEFAULT_MULTICAST_GROUP

from .base import Frame, MocapSource, Pose
from .pose import check_up_axis, position_to_tank, quaternion_yaw


def frame_to_tank(frame, up_axis="y", received_s=0.0):
    """A mocap Frame (tank poses) from a NatNet FrameOfData."""
    up_axis = check_up_axis(up_axis)          # once a frame, not once a body
    poses, t_s, isfinite = {}, frame.timestamp_s, math.isfinite
    for rb in frame.rigid_bodies:
        x, y, _z = position_to_tank(rb.position_m, up_axis)
        yaw = quaternion_yaw(rb.orientation, up_axis)
        valid = bool(rb.params & RB_TRACKING_VALID) and isfinite(yaw) and isfinite(x) and isfinite(y)
        poses[rb.id] = Pose(x, y, yaw, t_s, valid)
    return Frame(frame.frame_number, t_s, poses, received_s)


class NatNetSource(MocapSource):
    def __init__(self, server="127.0.0.1", local=None, transport=None, command_port=DEFAULT_COMMAND_PORT,
                 data_port=DEFAULT_DATA_PORT, multicast_group=DEFAULT_MULTICAST_GROUP, up_axis="y",
                 connect_timeout_s=2.0, clock=time.monotonic, **_mission_extras):
        """Keyword arguments match the mission's ``mocap`` section (extra keys ignored)."""
        self.up_axis = check_up_axis(up_axis)
        self.connect_timeout_s = connect_timeout_s
        self.clock = clock
        self.client = NatNetClient(server=server, local=local, command_port=command_port,
                                   data_port=data_port, transport=transport,
                                   multicast_group=multicast_group, clock=clock)
        self.last_raw = None

    def connect(self):
        return self.client.connect(self.connect_timeout_s)

    def poll(self, timeout_s=0.1):
        raw = self.client.poll(timeout_s)
        if raw is None:
            return None
        self.last_raw = raw
        return frame_to_tank(raw, self.up_axis, self.clock())

    def close(self):
        self.client.close()

    def filenos(self):
        return self.client.filenos()

    @property
    def rigid_body_names(self):
        return self.client.rigid_body_names

    @property
    def server_info(self):
        return self.client.server_info

    @property
    def stats(self):
        return self.client.stats
