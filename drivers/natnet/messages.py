"""NatNet packet framing, the connect handshake and server info.

Every NatNet datagram is ``uint16 message id, uint16 payload bytes, payload``,
little-endian. Layouts here follow OptiTrack's NatNet SDK documentation and
samples (PacketClient, PythonClient) for NatNet 3.0-4.1.
"""

import socket
from dataclasses import dataclass

from .wire import ParseError, Reader, Writer

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST = 2
NAT_RESPONSE = 3
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_REQUEST_FRAMEOFDATA = 6
NAT_FRAMEOFDATA = 7
NAT_MESSAGESTRING = 8
NAT_DISCONNECT = 9
NAT_KEEPALIVE = 10
NAT_UNRECOGNIZED_REQUEST = 100

MESSAGE_NAMES = {
    NAT_CONNECT: "connect", NAT_SERVERINFO: "server_info", NAT_REQUEST: "request",
    NAT_RESPONSE: "response", NAT_REQUEST_MODELDEF: "request_modeldef",
    NAT_MODELDEF: "modeldef", NAT_REQUEST_FRAMEOFDATA: "request_frame",
    NAT_FRAMEOFDATA: "frame", NAT_MESSAGESTRING: "message_string",
    NAT_DISCONNECT: "disconnect", NAT_KEEPALIVE: "keepalive",
    NAT_UNRECOGNIZED_REQUEST: "unrecognized_request",
}

DEFAULT_COMMAND_PORT = 1510
DEFAULT_DATA_PORT = 1511
DEFAULT_MULTICAST_GROUP = "239.255.42.99"
MAX_PAYLOAD = 0xFFFF
SENDER_NAME_BYTES = 256           # sSender.szName
SERVER_INFO_BASE_BYTES = 264      # name + app version[4] + NatNet version[4]
SERVER_INFO_BYTES = 279           # + clock frequency u64, data port u16, multicast u8, group[4] (3.0+)
CONNECT_VERSIONED_BYTES = 270     # sSender (264) + subscribedDataOnly u8 + bitstream version[4] + pad


def pack_packet(message_id, payload=b""):
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds the 16-bit size field")
    return Writer().u16(message_id).u16(len(payload)).raw(payload).bytes()


def split_packet(data):
    """(message_id, payload memoryview) of one datagram; ParseError if it is short.

    The payload is cut to the declared size (bytes after it are ignored).
    """
    r = Reader(data)
    if r.remaining < 4:
        raise ParseError("truncated", f"datagram of {r.remaining} bytes has no header")
    message_id = r.u16()
    size = r.u16()
    if size > r.remaining:
        raise ParseError("truncated", f"header declares {size} payload bytes, {r.remaining} arrived")
    return message_id, r.data[4:4 + size]


def pack_connect(requested_version=None):
    """NAT_CONNECT. Without a version: the short ``Ping`` form every Motive accepts.

    With ``requested_version`` (major, minor): the SDK's 270-byte form asking a
    NatNet 4+ server to stream that bitstream version.
    """
    if requested_version is None:
        return pack_packet(NAT_CONNECT, b"Ping\0")
    v = tuple(requested_version) + (0,) * (4 - len(requested_version))
    body = Writer().fixed_string("Ping", SENDER_NAME_BYTES).raw(bytes(8)).raw(b"\0").raw(bytes(v[:4]))
    payload = body.bytes().ljust(CONNECT_VERSIONED_BYTES, b"\0")
    return pack_packet(NAT_CONNECT, payload)


def parse_connect(payload):
    """The bitstream version a NAT_CONNECT asks for, or None (short form or zeros)."""
    if len(payload) < SERVER_INFO_BASE_BYTES + 5:
        return None
    v = tuple(payload[SERVER_INFO_BASE_BYTES + 1:SERVER_INFO_BASE_BYTES + 5])
    return v if any(v) else None


@dataclass(frozen=True)
class ServerInfo:
    """The NAT_SERVERINFO reply: who streams, which NatNet version, where."""

    app_name: str
    app_version: tuple          # 4 bytes: major.minor.build.revision
    natnet_version: tuple       # 4 bytes; the bitstream version frames use
    clock_frequency_hz: int = None   # host high-resolution clock, ticks per second (3.0+)
    data_port: int = None            # (3.0+)
    multicast: bool = None           # (3.0+) True when Motive streams multicast
    multicast_group: str = None      # (3.0+) dotted quad

    @property
    def version(self):
        """(major, minor) of the NatNet bitstream."""
        return tuple(self.natnet_version[:2])

    @property
    def version_text(self):
        return ".".join(str(v) for v in self.natnet_version[:2])

    def as_dict(self):
        return {
            "app_name": self.app_name,
            "app_version": ".".join(map(str, self.app_version)),
            "natnet_version": ".".join(map(str, self.natnet_version)),
            "clock_frequency_hz": self.clock_frequency_hz,
            "data_port": self.data_port,
            "multicast": self.multicast,
            "multicast_group": self.multicast_group,
        }


def pack_server_info(info):
    w = Writer().fixed_string(info.app_name, SENDER_NAME_BYTES)
    w.raw(bytes(info.app_version)).raw(bytes(info.natnet_version))
    if info.natnet_version[0] >= 3:
        w.u64(info.clock_frequency_hz or 0).u16(info.data_port or 0)
        w.raw(b"\x01" if info.multicast else b"\x00")
        w.raw(socket.inet_aton(info.multicast_group or "0.0.0.0"))
    return pack_packet(NAT_SERVERINFO, w.bytes())


def parse_server_info(payload):
    r = Reader(payload)
    name = r.fixed_string(SENDER_NAME_BYTES, "server name")
    app_version = tuple(r.raw(4, "app version"))
    natnet_version = tuple(r.raw(4, "NatNet version"))
    if natnet_version[0] >= 3 and r.remaining >= SERVER_INFO_BYTES - SERVER_INFO_BASE_BYTES:
        freq = r.u64("clock frequency")
        port = r.u16("data port")
        multicast = r.raw(1, "multicast flag") != b"\x00"
        group = socket.inet_ntoa(r.raw(4, "multicast group"))
        return ServerInfo(name, app_version, natnet_version, freq, port, multicast, group)
    return ServerInfo(name, app_version, natnet_version)
