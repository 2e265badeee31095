"""Operator control of a running daemon: pause, resume, hold, estop, release.

One entry point, :meth:`OperatorDesk.submit` (thread-safe): a request
(:class:`drivers.bus.messages.CtlRequest`: action, target ``BOAT`` or ``all``,
sender ``user@host`` and pid, request id, how long the sender waits) and a
``reply(CtlReply, final)`` callable. It only queues. Its callers:

* :class:`OperatorServer`, a zenoh queryable on ``flotilla/<site>/ctl``
  (``flotilla ctl``, the operator view or dashboard: the same query); its
  callback runs on a zenoh thread and only decodes and queues;
* the lockstep HIL's tests and ``flotilla run --sim --replay-ctl``, which
  submit at chosen simulated times.

The desk belongs to the allocation (:class:`~.components.allocation.AllocationComponent`
holds one, in one process and as a process of its own): the allocation
drains the queue at the end of each of its steps (:meth:`OperatorDesk.apply`),
after the switches due by then, so an action takes effect at that step's
time on the allocation's clock, and every switch drawn before it was drawn
under the rates that held until then. Pause and resume act on the
allocation itself; hold, e-stop and release leave the fleet's counts at once
(``Fleet.set_held``) and go out on the bus as
:class:`~drivers.bus.messages.OperatorOrder` (``flotilla/<site>/operator``,
one order for ``all`` or one per boat) to every radio bridge, each of which
takes it for its own boats (:mod:`.components.operator_orders`) and reports
each boat's outcome as an :class:`~drivers.bus.messages.OperatorOutcome`
(``outcome/<boat>``). The desk collects them (:meth:`OperatorDesk.poll`),
times out the boats no radio answered for, and answers.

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
    each radio bridge's broadcast burst (15 copies, one per daemon step,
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
    go to the task the allocation last sent it to (a *continue* would go to
    whatever the boat kept, which a superseded go may have left behind); it
    is back in X. Done per boat when the go's ACK comes (or the ACK of the
    allocator's next go for it, when that one supersedes the release's).

Answers (:class:`~drivers.bus.messages.CtlReply`): ``accepted`` (a final
answer follows), then ``done`` (every boat's outcome is the one wanted) or
``incomplete`` (some boat denied, failed or timed out, each named); or at once
``done`` (pause, resume, nothing to release) or ``refused`` with one line why
(unknown boat, unknown action, a boat given to pause, the mission finished).
The final answer goes out ``REPLY_MARGIN_S`` before the sender stops waiting.
Every request, its answer and who sent it are recorded on ``/daemon/operator``
(with the request's ``timeout_s``, so a recorded run's requests can be
submitted again at the same steps: ``flotilla run --sim --replay-ctl``).
"""

from __future__ import annotations

import queue
from dataclasses import dataclass, field

from drivers.bus import keys
from drivers.bus.errors import DecodeError
from drivers.bus.messages import (BoatOutcome, CtlReply, CtlRequest, OperatorOrder, OperatorOutcome,
                                  decode, encode)

from .commands import ESTOP_COPIES

ACTIONS = ("pause", "resume", "hold", "estop", "release")
FLEET_ONLY = ("pause", "resume")         # they act on the switching, not on a boat
REPLY_MARGIN_S = 0.3     # the final answer goes out this long before the sender gives up
MIN_WAIT_S = 0.2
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
    ids: dict                 # boat -> the action id of the order whose outcome settles it
    outcomes: dict = field(default_factory=dict)   # boat -> (outcome, t_s)


class OperatorDesk:
    """The operator controls of ``allocation`` (an AllocationComponent) on its ``bus``."""

    def __init__(self, allocation, bus):
        self.allocation = allocation
        self._queue = queue.SimpleQueue()
        self.stopped = {}          # boat -> "hold" | "estop": what the operator did, until release
        self._open = []
        self._orders = bus.publisher(keys.operator(bus.site))
        self._outcomes = bus.subscriber(keys.outcome_all(bus.site))
        self._action_id = 0

    @property
    def paused(self):
        """The operator's pause holds (the allocation's pause reason ``"operator"``)."""
        return PAUSE_REASON in self.allocation.pauses

    @property
    def boats(self):
        return self.allocation.fleet.boats

    # --- any thread: the one entry point ----------------------------------------------
    def submit(self, request, reply=None):
        """Queue ``request`` (a CtlRequest, or a str: why a request could not be read).

        ``reply(CtlReply, final)`` is called later on the allocation's stepping thread:
        ``final`` False for ``accepted``, True for the last answer."""
        self._queue.put((request, reply))

    # --- the stepping thread ----------------------------------------------------------
    def apply(self, now):
        """Apply every queued request at ``now`` (seconds on the allocation's clock)."""
        a = self.allocation
        while True:
            try:
                request, reply = self._queue.get_nowait()
            except queue.Empty:
                return
            if isinstance(request, str):
                a.record.add(TOPIC, a.clock.now_us, action="", target="",
                             sender="", result="refused", detail=request)
                continue
            problem = self._problem(request)
            if problem:
                self._answer(request, reply, "refused", problem, final=True)
                continue
            names = list(self.boats) if request.target == "all" else [request.target]
            getattr(self, "_" + request.action)(request, reply, names, now)

    def poll(self, now):
        """The radio bridges' outcomes, timeouts, and the final answers due."""
        for key, msg in self._outcomes.drain():
            if type(msg) is not OperatorOutcome:
                continue
            for o in self._open:
                if o.ids.get(msg.boat) == msg.action_id and msg.boat not in o.outcomes:
                    o.outcomes[msg.boat] = (msg.outcome, now)
        for o in list(self._open):
            if now >= o.deadline_s:
                for name in o.ids:
                    o.outcomes.setdefault(name, ("timeout", now))
            if len(o.outcomes) == len(o.ids):
                self._open.remove(o)
                self._settle(o)

    def close(self):
        """The daemon stops: answer what is still open or queued."""
        for o in self._open:
            for name in o.ids:
                o.outcomes.setdefault(name, ("daemon_stopped", self.allocation.clock.monotonic()))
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
        a = self.allocation
        if r.action not in ACTIONS:
            return f"unknown action {r.action!r} (one of {', '.join(ACTIONS)})"
        if r.target != "all" and r.target not in self.boats:
            return (f"unknown boat {r.target!r}: this mission's boats are "
                    f"{', '.join(self.boats)} (or all)")
        if r.action in FLEET_ONLY and r.target != "all":
            return f"{r.action} acts on the whole fleet's switching: give all, not {r.target!r}"
        if a.finished_s is not None and r.action in ("pause", "resume", "release"):
            return f"the mission has finished and every boat is held: nothing to {r.action}"
        return None

    def restore(self, stopped, paused, now):
        """A resumed run (``flotilla run --resume``): the killed run's operator stops
        ({boat: "hold" | "estop"}) and pause in force again, before the first go: each
        boat held in the fleet and ordered stopped on its radio (which then withholds
        its go until a release), the allocation paused. Recorded on ``/daemon/operator``
        (action ``restore``)."""
        fleet = self.allocation.fleet
        for name, how in sorted(stopped.items()):
            if name not in fleet.boats:
                continue
            fleet.set_held(name, True, now)
            self.stopped[name] = how
            self._order(how, name, now)
        if paused:
            self.allocation.pause(PAUSE_REASON)
        a = self.allocation
        a.record.add(TOPIC, a.clock.now_us, action="restore", target="all",
                     sender="flotilla run --resume", result="done",
                     detail=(f"{len(stopped)} boat(s) stopped by the operator stay stopped"
                             + ("; switching stays paused" if paused else "")),
                     stopped=dict(stopped), paused=bool(paused), boats=[])

    def _order(self, kind, target, now):
        """Publish one OperatorOrder; returns its action id."""
        self._action_id = self._action_id % 0xFFFFFFFF + 1
        self._orders.put(OperatorOrder(self._action_id, float(now), kind, target))
        return self._action_id

    def _pause(self, r, reply, names, now):
        detail = "already paused" if self.paused else \
            f"switching paused at {now:.3f} s; boats keep circling"
        self.allocation.pause(PAUSE_REASON)
        self._answer(r, reply, "done", detail, final=True)

    def _resume(self, r, reply, names, now):
        if not self.paused:
            self._answer(r, reply, "done", "not paused", final=True)
            return
        self.allocation.resume(PAUSE_REASON)   # with no other reason left: the clock redrawn from now
        others = sorted(self.allocation.pauses)
        detail = (f"switching resumed at {now:.3f} s" if not others else
                  f"operator pause lifted at {now:.3f} s; still paused: {', '.join(others)}")
        self._answer(r, reply, "done", detail, final=True)

    def _hold(self, r, reply, names, now):
        fleet = self.allocation.fleet
        aid = self._order("hold", r.target, now)
        for name in names:
            fleet.set_held(name, True, now)
            self.stopped.setdefault(name, "hold")
        self._wait(r, reply, now, "held", dict.fromkeys(names, aid), "hold sent (motors off, task kept)")

    def _estop(self, r, reply, names, now):
        fleet = self.allocation.fleet
        aid = self._order("estop", r.target, now)
        how = (f"broadcast e-stop, {ESTOP_COPIES} copies from each radio" if r.target == "all"
               else "unicast e-stop, retried until acknowledged")
        for name in names:
            fleet.set_held(name, True, now)
            self.stopped[name] = "estop"
        self._wait(r, reply, now, "confirmed", dict.fromkeys(names, aid), how)

    def _release(self, r, reply, names, now):
        fleet = self.allocation.fleet
        chosen = [n for n in names if n in self.stopped or fleet.state(n) == "estopped"]
        if not chosen:
            self._answer(r, reply, "done", f"nothing to release: {r.target} is not held or "
                         "e-stopped", final=True)
            return
        ids = {}
        for name in chosen:                  # one order each: only these boats are released
            self.stopped.pop(name, None)
            fleet.set_held(name, False, now)
            ids[name] = self._order("release", name, now)
        self._wait(r, reply, now, "released", ids, "a resume where e-stopped, then a go to "
                   "the commanded task")

    # --- answers ---------------------------------------------------------------------
    def _wait(self, r, reply, now, want, ids, how):
        wait = max(MIN_WAIT_S, r.timeout_s - REPLY_MARGIN_S)
        self._open.append(_Open(r, reply, now, now + wait, want, ids))
        self._answer(r, reply, "accepted", f"{how}; answering per boat within {wait:.1f} s")

    def _settle(self, o):
        boats = tuple(BoatOutcome(n, o.outcomes[n][0], max(0.0, o.outcomes[n][1] - o.t0_s))
                      for n in o.ids)
        bad = [f"{b.boat} {b.outcome}" for b in boats if b.outcome != o.want]
        if bad:
            self._answer(o.request, o.reply, "incomplete", "; ".join(bad), boats, final=True)
        else:
            self._answer(o.request, o.reply, "done", f"every boat {o.want}", boats, final=True)

    def _answer(self, r, reply, status, detail, boats=(), final=False):
        a = self.allocation
        a.record.add(TOPIC, a.clock.now_us, action=r.action, target=r.target,
                     sender=f"{r.sender} pid {r.pid}", result=status, detail=detail,
                     request_id=r.request_id, sent_unix_s=r.sent_unix_s, timeout_s=r.timeout_s,
                     boats=[[b.boat, b.outcome, round(b.after_s, 6)] for b in boats])
        if reply is not None:
            detail = detail.encode("utf-8")[:1000].decode("utf-8", "ignore")   # the schema's bound
            reply(CtlReply(r.request_id, status, a.clock.monotonic(), detail, boats), final)


def recorded_requests(entries):
    """``[(t_us, CtlRequest or str)]``: the requests a record's ``/daemon/operator`` entries
    answered, each at the time it was applied (its first answer), in order; a str is a
    request that could not be read (recorded with its reason). ``entries``:
    ``(topic, t_us, fields)`` as :func:`ground_station.recorder.read_mcap` gives them."""
    out, seen = [], set()
    for topic, t_us, m in entries:
        if topic != TOPIC:
            continue
        if not m.get("action"):
            out.append((t_us, m["detail"]))
            continue
        if m["action"] == "restore":          # a resumed run's own act (OperatorDesk.restore)
            continue
        rid = m["request_id"]
        if rid in seen:
            continue
        seen.add(rid)
        sender, _, pid = m["sender"].rpartition(" pid ")
        out.append((t_us, CtlRequest(rid, m["action"], m["target"], sender, int(pid),
                                     float(m["sent_unix_s"]), float(m["timeout_s"]))))
    return out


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
