"""The daemon on the hardware the mission names: a serial port, a Motive stream, the wall clock.

``flotilla run MISSION`` (no ``--sim``): the station's XBee is opened with
pyserial at ``radio.port`` / ``radio.baud`` (with a ``radios`` list, each
radio's own port, each its own reconnecting link and supervisor task), the poses come from the real
NatNet client (``mocap`` section), both behind links that reconnect when
the hardware goes away (``links.py``), and :class:`~ground_station.daemon.station.DaemonStation`
is stepped every ``step_s`` of ``time.monotonic`` by the supervisor
(``supervisor.py``: one asyncio task per link and one for the loop,
SIGINT/SIGTERM end the mission with every boat held, systemd readiness).
Signing timestamps come from ``time.time`` so that they never go backwards
across restarts.
The daemon answers operator requests (``flotilla ctl``) on the mission's bus
(``bus`` section; ``flotilla/<site>/ctl``, :mod:`~ground_station.daemon.operator`).

Nothing here is HIL-specific: the wall-clock HIL (``hil_tests.wallclock``,
``external_station=True``) puts a pty and a loopback NatNet server where
the tank's would be, and ``tests/test_daemon_hardware.py`` runs this code
against it unchanged.
"""

from __future__ import annotations

import asyncio
import os
import stat
import time

import numpy as np

from drivers.bus import Bus
from drivers.mocap import open_mocap

from ..errors import UsageError
from .links import Backoff, ReconnectingMocap, ReconnectingSerial
from .operator import OperatorServer
from .resume import RESUME_STREAM, FloorClock
from .sdnotify import Notifier
from .station import DaemonStation
from .supervisor import STEP_S, Supervisor

KEY_BYTES = 32
LINK_STREAM = 0x11E5             # backoff draws: SeedSequence([seed, LINK_STREAM, link])


class WallClock:
    """Seconds and whole microseconds since the start, on ``time.monotonic``."""

    def __init__(self, now=time.monotonic):
        self._now = now
        self.origin_s = now()

    def monotonic(self):
        return self._now() - self.origin_s

    @property
    def now_us(self):
        return int(round(self.monotonic() * 1e6))


def read_key(path):
    """The fleet's 32-byte MAVLink signing key from ``path``; refused when the file
    is readable or writable by group or others (one line naming the file)."""
    try:
        st = os.stat(path)
    except OSError as err:
        raise UsageError(f"--key {path}: cannot read ({err.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise UsageError(f"--key {path}: not a regular file")
    if st.st_mode & 0o077:
        raise UsageError(f"--key {path}: mode {stat.S_IMODE(st.st_mode):04o} lets group or others "
                         f"read it: chmod 600 {path}")
    with open(path, "rb") as fh:
        key = fh.read(KEY_BYTES + 1)
    if len(key) != KEY_BYTES:
        raise UsageError(f"--key {path}: {len(key)} bytes, a MAVLink signing key has {KEY_BYTES}")
    return key


def require_key(mission, key):
    """A signed mission needs the fleet key: one line (exit 2) when ``key`` is None."""
    if mission.radio.get("signing") and key is None:
        raise UsageError("radio.signing is on: give the fleet key with --key FILE (32 bytes)")


def run_hardware(mission, record, key=None, seed=None, duration_s=None, policy=None,
                 transit_aware=None, step_s=STEP_S, ready_timeout_s=None, settle_s=10.0,
                 progress=None, stop=None, say=None, environ=None, tlog=None, resume=None):
    """Run the mission on the hardware under the supervisor; returns the
    :class:`~ground_station.daemon.supervisor.Supervisor` when it ended (``.daemon``,
    ``.stopped_by``: None when the mission ran out, ``"SIGINT"``, ``"SIGTERM"``, ``"stop"``).

    ``stop``: an optional callable; when it returns True the mission ends early
    (every boat is held first), as SIGINT and SIGTERM do. ``progress(t_s, daemon)``
    is called after every pass (it decides how often to show). ``say(line)``: the
    operator's log (one line each: link outages, reconnect attempts, the
    start, the stop). ``environ``: where ``NOTIFY_SOCKET`` is read (default
    ``os.environ``). Link reconnection delays draw from their own stream of
    ``seed``, so they never shift the switching draws. ``tlog``: a path for the
    radio's .tlog (:mod:`.tlog`). ``resume``: a :class:`~.resume.ResumePoint` (``flotilla run
    --resume``): the run goes on from a killed run's record (assignment, command ids, the
    rest of its duration), signs above every timestamp the killed run reserved (a
    :class:`~.resume.FloorClock`, even if the wall clock went back) and draws from its
    own generator, ``SeedSequence([seed, RESUME_STREAM, n])``.
    """
    require_key(mission, key)
    rng = np.random.default_rng(seed)        # seed None: fresh entropy, printed by the caller
    signing_clock = time.time
    if resume is not None:
        if seed is not None:
            rng = np.random.default_rng(np.random.SeedSequence([int(seed), RESUME_STREAM,
                                                                resume.resumes + 1]))
        if resume.signing_floor_unix_s is not None:
            signing_clock = FloorClock(resume.signing_floor_unix_s)
    radios = mission.radio_list
    # link streams: 0 radio 0's serial, 1 the mocap (as with one radio), 2.. radios 1, 2, ...
    serial_rngs, mocap_rng = ([np.random.default_rng(None if seed is None else
                                                     [int(seed), LINK_STREAM, i])
                               for i in [0] + list(range(2, len(radios) + 1))],
                              np.random.default_rng(None if seed is None else
                                                    [int(seed), LINK_STREAM, 1]))
    say = say or (lambda line: None)
    notifier = Notifier(environ, warn=say)

    def tell(line):
        say(line)
        notifier.status(line)

    bus = Bus.for_mission(mission).open()        # a busy port or no router: one line
    server = daemon = None
    try:
        clock = WallClock()
        sers = [ReconnectingSerial(r["port"], r["baud"], Backoff(g), record, clock, log=tell)
                for r, g in zip(radios, serial_rngs)]
        server_host = mission.mocap.get("server", "127.0.0.1")
        src = ReconnectingMocap(lambda: open_mocap("natnet", **mission.mocap), Backoff(mocap_rng),
                                record, clock, log=tell, name=f"mocap {server_host}")
        daemon = DaemonStation(mission, sers[0] if len(sers) == 1 else sers, src, clock, record,
                               key=key, rng=rng,
                               duration_s=duration_s, policy=policy, transit_aware=transit_aware,
                               ready_timeout_s=ready_timeout_s, module=mission.radio["module"],
                               signing_clock=signing_clock, tlog=tlog, seed=seed,
                               relay_on_frame=True, check_module_settings=True, resume=resume)
        for ser, radio in zip(sers, daemon.radios):
            ser.on_reconnect = radio.port_reconnected        # is it the XBee it was?
            radio.say = tell
        server = OperatorServer(bus, daemon.operator)
        bus.announce("daemon")
        limit_s = daemon.ready_timeout_s + daemon.duration_s + settle_s
        sup = Supervisor(daemon, [*sers, src], clock, limit_s, notifier, say=say, progress=progress,
                         stop=stop, step_s=step_s)
        return asyncio.run(sup.run())
    finally:
        if server is not None:
            server.close()                           # no new requests, then
        if daemon is not None:
            daemon.operator.close()                  # answer what is still open
            daemon.recording.close()
        bus.close()
        notifier.close()
