"""The daemon on the hardware the mission names: a serial port, a Motive stream, the wall clock.

``flotilla run MISSION`` (no ``--sim``): the station's XBee is opened with
pyserial at ``radio.port`` / ``radio.baud``, the poses come from the real
NatNet client (``mocap`` section), and :class:`~ground_station.daemon.station.DaemonStation`
is stepped every ``step_s`` of ``time.monotonic`` (deadlines k * step_s from
the start, so a late pass never turns into drift). Signing timestamps come
from ``time.time`` so that they never go backwards across restarts. The
daemon answers operator requests (``flotilla ctl``) on the mission's bus
(``bus`` section; ``flotilla/<site>/ctl``, :mod:`~ground_station.daemon.operator`).

Nothing here is HIL-specific: the wall-clock HIL (``hil_tests.wallclock``,
``external_station=True``) puts a pty and a loopback NatNet server where
the tank's would be, and ``tests/test_daemon_hardware.py`` runs this code
against it unchanged.
"""

from __future__ import annotations

import os
import stat
import time

import numpy as np

from drivers.bus import Bus
from drivers.mocap import open_mocap
from drivers.xbee.serial_link import open_serial

from ..errors import FlotillaError, UsageError
from .operator import OperatorServer
from .station import DaemonStation

STEP_S = 0.01
KEY_BYTES = 32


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


def run_hardware(mission, record, key=None, seed=None, duration_s=None, policy=None,
                 transit_aware=None, step_s=STEP_S, ready_timeout_s=None, settle_s=10.0,
                 progress=None, stop=None):
    """Run the mission on the hardware; returns the DaemonStation when it ended.

    ``stop``: an optional callable; when it returns True the mission ends early
    (every boat is held first). Ctrl-C does the same.
    """
    if mission.radio.get("signing") and key is None:
        raise UsageError("radio.signing is on: give the fleet key with --key FILE (32 bytes)")
    rng = np.random.default_rng(seed)        # seed None: fresh entropy, printed by the caller
    ser = open_serial(mission.radio["port"], mission.radio["baud"], read_timeout_s=0)
    src = bus = server = daemon = None
    try:
        bus = Bus.for_mission(mission).open()        # a busy port or no router: one line
        src = open_mocap("natnet", **mission.mocap)
        src.connect()
        clock = WallClock()
        daemon = DaemonStation(mission, ser, src, clock, record, key=key, rng=rng,
                               duration_s=duration_s, policy=policy, transit_aware=transit_aware,
                               ready_timeout_s=ready_timeout_s, module=mission.radio["module"],
                               signing_clock=time.time)
        server = OperatorServer(bus, daemon.operator)
        bus.announce("daemon")
        limit_s = daemon.ready_timeout_s + daemon.duration_s + settle_s
        k = 0
        try:
            while not daemon.done and clock.monotonic() < limit_s:
                if stop is not None and stop() and daemon.finished_s is None:
                    _hold_all(daemon)
                    break
                daemon.step()
                if progress is not None and k % 100 == 0:
                    progress(clock.monotonic(), daemon)
                k += 1
                delay = k * step_s - clock.monotonic()
                if delay > 0:
                    time.sleep(delay)
        except KeyboardInterrupt:
            _hold_all(daemon)
            raise
        return daemon
    finally:
        if server is not None:
            server.close()                           # no new requests, then
        if daemon is not None:
            daemon.operator.close()                  # answer what is still open
        if bus is not None:
            bus.close()
        if src is not None:
            src.close()
        ser.close()


def _hold_all(daemon, passes=50, step_s=STEP_S):
    """Hold every boat (motors off, task kept) and give the holds a few passes to go out."""
    for link in daemon.boats.values():
        daemon.cmds.hold(link.system_id)
    for _ in range(passes):
        try:
            daemon.step()
        except FlotillaError:
            break
        if not any(daemon.cmds.pending(b.system_id) for b in daemon.boats.values()):
            break
        time.sleep(step_s)
