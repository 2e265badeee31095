"""A MAVLink 2 endpoint over any byte transport: encode (optionally signed), decode a stream.

No serial or XBee assumptions: ``encode`` returns bytes, ``feed`` takes bytes
(a stream chunk or one radio datagram). The XBee link (``drivers.xbee``) moves
the bytes.

Decoding is our own framer around the generated dialect's ``decode``:

- resynchronisation: bytes before a 0xFD start marker are counted as garbage;
  a candidate frame that fails its CRC, names an unknown message id or sets
  unknown incompat flags is dropped **one byte at a time** (the search for the
  next 0xFD restarts right after the rejected marker), so a corrupted length
  byte never swallows the good frames behind it; a frame whose CRC is good
  but whose signature is rejected gives up only its CRC-covered part (the
  13 signature bytes are searched again, as they may be the start of the
  next frame after a truncated one);
- signing is checked here, not by pymavlink: the 6-byte SHA-256 signature
  first, then the timestamp rule (per link id, system, component: strictly
  increasing; a new stream at most one minute behind our own clock). pymavlink
  records a stream's timestamp before it checks the hash, so one forged frame
  with a huge timestamp would lock the real sender out; here a timestamp is
  recorded only after the signature matched;
- the buffer never holds more than one maximal frame (280 bytes) plus the
  chunk being fed;
- counters: see :class:`LinkStats`.

MAVLink 1 frames (0xFE) are not accepted: the Flotilla link is MAVLink 2 only.
"""

import hashlib
import struct
import time
from dataclasses import dataclass, field

from . import dialect

STX = 0xFD
HEADER_LEN = 10
CRC_LEN = 2
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
MAX_FRAME = HEADER_LEN + 255 + CRC_LEN + SIGNATURE_LEN   # 280 bytes
SIGNING_EPOCH_UNIX_S = 1420070400        # 2015-01-01T00:00:00Z
SIGNING_TICKS_PER_S = 100_000            # signing timestamps count 10 microseconds
NEW_STREAM_WINDOW = 60 * SIGNING_TICKS_PER_S
_HEADER = struct.Struct("<BBBBBBBHB")     # STX, len, incompat, compat, seq, sys, comp, msgid 24 bits
_SIGN_TAIL = struct.Struct("<BQ")         # link id, timestamp (48 bits used: the first 7 bytes)


class LinkError(ValueError):
    """Bad endpoint configuration (key length, ids)."""


@dataclass
class LinkStats:
    frames_received: int = 0     # accepted messages
    bad_crc: int = 0             # candidate frames with a CRC mismatch
    bad_signature: int = 0       # signature mismatch, replayed/old timestamp, or unsigned when signing is required
    unknown_msgid: int = 0       # frames naming a message id the dialect lacks
    malformed: int = 0           # unknown incompat flags, undecodable payload
    garbage_bytes: int = 0       # bytes skipped while looking for a frame start
    dropped: int = 0             # frames lost, from gaps in each sender's sequence numbers
    duplicates: int = 0          # a sender's last accepted frame again, byte for byte (not acted on)
    frames_sent: int = 0
    bytes_sent: int = 0
    last_seq: dict = field(default_factory=dict, repr=False)  # (system, component) -> seq
    last_frame: dict = field(default_factory=dict, repr=False)  # (system, component) -> its bytes


def signing_timestamp(unix_s):
    """MAVLink signing timestamp (10 us ticks since 2015-01-01) of a Unix time in seconds."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * SIGNING_TICKS_PER_S))


class MavlinkEndpoint:
    """One MAVLink 2 system/component talking over a byte transport.

    ``signing_key``: 32 bytes to sign every outgoing frame and require valid
    signatures on incoming ones (``accept_unsigned=True`` also lets unsigned
    frames in). ``clock``: seconds (Unix time) for signing timestamps; the
    one injectable time source of the endpoint. ``write``: optional callable
    taking bytes, used by :meth:`send`.
    """

    def __init__(self, system_id, component_id, signing_key=None, link_id=0,
                 accept_unsigned=False, clock=time.time, write=None):
        if not 0 <= int(system_id) <= 255 or not 0 <= int(component_id) <= 255:
            raise LinkError(f"system/component id out of 0..255: {system_id}/{component_id}")
        if signing_key is not None and len(bytes(signing_key)) != 32:
            raise LinkError(f"signing key: {len(bytes(signing_key))} bytes, MAVLink 2 signing needs 32")
        if not 0 <= int(link_id) <= 255:
            raise LinkError(f"link_id: {link_id} not in 0..255")
        self._d = dialect()
        self._tx = self._d.MAVLink(None, int(system_id), int(component_id))
        self._rx = self._d.MAVLink(None, 0, 0)   # parsing only; signing checked here
        self._key = bytes(signing_key) if signing_key is not None else None
        self._accept_unsigned = bool(accept_unsigned) or self._key is None
        self._clock = clock
        self._write = write
        self._streams = {}   # (link_id, system, component) -> last accepted timestamp
        self._buf = bytearray()
        self.stats = LinkStats()
        if self._key is not None:
            self._tx.signing.secret_key = self._key
            self._tx.signing.sign_outgoing = True
            self._tx.signing.link_id = int(link_id)
            self._tx.signing.timestamp = signing_timestamp(clock())

    @property
    def system_id(self):
        return self._tx.srcSystem

    @property
    def component_id(self):
        return self._tx.srcComponent

    @property
    def signing(self):
        return self._key is not None

    @property
    def next_seq(self):
        """Header sequence number the next encoded frame will carry."""
        return self._tx.seq

    @property
    def signing_timestamp(self):
        """The signing timestamp (10 us ticks) the next frame carries at least: every frame
        sent so far carried a smaller one (None when not signing)."""
        return self._tx.signing.timestamp if self._key is not None else None

    def _now_ts(self):
        return max(self._tx.signing.timestamp, signing_timestamp(self._clock()))

    # ------------------------------------------------------------ encoding
    def encode(self, msg):
        """Wire bytes of ``msg`` (MAVLink 2, trailing payload zeros truncated, signed if keyed)."""
        if self._key is not None:
            self._tx.signing.timestamp = self._now_ts()
        buf = bytes(msg.pack(self._tx))
        self._tx.seq = (self._tx.seq + 1) % 256
        self.stats.frames_sent += 1
        self.stats.bytes_sent += len(buf)
        return buf

    def encode_payload(self, msg_class, payload):
        """Wire bytes of one message of ``msg_class`` (a dialect message class: its ``id`` and
        ``crc_extra``) whose packed payload is ``payload``: the same bytes, sequence number and
        signing timestamp as :meth:`encode` of that message, without building it (the pose
        relay, every 50 ms on the daemon's path from a mocap frame to the serial port)."""
        tx = self._tx
        plen = len(payload)
        while plen > 1 and payload[plen - 1] == 0:      # MAVLink 2 trims trailing zeros
            plen -= 1
        msgid = msg_class.id
        signed = self._key is not None
        buf = bytearray(_HEADER.pack(STX, plen, IFLAG_SIGNED if signed else 0, 0, tx.seq,
                                     tx.srcSystem, tx.srcComponent, msgid & 0xFFFF, msgid >> 16))
        buf += payload[:plen]
        crc = self._d.x25crc(bytes(buf[1:]))
        crc.accumulate(bytes((msg_class.crc_extra,)))
        buf += crc.crc.to_bytes(2, "little")
        if signed:
            sig = tx.signing
            sig.timestamp = self._now_ts()
            buf += _SIGN_TAIL.pack(sig.link_id, sig.timestamp)[:7]
            buf += hashlib.sha256(self._key + buf).digest()[:6]
            sig.timestamp += 1
        tx.seq = (tx.seq + 1) % 256
        self.stats.frames_sent += 1
        self.stats.bytes_sent += len(buf)
        return bytes(buf)

    def send(self, msg):
        """Encode ``msg``, hand the bytes to ``write``; returns the header seq it carried."""
        if self._write is None:
            raise LinkError("send: this endpoint has no write callable (use encode)")
        seq = self._tx.seq
        self._write(self.encode(msg))
        return seq

    # ------------------------------------------------------------ decoding
    def feed(self, data):
        """Decode bytes; returns the messages completed by them, in order."""
        buf = self._buf
        buf += data
        out = []
        while True:
            start = buf.find(STX)
            if start < 0:
                self.stats.garbage_bytes += len(buf)
                buf.clear()
                break
            if start:
                self.stats.garbage_bytes += start
                del buf[:start]
            if len(buf) >= 3 and buf[2] & ~IFLAG_SIGNED:
                self.stats.malformed += 1
                self._skip_marker()
                continue
            if len(buf) < HEADER_LEN:
                break
            total = HEADER_LEN + buf[1] + CRC_LEN + (SIGNATURE_LEN if buf[2] & IFLAG_SIGNED else 0)
            if len(buf) < total:
                break
            frame = bytes(buf[:total])
            msg = self._decode(frame)
            if msg is None:
                self._skip_marker()
                continue
            if msg is False and buf[2] & IFLAG_SIGNED and not self._duplicate:
                # CRC good, signature rejected: the signature block is not
                # covered by the CRC, so trust only header+payload+CRC and
                # look for the next frame inside the 13 signature bytes.
                del buf[:total - SIGNATURE_LEN]
                continue
            del buf[:total]
            if msg is not False:
                out.append(msg)
        return out

    def _skip_marker(self):
        """Drop the 0xFD at the buffer head (counted elsewhere), resync after it."""
        del self._buf[:1]

    def _decode(self, frame):
        """Message, False (well-framed but rejected: consume it) or None (resync)."""
        d = self._d
        self._duplicate = False      # True: the rejected frame is one already accepted, whole
        try:
            msg = self._rx.decode(bytearray(frame))
        except d.MAVError as err:
            if "CRC" in str(err.message):
                self.stats.bad_crc += 1
            else:
                self.stats.malformed += 1
            return None
        if isinstance(msg, d.MAVLink_unknown):
            self.stats.unknown_msgid += 1
            return None
        hdr = msg.get_header()
        sender = (hdr.srcSystem, hdr.srcComponent)
        if hdr.seq == self.stats.last_seq.get(sender) and bytes(frame) == self.stats.last_frame.get(sender):
            # a radio's retry or a repeater heard twice: the same frame, already acted on. Not 255
            # frames lost, and (when signed) not a replay attack either: it was accepted once.
            self.stats.duplicates += 1
            self._duplicate = True   # its signature bytes are known good: consume it whole
            return False
        signed = bool(frame[2] & IFLAG_SIGNED)
        if self._key is not None:
            if signed:
                if not self._signature_ok(frame, hdr.srcSystem, hdr.srcComponent):
                    self.stats.bad_signature += 1
                    return False
                msg._signed = True
                msg._link_id = frame[-SIGNATURE_LEN]
            elif not self._accept_unsigned:
                self.stats.bad_signature += 1
                return False
        self._count_sequence(hdr.srcSystem, hdr.srcComponent, hdr.seq)
        self.stats.last_frame[sender] = bytes(frame)
        self.stats.frames_received += 1
        return msg

    def _signature_ok(self, frame, system, component):
        link_id = frame[-SIGNATURE_LEN]
        ts = int.from_bytes(frame[-12:-6], "little")
        expect = hashlib.sha256(self._key + frame[:-6]).digest()[:6]
        if expect != frame[-6:]:
            return False
        key = (link_id, system, component)
        last = self._streams.get(key)
        if last is not None:
            if ts <= last:
                return False
        elif ts + NEW_STREAM_WINDOW < self._now_ts():
            return False
        self._streams[key] = ts
        self._tx.signing.timestamp = max(self._tx.signing.timestamp, ts)
        return True

    def _count_sequence(self, system, component, seq):
        key = (system, component)
        last = self.stats.last_seq.get(key)
        if last is not None and seq != last:      # same seq, other bytes: not a loss of 255
            self.stats.dropped += (seq - last - 1) % 256
        self.stats.last_seq[key] = seq

    @property
    def buffered(self):
        """Bytes held waiting for the rest of a frame (at most MAX_FRAME - 1)."""
        return len(self._buf)
