"""Wall-clock mode of the virtual mocap: its frames as NatNet bytes over UDP on loopback.

``NatNetPublisher(mocap, ...)`` wraps ``drivers.natnet.server.VirtualNatNetServer``
(NatNet 4.1 by default, unicast or multicast as the mission's ``mocap``
section says) and sends each frame the :class:`hil_tests.mocap.VirtualMocap`
made, with that frame's number, timestamp and bodies (lost ones without the
tracking-valid bit, absent ones left out, dropped ones never sent), when its
delivery time comes on the wall clock. The real client
(``open_mocap("natnet", ...)``) then parses the same frames lockstep mode
hands over, poses rounded to float32 by the wire.

Simulated time ``t`` is wall time ``origin_s + t`` on ``clock``; whoever
steps the physics paces ``mocap.advance(t, poses)`` on the same origin
(``restart_clock()`` sets it, e.g. once the client is connected). A frame
made after its delivery time (the physics ran late) is sent at once.

    with NatNetPublisher(mocap, transport="unicast") as pub:     # command_port=0: a free port
        src = open_mocap("natnet", command_port=pub.command_port, transport="unicast")
        src.connect()
        t0 = pub.restart_clock()
        ...  # every 10 ms of wall time: mocap.advance(k * 0.01, eta)
"""

import threading
import time

from drivers.mocap.pose import check_up_axis
from drivers.natnet.messages import DEFAULT_MULTICAST_GROUP
from drivers.natnet.server import BodyState, VirtualNatNetServer

MAX_WAIT_S = 0.002          # longest the sender sleeps before looking for a newly made frame


def _no_poses(_t_s):
    return {}


class NatNetPublisher:
    def __init__(self, mocap, version="4.1", transport="unicast", server="127.0.0.1", command_port=0,
                 data_port=None, multicast_group=DEFAULT_MULTICAST_GROUP, up_axis="y",
                 clock=time.monotonic, **_mission_extras):
        """Keyword arguments match the mission's ``mocap`` section (``server`` is where to bind)."""
        self.mocap = mocap
        self.up_axis = check_up_axis(up_axis)
        self.clock = clock
        self.server = VirtualNatNetServer(mocap.names, _no_poses, version=version,
                                          rate_hz=mocap.base_rate_hz, host=server,
                                          command_port=command_port, data_port=data_port,
                                          transport=transport, multicast_group=multicast_group,
                                          clock=clock)
        self.origin_s = clock()
        self.frames_sent = 0
        self._stop = threading.Event()
        self._thread = None

    @property
    def command_port(self):
        return self.server.command_port

    @property
    def data_port(self):
        return self.server.data_port

    def restart_clock(self):
        """Simulated t = 0 is now on the wall clock; returns that wall time (seconds)."""
        self.origin_s = self.clock()
        return self.origin_s

    def elapsed_s(self):
        """Simulated seconds the wall clock has reached."""
        return self.clock() - self.origin_s

    def send_due(self):
        """Send every frame delivered by now on the wall clock; returns how many."""
        frames = self.mocap.take_due(self.elapsed_s())
        for f in frames:
            states = {rb: BodyState.from_tank(p.x_m, p.y_m, p.yaw_rad, self.up_axis, p.valid)
                      for rb, p in f.poses.items()}
            self.server.send_frame(t_s=f.timestamp_s, states=states, frame_number=f.frame_number)
        self.frames_sent += len(frames)
        return len(frames)

    def _run(self):
        while not self._stop.is_set():
            self.send_due()
            due = self.mocap.next_delivery_s()
            wait = MAX_WAIT_S if due is None else min(MAX_WAIT_S, max(0.0, due - self.elapsed_s()))
            self.server.serve_commands(wait)

    def start(self):
        self._thread = threading.Thread(target=self._run, name="virtual-mocap-natnet", daemon=True)
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.server.stop()

    def __enter__(self):
        if self._thread is None:
            self.start()
        return self

    def __exit__(self, *exc):
        self.stop()
