"""MAVLink 2 codec for the few messages a boat needs, driven by the generated table.

Message ids, CRC_EXTRA bytes and payload layouts come from the generated
table ``mavlink_table`` (``python -m drivers.mavlink.codegen --lang
onboard-table``, from drivers/mavlink/flotilla.xml; never typed by hand).
A message definition is an entry of its ``MESSAGES`` dict:
``msgid -> (name, crc_extra, length, min_length, struct_format, fields)``
with ``fields`` = ``((name, struct code, count, offset), ...)`` in wire order
(``count`` > 1 for arrays).  Functions here take ``(msgid, definition)``.

Frame: 0xFD len incompat compat seq sysid compid msgid(3, LE) payload crc(2, LE)
[signature 13 bytes when incompat & 0x01].  The CRC is CRC-16/MCRF4XX over
everything after 0xFD plus the message's CRC_EXTRA.  Senders drop trailing
zero bytes of the payload (at least one byte is kept); receivers pad them back.

Signing (optional): signature = link id (1) | timestamp (u48 LE, 10 us units
since 2015-01-01) | first 6 bytes of SHA-256(key32 | header | payload | crc |
link id | timestamp).  Timestamps must increase strictly per (system,
component, link id); a new stream may be at most one minute behind the
receiver's clock, which is raised to every valid timestamp (docs/protocol.md).
A boat has no real-time clock: its Encoder continues from the Parser's clock.
"""

import struct

from micropython import const

from flotboat import config as C

STX = const(0xFD)
HEADER_LEN = const(10)   # including STX
SIGNED = const(0x01)
SIG_LEN = const(13)

# Why a frame was dropped (index into Parser.drops).
DROP_SHORT = const(0)      # truncated / shorter than its length field says
DROP_MAGIC = const(1)      # not a MAVLink 2 start byte
DROP_CRC = const(2)        # checksum mismatch
DROP_UNKNOWN = const(3)    # message id not in the table (CRC cannot be checked)
DROP_INCOMPAT = const(4)   # unknown incompatibility flags
DROP_SIGNATURE = const(5)  # unsigned when a key is set, bad signature or replay



def _crc_step(b, crc):
    """One byte of CRC-16/MCRF4XX, bit arithmetic (builds the table)."""
    t = (b ^ crc) & 0xFF
    t = (t ^ (t << 4)) & 0xFF
    return ((crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)) & 0xFFFF


# crc' = (crc >> 8) ^ TABLE[(crc ^ b) & 0xFF]: the step's t-terms depend only on the
# low byte of crc ^ b (MAVLink's C code and pymavlink's accumulate, table-driven)
_CRC_TABLE = tuple(_crc_step(i, 0) for i in range(256))


def crc16(data, crc=0xFFFF):
    """CRC-16/MCRF4XX (the MAVLink X.25 checksum) of ``data`` continuing ``crc``."""
    tab = _CRC_TABLE
    if crc >> 16:               # more than 16 bits (or negative): the first step masks them
        for b in data:
            crc = ((crc >> 8) & 0xFFFF) ^ tab[(crc ^ b) & 0xFF]
        return crc
    for b in data:
        crc = (crc >> 8) ^ tab[(crc ^ b) & 0xFF]
    return crc


def _crc_byte(b, crc):
    return ((crc >> 8) & 0xFFFF) ^ _CRC_TABLE[(b ^ crc) & 0xFF]


def unpack(msgdef, payload):
    """Dict of field values (lists for arrays) from a payload (short ones padded)."""
    wire_len = msgdef[2]
    if len(payload) < wire_len:
        payload = bytes(payload) + bytes(wire_len - len(payload))
    flat = struct.unpack(msgdef[4], payload[:wire_len])
    out = {}
    i = 0
    for name, _code, count, _off in msgdef[5]:
        if count == 1:
            out[name] = flat[i]
        else:
            out[name] = list(flat[i:i + count])
        i += count
    return out


def pack_payload(msgdef, values):
    """Full-length payload bytes; missing fields are 0 (arrays: zero-filled)."""
    flat = []
    for name, _code, count, _off in msgdef[5]:
        v = values.get(name, 0)
        if count == 1:
            flat.append(v)
        else:
            if v == 0:
                v = ()
            v = list(v)
            flat.extend(v[:count])
            for _ in range(count - len(v)):
                flat.append(0)
    return struct.pack(msgdef[4], *flat)


def _sha256():
    import hashlib
    return hashlib.sha256


def _signature(key, frame_wo_sig, link_id, timestamp):
    h = _sha256()()
    h.update(key)
    h.update(frame_wo_sig)
    tail = bytearray(7)
    tail[0] = link_id
    for i in range(6):
        tail[1 + i] = (timestamp >> (8 * i)) & 0xFF
    h.update(tail)
    return bytes(tail) + h.digest()[:6]


class Encoder:
    """Builds frames from one system/component; owns the sequence number."""

    def __init__(self, sysid, compid, key=None, link_id=0):
        self.sysid = sysid
        self.compid = compid
        self.seq = 0
        self.key = key
        self.link_id = link_id
        self.timestamp = 0  # last signing timestamp used (10 us units)

    def frame(self, msgid, msgdef, values):
        """Wire bytes of one message (``values``: field name -> value)."""
        payload = pack_payload(msgdef, values)
        n = len(payload)
        while n > 1 and payload[n - 1] == 0:
            n -= 1
        hdr = bytearray(HEADER_LEN)
        hdr[0] = STX
        hdr[1] = n
        hdr[2] = SIGNED if self.key else 0
        hdr[3] = 0
        hdr[4] = self.seq
        hdr[5] = self.sysid
        hdr[6] = self.compid
        hdr[7] = msgid & 0xFF
        hdr[8] = (msgid >> 8) & 0xFF
        hdr[9] = (msgid >> 16) & 0xFF
        self.seq = (self.seq + 1) & 0xFF
        body = bytes(hdr) + payload[:n]
        crc = crc16(body[1:])
        crc = _crc_byte(msgdef[1], crc)
        body += bytes((crc & 0xFF, crc >> 8))
        if self.key:
            self.timestamp += 1
            body += _signature(self.key, body, self.link_id, self.timestamp)
        return body


class Parser:
    """Splits a buffer of whole MAVLink 2 frames (one radio payload) and checks them.

    ``table`` maps msgid -> message definition (the table's ``MESSAGES``).  ``parse(buf)`` returns a list
    of ``(msgid, sysid, compid, seq, payload)``; whatever cannot be checked is
    dropped and counted (``drops[reason]``); parsing stops at the first bad
    frame because its length cannot be trusted.

    ``for_others(msgid, buf, payload_at, plen)``, when set, is asked before the
    CRC and the signature are checked: True drops the frame unchecked and counts
    it in ``skipped`` (a pose relay whose slots are all other boats': every boat
    hears every broadcast, and checking what it would ignore is most of its
    radio work in a big fleet).  The radio frame's own checksum has already
    passed, so the length it skips by is the one that was sent.
    """

    def __init__(self, table, key=None, for_others=None):
        self.table = table
        self.key = key
        self.for_others = for_others
        self.drops = [0, 0, 0, 0, 0, 0]
        self.good = 0
        self.skipped = 0
        # (sysid, compid, link id) -> last accepted timestamp; at most
        # SIGNING_STREAMS entries, the firmware's policy: a further new
        # stream is refused, an old one is never forgotten (forgetting one
        # would let its frames be replayed)
        self.last_ts = {}
        self.timestamp = 0  # own signing clock: the newest valid timestamp seen (10 us)

    def parse(self, buf):
        out = []
        i = 0
        n = len(buf)
        while i < n:
            if buf[i] != STX:
                self.drops[DROP_MAGIC] += 1
                break
            if n - i < HEADER_LEN + 2:
                self.drops[DROP_SHORT] += 1
                break
            plen = buf[i + 1]
            incompat = buf[i + 2]
            flen = HEADER_LEN + plen + 2 + (SIG_LEN if incompat & SIGNED else 0)
            if n - i < flen:
                self.drops[DROP_SHORT] += 1
                break
            if incompat & ~SIGNED:
                self.drops[DROP_INCOMPAT] += 1
                break
            msgid = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
            msgdef = self.table.get(msgid)
            if msgdef is None:
                self.drops[DROP_UNKNOWN] += 1
                i += flen  # length is framed by the radio payload: skip it
                continue
            end = i + HEADER_LEN + plen
            if self.for_others is not None and self.for_others(msgid, buf, i + HEADER_LEN, plen):
                self.skipped += 1
                i += flen
                continue
            crc = crc16(buf[i + 1:end])
            crc = _crc_byte(msgdef[1], crc)
            if buf[end] != (crc & 0xFF) or buf[end + 1] != (crc >> 8):
                self.drops[DROP_CRC] += 1
                break
            sysid = buf[i + 5]
            compid = buf[i + 6]
            if self.key:
                if not incompat & SIGNED or not self._check_sig(buf, i, end + 2, sysid, compid):
                    self.drops[DROP_SIGNATURE] += 1
                    i += flen
                    continue
            self.good += 1
            out.append((msgid, sysid, compid, buf[i + 4], bytes(buf[i + HEADER_LEN:end])))
            i += flen
        return out

    def _check_sig(self, buf, start, sig_at, sysid, compid):
        link_id = buf[sig_at]
        ts = 0
        for k in range(6):
            ts |= buf[sig_at + 1 + k] << (8 * k)
        want = _signature(self.key, bytes(buf[start:sig_at]), link_id, ts)
        if want != bytes(buf[sig_at:sig_at + SIG_LEN]):
            return False
        stream = (sysid, compid, link_id)
        last = self.last_ts.get(stream)
        if last is None:
            if ts + C.SIGN_NEW_STREAM_WINDOW < self.timestamp:
                return False   # a new stream more than a minute behind our clock
            if len(self.last_ts) >= C.SIGNING_STREAMS:
                return False   # table full: refuse a new stream, never forget one
        elif ts <= last:
            return False       # replayed or reordered
        self.last_ts[stream] = ts
        if ts > self.timestamp:
            self.timestamp = ts
        return True
