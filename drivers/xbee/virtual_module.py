"""A virtual XBee module on a pseudo-terminal, for tests and the HIL harness.

``VirtualXBeeModule`` opens a pty pair (``os.openpty``); :attr:`port` is the
slave path (``/dev/pts/N``) that pyserial, ``flotilla radio probe`` or the
onboard code open like a real module's ``/dev/ttyUSB0``.  A thread on the
master side speaks API frames in the module's own AP mode:

* 0x08 local AT command: answers 0x88 from its settings (SH, SL, MY, NI, ID,
  CH, AP, BD, VR, HV, CE, MM, PL, RR, NP, AI ...); with a parameter it stores
  the new value; WR, AC, CN, FR answer OK; unknown commands answer status 2.
  Changing AP or BD takes effect after the answer, as on a real module.
* 0x00 TX64 / 0x10 TX request: transmits on the attached
  :class:`~drivers.xbee.virtual.VirtualAir` (if any) and answers 0x89 / 0x8B.
* Packets from the air come out as 0x80 RX64 (802.15.4) or 0x90 RX (Zigbee).

Fault modes, to test the host side: ``silent=True`` never answers; AP=0
(transparent mode) answers no AT frame, sends the host's bytes raw to DH:DL
and writes received payloads raw; a host whose tty speed differs from the
module's BD setting is not understood (no answer), as with a real baud
mismatch.
"""

from __future__ import annotations

import errno
import os
import select
import termios
import threading
import tty
from collections import deque

from . import frames as fr
from .module_core import ModuleCore, bd_baud, bd_index  # noqa: F401  (re-exported)
from .probe import BD_RATES
from .link import rx_frame_data
from .virtual import VirtualAir


HOST_FRAMES_KEPT = 4096

_TERMIOS_SPEEDS = {getattr(termios, f"B{rate}"): rate for rate in BD_RATES
                   if hasattr(termios, f"B{rate}")}


class VirtualXBeeModule:
    """One virtual module behind ``/dev/pts/N``; use as a context manager.

    Settings, AT answers, AP modes and TX/RX frame building are the shared
    :class:`~drivers.xbee.module_core.ModuleCore` (the lockstep HIL module
    uses the same core); this class adds the pty, a reader thread and the
    instant :class:`~drivers.xbee.virtual.VirtualAir`.
    """

    def __init__(self, address64=0x0013A20040A1B2C1, module: str = "xbee-802.15.4",
                 api_mode: int = 2, baud: int = 57600, node_id: str = "FLOTILLA",
                 pan_id: int = 0x3332, channel: int = 0x0C, firmware: int | None = None,
                 hardware: int | None = None, my16: int = 0xFFFE,
                 air: VirtualAir | None = None, silent: bool = False, check_baud: bool = True,
                 rr: int = 0, mm: int = 2):
        self.core = ModuleCore(address64, module=module, api_mode=api_mode, baud=baud,
                               node_id=node_id, pan_id=pan_id, channel=channel, firmware=firmware,
                               hardware=hardware, my16=my16, rr=rr, mm=mm)
        self.address64 = self.core.address64
        self.module = module
        self.silent = silent
        self.check_baud = check_baud
        self.air = air
        self.settings = self.core.settings
        # the last HOST_FRAMES_KEPT frames the host sent, parsed
        self.host_frames: deque = deque(maxlen=HOST_FRAMES_KEPT)
        self.write_dropped = 0        # bytes not written because the host did not read
        self._lock = threading.Lock()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self._set_tty_speed(baud)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"virtual-xbee {self.port}",
                                        daemon=True)
        if air is not None:
            air.attach(self.address64, self._from_air)
        self._thread.start()

    # -- settings ---------------------------------------------------------

    @property
    def api_mode(self) -> int:
        return self.core.api_mode

    @property
    def baud(self) -> int:
        return self.core.baud

    def _set_tty_speed(self, baud):
        speed = next((k for k, v in _TERMIOS_SPEEDS.items() if v == baud), None)
        if speed is None:
            return
        attrs = termios.tcgetattr(self._slave)
        attrs[4] = attrs[5] = speed
        termios.tcsetattr(self._slave, termios.TCSANOW, attrs)

    def _host_speed_ok(self) -> bool:
        if not self.check_baud:
            return True
        try:
            speed = termios.tcgetattr(self._slave)[5]
        except termios.error:
            return True
        host = _TERMIOS_SPEEDS.get(speed)
        return host is None or host == self.baud

    # -- life cycle -------------------------------------------------------

    def close(self):
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self.air is not None:
            self.air.detach(self.address64)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- host side --------------------------------------------------------

    def inject(self, source64, payload: bytes, rssi_dbm: int = -40, source16: int = fr.UNKNOWN16):
        """Hand the host a received packet, as if heard over the air."""
        self._send(rx_frame_data(self.module, source64, payload, rssi_dbm, source16))

    def inject_raw(self, data: bytes):
        """Write raw bytes to the host (garbage, hand-made frames)."""
        self._write(bytes(data))

    def _from_air(self, source64, payload, rssi_dbm):
        if not self._stop.is_set():
            # AP=0: the payload comes out raw, as a transparent module writes it
            self._write(self.core.rx_to_host(source64, None, payload, rssi_dbm, False))

    def _send(self, frame_data: bytes):
        self._write(self.core.encode(frame_data))

    def _write(self, data: bytes):
        with self._lock:
            view = memoryview(data)
            while view:
                try:
                    n = os.write(self._master, view)
                except BlockingIOError:
                    self.write_dropped += len(view)
                    return
                except OSError:
                    return
                view = view[n:]

    def _run(self):
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.05)
            except (OSError, ValueError):
                return
            if not ready:
                continue
            try:
                chunk = os.read(self._master, 4096)
            except OSError as err:
                if err.errno in (errno.EAGAIN, errno.EINTR):
                    continue
                return
            if not chunk or self.silent:
                continue
            if not self._host_speed_ok():
                continue
            if self.api_mode not in (1, 2):
                # transparent mode: the bytes are data for DH:DL (one chunk, one packet)
                if self.air is not None:
                    self.air.transmit(self.address64, self.core.dest64, chunk)
                continue
            for frame in self.core.feed(chunk):
                self.host_frames.append(frame)
                self._handle(frame)

    def _handle(self, frame):
        reply, job = self.core.handle(frame)
        if reply is not None:
            self._send(reply)
        if job is None:
            return
        if self.core.too_large(job):
            status = self.core.tx_status(job, 0x74)
        else:
            delivered = job.broadcast
            if self.air is not None and job.dest64 is not None:
                delivered = self.air.transmit(self.address64, job.dest64, job.payload)
            status = self.core.tx_status(job, 0x00 if delivered else 0x01, 0 if delivered else 2)
        if status is not None:
            self._send(status)
