"""The daemon's ground station: poses -> occupancy -> rates -> decisions -> commands -> radio.

One object, stepped on one clock (the HIL's simulated clock in ``flotilla
run --sim``, the wall clock on a tank; it does not know which):

* the radio bridge (:class:`~ground_station.daemon.radio_bridge.RadioBridge`)
  relays the poses, sends the heartbeat, decodes telemetry and checks that
  the fleet is ready;
* the fleet (:class:`~ground_station.daemon.fleet.Fleet`) turns poses,
  telemetry and commands into the live counts X and the eligible boats;
* the allocator (:class:`~ground_station.daemon.allocator.Allocator`) draws
  the switches from the model's rates on X, seeded;
* the command manager (:class:`~ground_station.daemon.commands.CommandManager`)
  sends each decision as a go command with a command id, retried until the
  boat's ACK of that id.

The mission starts the moment the fleet is ready (every rigid body seen,
every boat heard, the station's module answering): every boat is sent to the
task it counts at, so it circles there, and the allocator's clock starts.
It ends ``duration_s`` later with a hold to every boat. Everything the
daemon decides goes to the record: ``/daemon/switch`` (boat, src, dst),
``/daemon/counts`` (X on every change), ``/daemon/command`` (what the
command manager reports), ``/daemon/phase`` (ready, started, finished),
``/daemon/operator`` (every operator request, its answer and its sender;
:mod:`~ground_station.daemon.operator`, drained once per step), and through
:class:`~ground_station.daemon.recording.DaemonRecording` ``/daemon/rates`` and
``/daemon/link_stats`` (and the radio's ``.tlog``).

Under the mission's ``switching: onboard`` the boats draw their own switches
and :class:`~ground_station.daemon.onboard_switching.OnboardSwitching` takes
the allocator's place: it broadcasts X and counts the boats' reports.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.mavlink import messages as P

from ..errors import FlotillaError
from .allocator import Allocator
from .commands import CommandManager
from .fleet import Fleet
from .onboard_switching import OnboardSwitching
from .operator import OperatorDesk
from .radio_bridge import RadioBridge
from .recording import DaemonRecording

from ..mission.sections import DAEMON_DEFAULTS


class DaemonError(FlotillaError):
    exit_status = 2


class DaemonStation(RadioBridge):
    def __init__(self, mission, serial, mocap, clock, record, key=None, rng=None,
                 duration_s=None, policy=None, transit_aware=None, ready_timeout_s=None,
                 module="xbee-802.15.4", boats=None, signing_clock=None, tlog=None):
        """``policy``, ``transit_aware``, ``ready_timeout_s``: None takes the mission's
        ``daemon`` section (``flotilla run`` flags override it). ``tlog``: a path for the radio's raw
        MAVLink stream (:mod:`.tlog`), or None."""
        if not isinstance(rng, np.random.Generator):
            raise DaemonError("daemon: rng must be a seeded numpy.random.Generator")
        cfg = {**DAEMON_DEFAULTS, **(getattr(mission, "daemon", None) or {})}
        if ready_timeout_s is None:
            ready_timeout_s = cfg["ready_timeout_s"]
        super().__init__(mission, serial, mocap, clock, record, key=key,
                         ready_timeout_s=ready_timeout_s, module=module, boats=boats,
                         signing_clock=signing_clock)
        self.rng = rng
        self.duration_s = float(mission.duration_s if duration_s is None else duration_s)
        self.policy = cfg["policy"] if policy is None else policy
        self.transit_aware = bool(cfg["transit_aware"] if transit_aware is None else transit_aware)
        names = list(self.boats)
        self.fleet = Fleet(mission, mission.circle_radius_m + cfg["capture_margin_m"],
                           stale_s=cfg["pose_stale_s"], lost_s=cfg["pose_lost_s"],
                           policy=self.policy, boats=names)
        self.cmds = CommandManager(self.send, clock.monotonic,
                                   first_id=int(rng.integers(1, 65536)))
        self.allocator = None
        self.onboard = (OnboardSwitching(self, rng, self.transit_aware)
                        if mission.switching["mode"] == "onboard" else None)
        self.started_s = None
        self.finished_s = None
        self.switches = {name: 0 for name in names}
        self._x_area = np.zeros(mission.n_tasks)      # integral of X dt since the start
        self._x2_area = np.zeros(mission.n_tasks)     # integral of X^2 dt
        self._last_counts = None
        self._last_t = None
        self.paused_s = 0.0                           # time the operator paused the switching
        self.operator = OperatorDesk(self)
        self.recording = DaemonRecording(self, tlog)     # rates, link statistics, the .tlog

    # --- inputs from the bridge -----------------------------------------------
    def on_pose(self, boat, pose, now):
        self.fleet.update_pose(boat.name, pose.x_m, pose.y_m, pose.yaw_rad, now, pose.valid)

    def on_message(self, boat, name, msg, fields, now):
        if name == "FLOTILLA_BOAT_STATUS":
            self.fleet.update_telemetry(boat.name, fields, now)
            self.cmds.on_status(boat.system_id, fields["state"])
        elif name == "HEARTBEAT":
            state, _task, _fs = P.decode_custom_mode(msg.custom_mode)
            self.fleet.update_telemetry(boat.name, {"state": state}, now)
            self.cmds.on_status(boat.system_id, state)
        elif name == "COMMAND_ACK":
            self.cmds.on_ack(boat.system_id, msg.command, msg.result, msg.result_param2)
        if self.onboard is not None:
            self.onboard.on_message(boat, name, msg, fields, now)

    # --- the loop ---------------------------------------------------------------
    def step(self):
        """Decisions due by now under the rates that held until now, then the frame
        (poses, telemetry) goes to the fleet (the allocator's call order)."""
        now = self.clock.monotonic()
        if self.started_s is not None and self.finished_s is None:
            self._accumulate(now)
            end = self.started_s + self.duration_s
            if not self.operator.paused:
                for d in self.allocator.advance(min(now, end)):
                    self._switch(d)
            if now >= end:
                self._finish(now)
        self.operator.apply(now)        # after the switches due by now: actions take effect at now
        super().step()

    def tick(self, now):
        self.fleet.tick(now)
        if self.onboard is not None:
            self.onboard.tick(now)
        if self.started_s is None:
            if not self.problems(now) and all(self.fleet.counted_at(n) is not None for n in self.boats):
                self._start(now)
        self.cmds.poll()
        for ev in self.cmds.pop_events():
            self.record.add("/daemon/command", self.clock.now_us, event=ev.kind, boat=ev.boat,
                            command_id=ev.command_id, command=ev.command_kind, result=ev.result,
                            attempts=ev.attempts)
            self.operator.on_event(ev)
        counts = self.fleet.counts()
        if self._last_counts is None or not np.array_equal(counts, self._last_counts):
            self._last_counts = counts.copy()
            self.record.add("/daemon/counts", self.clock.now_us, x=[int(c) for c in counts],
                            team=int(self.fleet.team_size))
        self.operator.poll(now)
        self.recording.tick(now)

    def _go(self, name, task):
        x, y = self.mission.tasks[task].position_m
        self.cmds.go(self.boats[name].system_id, task, x, y, self.mission.circle_radius_m)

    def _start(self, now):
        self.ready = True
        self.started_s = now
        self.record.add("/daemon/phase", self.clock.now_us, phase="started",
                        x=[int(c) for c in self.fleet.counts()])
        for name in self.boats:
            task = self.fleet.counted_at(name)
            self.fleet.command_sent(name, task, now)
            if name not in self.operator.stopped:       # a boat the operator stopped waits for release
                self._go(name, task)
        if self.onboard is not None:
            self.allocator = self.onboard
            self.onboard.start(now)
        else:
            self.allocator = Allocator(self.mission, self.fleet, self.rng,
                                       transit_aware=self.transit_aware, start_s=now)
        self._last_t = now

    def _switch(self, d):
        self.switches[d.boat] += 1
        self.record.add("/daemon/switch", int(round(d.t_s * 1e6)), boat=d.boat, src=d.src, dst=d.dst)
        self._go(d.boat, d.dst)

    def _accumulate(self, now):
        end = self.started_s + self.duration_s
        t = min(now, end)
        dt = t - self._last_t
        if dt > 0 and self.operator.paused:
            self.paused_s += dt
            self._last_t = t
        elif dt > 0:
            x = self.fleet.counts().astype(float)
            self._x_area += x * dt
            self._x2_area += x * x * dt
            self._last_t = t

    def _finish(self, now):
        self.finished_s = now
        if self.onboard is not None:
            self.onboard.finish(now)
        for name in self.boats:
            self.cmds.hold(self.boats[name].system_id)
        self.record.add("/daemon/phase", self.clock.now_us, phase="finished",
                        x=[int(c) for c in self.fleet.counts()])

    @property
    def done(self):
        """The mission ran its duration and every hold was acknowledged (or gave up)."""
        return self.finished_s is not None and not any(
            self.cmds.pending(b.system_id) for b in self.boats.values())

    def check_ready(self, now):
        if self.started_s is not None:
            return
        super().check_ready(now)
        away = [n for n in self.boats if self.fleet.counted_at(n) is None]
        if away:
            raise DaemonError("; ".join(
                f"{n}: not within {self.fleet.capture_radius_m:g} m of any task at the start "
                f"(fleet state {self.fleet.state(n)})" for n in away))

    # --- what it says at the end ---------------------------------------------
    def summary(self):
        span = (self._last_t - self.started_s - self.paused_s) if self.started_s is not None else 0.0
        mean = self._x_area / span if span > 0 else np.full(self.mission.n_tasks, math.nan)
        var = self._x2_area / span - mean * mean if span > 0 else mean
        names = self.mission.task_names
        return {
            "switches": int(sum(self.switches.values())),
            "switches_per_boat": dict(self.switches),
            "final_counts": dict(zip(names, (int(c) for c in self.fleet.counts()))),
            "time_average": {n: {"mean": float(m), "variance": float(max(v, 0.0))}
                             for n, m, v in zip(names, mean, var)},
            "duration_s": float(span),                  # of switching: paused time left out
            "paused_s": float(self.paused_s),
            "policy": self.policy,
            "transit_aware": self.transit_aware,
            "started_s": self.started_s,
            "commands": {"sent": self.cmds.stats.sent, "retries": self.cmds.stats.retries,
                         "acked": self.cmds.stats.acked, "failed": self.cmds.stats.failed},
            "switching": self.mission.switching["mode"],
            **({"onboard": dict(self.onboard.stats)} if self.onboard is not None else {}),
        }
