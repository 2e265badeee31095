"""The daemon's ground station: poses -> occupancy -> rates -> decisions -> commands -> radio.

The components of :mod:`ground_station.daemon.components` in one process,
on one in-process :class:`~ground_station.daemon.components.lockstep_bus.LockstepBus`,
stepped on one clock (the HIL's simulated clock in ``flotilla run --sim``,
the wall clock on a tank; it does not know which):

* the mocap bridge puts the source's frames on the bus;
* the radio bridge (:class:`~ground_station.daemon.components.radio.RadioComponent`)
  relays the poses, sends the heartbeat, decodes telemetry, checks that the
  fleet is ready and sends each command with a command id, retried until
  the boat's ACK of that id (:attr:`cmds`);
* the allocation (:class:`~ground_station.daemon.components.allocation.AllocationComponent`)
  keeps the fleet (the live counts X, :attr:`fleet`) and the allocator
  (:attr:`allocator`, seeded) and publishes the decisions.

One :meth:`step`: the bus delivers what was published in the last step,
then the mocap bridge, the radio bridge and the allocation each take a
step. The same components run as separate processes on the Zenoh bus
(``flotilla component``, docs/daemon.md "Processes").

The mission starts the moment the fleet is ready (every rigid body seen,
every boat heard, the station's module answering, every boat at a task):
every boat is sent to the task it counts at, so it circles there, and the
allocator's clock starts. It ends ``duration_s`` later with a hold to every
boat. Everything the daemon decides goes to the record: ``/daemon/switch``
(boat, src, dst), ``/daemon/counts`` (X on every change), ``/daemon/command``
(what the command manager reports), ``/daemon/phase`` (started, finished,
paused, resumed), ``/daemon/operator`` (every operator request, its answer
and its sender), and through
:class:`~ground_station.daemon.recording.DaemonRecording` ``/daemon/rates`` and
``/daemon/link_stats`` (and the radio's ``.tlog``).

Operator control (:class:`~ground_station.daemon.operator.OperatorDesk`,
:attr:`operator`, ``flotilla ctl``) is the allocation's: its pause is the
allocation's pause ``"operator"``; its holds, e-stops and releases go to the
radio bridge as bus orders (``operator``) and come back as per-boat outcomes,
as they do between processes; a go the allocation published for a boat the
operator stopped is not sent (its release sends one). The desk's queue is
drained at the end of each allocation step.

Under the mission's ``switching: onboard`` the boats draw their own switches
and :class:`~ground_station.daemon.onboard_switching.OnboardSwitching` takes
the allocator's place in the allocation: it publishes the configuration and
X for the radio bridge to broadcast and counts the switch reports the bridge
passes on (bus messages, the same in one process and as processes).
"""

from __future__ import annotations

import numpy as np

from .components.allocation import AllocationComponent, DaemonError, daemon_settings
from .components.lockstep_bus import LockstepBus
from .components.mocap_bridge import MocapBridge
from .components.radio import RadioComponent
from .recording import DaemonRecording

__all__ = ["DaemonError", "DaemonStation"]


class DaemonStation:
    """See the module docstring. ``wire=True`` carries every bus message as its bytes."""

    def __init__(self, mission, serial, mocap, clock, record, key=None, rng=None,
                 duration_s=None, policy=None, transit_aware=None, ready_timeout_s=None,
                 module="xbee-802.15.4", boats=None, signing_clock=None, tlog=None, wire=False):
        """``policy``, ``transit_aware``, ``ready_timeout_s``: None takes the mission's
        ``daemon`` section (``flotilla run`` flags override it). ``tlog``: a path for the radio's raw
        MAVLink stream (:mod:`.tlog`), or None."""
        if not isinstance(rng, np.random.Generator):
            raise DaemonError("daemon: rng must be a seeded numpy.random.Generator")
        self.mission = mission
        self.clock = clock
        self.record = record
        self.rng = rng
        if ready_timeout_s is None:
            ready_timeout_s = daemon_settings(mission)["ready_timeout_s"]
        self.bus = LockstepBus(mission.site, wire=wire)
        first_id = int(rng.integers(1, 65536))        # before the allocator's draws
        self.mocap_bridge = MocapBridge(self.bus, mocap, clock)
        self.radio = RadioComponent(mission, self.bus, serial, clock, record, key=key,
                                    first_id=first_id, ready_timeout_s=ready_timeout_s,
                                    module=module, boats=boats, signing_clock=signing_clock)
        self.allocation = AllocationComponent(mission, self.bus, clock, record, rng,
                                              duration_s=duration_s, policy=policy,
                                              transit_aware=transit_aware,
                                              ready_timeout_s=ready_timeout_s, boats=boats)
        self.components = (self.mocap_bridge, self.radio, self.allocation)
        self.onboard = self.allocation.onboard           # under switching: onboard, else None
        self.operator = self.allocation.operator         # the desk: OperatorDesk.submit
        self.recording = DaemonRecording(self, tlog)     # rates, link statistics, the .tlog

    def step(self):
        self.bus.step()
        for c in self.components:
            c.step()                    # the allocation drains the operator desk at its step's end
        self.recording.tick(self.clock.monotonic())

    def send(self, sysid, msg):
        """Send a MAVLink message on the radio bridge (0: broadcast)."""
        return self.radio.send(sysid, msg)

    def pause(self, reason):
        """No switch until :meth:`resume` of ``reason`` (the allocation's pauses by reason)."""
        self.allocation.pause(reason)

    def resume(self, reason):
        self.allocation.resume(reason)

    @property
    def paused(self):
        return self.allocation.paused

    @property
    def paused_s(self):
        return self.allocation.paused_s

    # --- the names the daemon has always had ---------------------------------
    @property
    def fleet(self):
        return self.allocation.fleet

    @property
    def allocator(self):
        return self.allocation.allocator

    @property
    def cmds(self):
        return self.radio.cmds

    @property
    def boats(self):
        """{name: BoatLink} of the radio bridge (last status, heartbeat, where heard from)."""
        return self.radio.boats

    @property
    def stats(self):
        return self.radio.stats

    @property
    def ser(self):
        """The station's serial port (the radio bridge's)."""
        return self.radio.ser

    @property
    def mocap(self):
        """The MocapSource (the mocap bridge's)."""
        return self.mocap_bridge.source

    @property
    def poses(self):
        """{system id: (x_m, y_m, yaw_rad, t_s)}: the newest valid pose the radio bridge has."""
        return self.radio.poses

    @property
    def policy(self):
        return self.allocation.policy

    @property
    def transit_aware(self):
        return self.allocation.transit_aware

    @property
    def ready(self):
        return self.allocation.started_s is not None

    @property
    def ready_timeout_s(self):
        return self.radio.ready_timeout_s

    @property
    def duration_s(self):
        return self.allocation.duration_s

    @duration_s.setter
    def duration_s(self, value):
        """The supervisor ends a mission early by shortening it (the allocation ends it)."""
        self.allocation.duration_s = float(value)

    @property
    def started_s(self):
        return self.allocation.started_s

    @property
    def finished_s(self):
        return self.allocation.finished_s

    @property
    def switches(self):
        return self.allocation.switches

    @property
    def done(self):
        """The mission ran its duration and every hold was acknowledged (or gave up)."""
        return self.allocation.done

    def problems(self, now):
        return self.radio.problems(now)

    def summary(self):
        out = self.allocation.summary()
        st = self.cmds.stats
        out["commands"] = {"sent": st.sent, "retries": st.retries, "acked": st.acked,
                           "failed": st.failed}
        return out

    def close(self):
        for c in reversed(self.components):
            c.close()
