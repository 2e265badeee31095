"""A station killed mid-mission, started again: what it must not forget, and where it reads it.

``flotilla run MISSION --resume RUN.mcap`` (the hardware path) reads the record a
killed daemon left (:func:`ground_station.report.run.load_run`: a cut file is
read up to its last whole record) and starts a new run that continues the old:

* **the assignment**: the task each boat was last commanded to (``/daemon/assign``,
  one entry per go the allocation published); the new run sends each boat there
  again instead of to the task it happens to be near (a boat caught in transit
  is sent on to where it was going);
* **command ids**: a boat remembers the id of the last command it took and does
  not act on the same id again (docs/protocol.md, "Command ids"); the new
  station's ids continue at the end of the old one's reservation (below), so its
  first command is never taken for a repeat and no old id is reused;
* **MAVLink signing timestamps**: a boat drops a frame whose timestamp is not
  above the last it accepted from the station; the new station signs above the
  old one's reservation, whatever the wall clock says (:class:`FloorClock`: a
  clock that went back an hour does not put the station an hour behind its boats);
* **the operator's stops and pause**: a boat the operator held or e-stopped
  and did not release stays held (e-stopped) and its go is withheld; a pause
  stays in force (:func:`operator_state`, put back by
  :meth:`~ground_station.daemon.operator.OperatorDesk.restore` before the
  first go);
* **the mission's time**: the new run allocates for what was left of the old
  run's ``duration_s`` (the time the station was away is not counted), with its
  recorded policy and transit awareness. The allocator starts afresh on the
  restored X (exponential clocks are memoryless: a clock redrawn at the
  restart is still the exact law) with a generator of its own
  (``SeedSequence([seed, RESUME_STREAM, n])``, ``n`` the number of resumes so far),
  recorded in its ``/daemon/config`` like any run's, so the resumed record
  replays on its own (``flotilla replay``).

Why reservations (``/daemon/lease``) and not the last id or timestamp seen in
the record: the record on disk lags the radio by up to one flush period and a
pass (``docs/daemon.md``, "Recording"), so the frames of a kill's last ~60 ms
are never in it. Each radio bridge therefore writes down, before it gets there,
how far it may go: ids up to ``command_id_end`` (a block of :data:`ID_BLOCK`)
and signing timestamps up to ``signing_ts_end`` (:data:`TS_BLOCK_S` of signing
time ahead), renewed when half is used. The renewal goes to disk with the
pass's ordinary flush (50 ms), long before the other half is used; if a
stalled loop ever got there first, the bridge forces the record to disk before
it uses the id or sends the frame (:meth:`Lease.take_id`, :meth:`Lease.frame`).
So the old station never used anything at or past the last reservation on
disk, and the new one starts there. The cost: each restart skips up to 1,024
ids of 65,535 and moves the signing clock up to a minute ahead.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from drivers.mavlink.link import SIGNING_EPOCH_UNIX_S, SIGNING_TICKS_PER_S
from drivers.mavlink.messages import COMMAND_ID_MAX

from ..errors import UsageError

ID_BLOCK = 1024            # command ids reserved ahead (more than one pass can take: 2 per boat)
TS_BLOCK_S = 60.0          # signing time reserved ahead, s
FRAME_MARGIN_S = 1.0       # a frame this close to the durable reservation's end forces a renewal
RESUME_STREAM = 0x4E5E     # the resumed run's generator: SeedSequence([seed, RESUME_STREAM, n])
TOPIC = "/daemon/lease"


def id_ahead(command_id, n):
    """The command id ``n`` ids after ``command_id`` (1..65535, wrapping past 0 as the
    station's counter does)."""
    return (int(command_id) - 1 + int(n)) % COMMAND_ID_MAX + 1


def id_distance(a, b):
    """How many ids the counter takes from ``a`` to reach ``b`` (0..65534)."""
    return (int(b) - int(a)) % COMMAND_ID_MAX


def ticks_to_unix_s(ticks):
    """Unix seconds of a MAVLink signing timestamp (10 us ticks since 2015-01-01)."""
    return SIGNING_EPOCH_UNIX_S + int(ticks) / SIGNING_TICKS_PER_S


class Lease:
    """One radio bridge's reservation of command ids and signing timestamps, written to
    its record (``/daemon/lease``: radio, command_id_end, signing_ts_end; the ends are
    exclusive: never used by this station). ``bridge``: the radio bridge (its ``cmds``
    counter, its MAVLink endpoint ``mav``, ``index``)."""

    def __init__(self, bridge, record, clock):
        self.bridge, self.record, self.clock = bridge, record, clock
        self.radio = int(getattr(bridge, "index", 0))
        self.id_end = self.ts_end = None          # the newest reservation recorded
        self._durable = (None, None)              # the newest one known to be on disk
        self._pending_chunks = None               # record.chunks when the newest was recorded
        self.renewals = 0
        self.forced = 0
        self._renew(force=False)

    # --- reading the counters ---------------------------------------------------
    def _next_id(self):
        return self.bridge.cmds._next_id

    def _next_ts(self):
        mav = self.bridge.mav
        return mav.signing_timestamp if mav.signing else None

    # --- reserving ---------------------------------------------------------------
    def _renew(self, force):
        self.id_end = id_ahead(self._next_id(), ID_BLOCK)
        ts = self._next_ts()
        self.ts_end = None if ts is None else ts + int(TS_BLOCK_S * SIGNING_TICKS_PER_S)
        self.record.add(TOPIC, self.clock.now_us, radio=self.radio, command_id_end=self.id_end,
                        signing_ts_end=self.ts_end, next_command_id=self._next_id(),
                        signing_ts=ts)
        self.renewals += 1
        chunks = getattr(self.record, "chunks", None)
        if chunks is None:                        # an in-memory record: nothing to wait for
            self._durable = (self.id_end, self.ts_end)
            self._pending_chunks = None
        elif force:
            self.record.flush()                   # to the OS before the id or frame is used
            self.forced += 1
            self._durable = (self.id_end, self.ts_end)
            self._pending_chunks = None
        else:
            self._pending_chunks = chunks

    def _settle(self):
        """Has the newest reservation reached the disk (a chunk written since)?"""
        if self._pending_chunks is not None and self.record.chunks > self._pending_chunks:
            self._durable = (self.id_end, self.ts_end)
            self._pending_chunks = None

    def tick(self):
        """At the end of the bridge's step: renew when half of a reservation is used."""
        self._settle()
        ts = self._next_ts()
        if id_distance(self._next_id(), self.id_end) < ID_BLOCK // 2 or \
                (ts is not None and self.ts_end - ts < TS_BLOCK_S * SIGNING_TICKS_PER_S / 2):
            self._renew(force=False)

    def take_id(self, command_id):
        """The command counter is about to use ``command_id``: never at or past the end of
        the reservation on disk (renewed and forced to disk first)."""
        self._settle()
        end = self._durable[0]
        if end is not None and id_distance(command_id, end) <= 1:
            self._renew(force=True)

    def frame(self):
        """A signed frame was just encoded and is about to be written: its timestamp stays
        ``FRAME_MARGIN_S`` below the end of the reservation on disk."""
        ts, end = self._next_ts(), self._durable[1]
        if ts is not None and end is not None \
                and ts + FRAME_MARGIN_S * SIGNING_TICKS_PER_S >= end:
            self._settle()
            if self._durable[1] is None or ts + FRAME_MARGIN_S * SIGNING_TICKS_PER_S >= self._durable[1]:
                self._renew(force=True)


class FloorClock:
    """Unix seconds for signing that never fall below ``floor_unix_s``: ``now()`` when it
    is above, else ``floor_unix_s`` plus the ``monotonic`` time since the clock was made
    (a wall clock set back keeps the signing clock running on from the floor)."""

    def __init__(self, floor_unix_s, now=None, monotonic=None):
        self.floor_unix_s = float(floor_unix_s)
        self._now, self._mono = now, monotonic      # None: time.time, time.monotonic
        self._mono0 = self._monotonic()

    def _monotonic(self):
        return time.monotonic() if self._mono is None else self._mono()

    def __call__(self):
        wall = time.time() if self._now is None else self._now()
        return max(wall, self.floor_unix_s + (self._monotonic() - self._mono0))


@dataclass(frozen=True)
class ResumePoint:
    """What a new run takes from a killed one's record (:func:`read_resume_point`)."""

    path: str
    assignment: dict          # boat name -> task index (0-based) last commanded
    first_ids: tuple          # per radio: the first command id of the new run
    signing_floor_unix_s: float | None   # the new run signs above this (None: unsigned run)
    elapsed_s: float          # allocation time the killed run had had
    remaining_s: float        # what is left of its duration_s
    policy: str
    transit_aware: bool
    resumes: int              # how many resumes before this one (0: the record is a first run)
    last_us: int              # the latest record time in the cut file, us
    killed_run_seed: int | None
    stopped: dict = None      # boat name -> "hold" | "estop": the operator's stops not released
    paused: bool = False      # the operator's pause was in force

    def config(self):
        """For the new run's ``/daemon/config`` (``resume``)."""
        return {"from": self.path, "elapsed_s": self.elapsed_s, "remaining_s": self.remaining_s,
                "assignment": dict(self.assignment), "first_command_ids": list(self.first_ids),
                "signing_floor_unix_s": self.signing_floor_unix_s, "n": self.resumes + 1,
                "record_last_us": self.last_us, "stopped": dict(self.stopped or {}),
                "paused": self.paused}


def operator_state(run, boats):
    """({boat: "hold" | "estop"}, paused) in force at the end of ``run``'s record: the
    operator's holds and e-stops not released since and its pause not lifted (from
    ``/daemon/operator``: each answer names its action and target; a refused one did
    nothing). A resumed station puts them in force again before its first go: a boat the
    operator held must not sail off because the station was restarted."""
    stopped, paused = {}, False
    for _t, m in run.topic("/daemon/operator"):
        action, result = m.get("action"), m.get("result")
        if not action or result in ("refused", "error"):
            continue
        target = m.get("target") or "all"
        names = list(boats) if target == "all" else [target] if target in boats else []
        if action == "pause":
            paused = True
        elif action == "resume":
            paused = False
        elif action == "hold":
            for n in names:
                stopped.setdefault(n, "hold")
        elif action == "estop":
            for n in names:
                stopped[n] = "estop"
        elif action == "release":
            for n in names:
                stopped.pop(n, None)
        elif action == "restore":            # a resumed run's own restore (a second resume)
            stopped.update(m.get("stopped") or {})
            paused = paused or bool(m.get("paused"))
    return stopped, paused


def read_resume_point(path, mission):
    """The :class:`ResumePoint` of the (finished or cut) record at ``path`` for ``mission``;
    one-line :class:`~ground_station.errors.UsageError` (exit 2) when it cannot resume:
    not a run's record, another mission's (other boats, tasks or radios), a mission
    that never started or had finished, a record without reservations."""
    from ..report.run import RunFileError, load_run

    try:
        run = load_run(path)
    except RunFileError as err:
        raise UsageError(f"--resume {err}") from None
    cfg = run.config
    if cfg is None:
        raise UsageError(f"--resume {path}: no /daemon/config record: not a daemon run's record")
    recorded = run.mission()
    where = f"--resume {path}"
    mine = [(b.name, b.system_id) for b in mission.boats]
    theirs = [(b.name, b.system_id) for b in recorded.boats]
    if mine != theirs:
        raise UsageError(f"{where}: recorded with boats {_names(theirs)}, the mission {mission.source} "
                         f"has {_names(mine)}: resume the same mission")
    mine_t = [(t.name, tuple(t.position_m)) for t in mission.tasks]
    theirs_t = [(t.name, tuple(t.position_m)) for t in recorded.tasks]
    if mine_t != theirs_t:
        raise UsageError(f"{where}: recorded with tasks {_tasks(theirs_t)}, the mission "
                         f"{mission.source} has {_tasks(mine_t)}: resume the same mission")
    if len(mission.radio_list) != len(recorded.radio_list):
        raise UsageError(f"{where}: recorded with {len(recorded.radio_list)} radio(s), the mission "
                         f"{mission.source} has {len(mission.radio_list)}")
    phases = [(t, m) for t, m in run.topic("/daemon/phase")]
    started = [t for t, m in phases if m.get("phase") == "started"]
    if not started:
        raise UsageError(f"{where}: the mission never started in it (killed while waiting for "
                         "the fleet): start it afresh, without --resume")
    if any(m.get("phase") == "finished" for _t, m in phases):
        raise UsageError(f"{where}: the mission had finished (its holds were sent): nothing to resume")
    leases = {}
    for _t, m in run.topic(TOPIC):
        leases[int(m["radio"])] = m
    if sorted(leases) != list(range(len(mission.radio_list))):
        raise UsageError(f"{where}: no command id reservation (/daemon/lease) for every radio: "
                         "recorded by a flotilla before --resume existed")
    assignment = {}
    for _t, m in run.topic("/daemon/assign"):
        assignment[m["boat"]] = int(m["task"])
    missing = [b for b, _ in mine if b not in assignment]
    if missing:
        raise UsageError(f"{where}: no commanded task recorded for {', '.join(missing)}")
    stamps = [leases[k]["signing_ts_end"] for k in sorted(leases)]
    floor = None if any(s is None for s in stamps) else ticks_to_unix_s(max(stamps))
    elapsed = max(0.0, (run.last_us - started[-1]) / 1e6)
    duration = float(cfg["duration_s"])
    resume = cfg.get("resume") or {}
    stopped, paused = operator_state(run, [b for b, _ in mine])
    return ResumePoint(str(path), assignment,
                       tuple(int(leases[k]["command_id_end"]) for k in sorted(leases)),
                       floor, elapsed, max(0.0, duration - elapsed), cfg["policy"],
                       bool(cfg["transit_aware"]), int(resume.get("n", 0)), int(run.last_us),
                       run.seed, stopped, paused)


def _names(pairs):
    return ", ".join(f"{n} (system {s})" for n, s in pairs) or "none"


def _tasks(pairs):
    return ", ".join(n for n, _ in pairs) or "none"
