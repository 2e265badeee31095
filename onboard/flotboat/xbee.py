"""XBee API mode 2 (escaped) framing for the boat: TX64 (0x00) out, RX64 (0x80) in.

Wire frame: 0x7E | length (u16 big-endian) | frame data | checksum, where
checksum = 0xFF - (sum(frame data) & 0xFF).  Every byte after the delimiter
that is 0x7E, 0x7D, 0x11 or 0x13 goes as 0x7D, byte ^ 0x20.

``Decoder.feed(data)`` is a state machine (runs of plain frame data are copied in one
slice, the rest byte by byte): an unescaped 0x7E
always starts a new frame (a frame cut short by it is dropped and counted),
frames longer than ``max_len`` and bad checksums are dropped and counted,
bytes outside any frame are counted as junk.  Buffered bytes never exceed
``max_len``.
"""

from micropython import const

START = const(0x7E)
ESC = const(0x7D)
XON = const(0x11)
XOFF = const(0x13)
TX64 = const(0x00)
RX64 = const(0x80)
RX64_HEADER = const(11)  # type, source64 (8), rssi, options

_WAIT = const(0)
_LEN_HI = const(1)
_LEN_LO = const(2)
_DATA = const(3)
_CSUM = const(4)


def _escape_into(out, b):
    if b == START or b == ESC or b == XON or b == XOFF:
        out.append(ESC)
        out.append(b ^ 0x20)
    else:
        out.append(b)


def encode(frame_data):
    """API mode 2 wire bytes for one frame (frame data starts with the type byte)."""
    n = len(frame_data)
    out = bytearray()
    out.append(START)
    _escape_into(out, (n >> 8) & 0xFF)
    _escape_into(out, n & 0xFF)
    s = 0
    for b in frame_data:
        s += b
        _escape_into(out, b)
    _escape_into(out, 0xFF - (s & 0xFF))
    return bytes(out)


def tx64(dest64, payload, frame_id=0, options=0):
    """Frame data of a TX64 request (0x00) to a 64-bit address (an int)."""
    fd = bytearray(11 + len(payload))
    fd[0] = TX64
    fd[1] = frame_id
    for i in range(8):
        fd[2 + i] = (dest64 >> (56 - 8 * i)) & 0xFF
    fd[10] = options
    fd[11:] = payload
    return bytes(fd)


def parse_rx64(frame_data):
    """(source64, rssi_minus_dbm, options, payload) of an RX64 frame, or None."""
    if len(frame_data) < RX64_HEADER or frame_data[0] != RX64:
        return None
    return (int.from_bytes(frame_data[1:9], "big"), frame_data[9], frame_data[10],
            frame_data[RX64_HEADER:])


class Decoder:
    """Streaming API-2 decoder; complete frames' data go to ``on_frame(bytes)``."""

    def __init__(self, on_frame, max_len=128):
        self.on_frame = on_frame
        self.max_len = max_len
        self.buf = bytearray(max_len)
        self.frames = 0      # good frames delivered
        self.dropped = 0     # bad checksum, truncated, oversize or zero length
        self.junk = 0        # bytes seen outside any frame
        self._state = _WAIT
        self._esc = False
        self._need = 0
        self._n = 0
        self._sum = 0

    def feed(self, data):
        if not isinstance(data, bytes):
            data = bytes(data)
        i = 0
        n = len(data)
        while i < n:
            if self._state == _DATA and not self._esc:
                # fast path: a run of frame data with no delimiter and no escape
                # in it, at most what the frame still needs, copied in one go
                end = i + self._need - self._n
                if end > n:
                    end = n
                j = data.find(b"\x7e", i, end)
                if j < 0:
                    j = end
                k = data.find(b"\x7d", i, j)
                if k >= 0:
                    j = k
                if j > i:
                    chunk = data[i:j]
                    m = self._n
                    self.buf[m:m + j - i] = chunk
                    self._n = m + j - i
                    self._sum += sum(chunk)
                    if self._n == self._need:
                        self._state = _CSUM
                    i = j
                    continue
            b = data[i]
            i += 1
            if b == START:
                if self._state != _WAIT:
                    self.dropped += 1  # cut short by a new delimiter
                self._state = _LEN_HI
                self._esc = False
                continue
            st = self._state
            if st == _WAIT:
                self.junk += 1
                continue
            if self._esc:
                b ^= 0x20
                self._esc = False
            elif b == ESC:
                self._esc = True
                continue
            if st == _LEN_HI:
                self._need = b << 8
                self._state = _LEN_LO
            elif st == _LEN_LO:
                need = self._need | b
                if need == 0 or need > self.max_len:
                    self.dropped += 1
                    self._state = _WAIT
                else:
                    self._need = need
                    self._n = 0
                    self._sum = 0
                    self._state = _DATA
            elif st == _DATA:
                self.buf[self._n] = b
                self._n += 1
                self._sum += b
                if self._n == self._need:
                    self._state = _CSUM
            else:  # _CSUM
                self._state = _WAIT
                if ((self._sum + b) & 0xFF) == 0xFF:
                    self.frames += 1
                    self.on_frame(bytes(self.buf[:self._n]))
                else:
                    self.dropped += 1
