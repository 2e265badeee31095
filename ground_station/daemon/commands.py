"""Commands to the boats through the radio bridge: ids, retries, the e-stop burst.

Pure: the clock (``clock()`` -> seconds) and the send function
(``send(target_system, msg)``, ``target_system`` 0 for a broadcast; it
encodes a *new* MAVLink frame every call) are passed in; nothing here reads
a clock, a socket or a random source. The daemon calls :meth:`poll` often
(every pass of its loop) and feeds it the boats' COMMAND_ACKs
(:meth:`on_ack`) and telemetry states (:meth:`on_status`); what happened
comes back from :meth:`pop_events`. Boats are MAVLink system ids.

Rules (docs/protocol.md "Command ids"):

* every command gets a **command id** (1..65535, one counter for the whole
  station, so a broadcast's id is never a boat's last unicast id; start it
  somewhere random, ``first_id``, so that a restarted station does not reuse
  the id a boat remembers); the boat acts on an id once and answers a
  repeat with the first result;
* per boat one command is in flight at a time, the rest wait in order; the
  one in flight is resent (the same message, so the same id, in a new frame)
  every ``retry_s`` until the boat's COMMAND_ACK with that id and MAV_CMD,
  ``attempts`` times; then the boat is reported **unresponsive**
  (once, until it ACKs a command again: its telemetry may still come
  through while it hears nothing) and
  - a **go** is kept and resent every ``slow_retry_s`` until it is
    acknowledged or superseded: the allocation counts the boat at its new
    task from the moment the go is sent (the commanded policy), so a go
    given up would leave X counting a boat where it never went (a radio
    down for 5 s outlasts the ``attempts``);
  - any other command has **failed** (its sender is told: the operator's
    order, the mission's final hold) and the next queued command is tried;
* an ACK with any other id (a superseded go, an answer that came late) is
  ignored (``stats.stale_acks``);
* a new command for a boat **supersedes** its un-acked go commands (in
  flight or queued): a newer go replaces the target, and a stop makes the
  go moot; the superseded go is reported, and the boat's task is then what
  its telemetry says;
* **e-stop of the fleet** (:meth:`estop_all`): one broadcast COMMAND_INT
  with one id, sent ``estop_copies`` times (15) at least ``estop_spacing_s``
  apart (one copy per :meth:`poll`), so that at 30 % loss a boat misses
  every copy with probability 0.3**15 = 1.4e-8. Every queued command is
  cancelled, and nothing else is sent until the last copy is out (a resume
  must never overtake a copy: the copy would stop the boat again). Each
  boat is **confirmed** by a status saying ESTOP or an ACK of that id; one
  not confirmed ``estop_confirm_s`` after the last copy is reported and gets
  a unicast e-stop with retries (a resume for it first drops this).
"""

from collections import deque
from dataclasses import dataclass, field

from drivers.mavlink import messages as P

ESTOP_STATE = 4              # FLOTILLA_BOAT_STATE_ESTOP (docs/protocol.md)
MAV_RESULT_ACCEPTED = 0
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_DO_FLIGHTTERMINATION = 185

RETRY_S = 0.3                # a boat answers within ~50 ms; the XBee's MAC retries take < 0.1 s
ATTEMPTS = 10
SLOW_RETRY_S = 1.0           # a go past its ATTEMPTS: resent this often until acknowledged
PERSISTENT = ("go",)         # the kinds never given up
ESTOP_COPIES = 15            # 0.3**15 = 1.4e-8
ESTOP_SPACING_S = 0.005
ESTOP_CONFIRM_S = 2.5        # two 1 Hz statuses and some
_EPS = 1e-9
ACK_HISTORY = 1024           # latest ACK latencies kept for the live status


@dataclass
class Command:
    boat: int                # system id
    kind: str                # go, hold, continue, resume, estop
    command_id: int
    command: int             # MAV_CMD
    msg: object              # the COMMAND_INT (re-encoded, as a new frame, on every attempt)
    queued_at_s: float
    task: int | None = None
    sent_at_s: float | None = None
    attempts: int = 0
    first_sent_at_s: float | None = None


@dataclass(frozen=True)
class CommandEvent:
    """kind: acked (result: the boat's MAV_RESULT), failed (no ACK after every
    attempt), superseded, cancelled (by an e-stop of the fleet), unresponsive,
    estop_confirmed, estop_unconfirmed."""

    kind: str
    boat: int
    t_s: float
    command_id: int = 0
    command: int = 0
    command_kind: str = ""
    result: int | None = None
    attempts: int = 0


@dataclass
class CommandStats:
    sent: int = 0            # frames, first attempts and retries
    retries: int = 0
    acked: int = 0
    failed: int = 0
    superseded: int = 0
    stale_acks: int = 0
    estop_copies: int = 0
    # ACK latency (first attempt sent -> its ACK, s): run totals, and the latest acks
    # as (t_s, latency_s) for the live status's windows
    ack_latency_total_s: float = 0.0
    ack_latency_max_s: float = 0.0
    recent_acks: deque = field(default_factory=lambda: deque(maxlen=ACK_HISTORY))


@dataclass
class _Burst:
    command_id: int
    msg: object
    left: int
    last_at_s: float
    done_at_s: float | None = None
    waiting: set = field(default_factory=set)   # boats not confirmed yet


class CommandManager:
    def __init__(self, send, clock, first_id=1, retry_s=RETRY_S, attempts=ATTEMPTS,
                 estop_copies=ESTOP_COPIES, estop_spacing_s=ESTOP_SPACING_S,
                 estop_confirm_s=ESTOP_CONFIRM_S, slow_retry_s=SLOW_RETRY_S):
        if not 1 <= int(first_id) <= P.COMMAND_ID_MAX:
            raise ValueError(f"first_id must be in 1..{P.COMMAND_ID_MAX}, got {first_id}")
        if not (retry_s > 0 and attempts >= 1 and estop_copies >= 1 and estop_spacing_s >= 0
                and estop_confirm_s > 0 and slow_retry_s >= retry_s):
            raise ValueError("need retry_s > 0, attempts >= 1, estop_copies >= 1, "
                             "estop_spacing_s >= 0, estop_confirm_s > 0, slow_retry_s >= retry_s")
        self.send = send
        self.clock = clock
        self.retry_s = float(retry_s)
        self.slow_retry_s = float(slow_retry_s)
        self.attempts = int(attempts)
        self.estop_copies = int(estop_copies)
        self.estop_spacing_s = float(estop_spacing_s)
        self.estop_confirm_s = float(estop_confirm_s)
        self._next_id = int(first_id)
        self.on_new_id = None    # optional f(command_id) before an id is used (the reservation)
        self._queues = {}        # boat -> deque of Command, [0] in flight once sent
        self._burst = None
        self.unresponsive = set()
        self.stats = CommandStats()
        self._events = []

    # --- what the daemon asks -------------------------------------------------
    def go(self, boat, task_index, x_m, y_m, radius_m, clockwise=False, speed_m_s=0.0):
        cid = self._new_id()
        msg = P.go_command(boat, task_index, x_m, y_m, radius_m, clockwise, speed_m_s, command_id=cid)
        return self._submit(boat, "go", msg, cid, task=int(task_index))

    def hold(self, boat):
        cid = self._new_id()
        return self._submit(boat, "hold", P.hold_command(boat, command_id=cid), cid)

    def continue_task(self, boat):
        cid = self._new_id()
        return self._submit(boat, "continue", P.continue_command(boat, command_id=cid), cid)

    def resume(self, boat):
        """Clear boat's e-stop (unicast); drops a pending e-stop confirmation of it."""
        if self._burst is not None:
            self._burst.waiting.discard(boat)
        cid = self._new_id()
        return self._submit(boat, "resume", P.resume_command(boat, command_id=cid), cid)

    def estop(self, boat):
        """E-stop one boat (unicast, retried like any command)."""
        cid = self._new_id()
        return self._submit(boat, "estop", P.estop_command(boat, command_id=cid), cid)

    def estop_all(self, boats):
        """E-stop every boat: the broadcast burst; ``boats`` are the system ids to confirm."""
        now = self.clock()
        for boat, q in self._queues.items():
            for c in q:
                self._event("cancelled", c, now)
            q.clear()
        cid = self._new_id()
        msg = P.estop_command(0, command_id=cid)
        self._burst = _Burst(cid, msg, self.estop_copies, now, waiting=set(int(b) for b in boats))
        self._send_copy(now)
        return cid

    def pending(self, boat):
        """The commands of ``boat`` not acknowledged yet, the one in flight first."""
        return list(self._queues.get(boat, ()))

    @property
    def estop_waiting(self):
        """Boats whose e-stop is not confirmed yet."""
        return set(self._burst.waiting) if self._burst else set()

    def pop_events(self):
        out, self._events = self._events, []
        return out

    # --- what the daemon hears --------------------------------------------------
    def on_ack(self, boat, command, result, command_ref):
        """A COMMAND_ACK from ``boat``; ``command_ref`` is its result_param2.
        Returns True when it answered the command in flight."""
        now = self.clock()
        self.unresponsive.discard(boat)
        b = self._burst
        if b is not None and command_ref == b.command_id and command == MAV_CMD_DO_FLIGHTTERMINATION:
            if result == MAV_RESULT_ACCEPTED:
                self._confirm(boat, now)
            return False            # an answer to the broadcast, not to a queued command
        q = self._queues.get(boat)
        if q and q[0].sent_at_s is not None and q[0].command_id == command_ref and q[0].command == command:
            c = q.popleft()
            self.stats.acked += 1
            latency = now - c.first_sent_at_s
            self.stats.ack_latency_total_s += latency
            self.stats.ack_latency_max_s = max(self.stats.ack_latency_max_s, latency)
            self.stats.recent_acks.append((now, latency))
            self._events.append(CommandEvent("acked", boat, now, c.command_id, c.command, c.kind,
                                             int(result), c.attempts))
            if c.kind == "estop" and result == MAV_RESULT_ACCEPTED:
                self._confirm(boat, now)
            if not self._bursting():
                self._pump(boat, now)
            return True
        self.stats.stale_acks += 1
        return False

    def on_status(self, boat, state):
        """A boat's telemetry state (FLOTILLA_BOAT_STATUS.state or its HEARTBEAT's)."""
        if state == ESTOP_STATE:
            self._confirm(boat, self.clock())

    # --- the loop ---------------------------------------------------------------
    def poll(self):
        now = self.clock()
        b = self._burst
        if self._bursting():
            if now + _EPS >= b.last_at_s + self.estop_spacing_s:
                self._send_copy(now)
            if self._bursting():
                return            # nothing may overtake a copy of the e-stop
        if b is not None and b.waiting and now + _EPS >= b.done_at_s + self.estop_confirm_s:
            for boat in sorted(b.waiting):
                self._events.append(CommandEvent("estop_unconfirmed", boat, now, b.command_id,
                                                 MAV_CMD_DO_FLIGHTTERMINATION, "estop"))
                cid = self._new_id()
                self._submit(boat, "estop", P.estop_command(boat, command_id=cid), cid, front=True)
            b.waiting.clear()
        for boat in list(self._queues):
            self._pump(boat, now)

    # --- inside -------------------------------------------------------------------
    def _new_id(self):
        cid = self._next_id
        if self.on_new_id is not None:
            self.on_new_id(cid)
        self._next_id = P.next_command_id(cid)
        return cid

    def _bursting(self):
        return self._burst is not None and self._burst.left > 0

    def _send_copy(self, now):
        b = self._burst
        self.send(0, b.msg)
        self.stats.sent += 1
        self.stats.estop_copies += 1
        b.left -= 1
        b.last_at_s = now
        if b.left == 0:
            b.done_at_s = now

    def _confirm(self, boat, now):
        b = self._burst
        if b is not None and boat in b.waiting:
            b.waiting.discard(boat)
            self._events.append(CommandEvent("estop_confirmed", boat, now, b.command_id,
                                             MAV_CMD_DO_FLIGHTTERMINATION, "estop"))

    def _event(self, kind, c, now):
        self._events.append(CommandEvent(kind, c.boat, now, c.command_id, c.command, c.kind,
                                         None, c.attempts))

    def _submit(self, boat, kind, msg, cid, task=None, front=False):
        now = self.clock()
        q = self._queues.setdefault(boat, deque())
        for c in [c for c in q if c.kind == "go"]:
            q.remove(c)             # superseded: a newer go retargets, a stop makes it moot
            self.stats.superseded += 1
            self._event("superseded", c, now)
        c = Command(boat, kind, cid, msg.command, msg, now, task)
        if front and q and q[0].sent_at_s is None:
            q.appendleft(c)
        elif front and q:
            q.insert(1, c)          # right after the one in flight
        else:
            q.append(c)
        if not self._bursting():
            self._pump(boat, now)
        return cid

    def _pump(self, boat, now):
        q = self._queues.get(boat)
        while q:
            c = q[0]
            if c.sent_at_s is not None and now + _EPS < c.sent_at_s + self.retry_s:
                return              # in flight, not due again yet
            if c.attempts >= self.attempts and c.kind in PERSISTENT:
                if boat not in self.unresponsive:
                    self.unresponsive.add(boat)
                    self._event("unresponsive", c, now)
                if now + _EPS < c.sent_at_s + self.slow_retry_s:
                    return          # kept until acknowledged (or superseded), resent slowly
            elif c.attempts >= self.attempts:
                q.popleft()
                self.stats.failed += 1
                self._event("failed", c, now)
                if boat not in self.unresponsive:
                    self.unresponsive.add(boat)
                    self._event("unresponsive", c, now)
                continue            # the next command gets its own attempts
            self.send(boat, c.msg)  # the same id, a new frame (new seq, new signature timestamp)
            self.stats.sent += 1
            if c.attempts:
                self.stats.retries += 1
            else:
                c.first_sent_at_s = now
            c.attempts += 1
            c.sent_at_s = now
            return
