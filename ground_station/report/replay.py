"""Replay: the allocator re-run on what it consumed in a recorded run, decision by decision.

The allocator (:class:`~ground_station.daemon.allocator.Allocator`) reads
only the fleet's counts and eligible sets, the times it is asked to look at
their changes, the horizon it is advanced to, its generator and its beta.
The daemon records all of it (docs/report.md, "Replay"): ``/daemon/fleet``
(every change of the fleet, in the order it was made), ``/daemon/alloc``
(``start``: the generator's state and the beta; ``on_change``: each look,
with the horizon of the last advance before it; ``end``) and
``/daemon/config`` (the mission's text, the seed's entropy and the
generator's state when the daemon was built). :func:`replay` builds a fleet
that makes the recorded changes (:meth:`Fleet.apply_changes`: the same
eligible sets in the same order, so the uniform pick by position picks the
same boat), an allocator on it with the recorded generator, and walks the
record: each change applied, each look and advance made where the run made
it. Every decision it draws is compared with the run's ``/daemon/switch``
(time to the microsecond, boat, source, destination) and with the fleet
change the run's decision made (exact time); the first difference stops it.

:class:`Replayer` is the walk one record at a time (what ``flotilla replay
--dashboard`` steps through as it plays the run), :func:`iter_replay` yields
the decisions as they are re-made, :func:`replay` checks them all.
Under ``switching: onboard`` the boats drew the switches themselves: there
is no station decision to re-make, and :func:`replay` says so.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..daemon.allocator import Allocator
from ..daemon.components.allocation import rng_from_state
from ..daemon.fleet import Fleet
from .run import RunFileError, seed_entropy

JOURNAL = ("/daemon/fleet", "/daemon/alloc")


class NotReplayable(RunFileError):
    """The recording cannot be replayed (one line why; exit 2)."""


@dataclass(frozen=True)
class Step:
    """One decision re-made: ``n`` (1-based), the run's (``expected``) and the replay's
    (``got``), each ``(t_us, boat, src, dst)`` or None; ``ok`` when they agree."""

    n: int
    expected: tuple | None
    got: tuple | None

    @property
    def ok(self):
        return self.expected == self.got


class Mismatch(Exception):
    """The replay differs from the run: ``step`` (a :class:`Step`), ``why``."""

    def __init__(self, step, why):
        super().__init__(why)
        self.step, self.why = step, why


def describe(ev, tasks):
    if ev is None:
        return "no switch"
    t_us, boat, src, dst = ev
    return f"{boat} {tasks[src]}->{tasks[dst]} at {t_us / 1e6:.6f} s"


class _ReplayFleet(Fleet):
    """A fleet whose changes come from the record. The allocator's own commands are its
    decisions: each is compared, as it is made, with the run's next ``/daemon/switch``
    and the fleet change the run's decision made (the same boat at the same instant),
    and takes that change; the first difference raises :class:`Mismatch`."""

    def __init__(self, mission, capture_radius_m, policy, boats, expected):
        super().__init__(mission, capture_radius_m, policy=policy, boats=boats)
        self.tasks = mission.task_names
        self.decisions = deque()          # the run's decision changes not yet re-made
        self.expected = expected          # the run's /daemon/switch (t_us, boat, src, dst) not yet met
        self.made = []                    # Steps re-made and matched, not yet handed out
        self.n = 0
        self.tail = False                 # the end of a cut file: a decision's switch record may be lost

    def command_sent(self, boat, task, t_s, by="command"):
        if by != "decision":
            raise AssertionError("the replayed fleet takes commands from the allocator only")
        i = int(boat)
        self.n += 1
        got = (int(round(t_s * 1e6)), self.boats[i], int(self._elig[i]), int(task))
        m = self.decisions[0] if self.decisions else None
        if self.expected:
            want = self.expected[0]
        else:   # cut between a decision's fleet change and its switch record: the change tells
            want = got if self.tail and m is not None else None
        step = Step(self.n, want, got)
        if not step.ok or m is None or (m["subject"], float(m["time_s"])) != (i, float(t_s)):
            why = f"switch {self.n}: expected {describe(step.expected, self.tasks)}, " \
                  f"got {describe(got, self.tasks)}"
            if step.ok:          # the switch records agree, the decision's fleet change does not
                why += (" (the run's decision changed the fleet for " +
                        ("nothing" if m is None else
                         f"{self.boats[m['subject']]} at {float(m['time_s']):.6f} s") + ")")
            raise Mismatch(step, why)
        if self.expected:
            self.expected.popleft()
        self.decisions.popleft()
        self.apply_changes(m["boats"], m["where"], m["eligible"], m["settled"], t_s)
        self.made.append(step)


def _beta(n_tasks, edges, b):
    beta = np.zeros((n_tasks, n_tasks))
    for (i, j), v in zip(edges, b):
        beta[i, j] = beta[j, i] = v
    return beta


def check_seed(run):
    """``(ok, line)``: does the recorded seed entropy give the generator state the daemon
    recorded when it was built? (None when the recording holds no entropy.)"""
    cfg = run.config
    ent = seed_entropy(cfg)
    if ent is None or cfg.get("rng_state") is None:
        return None, "no seed entropy recorded"
    from ..daemon.components.allocation import rng_state

    rng = np.random.default_rng(np.random.SeedSequence(ent))
    ok = rng_state(rng) == cfg["rng_state"]
    return ok, (f"seed {run.seed} (entropy {ent}) gives the recorded generator" if ok else
                f"seed entropy {ent} does not give the generator state recorded at the start")


class Replayer:
    """The replay's walk, one record at a time: :meth:`feed` each entry of the run in
    record order (any topic; only the journal is read), :meth:`finish` at the end of the
    record; each returns the :class:`Step` s re-made by it. ``fleet`` is the replay's
    fleet as of the last entry fed (counts, eligible and settled sets: a dashboard shows
    it), ``allocator`` the re-built allocator once the mission started (None before).
    Raises :class:`NotReplayable` (one line) when built on a recording that lacks what
    replay needs, :class:`Mismatch` at the first difference."""

    def __init__(self, run):
        cfg = run.config
        if cfg is None:
            raise NotReplayable(f"{run.path}: no /daemon/config record (recorded before replay "
                                "existed, or a component's own record): nothing to replay from")
        if cfg.get("switching") == "onboard":
            raise NotReplayable(f"{run.path}: switching: onboard: the boats drew the switches "
                                "themselves, there is no station decision to replay")
        if not any(m.get("call") == "start" for _t, m in run.topic("/daemon/alloc")):
            raise NotReplayable(f"{run.path}: the mission never started (no /daemon/alloc start record)")
        self.mission = run.mission()
        self.tasks = self.mission.task_names
        self.expected = deque((t, m["boat"], m["src"], m["dst"])
                              for t, m in run.topic("/daemon/switch"))
        self.fleet = _ReplayFleet(self.mission, cfg["capture_radius_m"], cfg["policy"],
                                  cfg["boats"], self.expected)
        self.allocator = None
        self.ended = False
        self._last_decision_s = None

    def _advance(self, h):
        self.allocator.advance(h)         # each decision checked as it is made (the fleet)
        made = list(self.fleet.made)
        self.fleet.made.clear()
        return made

    def feed(self, tp, _t_us, m):
        """One record entry; the decisions it let the allocator re-make."""
        if self.ended or tp not in JOURNAL:
            return []
        fleet, alloc, made = self.fleet, self.allocator, []
        if tp == "/daemon/fleet":
            if m["by"] == "decision":
                fleet.decisions.append(m)
                self._last_decision_s = m["time_s"]
                return made
            h = m.get("advanced_s")
            if alloc is not None and h is not None and h > alloc.advanced_s:
                made = self._advance(h)
            fleet.apply_changes(m["boats"], m["where"], m["eligible"], m["settled"], m["time_s"])
        elif m["call"] == "start":
            beta = _beta(self.mission.n_tasks, m["edges"], m["beta"])
            self.allocator = Allocator(self.mission, fleet, rng_from_state(m["rng_state"]),
                                       transit_aware=m["transit_aware"], beta=beta,
                                       start_s=m["time_s"])
        elif alloc is not None:
            h = m.get("advanced_s")
            if h is not None and h > alloc.advanced_s:
                made = self._advance(h)
            if m["call"] == "on_change":
                alloc.on_change(m["time_s"])
            elif m["call"] == "end":
                self.ended = True
        return made

    def finish(self):
        """The end of the record: a file cut short is advanced to its last decision; the
        decisions the run made and the replay did not are a :class:`Mismatch`."""
        fleet, alloc, made = self.fleet, self.allocator, []
        if alloc is not None and not self.ended and self._last_decision_s is not None \
                and self._last_decision_s > alloc.advanced_s:
            # a file cut short: no end record; the run advanced at least to its last decision
            fleet.tail = True
            made = self._advance(self._last_decision_s)
        if fleet.decisions or (self.expected and self.ended):
            n = fleet.n + 1
            exp = self.expected[0] if self.expected else None
            raise Mismatch(Step(n, exp, None), f"switch {n}: expected {describe(exp, self.tasks)}, "
                                               "got no switch (the replay ended)")
        return made


def iter_replay(run):
    """Re-make the run's decisions; yields a :class:`Step` per decision (the run's or the
    replay's). Raises :class:`NotReplayable` (one line) before the first when the
    recording lacks what replay needs, :class:`Mismatch` at the first difference."""
    r = Replayer(run)
    for tp, t_us, m in run.entries:
        yield from r.feed(tp, t_us, m)
        if r.ended:
            break
    yield from r.finish()


@dataclass(frozen=True)
class ReplayResult:
    """``decisions`` re-made and matched; ``mismatch`` (a :class:`Mismatch`) or None;
    ``complete``: the record has its end (a cut file is checked up to its last record);
    ``seed``: :func:`check_seed`'s (ok, line)."""

    decisions: int
    mismatch: Mismatch | None
    complete: bool
    seed: tuple

    @property
    def ok(self):
        return self.mismatch is None and self.seed[0] is not False


def replay(run):
    """Check every decision of ``run``; a :class:`ReplayResult`."""
    seed = check_seed(run)
    n, bad = 0, None
    try:
        for _step in iter_replay(run):
            n += 1
    except Mismatch as err:
        bad, n = err, err.step.n - 1      # the decisions before it matched
    complete = any(m.get("call") == "end" for _t, m in run.topic("/daemon/alloc"))
    return ReplayResult(n, bad, complete, seed)


__all__ = ["Mismatch", "NotReplayable", "ReplayResult", "Replayer", "Step", "check_seed", "iter_replay",
           "replay", "describe"]
