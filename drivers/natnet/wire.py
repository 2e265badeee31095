"""Bounds-checked little-endian reading and writing for NatNet packets.

Every read checks the bytes it needs against the end of its window first, so a
truncated or malformed packet raises :class:`ParseError` (with a short reason
that the client counts), never ``struct.error`` or ``IndexError``. Counts read
from the wire are checked against the bytes left before any loop runs, so a
hostile count cannot make a parser spin or allocate without bound.
"""

import struct

_I16 = struct.Struct("<h")
_U16 = struct.Struct("<H")
_I32 = struct.Struct("<i")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_F32 = struct.Struct("<f")
_F64 = struct.Struct("<d")
_VEC3 = struct.Struct("<3f")
_QUAT = struct.Struct("<4f")

MAX_NAME_BYTES = 256  # MAX_NAMELENGTH in the NatNet SDK; longer strings are malformed


class ParseError(ValueError):
    """A packet that cannot be decoded; ``reason`` is a short counter key."""

    def __init__(self, reason, detail=""):
        self.reason = reason
        super().__init__(f"{reason}: {detail}" if detail else reason)


def version_at_least(version, major, minor=0):
    """True when NatNet ``version`` (a (major, minor, ...) tuple) >= major.minor."""
    return (version[0], version[1]) >= (major, minor)


def has_list_sizes(version):
    """NatNet 4.1 and later precede every frame data list and description by its byte size."""
    return version_at_least(version, 4, 1)


class Reader:
    """Reads from ``data[offset:end]``; every method raises ParseError past ``end``."""

    __slots__ = ("data", "pos", "end")

    def __init__(self, data, offset=0, end=None):
        self.data = data if isinstance(data, memoryview) else memoryview(data)
        self.pos = offset
        self.end = len(self.data) if end is None else end

    @property
    def remaining(self):
        return self.end - self.pos

    def _need(self, n, what):
        if n < 0 or self.pos + n > self.end:
            raise ParseError("truncated", f"{what} needs {n} bytes at offset {self.pos}, "
                             f"{max(self.end - self.pos, 0)} left")

    def _unpack(self, st, what):
        self._need(st.size, what)
        values = st.unpack_from(self.data, self.pos)
        self.pos += st.size
        return values

    def i16(self, what="int16"):
        return self._unpack(_I16, what)[0]

    def u16(self, what="uint16"):
        return self._unpack(_U16, what)[0]

    def i32(self, what="int32"):
        return self._unpack(_I32, what)[0]

    def u32(self, what="uint32"):
        return self._unpack(_U32, what)[0]

    def u64(self, what="uint64"):
        return self._unpack(_U64, what)[0]

    def f32(self, what="float"):
        return self._unpack(_F32, what)[0]

    def f64(self, what="double"):
        return self._unpack(_F64, what)[0]

    def vec3(self, what="vec3"):
        return self._unpack(_VEC3, what)

    def quat(self, what="quaternion"):
        return self._unpack(_QUAT, what)

    def record(self, st, what="record"):
        """All fields of a fixed-layout record (a ``struct.Struct``), one bounds check."""
        return self._unpack(st, what)

    def floats(self, n, what="floats"):
        self._need(4 * n, what)
        values = struct.unpack_from(f"<{n}f", self.data, self.pos)
        self.pos += 4 * n
        return values

    def raw(self, n, what="bytes"):
        self._need(n, what)
        out = bytes(self.data[self.pos:self.pos + n])
        self.pos += n
        return out

    def skip(self, n, what="bytes"):
        self._need(n, what)
        self.pos += n

    def cstring(self, what="string"):
        """A NUL-terminated UTF-8 string (invalid bytes replaced)."""
        limit = min(self.end, self.pos + MAX_NAME_BYTES)
        chunk = bytes(self.data[self.pos:limit])
        nul = chunk.find(b"\0")
        if nul < 0:
            if limit == self.end:
                raise ParseError("truncated", f"unterminated {what} at offset {self.pos}")
            raise ParseError("malformed", f"{what} longer than {MAX_NAME_BYTES} bytes")
        self.pos += nul + 1
        return chunk[:nul].decode("utf-8", "replace")

    def fixed_string(self, n, what="string"):
        """A string in a fixed n-byte field, NUL padded."""
        chunk = self.raw(n, what)
        return chunk.split(b"\0", 1)[0].decode("utf-8", "replace")

    def count(self, min_item_bytes, what="count"):
        """An int32 element count, checked against the bytes left in the window."""
        n = self.i32(what)
        if n < 0:
            raise ParseError("malformed", f"negative {what} {n}")
        if n * max(min_item_bytes, 1) > self.remaining:
            raise ParseError("bad_count", f"{what} {n} needs {n * min_item_bytes} bytes, {self.remaining} left")
        return n

    def window(self, size, what="list"):
        """A sub-reader over the next ``size`` bytes; this reader skips past them."""
        if size < 0:
            raise ParseError("malformed", f"negative byte size of {what}")
        if self.pos + size > self.end:   # message built only on failure (hot path)
            self._need(size, f"{what} of declared size {size}")
        sub = Reader(self.data, self.pos, self.pos + size)
        self.pos += size
        return sub


class Writer:
    """Accumulates little-endian fields (used by the virtual server and tests)."""

    __slots__ = ("buf",)

    def __init__(self):
        self.buf = bytearray()

    def i16(self, v):
        self.buf += _I16.pack(v)
        return self

    def u16(self, v):
        self.buf += _U16.pack(v)
        return self

    def i32(self, v):
        self.buf += _I32.pack(v)
        return self

    def u32(self, v):
        self.buf += _U32.pack(v)
        return self

    def u64(self, v):
        self.buf += _U64.pack(v)
        return self

    def f32(self, v):
        self.buf += _F32.pack(v)
        return self

    def f64(self, v):
        self.buf += _F64.pack(v)
        return self

    def vec3(self, v):
        self.buf += _VEC3.pack(*v)
        return self

    def quat(self, q):
        self.buf += _QUAT.pack(*q)
        return self

    def floats(self, values):
        self.buf += struct.pack(f"<{len(values)}f", *values)
        return self

    def cstring(self, s):
        raw = s.encode("utf-8")
        if b"\0" in raw or len(raw) >= MAX_NAME_BYTES:
            raise ValueError(f"name {s!r} has a NUL or is {MAX_NAME_BYTES}+ bytes")
        self.buf += raw + b"\0"
        return self

    def fixed_string(self, s, n):
        raw = s.encode("utf-8")[: n - 1]
        self.buf += raw + b"\0" * (n - len(raw))
        return self

    def raw(self, b):
        self.buf += b
        return self

    def sized(self, version, body):
        """Append ``body`` bytes, preceded by its int32 byte size when the version has sizes."""
        if has_list_sizes(version):
            self.i32(len(body))
        self.buf += body
        return self

    def bytes(self):
        return bytes(self.buf)
