"""A radio's raw MAVLink stream as a ``.tlog``, the file MAVLink tools read (pymavlink's
``mavutil.mavlink_connection``, ``mavlogdump.py``, MAVProxy, QGroundControl).

The format (pymavlink's ``mavlogfile``): each MAVLink frame preceded by an
8-byte big-endian timestamp, microseconds since the Unix epoch. Both
directions go to one file in the order they crossed the serial line:

* out: each MAVLink frame the station put in an XBee TX request, the bytes
  as encoded (signed when the fleet signs);
* in: the payloads of the XBee RX frames, per sending radio, cut into whole
  MAVLink 2 frames (a frame longer than the XBee's 100-byte payload arrives
  in pieces; it is written when its last byte came). Bytes that do not start
  a frame (line noise before a 0xFD) are left out and counted
  (:attr:`TlogWriter.skipped_bytes`); a corrupted frame is kept as it came.

Timestamps come from the clock the radio bridge signs with: Unix time on a
tank; in ``flotilla run --sim`` the simulated time from the fixed epoch
``radio_bridge.SIGNING_EPOCH_S`` (1.8e9 s, 2027-01-15), so a replayed run
writes the same file. The file is flushed to the OS at least every
``flush_every_s`` of that clock (checked on every frame and on :meth:`poll`).

Path: beside the run's MCAP, ``run.mcap`` -> ``run.radio0.tlog`` (radio
index 0 for the mission's first radio), ``run.radio1.tlog`` for the second
of a ``radios`` list, ...: :func:`tlog_path`, :func:`tlog_paths`. Each radio's
file holds only what crossed that radio's serial line.
"""

from __future__ import annotations

import struct
from pathlib import Path

STX = 0xFD
HEADER_LEN = 10            # MAVLink 2: STX, len, incompat, compat, seq, sys, comp, msgid[3]
CRC_LEN = 2
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
FLUSH_EVERY_S = 0.05

_STAMP = struct.Struct(">Q")


def tlog_path(mcap_path, radio_index=0):
    """``runs/x.mcap`` -> ``runs/x.radio0.tlog``."""
    p = Path(mcap_path)
    stem = p.name[:-len(".mcap")] if p.name.endswith(".mcap") else p.name
    return p.with_name(f"{stem}.radio{int(radio_index)}.tlog")


def tlog_paths(mcap_path, n_radios):
    """One .tlog path per radio: ``runs/x.radio0.tlog``, ``runs/x.radio1.tlog``, ..."""
    return [tlog_path(mcap_path, k) for k in range(int(n_radios))]


def frame_length(buf):
    """Length in bytes of the MAVLink 2 frame at the start of ``buf`` (None: header incomplete)."""
    if len(buf) < 3:
        return None
    return HEADER_LEN + buf[1] + CRC_LEN + (SIGNATURE_LEN if buf[2] & IFLAG_SIGNED else 0)


class TlogWriter:
    """``clock``: seconds since the Unix epoch (a callable), the timestamp of each frame."""

    def __init__(self, path, clock, flush_every_s=FLUSH_EVERY_S):
        self.path = Path(path)
        self._fh = open(self.path, "wb")
        self._clock = clock
        self._period_s = float(flush_every_s)
        self._next_flush_s = None
        self._rx = {}              # sending radio (64-bit address) -> bytes of a frame so far
        self.frames_out = 0
        self.frames_in = 0
        self.skipped_bytes = 0

    def _put(self, frame):
        now = self._clock()
        self._fh.write(_STAMP.pack(int(round(now * 1e6))) + frame)
        if self._next_flush_s is None:
            self._next_flush_s = now + self._period_s
        elif now >= self._next_flush_s:
            self._flush(now)

    def _flush(self, now):
        self._fh.flush()
        self._next_flush_s = now + self._period_s

    def tx(self, frame):
        """One MAVLink frame the station sent (bytes as encoded)."""
        self.frames_out += 1
        self._put(bytes(frame))

    def rx(self, source64, payload):
        """The payload of one XBee RX frame from radio ``source64``."""
        buf = self._rx.get(source64, b"") + bytes(payload)
        while buf:
            start = buf.find(STX)
            if start < 0:
                self.skipped_bytes += len(buf)
                buf = b""
                break
            if start:
                self.skipped_bytes += start
                buf = buf[start:]
            n = frame_length(buf)
            if n is None or len(buf) < n:
                break
            self.frames_in += 1
            self._put(buf[:n])
            buf = buf[n:]
        self._rx[source64] = buf

    def poll(self):
        """Flush when ``flush_every_s`` passed since the last flush (the loop calls this)."""
        if self._next_flush_s is not None and not self._fh.closed:
            now = self._clock()
            if now >= self._next_flush_s:
                self._flush(now)

    def close(self):
        if not self._fh.closed:
            self._fh.close()


def read_tlog(path):
    """``[(unix_s, message)]`` of a .tlog through pymavlink's own reader
    (``mavutil.mavlink_connection``), decoding with the Flotilla dialect
    (``drivers.mavlink.dialect()``) in place of pymavlink's default one; the
    signature of signed frames is not checked. ``message.get_type()`` is
    ``BAD_DATA`` for bytes that do not decode."""
    from pymavlink import mavutil

    from drivers.mavlink import dialect

    conn = mavutil.mavlink_connection(str(path), notimestamps=False)
    d = dialect()
    conn.mav = d.MAVLink(conn, srcSystem=conn.source_system, srcComponent=conn.source_component)
    conn.mav.robust_parsing = True
    conn.first_byte = False               # no switch back to pymavlink's default dialect
    conn.WIRE_PROTOCOL_VERSION = "2.0"
    out = []
    try:
        while True:
            m = conn.recv_msg()
            if m is None:
                break
            out.append((m._timestamp, m))
    finally:
        conn.close()
    return out
