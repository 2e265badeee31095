"""The allocation: mocap and telemetry in, commands and the live counts out.

In: ``flotilla/<site>/mocap`` (where each boat is), ``telemetry/*`` (which
boats talk, which are e-stopped, which commands were acknowledged), the
radio bridge's heartbeat (``ready``: its fleet checks pass). Out:
``cmd/<boat>`` (:class:`~drivers.bus.Command` to go to a task,
:class:`~drivers.bus.Order` hold at the end), ``state``
(:class:`~drivers.bus.AllocationState`: X on every change).

Inside, the fleet (:class:`~ground_station.daemon.fleet.Fleet`, the live X
and the eligible boats) and the allocator
(:class:`~ground_station.daemon.allocator.Allocator`, seeded): per step,
the decisions due by now under the rates that held until now, then the
step's poses and telemetry to the fleet (the allocator's call order).

The mission starts when the radio bridge is ready and every boat is within
``circle_radius_m + daemon.capture_margin_m`` of a task: each boat is sent to the
task it counts at and the allocator's clock starts; ``duration_s`` later
every boat is sent a hold. :attr:`done` when every hold was acknowledged
(or given up) as the radio's telemetry reports. Records ``/daemon/phase``,
``/daemon/switch``, ``/daemon/counts``, and what the allocator consumed, so a
run replays (:mod:`ground_station.replay`): ``/daemon/fleet`` (every change of
the fleet: who made it, the boats that moved and their new task, eligible and
settled task) and ``/daemon/alloc`` (``start``: the generator's state and the
beta the allocator starts with; ``on_change``: each time it looked at the
fleet's changes, with the horizon of its last advance; ``end``: its last horizon).

Safe reaction: while the radio bridge or the mocap bridge is lost
(:mod:`.liveness`), or a radio bridge says it is not ready (its XBee came
back with other settings, :mod:`~ground_station.daemon.module_check`), no
switch is issued (a decision could not reach its boat, or would be drawn on
poses nobody updates); the boats keep their last
command. When both are back the allocator's clock is redrawn from that
instant (exponential clocks are memoryless, so this is still the exact law).
Likewise after a stall of its own (no step for ``STALL_S``: the process
was stopped): the switches that fell due meanwhile are not sent in a burst.
The operator's pause (``flotilla ctl pause``) is one more reason, ``"operator"``;
paused time, whatever the reason, is left out of the time averages and the
summary's ``duration_s`` and reported as ``paused_s``.

Under the mission's ``switching: onboard`` :attr:`onboard`, an
:class:`~ground_station.daemon.onboard_switching.OnboardSwitching`, takes the
allocator's place: the boats draw their own switches; it publishes the
configuration and the counts for the radio bridges to broadcast
(``switching/setup``, ``switching/counts``) and counts the boats' reports
(``switch/<boat>``, before the step's telemetry); a pause clears its ENABLED flag.

The operator desk (:attr:`operator`, :class:`~ground_station.daemon.operator.OperatorDesk`)
lives here: it is drained at the end of every step (pause and resume act on
this component; hold, e-stop and release take boats out of X at once and go
to the radio bridges as ``operator`` orders).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from drivers.bus import keys as K
from drivers.bus.messages import AllocationState, Command, MocapFrame, Order, Telemetry

from ...errors import FlotillaError
from ...mission.sections import DAEMON_DEFAULTS
from ..allocator import Allocator
from ..fleet import Fleet
from ..onboard_switching import OnboardSwitching
from ..operator import OperatorDesk
from .liveness import SILENT_S, Presence
from .radio import radio_nodes

NODE = "allocation"
NEEDS = ("radio", "mocap")    # peers without which no switch is issued (one radio; else radio0, ...)
STALL_S = SILENT_S            # a gap between two steps longer than this: this process stalled


class DaemonError(FlotillaError):
    exit_status = 2


def body_lut(team):
    """Rigid body id -> boat index (-1: no boat) as an array, for :func:`frame_to_fleet`."""
    bodies = [b.rigid_body_id for b in team]
    lut = np.full(max([0, *bodies]) + 1, -1, dtype=np.int64)
    lut[[i for i in bodies if i >= 0]] = [k for k, i in enumerate(bodies) if i >= 0]
    return lut


def frame_to_fleet(fleet, lut, poses, t_s):
    """A bus :class:`~drivers.bus.MocapFrame`'s poses (``(body_id, x_m, y_m, yaw_rad, valid)``
    tuples) into ``fleet`` at ``t_s`` in one :meth:`Fleet.update_poses` call: the valid poses
    of the bodies ``lut`` (:func:`body_lut`) names. The tuples are flattened with
    ``np.fromiter`` (a third of what ``np.array`` of the tuples costs at 1,000 bodies)."""
    n = len(poses)
    if not n:
        return
    a = np.fromiter(itertools.chain.from_iterable(poses), dtype=float, count=5 * n).reshape(n, 5)
    body = a[:, 0].astype(np.int64)
    inside = (body >= 0) & (body < len(lut))
    ix = np.where(inside, lut[np.where(inside, body, 0)], -1)
    keep = (ix >= 0) & (a[:, 4] > 0)
    if keep.any():
        fleet.update_poses(ix[keep], a[keep, 1], a[keep, 2], t_s)


def rng_state(rng):
    """A numpy Generator's bit-generator state as JSON (its big integers as hex strings)."""
    st = rng.bit_generator.state
    inner = {k: hex(v) if isinstance(v, int) else v for k, v in st["state"].items()}
    return {**st, "state": inner}


def rng_from_state(state):
    """The Generator :func:`rng_state` wrote down, at that state."""
    bg = getattr(np.random, state["bit_generator"])()
    bg.state = {**state, "state": {k: int(v, 16) if isinstance(v, str) else v
                                   for k, v in state["state"].items()}}
    return np.random.Generator(bg)


def daemon_settings(mission):
    """The mission's ``daemon`` section over its defaults (policy, thresholds, timeout)."""
    return {**DAEMON_DEFAULTS, **(getattr(mission, "daemon", None) or {})}


class AllocationComponent:
    def __init__(self, mission, bus, clock, record, rng, duration_s=None, policy=None,
                 transit_aware=None, ready_timeout_s=None, boats=None, node=NODE, resume=None,
                 resume_stops=None, resume_paused=False):
        """``policy``, ``transit_aware``, ``ready_timeout_s``: None takes the mission's
        ``daemon`` section (``flotilla run`` flags override it). ``resume``: {boat name:
        task index} a killed run had commanded (:mod:`~ground_station.daemon.resume`):
        the mission starts once every boat is seen and heard, wherever it is, and sends
        each boat to that task instead of the one it is near; ``resume_stops`` ({boat:
        "hold" | "estop"}) and ``resume_paused``: the operator's stops and pause in force
        when it was killed, put back before the first go."""
        if not isinstance(rng, np.random.Generator):
            raise DaemonError("daemon: rng must be a seeded numpy.random.Generator")
        cfg = daemon_settings(mission)
        self.mission = mission
        self.clock = clock
        self.record = record
        self.rng = rng
        self.duration_s = float(mission.duration_s if duration_s is None else duration_s)
        self.policy = cfg["policy"] if policy is None else policy
        self.transit_aware = bool(cfg["transit_aware"] if transit_aware is None else transit_aware)
        self.ready_timeout_s = float(cfg["ready_timeout_s"] if ready_timeout_s is None
                                     else ready_timeout_s)
        team = list(boats if boats is not None else mission.boats)
        names = [b.name for b in team]
        self.boat_of_body = {b.rigid_body_id: b.name for b in team}
        # rigid body id -> boat index, as an array: a frame's poses go to the fleet in one call
        self._body_lut = body_lut(team)
        self.fleet = Fleet(mission, mission.circle_radius_m + cfg["capture_margin_m"],
                           stale_s=cfg["pose_stale_s"], lost_s=cfg["pose_lost_s"],
                           policy=self.policy, boats=names)
        site = bus.site
        self._mocap = bus.subscriber(K.mocap(site))
        self._tel = bus.subscriber(K.telemetry_all(site))
        self._cmd = {n: bus.publisher(K.cmd(site, n)) for n in names}
        self._state = bus.publisher(K.state(site))
        self.radio_nodes = tuple(radio_nodes(mission))
        self.needs = self.radio_nodes + ("mocap",)      # every radio bridge, and the mocap bridge
        self.presence = Presence(bus, node, watch=self.needs)
        self.allocator = None
        self.started_s = None
        self.finished_s = None
        self.pauses = set()          # why no switch is issued now ("radio lost", "operator", ...)
        self.paused_s = 0.0          # running time with a pause held, seconds
        self.onboard = None          # OnboardSwitching under switching: onboard
        self.switches = {n: 0 for n in names}
        self._seq = {n: 0 for n in names}
        self._hold_seq = {}
        self.acked_seq = {n: 0 for n in names}
        self.failed_seq = {n: 0 for n in names}
        self._heard_s = {n: -1.0 for n in names}     # telemetry's t_s: when the radio last heard it
        self._x_area = np.zeros(mission.n_tasks)      # integral of X dt since the start
        self._x2_area = np.zeros(mission.n_tasks)     # integral of X^2 dt
        self._last_counts = None
        self._last_t = None
        self._last_step_s = None
        self.resume_assignment = None if resume is None else {n: int(resume[n]) for n in names}
        self.resume_stops, self.resume_paused = dict(resume_stops or {}), bool(resume_paused)
        if (getattr(mission, "switching", None) or {}).get("mode") == "onboard":
            self.onboard = OnboardSwitching(self, bus, rng, self.transit_aware)
        self.operator = OperatorDesk(self, bus)
        self.fleet.journal = self._journal_fleet

    def record_config(self, config, switching):
        """``/daemon/config``: ``config`` (:func:`ground_station.daemon.station.run_config`:
        the mission's text, the seed, the generator) and this allocation's settings."""
        self.record.add("/daemon/config", self.clock.now_us, **config, duration_s=self.duration_s,
                        policy=self.policy, transit_aware=self.transit_aware,
                        ready_timeout_s=self.ready_timeout_s,
                        capture_radius_m=self.fleet.capture_radius_m, boats=list(self.fleet.boats),
                        switching=switching)

    # --- the loop ---------------------------------------------------------------
    def step(self):
        now = self.clock.monotonic()
        running = self.started_s is not None and self.finished_s is None
        stalled = self._last_step_s is not None and now - self._last_step_s > STALL_S
        self._last_step_s = now
        if running:
            self._accumulate(now)
            end = self.started_s + self.duration_s
            if stalled and not self.pauses and self.onboard is None:
                # this process did not run for a while (SIGSTOP, a swap storm): the switches
                # due meanwhile are not sent in a burst; the clock is redrawn from now
                self.allocator.on_change(now)
                self.record.add("/daemon/phase", self.clock.now_us, phase="stalled",
                                x=[int(c) for c in self.fleet.counts()])
            if not self.pauses:
                for d in self.allocator.advance(min(now, end)):
                    self._switch(d)
            if now >= end:
                self._finish(now)
        self._inputs(now)
        self._peers(now)
        self.fleet.tick(now)
        if self.onboard is not None:
            self.onboard.tick(now)
        if self.started_s is None:
            if self._radios_ready() and self._fleet_ready():
                self._start(now)
            elif now >= self.ready_timeout_s:
                self.check_ready(now)
        self.publish_counts(now)
        self.operator.apply(now)        # after the switches due by now: actions take effect at now
        self.publish_counts(now)        # X as the operator's holds left it, at now
        self.operator.poll(now)

    def publish_counts(self, now):
        """Record and publish X when it changed: at the end of every step, before and after
        the operator's actions of the step (a hold takes a boat out of X at that instant)."""
        counts = self.fleet.counts()
        if self._last_counts is None or not np.array_equal(counts, self._last_counts):
            self._last_counts = counts.copy()
            x = [int(c) for c in counts]
            # time_s: the step X holds from (what the summary integrates; on the wall clock
            # the record's time is read later)
            self.record.add("/daemon/counts", self.clock.now_us, x=x, team=int(self.fleet.team_size),
                            time_s=self._step_time())
            self._state.put(AllocationState(float(now), tuple(x)))

    def _inputs(self, now):
        fleet, lut = self.fleet, self._body_lut
        for _key, msg in self._mocap.drain():
            if type(msg) is MocapFrame:
                frame_to_fleet(fleet, lut, msg.poses, now)
        if self.onboard is not None:
            self.onboard.take_reports(now)     # before the telemetry that may follow a switch
        for key, msg in self._tel.drain():
            name = K.boat_of(key)
            if name not in self.switches or type(msg) is not Telemetry:
                continue
            if msg.t_s != self._heard_s[name]:    # the boat talked (not only news of an ACK)
                self._heard_s[name] = msg.t_s
                fleet.update_telemetry(name, {"state": msg.state}, now)
                if self.onboard is not None:
                    self.onboard.on_telemetry(name, msg.task, now)
            self.acked_seq[name] = max(self.acked_seq[name], msg.last_seq)
            self.failed_seq[name] = max(self.failed_seq[name], msg.counter("failed_seq", 0))

    def _peers(self, now):
        for ch in self.presence.step(now, ready=self.started_s is not None):
            self.record.add("/daemon/peer", self.clock.now_us, node=self.presence.node,
                            peer=ch.node, alive=ch.alive, why=ch.why)
        if self.started_s is None or self.finished_s is not None:
            return
        for n in self.needs:
            (self.pause if not self.presence.peers[n].alive else self.resume)(f"{n} lost")
        for n in self.radio_nodes:              # alive, but its XBee is not as it was
            radio = self.presence.peers[n]
            (self.pause if radio.alive and not radio.ready else self.resume)(f"{n} not ready")

    def _fleet_ready(self):
        """Every boat counted at a task; resuming: every boat seen and heard (not lost),
        wherever it is (a boat the killed run left in transit is sent on at the start)."""
        if self.resume_assignment is not None:
            return all(self.fleet.state(n) != "lost" for n in self.fleet.boats)
        return all(self.fleet.counted_at(n) is not None for n in self.fleet.boats)

    def _radios_ready(self):
        """Every radio bridge heard and ready (each its own module answering, its boats heard)."""
        return all(self.presence.peers[n].alive and self.presence.peers[n].ready
                   for n in self.radio_nodes)

    def _step_time(self):
        """The time of this component's latest step, s: where the summary's integrals cut."""
        return float(self.clock.monotonic() if self._last_step_s is None else self._last_step_s)

    @property
    def paused(self):
        return bool(self.pauses)

    def pause(self, reason):
        """Issue no switch until :meth:`resume` of every reason given (boats keep their task)."""
        if reason in self.pauses or self.finished_s is not None:
            return
        self.pauses.add(reason)
        if len(self.pauses) == 1:
            if self.onboard is not None:
                self.onboard.pause(self.clock.monotonic())     # the boats stop drawing
            self.record.add("/daemon/phase", self.clock.now_us, phase="paused", reason=reason,
                            x=[int(c) for c in self.fleet.counts()], time_s=self._step_time())

    def resume(self, reason):
        """Drop one reason to pause; with none left, switching goes on from now."""
        if reason not in self.pauses:
            return
        self.pauses.discard(reason)
        if not self.pauses and self.allocator is not None and self.finished_s is None:
            now = self.clock.monotonic()
            if self.onboard is not None:
                self.onboard.resume(now)        # the boats draw again
            else:
                self.allocator.on_change(now)   # redraw the clock from now (memoryless)
            self.record.add("/daemon/phase", self.clock.now_us, phase="resumed",
                            x=[int(c) for c in self.fleet.counts()], time_s=self._step_time())

    # --- what goes out ------------------------------------------------------------
    def _next_seq(self, name):
        self._seq[name] = s = self._seq[name] % 0xFFFFFFFF + 1
        return s

    def _go(self, name, task):
        x, y = self.mission.tasks[task].position_m
        # the assignment, for a restarted station (flotilla run --resume)
        self.record.add("/daemon/assign", self.clock.now_us, boat=name, task=int(task))
        self._cmd[name].put(Command(self._next_seq(name), int(task), float(x), float(y),
                                    float(self.mission.circle_radius_m)))

    def _start(self, now):
        self.started_s = now
        resume = self.resume_assignment
        self.record.add("/daemon/phase", self.clock.now_us, phase="started",
                        x=[int(c) for c in self.fleet.counts()],
                        **({} if resume is None else {"resumed": True}))
        if resume is not None and (self.resume_stops or self.resume_paused):
            self.operator.restore(self.resume_stops, self.resume_paused, now)   # before any go
        for name in self.fleet.boats:
            if resume is None:
                task = self.fleet.counted_at(name)
                self.fleet.command_sent(name, task, now)
            else:                   # where the killed run had sent it (replay: a fleet change)
                task = resume[name]
                self.fleet.command_sent(name, task, now, by="resume")
            self._go(name, task)     # a boat the operator stopped: the radio withholds it until release
        if self.onboard is not None:
            self.allocator = self.onboard
            self.onboard.start(now)
            if self.pauses:
                self.onboard.pause(now)
        else:
            state = rng_state(self.rng)            # before the allocator's first draw
            self.allocator = Allocator(self.mission, self.fleet, self.rng,
                                       transit_aware=self.transit_aware, start_s=now)
            self.record.add("/daemon/alloc", self.clock.now_us, call="start", time_s=float(now),
                            rng_state=state, transit_aware=self.transit_aware,
                            beta=self.allocator.edge_rates.b.tolist(),
                            edges=[list(e) for e in self.allocator.edge_rates.edges])
            self.allocator.journal = self._journal_alloc
        self._last_t = now

    def _switch(self, d):
        self.switches[d.boat] += 1
        self.record.add("/daemon/switch", int(round(d.t_s * 1e6)), boat=d.boat, src=d.src, dst=d.dst)
        self._go(d.boat, d.dst)

    def _journal_fleet(self, by, t_s, boats, where, eligible, settled, subject):
        a = self.allocator
        h = getattr(a, "advanced_s", None)
        self.record.add("/daemon/fleet", self.clock.now_us, by=by, time_s=float(t_s), boats=boats,
                        where=where, eligible=eligible, settled=settled, subject=subject,
                        advanced_s=h if h is not None and math.isfinite(h) else None)

    def _journal_alloc(self, t_s, advanced_s):
        self.record.add("/daemon/alloc", self.clock.now_us, call="on_change", time_s=float(t_s),
                        advanced_s=advanced_s if math.isfinite(advanced_s) else None)

    def _accumulate(self, now):
        t = min(now, self.started_s + self.duration_s)
        dt = t - self._last_t
        if dt > 0 and self.pauses:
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
        else:
            h = self.allocator.advanced_s
            self.record.add("/daemon/alloc", self.clock.now_us, call="end",
                            advanced_s=h if math.isfinite(h) else None)
        for name in self.fleet.boats:
            seq = self._hold_seq[name] = self._next_seq(name)
            self._cmd[name].put(Order(seq, "hold"))
        self.record.add("/daemon/phase", self.clock.now_us, phase="finished",
                        x=[int(c) for c in self.fleet.counts()],
                        end_s=float(min(now, self.started_s + self.duration_s)),
                        started_s=float(self.started_s), paused_s=float(self.paused_s))

    def pending(self, name):
        """A command to ``name`` not acknowledged (nor given up) yet, as the radio reports it."""
        return self._seq[name] > max(self.acked_seq[name], self.failed_seq[name])

    @property
    def done(self):
        """The mission ran its duration and every hold was acknowledged (or given up)."""
        return self.finished_s is not None and all(
            max(self.acked_seq[n], self.failed_seq[n]) >= s for n, s in self._hold_seq.items())

    def check_ready(self, now):
        """At the readiness timeout: one line naming why the mission did not start."""
        if self.started_s is not None:
            return
        if self._radios_ready():
            if self.resume_assignment is not None:
                lost = [n for n in self.fleet.boats if self.fleet.state(n) == "lost"]
                if lost:
                    raise DaemonError("; ".join(f"{n}: not seen and heard at the restart "
                                                f"(fleet state {self.fleet.state(n)})" for n in lost))
                return
            away = [n for n in self.fleet.boats if self.fleet.counted_at(n) is None]
            if away:
                raise DaemonError("; ".join(
                    f"{n}: not within {self.fleet.capture_radius_m:g} m of any task at the start "
                    f"(fleet state {self.fleet.state(n)})" for n in away))
        elif now >= self.ready_timeout_s + 2 * SILENT_S:
            bad = []
            for n in self.radio_nodes:
                p = self.presence.peers[n]
                if not (p.alive and p.ready):
                    k = "" if n == "radio" else f" --radio {n[len('radio'):]}"
                    bad.append(f"no ready radio bridge {n} on the bus in {now:.1f} s "
                               f"({'not heard' if not p.alive else 'its fleet checks fail'}: "
                               f"is `flotilla component radio{k}` running on this site?)")
            raise DaemonError("allocation: " + "; ".join(bad))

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
            "switching": (getattr(self.mission, "switching", None) or {}).get("mode", "station"),
            **({"onboard": dict(self.onboard.stats)} if self.onboard is not None else {}),
        }

    def close(self):
        self.operator.close()
        self.presence.close()
