"""Operator control of a running daemon: pause, resume, hold, estop, release.

A request (:class:`drivers.bus.messages.CtlRequest`: action, target ``BOAT`` or
``all``, sender ``user@host`` and pid, request id, how long the sender waits)
comes in through one door, :meth:`OperatorDesk.submit`, which only queues it
(thread-safe). Two callers use that door:

* :class:`OperatorServer`, a zenoh queryable on ``flotilla/<site>/ctl``
  (``flotilla ctl``, the operator view); its callback runs on a zenoh thread
  and only decodes and queues;
* the lockstep HIL's tests, which submit at chosen simulated times.

The daemon drains the queue on its stepping thread (:meth:`OperatorDesk.apply`,
once per step, after the switches due by then: an action takes effect at the
step's time, and every switch drawn before it was drawn under the rates that
held until then), follows the command manager's events
(:meth:`OperatorDesk.on_event`) and answers (:meth:`OperatorDesk.poll`).

Actions (``docs/daemon.md``, "Operator control"):

``pause all``
    the allocation's pause ``"operator"``: the allocator draws no switches; boats keep circling where they were
    sent. The paused time is left out of the summary's time averages and its
    ``duration_s`` and reported as ``paused_s``; the mission's end does not
    move (a tank run keeps its planned length).
``resume all``
    lifts that pause; with no other pause left (a lost radio or mocap
    bridge) the allocator's clock is redrawn from now on the live X. Exponential
    clocks are memoryless, so the process after the resume is the exact one,
    as if the paused time had been cut out.
``hold BOAT|all``
    a hold command (motors off, task kept; not latched); the boat leaves X
    (fleet state ``held``) so it is never chosen to switch. Done per boat
    when its ACK comes.
``estop all``
    the command manager's broadcast burst (15 copies, one per daemon step,
    so at 30 % loss a boat misses every copy with probability 1.4e-8).
    ``estop BOAT`` is a unicast e-stop retried until the boat's ACK (a
    broadcast would stop every boat). Each boat leaves X at once and is
    confirmed from what it sends after the e-stop went out: its ACK of the
    e-stop, or a status or heartbeat saying ESTOP (the command manager's
    confirmation; an older telemetry state never counts).
``release BOAT|all``
    a boat the operator held or e-stopped (or whose telemetry says ESTOP)
    gets a resume first when e-stopped (the only command that leaves the
    boats' e-stop latch: it leaves the boat IDLE, docs/protocol.md), then a
    go to the task the fleet has it commanded to (a *continue* would go to
    whatever the boat kept, which a superseded go may have left behind); it
    is back in X. Done per boat when the go's ACK comes (or the ACK of the
    allocator's next go for it, when that one supersedes the release's).

Answers (:class:`~drivers.bus.messages.CtlReply`): ``accepted`` (a final
answer follows), then ``done`` (every boat's outcome is the one wanted) or
``incomplete`` (some boat denied, failed or timed out, each named); or at once
``done`` (pause, resume, nothing to release) or ``refused`` with one line why
(unknown boat, unknown action, a boat given to pause, the mission finished).
The final answer goes out ``REPLY_MARGIN_S`` before the sender stops waiting.
Every request, its answer and who sent it are recorded on ``/daemon/operator``.
"""

from __future__ import annotations

import queue
from dataclasses import dataclass, field

from drivers.bus import keys
from drivers.bus.errors import DecodeError
from drivers.bus.messages import BoatOutcome, CtlReply, CtlRequest, decode, encode

ACTIONS = ("pause", "resume", "hold", "estop", "release")
FLEET_ONLY = ("pause", "resume")         # they act on the switching, not on a boat
REPLY_MARGIN_S = 0.3     # the final answer goes out this long before the sender gives up
MIN_WAIT_S = 0.2
MAV_RESULT_ACCEPTED = 0
TOPIC = "/daemon/operator"
PAUSE_REASON = "operator"     # the allocation's pauses are by reason: a lost peer cannot undo this


@dataclass
class _Open:
    """An action waiting for its boats' outcomes."""

    request: CtlRequest
    reply: object
    t0_s: float
    deadline_s: float
    want: str                 # the outcome that counts as success: held, confirmed, released
    cids: dict                # boat -> command id whose ACK settles it (None: the e-stop burst)
    outcomes: dict = field(default_factory=dict)   # boat -> (outcome, t_s)


class OperatorDesk:
    """The daemon's operator controls; ``station`` is the DaemonStation it acts on."""

    def __init__(self, station):
        self.station = station
        self._queue = queue.SimpleQueue()
        self.stopped = {}          # boat -> "hold" | "estop": what the operator did, until release
        self._open = []
        self._names = {link.system_id: name for name, link in station.boats.items()}

    @property
    def paused(self):
        """The operator's pause holds (the station's pause reason ``"operator"``)."""
        return PAUSE_REASON in self.station.allocation.pauses

    # --- any thread ---------------------------------------------------------------
    def submit(self, request, reply=None):
        """Queue ``request`` (a CtlRequest, or a str: why a request could not be read).

        ``reply(CtlReply, final)`` is called later on the daemon's stepping thread."""
        self._queue.put((request, reply))

    # --- the stepping thread ----------------------------------------------------------
    def apply(self, now):
        """Apply every queued request at ``now`` (seconds on the daemon's clock)."""
        while True:
            try:
                request, reply = self._queue.get_nowait()
            except queue.Empty:
                return
            if isinstance(request, str):
                self.station.record.add(TOPIC, self.station.clock.now_us, action="", target="",
                                        sender="", result="refused", detail=request)
                continue
            problem = self._problem(request)
            if problem:
                self._answer(request, reply, "refused", problem, final=True)
                continue
            names = list(self.station.boats) if request.target == "all" else [request.target]
            getattr(self, "_" + request.action)(request, reply, names, now)

    def on_event(self, ev):
        """A CommandEvent of the daemon's command manager."""
        name = self._names.get(ev.boat)
        for o in self._open:
            if name not in o.cids or name in o.outcomes:
                continue
            cid = o.cids[name]
            if o.want == "confirmed" and (ev.kind == "estop_confirmed" or (
                    ev.kind == "acked" and ev.command_kind == "estop"
                    and ev.result == MAV_RESULT_ACCEPTED)):
                o.outcomes[name] = ("confirmed", ev.t_s)
            elif o.want == "confirmed" and ev.kind == "failed" and ev.command_kind == "estop":
                o.outcomes[name] = ("failed", ev.t_s)
            elif cid is not None and ev.command_id == cid:
                if ev.kind == "acked":
                    o.outcomes[name] = (o.want if ev.result == MAV_RESULT_ACCEPTED
                                        else "denied", ev.t_s)
                elif ev.kind == "superseded" and o.want == "released" and self._newer_go(ev.boat):
                    o.cids[name] = self._newer_go(ev.boat)   # the allocator took it back: follow that go
                elif ev.kind in ("failed", "superseded", "cancelled"):
                    o.outcomes[name] = (ev.kind, ev.t_s)

    def _newer_go(self, sysid):
        gos = [c.command_id for c in self.station.cmds.pending(sysid) if c.kind == "go"]
        return gos[-1] if gos else None

    def poll(self, now):
        """Timeouts, and the final answers due."""
        for o in list(self._open):
            if now >= o.deadline_s:
                for name in o.cids:
                    o.outcomes.setdefault(name, ("timeout", now))
            if len(o.outcomes) == len(o.cids):
                self._open.remove(o)
                self._settle(o)

    def close(self):
        """The daemon stops: answer what is still open or queued."""
        for o in self._open:
            for name in o.cids:
                o.outcomes.setdefault(name, ("daemon_stopped", self.station.clock.monotonic()))
            self._settle(o)
        self._open = []
        while True:
            try:
                request, reply = self._queue.get_nowait()
            except queue.Empty:
                return
            if not isinstance(request, str):
                self._answer(request, reply, "refused", "the daemon is stopping", final=True)

    # --- the actions -----------------------------------------------------------------
    def _problem(self, r):
        st = self.station
        if r.action not in ACTIONS:
            return f"unknown action {r.action!r} (one of {', '.join(ACTIONS)})"
        if r.target != "all" and r.target not in st.boats:
            return (f"unknown boat {r.target!r}: this mission's boats are "
                    f"{', '.join(st.boats)} (or all)")
        if r.action in FLEET_ONLY and r.target != "all":
            return f"{r.action} acts on the whole fleet's switching: give all, not {r.target!r}"
        if st.finished_s is not None and r.action in ("pause", "resume", "release"):
            return f"the mission has finished and every boat is held: nothing to {r.action}"
        return None

    def _pause(self, r, reply, names, now):
        detail = "already paused" if self.paused else \
            f"switching paused at {now:.3f} s; boats keep circling"
        self.station.pause(PAUSE_REASON)
        self._answer(r, reply, "done", detail, final=True)

    def _resume(self, r, reply, names, now):
        if not self.paused:
            self._answer(r, reply, "done", "not paused", final=True)
            return
        self.station.resume(PAUSE_REASON)   # with no other reason left: the clock redrawn from now
        others = sorted(self.station.allocation.pauses)
        detail = (f"switching resumed at {now:.3f} s" if not others else
                  f"operator pause lifted at {now:.3f} s; still paused: {', '.join(others)}")
        self._answer(r, reply, "done", detail, final=True)

    def _hold(self, r, reply, names, now):
        st = self.station
        cids = {}
        for name in names:
            cids[name] = st.cmds.hold(st.boats[name].system_id)
            st.fleet.set_held(name, True, now)
            self.stopped.setdefault(name, "hold")
        self._wait(r, reply, now, "held", cids, "hold sent (motors off, task kept)")

    def _estop(self, r, reply, names, now):
        st = self.station
        if r.target == "all":
            st.cmds.estop_all([link.system_id for link in st.boats.values()])
            cids = dict.fromkeys(names)
            how = f"broadcast e-stop, {st.cmds.estop_copies} copies"
        else:
            cids = {names[0]: st.cmds.estop(st.boats[names[0]].system_id)}
            how = "unicast e-stop, retried until acknowledged"
        for name in names:
            st.fleet.set_held(name, True, now)
            self.stopped[name] = "estop"
        self._wait(r, reply, now, "confirmed", cids, how)

    def _release(self, r, reply, names, now):
        st = self.station
        chosen = [n for n in names if n in self.stopped or st.fleet.state(n) == "estopped"]
        if not chosen:
            self._answer(r, reply, "done", f"nothing to release: {r.target} is not held or "
                         "e-stopped", final=True)
            return
        cids = {}
        for name in chosen:
            sysid = st.boats[name].system_id
            cid = None
            if self.stopped.pop(name, None) == "estop" or st.fleet.state(name) == "estopped":
                cid = st.cmds.resume(sysid)              # leaves the latch: the boat idles
            task = st.fleet.commanded(name)
            if task is not None and st.started_s is not None:
                x, y = st.mission.tasks[task].position_m
                cid = st.cmds.go(sysid, task, x, y, st.mission.circle_radius_m)
            st.fleet.set_held(name, False, now)
            cids[name] = cid
        self._wait(r, reply, now, "released", cids, "a resume where e-stopped, then a go to "
                   "the commanded task")
        o = self._open[-1]
        for name, cid in cids.items():
            if cid is None:                              # before the start: nothing to send
                o.outcomes[name] = ("released", now)

    # --- answers ---------------------------------------------------------------------
    def _wait(self, r, reply, now, want, cids, how):
        wait = max(MIN_WAIT_S, r.timeout_s - REPLY_MARGIN_S)
        self._open.append(_Open(r, reply, now, now + wait, want, cids))
        self._answer(r, reply, "accepted", f"{how}; answering per boat within {wait:.1f} s")

    def _settle(self, o):
        boats = tuple(BoatOutcome(n, o.outcomes[n][0], max(0.0, o.outcomes[n][1] - o.t0_s))
                      for n in o.cids)
        bad = [f"{b.boat} {b.outcome}" for b in boats if b.outcome != o.want]
        if bad:
            self._answer(o.request, o.reply, "incomplete", "; ".join(bad), boats, final=True)
        else:
            self._answer(o.request, o.reply, "done", f"every boat {o.want}", boats, final=True)

    def _answer(self, r, reply, status, detail, boats=(), final=False):
        st = self.station
        st.record.add(TOPIC, st.clock.now_us, action=r.action, target=r.target,
                      sender=f"{r.sender} pid {r.pid}", result=status, detail=detail,
                      request_id=r.request_id, sent_unix_s=r.sent_unix_s,
                      boats=[[b.boat, b.outcome, round(b.after_s, 6)] for b in boats])
        if reply is not None:
            detail = detail.encode("utf-8")[:1000].decode("utf-8", "ignore")   # the schema's bound
            reply(CtlReply(r.request_id, status, st.clock.monotonic(), detail, boats), final)


class OperatorServer:
    """The desk on the bus: a zenoh queryable on ``flotilla/<site>/ctl``.

    Each query's payload is a CtlRequest; the replies are CtlReply payloads,
    the last one finalizing the query. Close it before its Bus."""

    def __init__(self, bus, desk):
        self.key = keys.ctl(bus.site)
        self.desk = desk
        self.unanswered = 0        # replies the sender was no longer there to take
        self._queryable = bus.session.declare_queryable(self.key, self._on_query)

    def _on_query(self, query):
        # On a zenoh thread holding the GIL: decode and hand over, nothing more.
        payload = query.payload
        try:
            request = decode(payload.to_bytes() if payload is not None else b"")
            if not isinstance(request, CtlRequest):
                raise DecodeError(f"a {type(request).__name__}, not a CtlRequest")
        except DecodeError as err:
            why = f"{self.key}: not a CtlRequest ({err})"
            query.reply_err(why)
            query.drop()
            self.desk.submit(why)
            return
        self.desk.submit(request, _QueryReply(self, query))

    def close(self):
        if self._queryable is not None:
            self._queryable.undeclare()
            self._queryable = None


class _QueryReply:
    def __init__(self, server, query):
        self.server, self.query = server, query

    def __call__(self, msg, final):
        import zenoh

        try:
            self.query.reply(self.server.key, encode(msg))
            if final:
                self.query.drop()
        except zenoh.ZError:
            self.server.unanswered += 1            # the sender stopped waiting
