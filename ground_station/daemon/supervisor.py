"""The hardware run's supervisor: every I/O link in its own task, the station's loop on its
deadlines, a clean stop on SIGINT or SIGTERM.

Structured concurrency with :class:`asyncio.TaskGroup` (Python 3.11's
standard library; trio would add a dependency for nothing asyncio lacks
here): one task per link (:mod:`ground_station.daemon.links`: the station's
XBee serial port, the Motive stream), each reconnecting with backoff on its
own, and one task that steps the :class:`~ground_station.daemon.station.DaemonStation`
every ``step_s`` (10 ms) at absolute deadlines k * step_s (a late pass
never turns into drift), and also at once whenever a link has new data
(a mocap frame queued, bytes from the serial port: the links' ``on_data``),
so a frame is taken, and the pose relay due goes out, in the pass woken by
its arrival instead of up to 10 ms later. Such a pass does not use up a
deadline: the timer passes go on at k * step_s. The garbage collector runs
between passes (:mod:`.gc_pace`), never inside the one relaying a frame. Nothing outlives the
group: when the loop ends (the mission finished, a signal, the time
limit) the link tasks are cancelled and their ports closed; when any task
fails, the others are cancelled and the error comes out as the one line
it carries.

A link that is down leaves the station safe without telling it anything:
no poses means every boat turns stale after 100 ms, then lost after 1 s,
and a stale boat carries no switching hazard (``fleet.py``), so no switch
is drawn; no radio means no heartbeat, and every boat stops its motors on
its own 3 s later (``docs/protocol.md``, FAILSAFE), resuming its last go
command when the heartbeat and the poses are back.

Signals: the first SIGINT or SIGTERM ends the mission early: the remaining
duration is cut to now, so the station holds every boat (motors off, task
kept) and records the mission's end as it does at the normal end; the
loop goes on (the links still up) until every hold is acknowledged or
``HOLD_S`` has passed. A second signal stops waiting for the holds.
:attr:`Supervisor.stopped_by` says which (``"SIGINT"``, ``"SIGTERM"``,
``"stop"`` for the ``stop`` callable, None when the mission ran out).

systemd (``sdnotify.py``): ``STATUS=`` as the run goes, ``READY=1`` when the
mission starts (the fleet is ready), ``WATCHDOG=1`` from this loop (so a
stuck loop is what the watchdog sees), ``STOPPING=1`` on a signal.
"""

from __future__ import annotations

import asyncio
import signal
import threading

from ..errors import FlotillaError
from .gc_pace import PassCollector
from .radio_bridge import PutOff

STEP_S = 0.01
HOLD_S = 1.0                 # longest wait for the holds to be acknowledged after a stop, s
STATUS_EVERY_S = 1.0


def _leaf(exc):
    """The first real error inside (nested) exception groups."""
    while isinstance(exc, BaseExceptionGroup):
        exc = next((e for e in exc.exceptions if not isinstance(e, asyncio.CancelledError)),
                   exc.exceptions[0])
    return exc


class _Wake:
    """The loop's alarm: its next deadline or data from a link, whichever comes first."""

    def __init__(self):
        self.pending = False        # data came while no one waited (during a pass)
        self.by_data = 0            # passes woken by data
        self._waiter = None

    def data(self):
        """A link has new data (called from the event loop: the links' callbacks)."""
        self.pending = True
        w = self._waiter
        if w is not None and not w.done():
            w.set_result(True)

    @staticmethod
    def _ring(w):
        if not w.done():
            w.set_result(False)

    async def until(self, delay_s):
        """Wait ``delay_s`` seconds at most; True when data woke it first (or was waiting)."""
        if self.pending or delay_s <= 0:
            woke = self.pending and delay_s > 0
            self.pending = False
            await asyncio.sleep(0)       # the links' callbacks run before the next pass
            self.by_data += woke
            return woke
        loop = asyncio.get_running_loop()
        w = self._waiter = loop.create_future()
        alarm = loop.call_later(delay_s, self._ring, w)
        try:
            woke = await w
        finally:
            alarm.cancel()
            self._waiter = None
        self.pending = False
        self.by_data += woke
        return woke


class Supervisor:
    """Run ``daemon`` over ``links`` (objects with ``start()``, ``run()``, ``close()``,
    ``up``, ``name``: :mod:`~ground_station.daemon.links`) on ``clock`` (``.monotonic()``).

    ``limit_s``: the loop ends at this clock time whatever happens (seconds);
    ``notifier``: a :class:`~ground_station.daemon.sdnotify.Notifier`;
    ``say(line)``: one line for the operator (stderr); ``progress(t_s, daemon)``
    after every pass; ``stop()``: True ends the mission early, as a signal does.
    """

    def __init__(self, daemon, links, clock, limit_s, notifier, say=None, progress=None,
                 stop=None, step_s=STEP_S):
        self.daemon, self.links, self.clock = daemon, list(links), clock
        self.limit_s, self.step_s = float(limit_s), float(step_s)
        self.notifier = notifier
        self.say = say or (lambda line: None)
        self.progress = progress
        self.stop = stop
        self.stopped_by = None
        self.late_steps = 0             # passes that began more than one step late
        self.wake = _Wake()
        self.gc = PassCollector()       # the garbage collector runs after passes (gc_pace.py)
        for link in self.links:
            link.on_data = self.wake.data
        self._signals = 0
        self._ready_sent = False
        self._next_status_s = 0.0
        self._next_watchdog_s = 0.0
        self._relay_soon = PutOff(getattr(daemon, "relay_soon", lambda: False), clock)

    # --- signals --------------------------------------------------------------------
    def _on_signal(self, sig):
        self._signals += 1
        if self.stopped_by is None:
            self.stopped_by = sig.name
            self.say(f"{sig.name}: ending the mission, holding every boat")
            self.notifier.stopping(f"{sig.name}: holding every boat")
        else:
            self.say(f"{sig.name} again: not waiting for the holds")

    def _install(self, loop):
        if threading.current_thread() is not threading.main_thread():
            return []                   # signals reach the main thread only
        saved = []
        for sig in (signal.SIGINT, signal.SIGTERM):
            saved.append((sig, signal.getsignal(sig)))
            loop.add_signal_handler(sig, self._on_signal, sig)
        return saved

    @staticmethod
    def _restore(loop, saved):
        for sig, old in saved:
            loop.remove_signal_handler(sig)
            signal.signal(sig, old)

    def _stopping(self):
        if self.stopped_by is None and self.stop is not None and self.stop():
            self.stopped_by = "stop"
        return self.stopped_by is not None

    # --- the run --------------------------------------------------------------------
    async def run(self):
        """Open every link, then run the group until the mission ends; returns self."""
        loop = asyncio.get_running_loop()
        saved = self._install(loop)
        try:
            self.notifier.status("opening the links: " + ", ".join(l.name for l in self.links))
            for link in self.links:
                await link.start()
                if self._stopping():
                    return self
            self.notifier.status("waiting for the fleet")
            try:
                async with asyncio.TaskGroup() as tg:
                    tasks = [tg.create_task(link.run(), name=link.name) for link in self.links]
                    tg.create_task(self._steps(tasks), name="station loop")
            except BaseExceptionGroup as group:
                raise _leaf(group) from None
            for link in self.links:
                st = link.stats
                if st["outages"]:
                    self.say(f"{link.name}: {st['outages']} outage(s), {st['attempts']} reconnect "
                             f"attempt(s) in the run")
            return self
        finally:
            for link in self.links:
                link.close()
            self._restore(loop, saved)

    async def _until(self, k):
        """Wait for step k's deadline (at once, yielding to the links, when late) or for
        new data from a link; True when the data came first (the deadline still stands)."""
        delay = k * self.step_s - self.clock.monotonic()
        if delay < -self.step_s:
            self.late_steps += 1
        return await self.wake.until(delay)

    async def _steps(self, link_tasks):
        d = self.daemon
        k = 0
        woke = False
        try:
            with self.gc:                       # collections between passes, not in them
                while not d.done and self.clock.monotonic() < self.limit_s and not self._stopping():
                    try:
                        d.step()
                    except FlotillaError:
                        raise
                    except Exception:
                        # a bug mid-mission: try to hold the fleet before the error comes out
                        self.stopped_by = self.stopped_by or "error"
                        await self._hold_all(k)
                        raise
                    self._report(k)
                    if not self._relay_soon():
                        self.gc.after_pass()
                    if not woke:
                        k += 1                      # this pass was deadline k's
                    woke = await self._until(k)
                if self._stopping() and not d.done:
                    await self._hold_all(k)
        finally:
            for task in link_tasks:
                task.cancel()

    async def _hold_all(self, k):
        """End the mission now: the station holds every boat; step until the holds are
        acknowledged, ``HOLD_S`` has passed, or a second signal."""
        d = self.daemon
        now = self.clock.monotonic()
        if d.started_s is None:
            d.duration_s = 0.0          # should the fleet become ready now, it ends at once
            for boat in d.boats.values():
                d.cmds.hold(boat.system_id)
        elif d.finished_s is None:
            d.duration_s = max(0.0, now - d.started_s)   # the station's own end: holds, phase
        end_s = now + HOLD_S
        woke = False
        while self._signals < 2 and self.clock.monotonic() < end_s:
            try:
                d.step()
            except FlotillaError:
                break
            self.gc.after_pass()
            if not woke:
                k += 1
            if d.done or (d.finished_s is None and not any(d.cmds.pending(b.system_id)
                                                            for b in d.boats.values())):
                break
            woke = await self._until(k)
        left = [b.name for b in d.boats.values() if d.cmds.pending(b.system_id)]
        self.say("every boat held" if not left else
                 f"holds not acknowledged by {', '.join(left)} in {HOLD_S:g} s "
                 f"(those boats stop on their own 3 s after the last heartbeat)")

    def _report(self, k):
        d, n = self.daemon, self.notifier
        now = self.clock.monotonic()
        if not self._ready_sent and d.started_s is not None:
            self._ready_sent = True
            line = f"fleet ready, mission started ({len(d.boats)} boats, {d.duration_s:g} s)"
            self.say(line)
            n.ready(line)
        if n.watchdog_s is not None and now >= self._next_watchdog_s:
            n.watchdog()
            self._next_watchdog_s = now + n.watchdog_s
        if self.progress is not None:            # every pass: it decides how often to show
            self.progress(now, d)
        if now >= self._next_status_s:
            self._next_status_s = now + STATUS_EVERY_S
            if n.enabled:
                n.status(self.status_line(now))

    def status_line(self, now):
        """One line: the phase, and every link that is down."""
        d = self.daemon
        if d.started_s is None:
            probs = d.problems(now)
            text = "waiting for the fleet" + (f": {probs[0]}" + (f" (+{len(probs) - 1} more)"
                                                                if len(probs) > 1 else "")
                                              if probs else "")
        elif d.finished_s is None:
            text = (f"running: {now - d.started_s:.0f} s of {d.duration_s:g}, "
                    f"{sum(d.switches.values())} switches")
        else:
            text = "mission finished, holding every boat"
        down = [l.name for l in self.links if not l.up]
        # a station XBee that came back otherwise
        modules = [r.module_check.problem for r in d.radios if r.module_check.problem]
        return (text + (f"; down: {', '.join(down)}" if down else "")
                + "".join(f"; {m}" for m in modules if d.started_s is not None))
