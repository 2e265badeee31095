"""Stream decoder for XBee API frames: bytes in, frames out, garbage counted.

``FrameDecoder(escaped=True).feed(chunk)`` returns the frames completed by
``chunk`` (parsed objects from :mod:`drivers.xbee.frames`); ``feed_data``
returns raw frame data instead.  Chunks may split a frame (or an escape pair)
anywhere.

Resynchronisation rules:

* Bytes outside a frame are skipped up to the next 0x7E (``garbage_bytes``).
* A length field of 0 or above ``max_frame_data`` is dropped at once
  (``oversize``) instead of being waited for; hunting resumes after that 0x7E.
* A bad checksum drops the candidate (``bad_checksum``).
* API mode 2: a 0x7E can only be a start delimiter, so a 0x7E inside a frame
  ends the partial frame (``truncated``) and starts a new one.  No valid frame
  that follows damage is ever lost.
* API mode 1: 0x7E may be ordinary data, so after a bad checksum or oversize
  length hunting resumes at the byte after the failed 0x7E: a frame hidden
  inside a damaged candidate is still found.
* A well-framed frame whose content is too short for its type is dropped
  (``malformed``).
* :meth:`FrameDecoder.flush` (end of stream, or a quiet line) abandons a
  partial frame (``truncated``) and decodes whatever complete frames were
  hidden behind it.

Memory: at most ``max_frame_data + 3`` unescaped bytes (mode 2) or
``max_frame_data + 4`` raw bytes (mode 1) stay buffered between calls.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass

from . import frames as fr

# Largest frame data a real module produces: a 0x90 RX of a 255-byte
# fragmented Zigbee payload is 267 bytes; 802.15.4 RX64 carries at most 100.
DEFAULT_MAX_FRAME_DATA = 300

_SPECIAL = re.compile(b"[\x7d\x7e]")


@dataclass
class DecoderStats:
    """What the decoder kept and what it dropped (counts since creation)."""

    frames: int = 0          # good frames returned
    garbage_bytes: int = 0   # bytes skipped while hunting a start delimiter
    bad_checksum: int = 0    # candidate frames with a wrong checksum
    oversize: int = 0        # length fields 0 or above max_frame_data
    truncated: int = 0       # partial frames cut by a new 0x7E or by flush()
    malformed: int = 0       # checksum-good frames too short for their type

    def dropped(self) -> int:
        """Number of dropping events (garbage counted once per byte)."""
        return self.garbage_bytes + self.bad_checksum + self.oversize + self.truncated + self.malformed

    def as_dict(self) -> dict:
        return asdict(self)


class FrameDecoder:
    """Incremental API-frame decoder for one serial byte stream."""

    def __init__(self, escaped: bool = True, max_frame_data: int = DEFAULT_MAX_FRAME_DATA):
        if not 1 <= int(max_frame_data) <= fr.MAX_FRAME_DATA:
            raise fr.FrameError(f"max_frame_data: {max_frame_data} outside 1..65535")
        self.escaped = bool(escaped)
        self.max_frame_data = int(max_frame_data)
        self.stats = DecoderStats()
        # Mode 2 state: unescaped bytes after the start delimiter.
        self._in_frame = False
        self._pending_escape = False
        self._body = bytearray()
        # Mode 1 state: raw bytes from a candidate 0x7E on.
        self._raw = bytearray()

    # -- public -----------------------------------------------------------

    @property
    def buffered(self) -> int:
        """Bytes held for a frame not yet complete."""
        return len(self._body) + len(self._raw)

    def feed(self, chunk: bytes) -> list:
        """Parsed frames completed by ``chunk`` (see module docstring)."""
        return self._parse_all(self.feed_data(chunk))

    def feed_data(self, chunk: bytes) -> list[bytes]:
        """Frame data (type byte first) of the frames completed by ``chunk``."""
        if self.escaped:
            return self._feed_escaped(bytes(chunk))
        self._raw += chunk
        return self._scan_raw(final=False)

    def flush(self) -> list:
        """Abandon any partial frame; return frames found behind it (parsed)."""
        return self._parse_all(self.flush_data())

    def flush_data(self) -> list[bytes]:
        if self.escaped:
            if self._in_frame:
                self.stats.truncated += 1
            self._reset_frame()
            return []
        return self._scan_raw(final=True)

    # -- internals --------------------------------------------------------

    def _parse_all(self, datas):
        out = []
        for data in datas:
            try:
                out.append(fr.parse_frame_data(data))
            except fr.FrameError:
                self.stats.malformed += 1
                self.stats.frames -= 1
        return out

    def _reset_frame(self):
        self._in_frame = False
        self._pending_escape = False
        self._body.clear()

    def _feed_escaped(self, chunk: bytes) -> list[bytes]:
        out = []
        body = self._body
        i, n = 0, len(chunk)
        while i < n:
            if not self._in_frame:
                j = chunk.find(fr.START, i)
                if j < 0:
                    self.stats.garbage_bytes += n - i
                    break
                self.stats.garbage_bytes += j - i
                self._in_frame = True
                i = j + 1
                continue
            if not self._pending_escape and len(body) >= 2:
                # Bulk copy of plain bytes up to the next 0x7D/0x7E or frame end.
                need = ((body[0] << 8) | body[1]) + 3 - len(body)
                m = _SPECIAL.search(chunk, i, min(n, i + need))
                stop = m.start() if m else min(n, i + need)
                if stop > i:
                    body += chunk[i:stop]
                    i = stop
                    if len(body) == ((body[0] << 8) | body[1]) + 3:
                        self._finish(out)
                    continue
            b = chunk[i]
            i += 1
            if b == fr.START:
                self.stats.truncated += 1
                self._reset_frame()
                self._in_frame = True
                continue
            if self._pending_escape:
                self._pending_escape = False
                b ^= fr.ESCAPE_XOR
            elif b == fr.ESCAPE:
                self._pending_escape = True
                continue
            body.append(b)
            if len(body) == 2:
                length = (body[0] << 8) | body[1]
                if length == 0 or length > self.max_frame_data:
                    self.stats.oversize += 1
                    self._reset_frame()
                continue
            if len(body) > 2 and len(body) == ((body[0] << 8) | body[1]) + 3:
                self._finish(out)
        return out

    def _finish(self, out):
        body = self._body
        data = bytes(body[2:-1])
        if (sum(data) + body[-1]) & 0xFF == 0xFF:
            self.stats.frames += 1
            out.append(data)
        else:
            self.stats.bad_checksum += 1
        self._reset_frame()

    def _scan_raw(self, final: bool) -> list[bytes]:
        out = []
        raw = self._raw
        pos = 0
        while True:
            j = raw.find(fr.START, pos)
            if j < 0:
                self.stats.garbage_bytes += len(raw) - pos
                pos = len(raw)
                break
            self.stats.garbage_bytes += j - pos
            pos = j
            if len(raw) - pos < 3:
                if final:
                    self.stats.truncated += 1
                    pos += 1
                    continue
                break
            length = (raw[pos + 1] << 8) | raw[pos + 2]
            if length == 0 or length > self.max_frame_data:
                self.stats.oversize += 1
                pos += 1
                continue
            end = pos + length + 4
            if len(raw) < end:
                if final:
                    self.stats.truncated += 1
                    pos += 1
                    continue
                break
            data = bytes(raw[pos + 3:end - 1])
            if (sum(data) + raw[end - 1]) & 0xFF == 0xFF:
                self.stats.frames += 1
                out.append(data)
                pos = end
            else:
                self.stats.bad_checksum += 1
                pos += 1
        del raw[:pos]
        return out
