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
step. With ``relay_on_frame`` (the hardware path, whose supervisor runs a
pass as soon as a frame arrives) the frames the mocap bridge took are
delivered at once, inside the pass, and the pose relay due waits for the
pass that takes a new frame (:attr:`RadioBridge.relay_on_frame`): frame in
to relay bytes in one pass. Off in lockstep, where every hop costs a step
and a run replays as before. The same components run as separate
processes on the Zenoh bus (``flotilla component``, docs/daemon.md
"Processes").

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

Several radios (the mission's ``radios`` list): one radio bridge per radio
(:attr:`radios`, :attr:`radio` is the first), each on its own serial port
(``serial`` is then a list, one port per radio), relaying only its own
boats' poses, sending its own heartbeat and only its boats' commands, with
its own command ids and signing stream; the allocation sees the whole fleet
and starts when every radio bridge is ready. The operator's orders and the
onboard broadcasts cross the bus, so each bridge takes those of its own
boats (an e-stop of all: each radio its own burst). :attr:`cmds` routes
each boat's commands to its radio's command manager (:class:`RadioCommands`:
the supervisor's final holds, the status). The readiness error names every
radio's problems in one line.

Under the mission's ``switching: onboard`` the boats draw their own switches
and :class:`~ground_station.daemon.onboard_switching.OnboardSwitching` takes
the allocator's place in the allocation: it publishes the configuration and
X for the radio bridge to broadcast and counts the switch reports the bridge
passes on (bus messages, the same in one process and as processes).
"""

from __future__ import annotations

import numpy as np

from .components.allocation import AllocationComponent, DaemonError, daemon_settings, rng_state
from .components.lockstep_bus import LockstepBus
from .components.mocap_bridge import MocapBridge
from .commands import CommandStats
from .components.radio import RadioComponent
from .radio_bridge import FleetNotReady
from .recording import DaemonRecording

__all__ = ["DaemonError", "DaemonStation", "RadioCommands"]


class RadioCommands:
    """The command managers of several radios behind the one face the supervisor and the
    status use: a boat's commands go to (and are
    asked of) its own radio's :class:`~ground_station.daemon.commands.CommandManager`.
    Command ids are per radio (a boat only ever hears its own)."""

    def __init__(self, radios):
        self.radios = list(radios)
        self._of = {link.system_id: r.cmds for r in self.radios for link in r.boats.values()}

    def go(self, boat, *a, **kw):
        return self._of[boat].go(boat, *a, **kw)

    def hold(self, boat):
        return self._of[boat].hold(boat)

    def continue_task(self, boat):
        return self._of[boat].continue_task(boat)

    def resume(self, boat):
        return self._of[boat].resume(boat)

    def estop(self, boat):
        return self._of[boat].estop(boat)

    def estop_all(self, boats):
        """The broadcast burst on every radio, each confirming its own boats."""
        boats = [int(b) for b in boats]
        return [r.cmds.estop_all([b for b in boats if self._of.get(b) is r.cmds])
                for r in self.radios][0]

    @property
    def estop_copies(self):
        return self.radios[0].cmds.estop_copies

    @property
    def estop_waiting(self):
        return set().union(*(r.cmds.estop_waiting for r in self.radios))

    def pending(self, boat):
        return self._of[boat].pending(boat)

    @property
    def unresponsive(self):
        return set().union(*(r.cmds.unresponsive for r in self.radios))

    @property
    def stats(self):
        """Every radio's counters summed (ACK latencies merged in time order)."""
        out = CommandStats()
        parts = [r.cmds.stats for r in self.radios]
        for name in ("sent", "retries", "acked", "failed", "superseded", "stale_acks",
                     "estop_copies", "ack_latency_total_s"):
            setattr(out, name, sum(getattr(p, name) for p in parts))
        out.ack_latency_max_s = max(p.ack_latency_max_s for p in parts)
        out.recent_acks.extend(sorted(a for p in parts for a in p.recent_acks))
        return out


CONFIG_FORMAT = 1      # of /daemon/config: what a reader may rely on


def run_config(mission, rng, seed=None):
    """What a report or a replay needs that the mission file and the flags decide: the
    mission's text, the seed, the generator's seed entropy and state (as JSON)."""
    from pathlib import Path

    from .. import __version__

    try:
        text = Path(mission.source).read_text()
    except OSError:
        text = None
    seq = getattr(rng.bit_generator, "seed_seq", None)
    entropy = getattr(seq, "entropy", None)
    # not the mission's path: the same mission from another file must give the same record
    # (its digest); the MCAP's metadata names the file
    return {"format": CONFIG_FORMAT, "flotilla": __version__,
            "mission_name": mission.name, "mission_text": text,
            "seed": None if seed is None else int(seed),
            "seed_entropy": None if entropy is None else str(entropy),
            "rng_state": rng_state(rng)}


class DaemonStation:
    """See the module docstring. ``wire=True`` carries every bus message as its bytes."""

    def __init__(self, mission, serial, mocap, clock, record, key=None, rng=None,
                 duration_s=None, policy=None, transit_aware=None, ready_timeout_s=None,
                 module="xbee-802.15.4", boats=None, signing_clock=None, tlog=None, wire=False,
                 relay_on_frame=False, check_module_settings=False, seed=None, resume=None):
        """``policy``, ``transit_aware``, ``ready_timeout_s``: None takes the mission's
        ``daemon`` section (``flotilla run`` flags override it). ``serial``: the station's
        port, or with several radios a list of ports (radio 0 first). ``tlog``: a path for
        the radio's raw MAVLink stream (:mod:`.tlog`), a list of paths (one per radio), or
        None. ``relay_on_frame``: see the module docstring. ``check_module_settings``:
        each radio bridge reads its XBee's AP, CH and ID at the start, to compare them when
        its port comes back (:mod:`.module_check`; the hardware path: the lockstep HIL's
        ports never go away, and its bytes stay as they were). ``seed``: the run's --seed, for the record
        (``/daemon/config``). ``resume``: a :class:`~ground_station.daemon.resume.ResumePoint`
        (``flotilla run --resume``): its assignment, each radio's first command id, its
        remaining duration, policy and transit awareness (the signing floor is the caller's
        ``signing_clock``)."""
        if not isinstance(rng, np.random.Generator):
            raise DaemonError("daemon: rng must be a seeded numpy.random.Generator")
        self.mission = mission
        self.clock = clock
        self.record = record
        self.rng = rng
        if ready_timeout_s is None:
            ready_timeout_s = daemon_settings(mission)["ready_timeout_s"]
        self.bus = LockstepBus(mission.site, wire=wire)
        n_radios = len(mission.radio_list)
        serials = list(serial) if isinstance(serial, (list, tuple)) else [serial]
        if len(serials) != n_radios:
            raise DaemonError(f"daemon: {len(serials)} serial port(s) for the mission's "
                              f"{n_radios} radio(s)")
        config = run_config(mission, rng, seed)         # before the first draw
        first_ids = [int(rng.integers(1, 65536)) for _ in range(n_radios)]  # before the allocator's
        if resume is not None:       # above every id the killed run reserved (the draws stay)
            first_ids = list(resume.first_ids)
            duration_s, policy = resume.remaining_s, resume.policy
            transit_aware = resume.transit_aware
            config["resume"] = resume.config()
        self.mocap_bridge = MocapBridge(self.bus, mocap, clock)
        if n_radios == 1:
            self.radios = [RadioComponent(mission, self.bus, serials[0], clock, record, key=key,
                                          first_id=first_ids[0], ready_timeout_s=ready_timeout_s,
                                          module=module, boats=boats, signing_clock=signing_clock)]
        else:
            self.radios = [RadioComponent(mission, self.bus, ser, clock, record, key=key,
                                          first_id=fid, ready_timeout_s=ready_timeout_s,
                                          module=module, signing_clock=signing_clock, radio_index=k)
                           for k, (ser, fid) in enumerate(zip(serials, first_ids))]
        self.radio = self.radios[0]
        self.allocation = AllocationComponent(mission, self.bus, clock, record, rng,
                                              duration_s=duration_s, policy=policy,
                                              transit_aware=transit_aware,
                                              ready_timeout_s=ready_timeout_s, boats=boats,
                                              resume=None if resume is None else resume.assignment,
                                              resume_stops=None if resume is None else resume.stopped,
                                              resume_paused=resume is not None and resume.paused)
        self.components = (self.mocap_bridge, *self.radios, self.allocation)
        self._cmds = self.radio.cmds if n_radios == 1 else RadioCommands(self.radios)
        self._boats = {}
        for r in self.radios:
            self._boats.update(r.boats)
        if n_radios > 1:            # mission order, whatever radio carries each
            self._boats = {b.name: self._boats[b.name] for b in mission.boats}
        self._poses = self.radio.poses if n_radios == 1 else _MergedPoses(self.radios)
        self.relay_on_frame = bool(relay_on_frame)
        for r in self.radios:
            r.relay_on_frame = self.relay_on_frame
            r.module_check.settings = bool(check_module_settings)
        self.onboard = self.allocation.onboard           # under switching: onboard, else None
        self.operator = self.allocation.operator         # the desk: OperatorDesk.submit
        self.recording = DaemonRecording(self, tlog)     # rates, link statistics, the .tlogs
        self.allocation.record_config(config, "onboard" if self.onboard is not None else "station")

    def step(self):
        self.bus.step()
        try:
            for c in self.components:
                c.step()                # the allocation drains the operator desk at its step's end
                if c is self.mocap_bridge and self.relay_on_frame:
                    self.bus.step()     # the frames just taken, to the radio bridges in this pass
        except FleetNotReady:
            if len(self.radios) == 1:
                raise
            # one line naming every radio's problems, not only those of the first to time out
            now = self.clock.monotonic()
            raise FleetNotReady("; ".join(p for r in self.radios for p in r.problems(now))) from None
        self.recording.tick(self.clock.monotonic())

    def relay_soon(self):
        """A pose relay is about to go out on some radio (:meth:`RadioBridge.relay_soon`):
        the record's chunk and the supervisor's collector are put off (``PutOff``)."""
        now = self.clock.monotonic()
        return any(r.relay_soon(now) for r in self.radios)

    def send(self, sysid, msg):
        """Send a MAVLink message on the boat's radio bridge (0: broadcast on every radio)."""
        if len(self.radios) == 1:
            return self.radio.send(sysid, msg)
        if sysid == 0:
            return [r.send(0, msg) for r in self.radios][0]
        return next(r for r in self.radios if sysid in r.by_sysid).send(sysid, msg)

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
        """The command manager (several radios: :class:`RadioCommands`, by the boat's radio)."""
        return self._cmds

    @property
    def boats(self):
        """{name: BoatLink} of every radio bridge (last status, heartbeat, where heard from)."""
        return self._boats

    @property
    def stats(self):
        """Radio 0's counters (``radios[k].stats`` per radio)."""
        return self.radio.stats

    @property
    def ser(self):
        """The station's serial port (radio 0's; ``radios[k].ser`` per radio)."""
        return self.radio.ser

    @property
    def mocap(self):
        """The MocapSource (the mocap bridge's)."""
        return self.mocap_bridge.source

    @property
    def poses(self):
        """{system id: (x_m, y_m, yaw_rad, t_s)}: the newest valid pose the radio bridges have."""
        return self._poses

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
        return [p for r in self.radios for p in r.problems(now)]

    def summary(self):
        out = self.allocation.summary()
        st = self.cmds.stats
        out["commands"] = {"sent": st.sent, "retries": st.retries, "acked": st.acked,
                           "failed": st.failed}
        return out

    def close(self):
        for c in reversed(self.components):
            c.close()


class _MergedPoses:
    """``poses.get(sysid)`` over every radio bridge's own poses (read-only)."""

    def __init__(self, radios):
        self._radios = radios

    def get(self, sysid, default=None):
        for r in self._radios:
            if sysid in r.by_sysid:
                return r.poses.get(sysid, default)
        return default

    def __getitem__(self, sysid):
        out = self.get(sysid)
        if out is None:
            raise KeyError(sysid)
        return out

    def __contains__(self, sysid):
        return self.get(sysid) is not None
