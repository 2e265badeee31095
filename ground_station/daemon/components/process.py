"""One component in its own process, on the wall clock and the Zenoh bus.

:func:`build` makes the component a name asks for, with the hardware the
mission names (``mocap``: the NatNet client of the ``mocap`` section;
``radio``: pyserial on ``radio.port`` at ``radio.baud``, or on radio K's own
port of a ``radios`` list: one process per radio); :func:`run`
steps it every ``step_s`` of ``time.monotonic`` (deadlines from the start;
after a stall, such as a SIGSTOP, it skips the missed steps instead of
running them in a burst), and also at once when what it relays arrives
(:mod:`.wake`: the mocap bridge when a NatNet socket is readable, the radio
bridge when a mocap frame comes off the bus, its pose relay then leaving
from that pass: ``relay_on_frame``; the garbage collector runs between
passes, :mod:`..gc_pace`), until it is done (the allocation: its mission
ended and the holds were answered) or told to stop (SIGTERM, SIGINT, or
``stop()``). A radio bridge told to stop holds every boat first. The
allocation serves the operator desk's queryable ``flotilla/<site>/ctl``
(``flotilla ctl``, :class:`~ground_station.daemon.operator.OperatorServer`).
"""

from __future__ import annotations

import signal
import time

import numpy as np

from ...errors import FlotillaError, UsageError
from ..hardware import WallClock, require_key
from .allocation import AllocationComponent, daemon_settings
from .mocap_bridge import MocapBridge
from .radio import RadioComponent
from .recorder import BusRecorder
from ..gc_pace import PassCollector
from .wake import Wake

NAMES = ("mocap", "radio", "allocation", "recorder")
STEP_S = 0.01
SETTLE_S = 10.0
RESYNC_S = 0.5          # later than this behind its deadlines, a loop skips the missed steps


class Built:
    """A component and what must be closed after it; ``fds`` and ``subscribers``: what
    wakes its loop between deadlines (:mod:`.wake`)."""

    def __init__(self, name, component, closers=(), fds=(), subscribers=()):
        self.name, self.component, self.closers = name, component, list(closers)
        self.fds, self.subscribers = tuple(fds), tuple(subscribers)

    def close(self):
        for close in [self.component.close, *self.closers]:
            try:
                close()
            except Exception:   # noqa: BLE001 - close everything whatever one does
                pass


def radio_index(mission, radio):
    """The radio a ``flotilla component radio`` process bridges: ``radio`` (``--radio K``)
    checked against the mission's radios; None for a mission of one radio and no --radio."""
    n = len(mission.radio_list)
    if radio is None:
        if n > 1:
            raise UsageError(f"component radio: {mission.source} lists {n} radios: give --radio K "
                             f"(0..{n - 1}), one process per radio")
        return None
    if not 0 <= int(radio) < n:
        raise UsageError(f"--radio {radio}: not a radio of {mission.source} "
                         f"({'0' if n == 1 else f'0..{n - 1}'})")
    return None if n == 1 else int(radio)


def build(name, mission, bus, clock, record, key=None, seed=None, duration_s=None,
          policy=None, transit_aware=None, ready_timeout_s=None, radio=None):
    """The component ``name`` (one of NAMES) on ``bus`` with the mission's hardware;
    ``radio``: which of the mission's radios a radio bridge drives (``--radio K``)."""
    if name not in NAMES:
        raise UsageError(f"component {name!r}: not one of {', '.join(NAMES)}")
    if radio is not None and name != "radio":
        raise UsageError(f"--radio is for the radio component, not {name}")
    rng = np.random.default_rng(seed)        # seed None: fresh entropy
    if ready_timeout_s is None:
        ready_timeout_s = daemon_settings(mission)["ready_timeout_s"]
    if name == "mocap":
        from drivers.mocap import open_mocap

        src = open_mocap("natnet", **mission.mocap)
        src.connect()
        return Built(name, MocapBridge(bus, src, clock), [src.close], fds=src.filenos())
    if name == "radio":
        from drivers.xbee.serial_link import open_serial

        k = radio_index(mission, radio)
        require_key(mission, key)
        r = mission.radio_list[k or 0]
        ser = open_serial(r["port"], r["baud"], read_timeout_s=0)
        try:
            comp = RadioComponent(mission, bus, ser, clock, record, key=key,
                                  first_id=int(rng.integers(1, 65536)),
                                  ready_timeout_s=ready_timeout_s, module=mission.radio["module"],
                                  signing_clock=time.time, radio_index=k)
        except Exception:
            ser.close()
            raise
        comp.relay_on_frame = True     # woken by each frame: the relay due leaves with it
        return Built(name, comp, [ser.close], subscribers=[comp.mocap.sub])
    if name == "allocation":
        from ..operator import OperatorServer
        from ..station import run_config

        config = run_config(mission, rng, seed)          # before the allocator's draws
        comp = AllocationComponent(mission, bus, clock, record, rng, duration_s=duration_s,
                                   policy=policy, transit_aware=transit_aware,
                                   ready_timeout_s=ready_timeout_s)
        # its own record replays (docs/report.md)
        comp.record_config(config, "onboard" if comp.onboard is not None else "station")
        server = OperatorServer(bus.bus, comp.operator)     # flotilla ctl: flotilla/<site>/ctl
        return Built(name, comp, [server.close])
    return Built(name, BusRecorder(bus, clock, record))


class StopFlag:
    """Set by SIGTERM or SIGINT (installed for the duration of a ``with``)."""

    def __init__(self):
        self.set_by = None

    def __call__(self):
        return self.set_by is not None

    def _handler(self, signum, _frame):
        self.set_by = signal.Signals(signum).name

    def __enter__(self):
        self._old = {s: signal.signal(s, self._handler) for s in (signal.SIGTERM, signal.SIGINT)}
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)


def run(built, clock, step_s=STEP_S, stop=None, limit_s=None, progress=None, wake=None):
    """Step ``built.component`` on the wall clock until done, ``stop()`` or ``limit_s``:
    at every deadline k * ``step_s``, and between them whenever one of ``built.fds`` or
    ``built.subscribers`` has data (that pass is not deadline k's: the next deadline still
    stands). ``wake``: the :class:`~.wake.Wake` to wait on (default a new one, closed at the
    end); its ``by_data`` counts the passes data woke."""
    comp = built.component
    own = wake is None
    if own:
        wake = Wake()
    for fd in built.fds:
        wake.watch_fd(fd)
    for sub in built.subscribers:
        wake.watch(sub)
    k = 0
    woke = False
    collector = PassCollector()         # the garbage collector between passes (gc_pace.py)
    try:
        collector.__enter__()
        while True:
            if stop is not None and stop():
                break
            if getattr(comp, "done", False):
                break
            if limit_s is not None and clock.monotonic() >= limit_s:
                break
            comp.step()
            collector.after_pass()
            if not woke:
                if progress is not None and k % 100 == 0:
                    progress(clock.monotonic(), comp)
                k += 1                                 # this pass was deadline k's
            delay = k * step_s - clock.monotonic()
            if delay < -RESYNC_S:
                k = int(clock.monotonic() / step_s) + 1     # the next pass at once, then on time
            woke = wake.wait(delay)
    finally:
        collector.__exit__(None, None, None)
        for sub in built.subscribers:
            sub.on_data = None
        if own:
            wake.close()
    if built.name == "radio":
        hold_all(comp, clock, step_s)          # this radio's boats


def hold_all(radio, clock, step_s=STEP_S, passes=50):
    """Hold every boat of a radio bridge and give the holds a few passes to be answered."""
    for link in radio.boats.values():
        radio.cmds.hold(link.system_id)
    for _ in range(passes):
        try:
            radio.step()
        except FlotillaError:
            break
        if not any(radio.cmds.pending(b.system_id) for b in radio.boats.values()):
            break
        time.sleep(step_s)


__all__ = ["NAMES", "Built", "StopFlag", "WallClock", "build", "hold_all", "radio_index", "run"]
