"""Links that outlive their hardware: a serial port that is unplugged, a Motive stream that stops.

The station (:class:`~ground_station.daemon.station.DaemonStation`) is handed
a serial-like port and a :class:`~drivers.mocap.base.MocapSource`; these two
wrappers are those, with the same interface, and keep reconnecting
underneath, so the station never learns what it holds (the HIL's lockstep
path hands it its in-memory endpoints unchanged):

* :class:`ReconnectingSerial`: ``in_waiting``, ``read(n)``, ``write(data)``,
  ``close()`` like ``serial.Serial``. Its task (:meth:`ReconnectingSerial.run`)
  reads the port into a buffer as bytes arrive (the event loop's reader on
  the port's file descriptor) and writes without blocking (what the kernel
  does not take at once waits for the port to drain). A read that fails or
  returns nothing on a readable port (a USB adapter pulled out: the tty hangs
  up; a pty whose other side closed), or a write that fails, takes the link
  down: the port is closed and reopened at the same path (a USB serial
  device comes back at the same ``/dev`` path) with backoff. While it is
  down, writes are dropped and counted: heartbeats and pose relays are only
  worth sending fresh, and the command manager resends a command until the
  boat acknowledges it.
* :class:`ReconnectingMocap`: a MocapSource whose :meth:`~ReconnectingMocap.poll`
  never waits (it hands over the frames its task received). A source with
  sockets (``filenos()``: the NatNet client's) is read by the event loop the
  moment a datagram arrives (a reader on each socket, ``poll(0)`` until it
  is empty); any other source is polled in a worker thread. No frame for
  ``quiet_s`` (0.5 s, 60 frames at Motive's 120 Hz) or an error takes it
  down: the source is closed and a new one connected (a fresh handshake: a
  restarted Motive streams to clients that said hello again).

Both call ``on_data()`` (when set: the supervisor's wake-up) as soon as new
bytes or frames are waiting, so the station's pass that takes them runs at
once rather than at its next 10 ms deadline, and ``on_reconnect()`` (when
set) once they are up again after an outage: the radio bridge then checks
that the XBee it finds behind the port is set as the one before
(:mod:`.module_check`).

Backoff (:class:`Backoff`): attempt n waits ``min(cap_s, base_s * 2**n)``
scaled by a uniform draw in [0.5, 1) from a seeded generator (jitter: two
stations never retry in step, and a seeded run replays its delays). It
starts over once the link has stayed up ``stable_s``. Every attempt is one
log line and one ``/daemon/link`` record (``event``: down, attempt, up).

The first connection of each link is made by the caller, before the
mission, and a failure there is an error (a wrong port or server is a
mistake to report, not to wait out); reconnection starts once a link has
been up.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
from collections import deque

from drivers.errors import FlotillaError
from drivers.mocap.base import MocapSource
from drivers.xbee.serial_link import open_serial

BASE_S = 0.1                # first reconnect delay, s
CAP_S = 5.0                 # longest delay between attempts, s
STABLE_S = 2.0              # up this long: the next outage starts the backoff over, s
QUIET_S = 0.5               # no mocap frame this long: the stream is down, s
POLL_S = 0.05               # longest one poll of the real mocap source waits, s
RX_LIMIT = 1 << 20          # bytes buffered from the port before the oldest are dropped
TX_LIMIT = 1 << 16          # bytes waiting for the port before new writes are dropped
FRAMES_KEPT = 256           # mocap frames waiting for the station before the oldest are dropped


class Backoff:
    """Reconnect delays: ``min(cap_s, base_s * 2**n)`` times a uniform draw in [0.5, 1)
    from ``rng`` (a seeded ``numpy.random.Generator``), n = 0, 1, 2, ..."""

    def __init__(self, rng, base_s=BASE_S, cap_s=CAP_S):
        if not 0 < base_s <= cap_s:
            raise ValueError(f"Backoff: need 0 < base_s <= cap_s (seconds), got {base_s}, {cap_s}")
        self.rng, self.base_s, self.cap_s = rng, float(base_s), float(cap_s)
        self.attempt = 0

    def next_s(self):
        """The delay before the next attempt, seconds (and counts the attempt)."""
        d = min(self.cap_s, self.base_s * 2.0 ** min(self.attempt, 60))
        self.attempt += 1
        return d * (0.5 + 0.5 * float(self.rng.random()))

    def reset(self):
        self.attempt = 0


class _Reconnecting:
    """What both links share: the down/attempt/up bookkeeping and the reconnect loop."""

    kind = "link"

    def __init__(self, name, backoff, record, clock, log, stable_s=STABLE_S):
        self.name = name
        self.backoff = backoff
        self.record = record
        self.clock = clock
        self.log = log or (lambda line: None)
        self.stable_s = float(stable_s)
        self.up = False
        self.up_since_s = None
        self.outages = 0
        self.attempts = 0
        self.down_reason = None
        self._down = None           # future: resolved by the reader/writer when the link fails
        self.on_data = None         # callable: new bytes or frames are waiting (wakes the loop)
        self.on_reconnect = None    # callable: the link is up again after an outage

    def _event(self, event, line, **fields):
        self.record.add("/daemon/link", self.clock.now_us, link=self.kind, name=self.name,
                        event=event, **fields)
        self.log(line)

    def _went_up(self, attempt=None):
        self.up = True
        self.up_since_s = self.clock.monotonic()
        self.down_reason = None
        if attempt is not None:
            self._event("up", f"{self.name}: back up after {attempt} attempt(s)", attempt=attempt)
            if self.on_reconnect is not None:
                self.on_reconnect()

    def _fail(self, reason):
        """Called from the I/O callbacks: the link is down (the task reconnects)."""
        if not self.up:
            return
        self.up = False
        self.down_reason = reason
        if self._down is not None and not self._down.done():
            self._down.set_result(reason)

    async def _serve_until_down(self):
        raise NotImplementedError

    async def _reopen(self):
        """One attempt; returns None when up, else the one-line reason."""
        raise NotImplementedError

    def _teardown(self):
        raise NotImplementedError

    async def run(self):
        """The link's task: serve it; when it goes down, reconnect with backoff; forever
        (until cancelled). The link must have been opened once first."""
        try:
            while True:
                reason = await self._serve_until_down()
                self._teardown()
                self.outages += 1
                up_s = self.clock.monotonic() - (self.up_since_s or 0.0)
                if self.up_since_s is not None and up_s >= self.stable_s:
                    self.backoff.reset()
                self._event("down", f"{self.name}: down ({reason}); reconnecting", reason=reason)
                n = 0
                while True:
                    n += 1
                    self.attempts += 1
                    delay = self.backoff.next_s()
                    await asyncio.sleep(delay)
                    why = await self._reopen()
                    self._event("attempt", f"{self.name}: reconnect attempt {n} after "
                                f"{delay:.2f} s: {why or 'connected'}", attempt=n,
                                delay_s=round(delay, 4), ok=why is None, error=why or "")
                    if why is None:
                        self._went_up(n)
                        break
        finally:
            self._teardown()


class ReconnectingSerial(_Reconnecting):
    """A serial port at ``port`` / ``baud`` that is reopened when it goes away; see the module
    docstring. ``opener(port, baud)`` opens it (pyserial, exclusively, one-line errors)."""

    kind = "serial"

    def __init__(self, port, baud, backoff, record, clock, log=None, opener=None,
                 stable_s=STABLE_S):
        super().__init__(f"serial {port}", backoff, record, clock, log, stable_s)
        self.port, self.baud = port, baud
        self._opener = opener or (lambda p, b: open_serial(p, b, read_timeout_s=0))
        self._ser = None
        self._fd = None
        self._loop = None
        self._rx = bytearray()
        self._tx = bytearray()
        self.tx_dropped = 0          # bytes written while down or beyond TX_LIMIT
        self.rx_dropped = 0

    # --- what the station uses (pyserial's names) -------------------------------
    @property
    def in_waiting(self):
        return len(self._rx)

    def read(self, size=1):
        data = bytes(self._rx[:size])
        del self._rx[:size]
        return data

    def write(self, data):
        """Queue ``data`` for the port; returns len(data) (dropped and counted while down)."""
        n = len(data)
        if not self.up or len(self._tx) + n > TX_LIMIT:
            self.tx_dropped += n
            return n
        if not self._tx:
            try:
                k = os.write(self._fd, data)
            except BlockingIOError:
                k = 0
            except OSError as err:
                self.tx_dropped += n
                self._fail(f"write failed: {err.strerror or err}")
                return n
            data = data[k:]
            if not data:
                return n
            self._loop.add_writer(self._fd, self._drain)
        self._tx += data
        return n

    def close(self):
        self._teardown()

    @property
    def stats(self):
        return {"outages": self.outages, "attempts": self.attempts, "tx_dropped": self.tx_dropped,
                "rx_dropped": self.rx_dropped}

    # --- opening ------------------------------------------------------------------
    def open(self):
        """The first open (before the mission, in the event loop): raises the opener's
        one-line error."""
        self._loop = asyncio.get_running_loop()
        self._attach(self._opener(self.port, self.baud))
        self._went_up()

    async def start(self):
        self.open()

    def _attach(self, ser):
        self._ser = ser
        self._fd = ser.fileno()
        os.set_blocking(self._fd, False)
        self._tx.clear()

    async def _reopen(self):
        try:
            ser = self._opener(self.port, self.baud)
        except FlotillaError as err:
            return str(err)
        self._attach(ser)
        return None

    def _teardown(self):
        if self._loop is not None and self._fd is not None:
            self._loop.remove_reader(self._fd)
            self._loop.remove_writer(self._fd)
        self.tx_dropped += len(self._tx)
        self._tx.clear()
        if self._ser is not None:
            with contextlib.suppress(Exception):    # the device may be gone already
                self._ser.close()
        self._ser = self._fd = None
        self.up = False

    # --- the task -------------------------------------------------------------------
    async def _serve_until_down(self):
        self._loop = asyncio.get_running_loop()
        self._down = self._loop.create_future()
        if not self.up:                          # failed between attach and now
            return self.down_reason or "closed"
        self._loop.add_reader(self._fd, self._on_readable)
        if self._tx:
            self._loop.add_writer(self._fd, self._drain)
        return await self._down

    def _on_readable(self):
        try:
            data = os.read(self._fd, 65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as err:
            self._fail(f"read failed: {err.strerror or err}")
            return
        if not data:
            self._fail("the device hung up (readable, no data)")
            return
        self._rx += data
        if len(self._rx) > RX_LIMIT:
            over = len(self._rx) - RX_LIMIT
            self.rx_dropped += over
            del self._rx[:over]
        if self.on_data is not None:
            self.on_data()

    def _drain(self):
        try:
            k = os.write(self._fd, self._tx)
        except BlockingIOError:
            return
        except OSError as err:
            self._fail(f"write failed: {err.strerror or err}")
            return
        del self._tx[:k]
        if not self._tx:
            self._loop.remove_writer(self._fd)


class ReconnectingMocap(_Reconnecting, MocapSource):
    """A MocapSource over ``make_source()`` (a new, unconnected MocapSource per connection,
    e.g. ``lambda: open_mocap("natnet", **mission.mocap)``); see the module docstring."""

    kind = "mocap"

    def __init__(self, make_source, backoff, record, clock, log=None, name="mocap",
                 quiet_s=QUIET_S, poll_s=POLL_S, stable_s=STABLE_S):
        super().__init__(name, backoff, record, clock, log, stable_s)
        if not 0 < poll_s < quiet_s:
            raise ValueError(f"ReconnectingMocap: need 0 < poll_s < quiet_s (seconds), got "
                             f"{poll_s}, {quiet_s}")
        self._make = make_source
        self.quiet_s, self.poll_s = float(quiet_s), float(poll_s)
        self._src = None
        self._frames = deque(maxlen=FRAMES_KEPT)
        self._names = {}
        self._loop = None
        self._reading = ()               # the source's sockets the loop reads while up
        self._last_frame_s = None
        self.frames = 0
        self._stats_before = {"frames": 0, "dropped": {}}

    # --- MocapSource ------------------------------------------------------------------
    def connect(self):
        """The first connection (before the mission): raises the source's one-line error."""
        src = self._make()
        src.connect()
        self._src = src
        self._names = dict(src.rigid_body_names)
        self._went_up()

    async def start(self):
        """:meth:`connect` in a worker thread (the handshake waits up to its timeout)."""
        await asyncio.to_thread(self.connect)

    def poll(self, timeout_s=0.0):
        """The oldest frame received and not handed over yet, or None; never waits
        (the link's task does the waiting)."""
        return self._frames.popleft() if self._frames else None

    def close(self):
        self._teardown()

    @property
    def rigid_body_names(self):
        return dict(self._names)

    @property
    def stats(self):
        s = self._src.stats if self._src is not None else {"frames": 0, "dropped": {}}
        return {"outages": self.outages, "attempts": self.attempts, "frames": self.frames,
                "dropped": dict(s.get("dropped", {}))}

    # --- the task -------------------------------------------------------------------
    def _poll_batch(self):
        """In the worker thread: the first frame waited for up to ``poll_s``, then every
        frame already waiting (one thread hand-off for a burst, not one a frame)."""
        out = []
        while len(out) < FRAMES_KEPT:
            frame = self._src.poll(0.0 if out else self.poll_s)
            if frame is None:
                break
            out.append(frame)
        return out

    async def _poll_once(self):
        work = asyncio.ensure_future(asyncio.to_thread(self._poll_batch))
        try:
            return await asyncio.shield(work)
        except asyncio.CancelledError:
            with contextlib.suppress(Exception):
                await asyncio.wait({work})     # let the worker's poll end before closing
            raise

    async def _next_frame(self):
        """Poll until frames came (queued; returns None) or, without one for ``quiet_s``
        or on an error, return the reason."""
        start_s = self.clock.monotonic()
        while True:
            try:
                frames = await self._poll_once()
            except (FlotillaError, OSError) as err:
                return f"poll failed: {err}"
            if frames:
                self.frames += len(frames)
                self._frames.extend(frames)
                if self.on_data is not None:
                    self.on_data()
                return None
            if self.clock.monotonic() - start_s > self.quiet_s:
                return f"no frame in {self.quiet_s:g} s"

    async def _serve_until_down(self):
        fds = tuple(self._src.filenos()) if self._src is not None else ()
        if fds:
            return await self._serve_reading(fds)
        while True:
            why = await self._next_frame()
            if why is not None:
                self.up = False
                return why

    async def _serve_reading(self, fds):
        """Read the source whenever one of its sockets is readable (in the loop's thread:
        no hand-off between threads for a frame); down after ``quiet_s`` without a frame
        or on an error."""
        loop = self._loop = asyncio.get_running_loop()
        self._down = loop.create_future()
        self._last_frame_s = self.clock.monotonic()
        self._reading = fds
        for fd in fds:
            loop.add_reader(fd, self._on_readable)
        try:
            while True:
                left = self._last_frame_s + self.quiet_s - self.clock.monotonic()
                if left <= 0:
                    self.up = False
                    return f"no frame in {self.quiet_s:g} s"
                try:
                    return await asyncio.wait_for(asyncio.shield(self._down), left)
                except TimeoutError:
                    continue
        finally:
            self._stop_reading()

    def _on_readable(self):
        n = 0
        try:
            while n < FRAMES_KEPT:
                frame = self._src.poll(0.0)
                if frame is None:
                    break
                self._frames.append(frame)
                n += 1
        except (FlotillaError, OSError) as err:
            self._fail(f"poll failed: {err}")
            return
        if n:
            self.frames += n
            self._last_frame_s = self.clock.monotonic()
            if self.on_data is not None:
                self.on_data()

    def _stop_reading(self):
        if self._reading and self._loop is not None:
            for fd in self._reading:
                self._loop.remove_reader(fd)
        self._reading = ()

    async def _reopen(self):
        """Connect a new source; up only once a frame comes through it."""
        src = self._make()
        try:
            await asyncio.to_thread(src.connect)
        except (FlotillaError, OSError) as err:
            with contextlib.suppress(Exception):
                src.close()
            return str(err)
        self._src = src
        self._names = dict(src.rigid_body_names) or self._names
        why = await self._next_frame()
        if why is not None:
            self._teardown()
            return f"connected, but {why}"
        return None

    def _teardown(self):
        self._stop_reading()
        if self._src is not None:
            with contextlib.suppress(Exception):
                self._src.close()
        self._src = None
        self.up = False
