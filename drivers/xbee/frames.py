"""XBee API frames: pure builders, the wire encoding (API mode 1 and 2), parsers.

Wire layout of one API frame::

    0x7E | length (uint16, big-endian) | frame data (length bytes) | checksum

``frame data`` starts with the frame-type byte.  ``checksum`` is
``0xFF - (sum(frame data) & 0xFF)``; a receiver checks that
``(sum(frame data) + checksum) & 0xFF == 0xFF``.

API mode 2 ("escaped", AP=2) escapes every byte after the start delimiter
(length, frame data and checksum alike) that is one of 0x7E, 0x7D, 0x11, 0x13
as the pair ``0x7D, byte ^ 0x20``.  Length and checksum are always computed on
the unescaped frame data.

Frame types covered (``frame data`` after the type byte):

=====  ========================  ==============================================
type   name                      fields
=====  ========================  ==============================================
0x00   TX64 request (802.15.4)   frame id, dest64 (8), options, payload
0x01   TX16 request (802.15.4)   frame id, dest16 (2), options, payload
0x08   local AT command          frame id, command (2 ASCII), parameter
0x10   TX request (Zigbee/DM)    frame id, dest64 (8), dest16 (2), radius,
                                 options, payload
0x80   RX64 packet (802.15.4)    source64 (8), RSSI (-dBm), options, payload
0x81   RX16 packet (802.15.4)    source16 (2), RSSI (-dBm), options, payload
0x88   AT command response       frame id, command (2), status, data
0x89   TX status (802.15.4)      frame id, status
0x8A   modem status              status
0x8B   TX status (Zigbee/DM)     frame id, dest16 (2), retries, delivery
                                 status, discovery status
0x90   RX packet (Zigbee/DM)     source64 (8), source16 (2), options, payload
=====  ========================  ==============================================

Addresses: 64-bit addresses are ``int`` in parsed frames; builders accept an
``int``, 8 ``bytes`` or a 16-digit hex string (as in the mission YAML,
``"0013A20040A1B2C1"``).  Broadcast is ``BROADCAST64`` (0x000000000000FFFF)
with 16-bit ``UNKNOWN16`` (0xFFFE) on 0x10 frames.

A frame id of 0 asks the module for no status frame (no 0x89/0x8B, no 0x88).
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.errors import FlotillaError

START = 0x7E
ESCAPE = 0x7D
XON = 0x11
XOFF = 0x13
ESCAPE_XOR = 0x20
SPECIAL_BYTES = frozenset((START, ESCAPE, XON, XOFF))

BROADCAST64 = 0x000000000000FFFF
UNKNOWN16 = 0xFFFE
BROADCAST16 = 0xFFFF
MAX_FRAME_DATA = 0xFFFF  # the length field is 16 bits

# Frame types.
TX64_REQUEST = 0x00
TX16_REQUEST = 0x01
AT_COMMAND = 0x08
TX_REQUEST = 0x10
RX64_PACKET = 0x80
RX16_PACKET = 0x81
AT_RESPONSE = 0x88
TX_STATUS_802 = 0x89
MODEM_STATUS = 0x8A
TX_STATUS = 0x8B
RX_PACKET = 0x90

# 802.15.4 TX status (0x89) values.
TX802_STATUS_TEXT = {
    0x00: "success",
    0x01: "no ACK received",
    0x02: "CCA failure",
    0x03: "purged (transmission queue)",
}

# Zigbee/DigiMesh delivery status (0x8B) values (the common ones).
DELIVERY_STATUS_TEXT = {
    0x00: "success",
    0x01: "MAC ACK failure",
    0x02: "CCA failure",
    0x15: "invalid destination endpoint",
    0x21: "network ACK failure",
    0x22: "not joined to network",
    0x23: "self-addressed",
    0x24: "address not found",
    0x25: "route not found",
    0x26: "broadcast relay not heard",
    0x2B: "invalid binding table index",
    0x2C: "resource error",
    0x74: "payload too large",
}

AT_STATUS_TEXT = {
    0: "OK",
    1: "ERROR",
    2: "invalid command",
    3: "invalid parameter",
    4: "transmission failure",
}


class FrameError(FlotillaError):
    """Malformed frame bytes or a field out of range."""


# --------------------------------------------------------------------------
# Field helpers
# --------------------------------------------------------------------------

def address64(value) -> int:
    """A 64-bit address from an int, 8 bytes, or a 16-digit hex string."""
    if isinstance(value, bool):
        raise FrameError(f"64-bit address: expected int, bytes or hex string, got {value!r}")
    if isinstance(value, int):
        addr = value
    elif isinstance(value, (bytes, bytearray, memoryview)):
        raw = bytes(value)
        if len(raw) != 8:
            raise FrameError(f"64-bit address: expected 8 bytes, got {len(raw)}")
        addr = int.from_bytes(raw, "big")
    elif isinstance(value, str):
        text = value.strip().replace(":", "").replace(" ", "")
        if text.lower().startswith("0x"):
            text = text[2:]
        if not text or len(text) > 16 or any(c not in "0123456789abcdefABCDEF" for c in text):
            raise FrameError(f"64-bit address: {value!r} is not up to 16 hex digits")
        addr = int(text, 16)
    else:
        raise FrameError(f"64-bit address: expected int, bytes or hex string, got {type(value).__name__}")
    if not 0 <= addr <= 0xFFFF_FFFF_FFFF_FFFF:
        raise FrameError(f"64-bit address: {value!r} out of range")
    return addr


def format64(addr: int) -> str:
    """``0013A20040A1B2C1`` form of a 64-bit address."""
    return f"{addr:016X}"


def _u8(name, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 0xFF:
        raise FrameError(f"{name}: expected an integer 0..255, got {value!r}")
    return value


def _u16(name, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 0xFFFF:
        raise FrameError(f"{name}: expected an integer 0..65535, got {value!r}")
    return value


def _payload(value) -> bytes:
    if not isinstance(value, (bytes, bytearray, memoryview)):
        raise FrameError(f"payload: expected bytes, got {type(value).__name__}")
    return bytes(value)


def _at_command(command) -> bytes:
    if isinstance(command, str):
        try:
            command = command.encode("ascii")
        except UnicodeEncodeError:
            raise FrameError(f"AT command: {command!r} is not ASCII") from None
    command = bytes(command)
    if len(command) != 2:
        raise FrameError(f"AT command: expected 2 characters, got {command!r}")
    return command


# --------------------------------------------------------------------------
# Wire encoding
# --------------------------------------------------------------------------

def checksum(frame_data: bytes) -> int:
    """``0xFF - (sum(frame_data) & 0xFF)``."""
    return 0xFF - (sum(frame_data) & 0xFF)


# (byte, its escaped pair); ESCAPE first: the later replacements insert 0x7D bytes
# that must not be escaped again, and no pair's second byte is special
_ESCAPE_PAIRS = tuple((bytes((b,)), bytes((ESCAPE, b ^ ESCAPE_XOR))) for b in (ESCAPE, START, XON, XOFF))


def escape(data: bytes) -> bytes:
    """API mode 2 escaping of ``data`` (everything after the start delimiter)."""
    out = bytes(data)
    for special, pair in _ESCAPE_PAIRS:
        if special in out:
            out = out.replace(special, pair)
    return out


def unescape(data: bytes) -> bytes:
    """Inverse of :func:`escape`; raises FrameError on a dangling escape byte."""
    out = bytearray()
    it = iter(data)
    for b in it:
        if b == ESCAPE:
            nxt = next(it, None)
            if nxt is None:
                raise FrameError("escaped frame ends in an escape byte (0x7D)")
            out.append(nxt ^ ESCAPE_XOR)
        else:
            out.append(b)
    return bytes(out)


def encode_frame(frame_data: bytes, escaped: bool) -> bytes:
    """Whole API frame for ``frame_data``: delimiter, length, data, checksum.

    ``escaped=True`` gives API mode 2 (AP=2) bytes, ``False`` API mode 1.
    """
    frame_data = bytes(frame_data)
    if not frame_data:
        raise FrameError("frame data: empty (needs at least the frame-type byte)")
    if len(frame_data) > MAX_FRAME_DATA:
        raise FrameError(f"frame data: {len(frame_data)} bytes exceeds the 65535-byte length field")
    body = len(frame_data).to_bytes(2, "big") + frame_data + bytes((checksum(frame_data),))
    return bytes((START,)) + (escape(body) if escaped else body)


def encoded_length(frame_data: bytes, escaped: bool) -> int:
    """Bytes on the wire for ``frame_data`` (same as ``len(encode_frame(...))``)."""
    return len(encode_frame(frame_data, escaped))


def decode_frame(raw: bytes, escaped: bool) -> bytes:
    """Frame data of one complete wire frame; checks delimiter, length, checksum."""
    raw = bytes(raw)
    if not raw or raw[0] != START:
        raise FrameError("frame: does not start with 0x7E")
    body = raw[1:]
    if escaped:
        if START in body:
            raise FrameError("escaped frame: unescaped 0x7E inside the frame")
        body = unescape(body)
    if len(body) < 3:
        raise FrameError(f"frame: {len(raw)} bytes is too short")
    length = int.from_bytes(body[:2], "big")
    if length == 0:
        raise FrameError("frame: length field is 0")
    if len(body) != length + 3:
        raise FrameError(f"frame: length field says {length} data bytes, frame holds {len(body) - 3}")
    data = body[2:2 + length]
    if (sum(data) + body[-1]) & 0xFF != 0xFF:
        raise FrameError(f"frame: bad checksum 0x{body[-1]:02X} (expected 0x{checksum(data):02X})")
    return data


# --------------------------------------------------------------------------
# Builders (frame data, starting with the frame-type byte)
# --------------------------------------------------------------------------

def tx64_request(frame_id, dest64, payload, options=0) -> bytes:
    """0x00 TX (transmit) request, 64-bit address (802.15.4 / Series 1)."""
    return (bytes((TX64_REQUEST, _u8("frame_id", frame_id)))
            + address64(dest64).to_bytes(8, "big")
            + bytes((_u8("options", options),)) + _payload(payload))


def tx16_request(frame_id, dest16, payload, options=0) -> bytes:
    """0x01 TX request, 16-bit address (802.15.4 / Series 1)."""
    return (bytes((TX16_REQUEST, _u8("frame_id", frame_id)))
            + _u16("dest16", dest16).to_bytes(2, "big")
            + bytes((_u8("options", options),)) + _payload(payload))


def tx_request(frame_id, dest64, payload, dest16=UNKNOWN16, radius=0, options=0) -> bytes:
    """0x10 TX request (Zigbee / DigiMesh / 802.15.4 firmware in 0x10 mode)."""
    return (bytes((TX_REQUEST, _u8("frame_id", frame_id)))
            + address64(dest64).to_bytes(8, "big")
            + _u16("dest16", dest16).to_bytes(2, "big")
            + bytes((_u8("radius", radius), _u8("options", options))) + _payload(payload))


def at_command(frame_id, command, parameter=b"") -> bytes:
    """0x08 local AT command; empty ``parameter`` reads the setting."""
    return (bytes((AT_COMMAND, _u8("frame_id", frame_id))) + _at_command(command)
            + _payload(parameter))


def at_response(frame_id, command, status=0, data=b"") -> bytes:
    """0x88 AT command response (what a module sends; used by the virtual module)."""
    return (bytes((AT_RESPONSE, _u8("frame_id", frame_id))) + _at_command(command)
            + bytes((_u8("status", status),)) + _payload(data))


def rx_packet(source64, payload, source16=UNKNOWN16, options=0) -> bytes:
    """0x90 RX packet (module -> host)."""
    return (bytes((RX_PACKET,)) + address64(source64).to_bytes(8, "big")
            + _u16("source16", source16).to_bytes(2, "big")
            + bytes((_u8("options", options),)) + _payload(payload))


def rx64_packet(source64, payload, rssi_dbm=-40, options=0) -> bytes:
    """0x80 RX64 packet (module -> host); ``rssi_dbm`` is -255..0 (sent as -dBm)."""
    return (bytes((RX64_PACKET,)) + address64(source64).to_bytes(8, "big")
            + bytes((_u8("rssi (-dBm)", -int(rssi_dbm)), _u8("options", options)))
            + _payload(payload))


def rx16_packet(source16, payload, rssi_dbm=-40, options=0) -> bytes:
    """0x81 RX16 packet (module -> host)."""
    return (bytes((RX16_PACKET,)) + _u16("source16", source16).to_bytes(2, "big")
            + bytes((_u8("rssi (-dBm)", -int(rssi_dbm)), _u8("options", options)))
            + _payload(payload))


def tx_status_802(frame_id, status=0) -> bytes:
    """0x89 TX status (802.15.4)."""
    return bytes((TX_STATUS_802, _u8("frame_id", frame_id), _u8("status", status)))


def tx_status(frame_id, dest16=UNKNOWN16, retries=0, delivery=0, discovery=0) -> bytes:
    """0x8B TX status (Zigbee / DigiMesh)."""
    return (bytes((TX_STATUS, _u8("frame_id", frame_id)))
            + _u16("dest16", dest16).to_bytes(2, "big")
            + bytes((_u8("retries", retries), _u8("delivery", delivery),
                     _u8("discovery", discovery))))


def modem_status(status) -> bytes:
    """0x8A modem status."""
    return bytes((MODEM_STATUS, _u8("status", status)))


# --------------------------------------------------------------------------
# Parsed frames (immutable)
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class Tx64Request:
    frame_id: int
    dest64: int
    options: int
    payload: bytes
    frame_type = TX64_REQUEST


@dataclass(frozen=True)
class Tx16Request:
    frame_id: int
    dest16: int
    options: int
    payload: bytes
    frame_type = TX16_REQUEST


@dataclass(frozen=True)
class TxRequest:
    frame_id: int
    dest64: int
    dest16: int
    radius: int
    options: int
    payload: bytes
    frame_type = TX_REQUEST


@dataclass(frozen=True)
class AtCommand:
    frame_id: int
    command: str
    parameter: bytes
    frame_type = AT_COMMAND


@dataclass(frozen=True)
class AtResponse:
    frame_id: int
    command: str
    status: int
    data: bytes
    frame_type = AT_RESPONSE

    # The low nibble is the command status; XBee 3 firmware may set high bits
    # (e.g. 0x40: RF disabled) on an otherwise successful answer.
    @property
    def ok(self) -> bool:
        return self.status & 0x0F == 0

    @property
    def status_text(self) -> str:
        return AT_STATUS_TEXT.get(self.status & 0x0F, f"status 0x{self.status:02X}")


@dataclass(frozen=True)
class RxPacket:
    source64: int
    source16: int
    options: int
    payload: bytes
    frame_type = RX_PACKET

    @property
    def broadcast(self) -> bool:
        return bool(self.options & 0x02)


@dataclass(frozen=True)
class Rx64Packet:
    source64: int
    rssi_dbm: int  # negative dBm (wire value is -dBm)
    options: int
    payload: bytes
    frame_type = RX64_PACKET

    @property
    def broadcast(self) -> bool:
        return bool(self.options & 0x06)


@dataclass(frozen=True)
class Rx16Packet:
    source16: int
    rssi_dbm: int
    options: int
    payload: bytes
    frame_type = RX16_PACKET

    @property
    def broadcast(self) -> bool:
        return bool(self.options & 0x06)


@dataclass(frozen=True)
class TxStatus802:
    frame_id: int
    status: int
    frame_type = TX_STATUS_802

    @property
    def delivered(self) -> bool:
        return self.status == 0

    @property
    def status_text(self) -> str:
        return TX802_STATUS_TEXT.get(self.status, f"status 0x{self.status:02X}")


@dataclass(frozen=True)
class TxStatus:
    frame_id: int
    dest16: int
    retries: int
    delivery: int
    discovery: int
    frame_type = TX_STATUS

    @property
    def delivered(self) -> bool:
        return self.delivery == 0

    @property
    def status_text(self) -> str:
        return DELIVERY_STATUS_TEXT.get(self.delivery, f"delivery status 0x{self.delivery:02X}")


@dataclass(frozen=True)
class ModemStatus:
    status: int
    frame_type = MODEM_STATUS


@dataclass(frozen=True)
class UnknownFrame:
    """A well-framed frame of a type this module does not interpret."""

    frame_type: int
    data: bytes  # frame data after the type byte


def _need(data, n, name):
    if len(data) < n:
        raise FrameError(f"{name} frame: {len(data)} bytes, needs at least {n}")


def _exact(data, n, name):
    if len(data) != n:
        raise FrameError(f"{name} frame: {len(data)} bytes, expected {n}")


def parse_frame_data(data: bytes):
    """Immutable object for one frame's data (type byte first).

    Unknown types give :class:`UnknownFrame`; a known type that is too short
    raises :class:`FrameError`.
    """
    data = bytes(data)
    if not data:
        raise FrameError("frame data: empty")
    t = data[0]
    if t == TX64_REQUEST:
        _need(data, 11, "TX64 request (0x00)")
        return Tx64Request(data[1], int.from_bytes(data[2:10], "big"), data[10], data[11:])
    if t == TX16_REQUEST:
        _need(data, 5, "TX16 request (0x01)")
        return Tx16Request(data[1], int.from_bytes(data[2:4], "big"), data[4], data[5:])
    if t == AT_COMMAND:
        _need(data, 4, "AT command (0x08)")
        return AtCommand(data[1], data[2:4].decode("latin-1"), data[4:])
    if t == TX_REQUEST:
        _need(data, 14, "TX request (0x10)")
        return TxRequest(data[1], int.from_bytes(data[2:10], "big"),
                         int.from_bytes(data[10:12], "big"), data[12], data[13], data[14:])
    if t == RX64_PACKET:
        _need(data, 11, "RX64 (0x80)")
        return Rx64Packet(int.from_bytes(data[1:9], "big"), -data[9], data[10], data[11:])
    if t == RX16_PACKET:
        _need(data, 5, "RX16 (0x81)")
        return Rx16Packet(int.from_bytes(data[1:3], "big"), -data[3], data[4], data[5:])
    if t == AT_RESPONSE:
        _need(data, 5, "AT response (0x88)")
        return AtResponse(data[1], data[2:4].decode("latin-1"), data[4], data[5:])
    if t == TX_STATUS_802:
        _exact(data, 3, "TX status (0x89)")
        return TxStatus802(data[1], data[2])
    if t == MODEM_STATUS:
        _exact(data, 2, "modem status (0x8A)")
        return ModemStatus(data[1])
    if t == TX_STATUS:
        _exact(data, 7, "TX status (0x8B)")
        return TxStatus(data[1], int.from_bytes(data[2:4], "big"), data[4], data[5], data[6])
    if t == RX_PACKET:
        _need(data, 12, "RX packet (0x90)")
        return RxPacket(int.from_bytes(data[1:9], "big"), int.from_bytes(data[9:11], "big"),
                        data[11], data[12:])
    return UnknownFrame(t, data[1:])


def build_frame_data(frame) -> bytes:
    """Frame data for a parsed frame object (inverse of :func:`parse_frame_data`)."""
    if isinstance(frame, Tx64Request):
        return tx64_request(frame.frame_id, frame.dest64, frame.payload, frame.options)
    if isinstance(frame, Tx16Request):
        return tx16_request(frame.frame_id, frame.dest16, frame.payload, frame.options)
    if isinstance(frame, TxRequest):
        return tx_request(frame.frame_id, frame.dest64, frame.payload, frame.dest16,
                          frame.radius, frame.options)
    if isinstance(frame, AtCommand):
        return at_command(frame.frame_id, frame.command.encode("latin-1"), frame.parameter)
    if isinstance(frame, AtResponse):
        return at_response(frame.frame_id, frame.command.encode("latin-1"), frame.status, frame.data)
    if isinstance(frame, RxPacket):
        return rx_packet(frame.source64, frame.payload, frame.source16, frame.options)
    if isinstance(frame, Rx64Packet):
        return rx64_packet(frame.source64, frame.payload, frame.rssi_dbm, frame.options)
    if isinstance(frame, Rx16Packet):
        return rx16_packet(frame.source16, frame.payload, frame.rssi_dbm, frame.options)
    if isinstance(frame, TxStatus802):
        return tx_status_802(frame.frame_id, frame.status)
    if isinstance(frame, TxStatus):
        return tx_status(frame.frame_id, frame.dest16, frame.retries, frame.delivery, frame.discovery)
    if isinstance(frame, ModemStatus):
        return modem_status(frame.status)
    if isinstance(frame, UnknownFrame):
        return bytes((_u8("frame_type", frame.frame_type),)) + frame.data
    raise FrameError(f"not a frame object: {type(frame).__name__}")
