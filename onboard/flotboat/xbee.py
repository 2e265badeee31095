"""XBee API mode 2 (escaped) framing for the boat: TX64 (0x00) out, RX64 (0x80) in.

Wire frame: 0x7E | length (u16 big-endian) | frame data | checksum, where
checksum = 0xFF - (sum(frame data) & 0xFF).  Every byte after the delimiter
that is 0x7E, 0x7D, 0x11 or 0x13 goes as 0x7D, byte ^ 0x20.

``Decoder.feed(data)`` is a state machine whose fast paths take whole pieces at once
(a run of plain frame data in one slice, an escaped pair, a length with no escape
in it, junk up to the next delimiter), the rest byte by byte: an unescaped 0x7E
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


def encode(frame_data):
    """API mode 2 wire bytes for one frame (frame data starts with the type byte)."""
    n = len(frame_data)
    raw = (bytes(((n >> 8) & 0xFF, n & 0xFF)) + bytes(frame_data)
           + bytes((0xFF - (sum(frame_data) & 0xFF),)))
    # every special byte after the delimiter escaped, 0x7D first: the escapes put in
    # are then left alone (the bytes after them, 0x5D 0x5E 0x31 0x33, are plain)
    raw = raw.replace(b"\x7d", b"\x7d\x5d").replace(b"\x7e", b"\x7d\x5e")
    return b"\x7e" + raw.replace(b"\x11", b"\x7d\x31").replace(b"\x13", b"\x7d\x33")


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

    def feed(self, data):
        if not isinstance(data, bytes):
            data = bytes(data)
        # the state lives in locals while the bytes are walked, and is put back at the
        # end (and before on_frame, which sees a decoder between frames)
        buf = self.buf
        st = self._state
        esc = self._esc
        need = self._need
        m = self._n
        i = 0
        n = len(data)
        while i < n:
            if st == _DATA and not esc:
                # a run of frame data with no delimiter and no escape in it, at most
                # what the frame still needs, copied in one slice
                end = i + need - m
                if end > n:
                    end = n
                j = data.find(b"\x7d", i, end)
                if j < 0:
                    j = end
                k = data.find(b"\x7e", i, j)
                if k >= 0:
                    j = k
                if j > i:
                    buf[m:m + j - i] = data[i:j]
                    m += j - i
                    i = j
                    if m == need:
                        st = _CSUM
                        continue
                # an escape with its escaped byte here (not a delimiter) is one byte
                # of data; an escape ending the chunk or followed by a delimiter goes
                # through the byte-by-byte path below
                if i + 1 < n and data[i] == ESC and data[i + 1] != START:
                    buf[m] = data[i + 1] ^ 0x20
                    m += 1
                    i += 2
                    if m == need:
                        st = _CSUM
                    continue
                if i >= n:
                    break
            b = data[i]
            i += 1
            if b == START:
                if st != _WAIT:
                    self.dropped += 1  # cut short by a new delimiter
                esc = False
                if i + 1 < n:
                    hi = data[i]
                    lo = data[i + 1]
                    if hi != ESC and hi != START and lo != ESC and lo != START:
                        # the length's two bytes, neither escaped: read at once
                        i += 2
                        need = (hi << 8) | lo
                        if need == 0 or need > self.max_len:
                            self.dropped += 1
                            st = _WAIT
                        else:
                            m = 0
                            st = _DATA
                        continue
                st = _LEN_HI
                continue
            if st == _WAIT:
                # junk: this byte and every one up to the next delimiter
                k = data.find(b"\x7e", i)
                if k < 0:
                    k = n
                self.junk += 1 + k - i
                i = k
                continue
            if esc:
                b ^= 0x20
                esc = False
            elif b == ESC:
                esc = True
                continue
            if st == _LEN_HI:
                need = b << 8
                st = _LEN_LO
            elif st == _LEN_LO:
                need |= b
                if need == 0 or need > self.max_len:
                    self.dropped += 1
                    st = _WAIT
                else:
                    m = 0
                    st = _DATA
            elif st == _DATA:
                buf[m] = b
                m += 1
                if m == need:
                    st = _CSUM
            else:  # _CSUM
                st = _WAIT
                frame = bytes(buf[:m])
                if ((sum(frame) + b) & 0xFF) == 0xFF:
                    self.frames += 1
                    self._state = _WAIT
                    self._esc = False
                    self._n = m
                    self.on_frame(frame)
                else:
                    self.dropped += 1
        self._state = st
        self._esc = esc
        self._need = need
        self._n = m
