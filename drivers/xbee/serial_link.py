"""XBeeSerialLink: a RadioLink on a real XBee module over pyserial.

One reader thread per link reads whatever bytes are waiting (pyserial read
returns as soon as a byte arrives, 0.1 s select timeout otherwise), feeds the
:class:`~drivers.xbee.decoder.FrameDecoder` and dispatches frames:

* RX (0x80 RX64, 0x90 RX, 0x81 RX16) -> bounded receive queue
  (:meth:`receive`); 0x81 frames carry only a 16-bit source and arrive with
  ``source64=None`` (set MY=FFFE on every boat so senders are named by their
  64-bit address);
* TX status (0x89 / 0x8B) -> delivery reports (:meth:`delivery`);
* AT command response (0x88) -> the waiting :meth:`at_command` call.

Nothing waits on a fixed delay: a reply is handed over the moment its frame is
complete, and an unknown source never blocks the reader (unlike digi-xbee's
XBeeDevice, which this module deliberately does not use).

The port is opened with ``exclusive=True`` (an flock), so two flotilla
processes (or XCTU-like tools that also lock) cannot share one module.
"""

from __future__ import annotations

import errno
import os
import threading
import time

import serial

from . import frames as fr
from .decoder import DEFAULT_MAX_FRAME_DATA, FrameDecoder
from .link import (DEFAULT_RX_QUEUE, RadioError, RadioLink, Received, check_module,
                   report_from_frame, tx_frame_data)

READ_TIMEOUT_S = 0.1
# A partial frame older than this is abandoned (the line went quiet mid-frame).
IDLE_FLUSH_S = 0.5


class PortAbsentError(RadioError):
    pass


class PortBusyError(RadioError):
    pass


def open_serial(port: str, baud: int, read_timeout_s: float = READ_TIMEOUT_S) -> serial.Serial:
    """pyserial port opened exclusively; one-line RadioError on every failure."""
    if not port:
        raise PortAbsentError("serial port: no path given (e.g. --port /dev/ttyUSB0)")
    if isinstance(baud, bool) or not isinstance(baud, int) or baud <= 0:
        raise RadioError(f"baud: expected a positive integer, got {baud!r}")
    try:
        return serial.Serial(port=port, baudrate=baud, timeout=read_timeout_s,
                             write_timeout=2.0, exclusive=True)
    except ValueError as err:
        raise RadioError(f"serial port {port}: {err}") from None
    except OverflowError:    # pyserial's custom-rate ioctl takes a C int
        raise RadioError(f"serial port {port}: {baud} baud is not a rate a serial port can "
                         f"use (XBee modules run 1200..230400)") from None
    except serial.SerialException as err:
        code = getattr(err, "errno", None)
        text = str(err)
        if code in (errno.ENOENT, errno.ENODEV, errno.ENXIO):
            raise PortAbsentError(
                f"serial port {port}: no such device (is the XBee plugged in? "
                f"try ls /dev/ttyUSB* /dev/serial/by-id/)") from None
        if code in (errno.EISDIR, errno.ENOTTY):
            raise RadioError(f"serial port {port}: not a serial port "
                             f"({os.strerror(code)})") from None
        if code in (errno.EACCES, errno.EPERM):
            raise RadioError(f"serial port {port}: permission denied "
                             f"(add your user to the dialout group)") from None
        if "exclusively lock" in text or code in (errno.EBUSY, errno.EAGAIN):
            raise PortBusyError(f"serial port {port}: busy, another process holds it "
                                f"(close the other flotilla, XCTU, screen or minicom)") from None
        if "configure port" in text:
            raise RadioError(f"serial port {port}: not a serial port ({text})") from None
        raise RadioError(f"serial port {port}: {text}") from None


class XBeeSerialLink(RadioLink):
    """RadioLink on an XBee in API mode 1 or 2 on ``port`` at ``baud``."""

    def __init__(self, port: str, baud: int = 57600, api_mode: int = 2,
                 module: str = "xbee-802.15.4", rx_queue: int = DEFAULT_RX_QUEUE,
                 max_frame_data: int = DEFAULT_MAX_FRAME_DATA, clock=time.monotonic):
        super().__init__(clock=clock, rx_queue=rx_queue)
        if api_mode not in (1, 2):
            raise RadioError(f"api_mode: {api_mode!r} must be 1 or 2 "
                             f"(AP=0 transparent mode cannot carry addressed frames)")
        self.module = check_module(module)
        self.port = port
        self.baud = baud
        self.api_mode = api_mode
        self.decoder = FrameDecoder(escaped=(api_mode == 2), max_frame_data=max_frame_data)
        self._at_cv = threading.Condition()
        self._at_replies: dict[int, fr.AtResponse] = {}
        self._write_lock = threading.Lock()
        self._closed = threading.Event()
        self._error: RadioError | None = None
        self._address64: int | None = None
        self.other_frames = 0      # frames of types the link does not use
        self.last_modem_status: int | None = None
        self._serial = open_serial(port, baud)
        self._serial.reset_input_buffer()
        self._reader = threading.Thread(target=self._read_loop, name=f"xbee-reader {port}",
                                        daemon=True)
        self._reader.start()

    # -- RadioLink --------------------------------------------------------

    @property
    def address64(self) -> int | None:
        return self._address64

    def read_address(self, timeout_s: float = 1.0) -> int:
        """Ask the module for SH/SL, remember and return its 64-bit address."""
        parts = []
        for cmd in ("SH", "SL"):
            resp = self.at_command(cmd, timeout_s=timeout_s)
            if resp is None or not resp.ok or len(resp.data) != 4:
                raise RadioError(f"serial port {self.port}: no valid {cmd} answer from the module")
            parts.append(resp.data)
        self._address64 = int.from_bytes(b"".join(parts), "big")
        return self._address64

    def _transmit(self, frame_id, dest64, payload):
        self._write(fr.encode_frame(tx_frame_data(self.module, frame_id, dest64, payload),
                                    self.api_mode == 2))

    def _is_closed(self) -> bool:
        return self._closed.is_set()

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        try:
            self._serial.cancel_read()
        except Exception:  # noqa: BLE001 - the port may already be gone
            pass
        self._reader.join(timeout=2.0)
        try:
            self._serial.close()
        except Exception:  # noqa: BLE001
            pass
        with self._rx_cv:
            self._rx_cv.notify_all()

    def stats(self) -> dict:
        """Decoder drop counts plus receive-queue overflow and unused frames."""
        out = self.decoder.stats.as_dict()
        out.update(rx_overflow=self.rx_overflow, other_frames=self.other_frames,
                   last_modem_status=self.last_modem_status)
        return out

    # -- AT commands ------------------------------------------------------

    def at_command(self, command: str, parameter: bytes = b"",
                   timeout_s: float = 1.0) -> fr.AtResponse | None:
        """Send a local AT command; the module's 0x88 answer, or None after ``timeout_s``."""
        frame_id = self._allocate_id()
        with self._at_cv:
            self._at_replies.pop(frame_id, None)
        self._write(fr.encode_frame(fr.at_command(frame_id, command, parameter),
                                    self.api_mode == 2))
        deadline = self._clock() + max(0.0, timeout_s)
        with self._at_cv:
            while True:
                resp = self._at_replies.pop(frame_id, None)
                if resp is not None:
                    return resp
                self._raise_if_failed()
                left = deadline - self._clock()
                if left <= 0 or self._closed.is_set():
                    return None
                self._at_cv.wait(min(left, 0.1))

    # -- internals --------------------------------------------------------

    def _raise_if_failed(self):
        if self._error is not None:
            raise self._error

    def _write(self, data: bytes) -> None:
        self._raise_if_failed()
        if self._closed.is_set():
            raise RadioError(f"serial port {self.port}: link is closed")
        try:
            with self._write_lock:
                self._serial.write(data)
        except (serial.SerialException, OSError) as err:
            raise RadioError(f"serial port {self.port}: write failed ({err})") from None

    def _read_loop(self):
        ser = self._serial
        last_byte = self._clock()
        while not self._closed.is_set():
            try:
                chunk = ser.read(max(1, ser.in_waiting))
            except (serial.SerialException, OSError, TypeError) as err:
                if not self._closed.is_set():
                    self._error = RadioError(f"serial port {self.port}: read failed ({err})")
                    self._wake_all()
                return
            now = self._clock()
            if chunk:
                last_byte = now
                frames = self.decoder.feed(chunk)
            elif self.decoder.buffered and now - last_byte > IDLE_FLUSH_S:
                frames = self.decoder.flush()
            else:
                continue
            for frame in frames:
                self._dispatch(frame)

    def _wake_all(self):
        for cv in (self._rx_cv, self._at_cv, self._reports_cv):
            with cv:
                cv.notify_all()

    def _dispatch(self, frame):
        if isinstance(frame, fr.Rx64Packet):
            self._push_received(Received(frame.source64, frame.payload, frame.rssi_dbm))
        elif isinstance(frame, fr.RxPacket):
            self._push_received(Received(frame.source64, frame.payload, None))
        elif isinstance(frame, fr.Rx16Packet):
            self._push_received(Received(None, frame.payload, frame.rssi_dbm))
        elif isinstance(frame, fr.AtResponse):
            with self._at_cv:
                self._at_replies[frame.frame_id] = frame
                if len(self._at_replies) > 255:
                    self._at_replies.pop(next(iter(self._at_replies)))
                self._at_cv.notify_all()
        elif isinstance(frame, fr.ModemStatus):
            self.last_modem_status = frame.status
        else:
            report = report_from_frame(frame)
            if report is not None:
                self._record_report(report)
            else:
                self.other_frames += 1

