"""A NatNet client: connect on the command port, read model defs, poll frames.

No threads: :meth:`NatNetClient.poll` waits on the sockets (``select``) for at
most the timeout it is given and returns the next decoded frame or None.

Transport. Multicast: Motive sends frames to the group (default 239.255.42.99)
on the data port (default 1511); the client binds the data port and joins the
group on its local interface. Unicast: Motive sends frames to the client; the
SDK samples disagree on whether they arrive at the client's command socket or
at its data port, so the client reads both (the virtual server uses the
command socket). In unicast the client sends NAT_KEEPALIVE every second.

Which transport Motive uses is its own setting (Streaming pane, Transmission
Type); the server-info reply of NatNet 3.0+ says which, and a mismatch with
what was asked for is an error naming the fix.
"""

import errno
import select
import socket
import time

from drivers.errors import FlotillaError

from .frame import parse_frame
from .messages import (DEFAULT_COMMAND_PORT, DEFAULT_DATA_PORT, DEFAULT_MULTICAST_GROUP,
                       MESSAGE_NAMES, NAT_FRAMEOFDATA, NAT_KEEPALIVE, NAT_MODELDEF,
                       NAT_REQUEST_MODELDEF, NAT_SERVERINFO, pack_connect, pack_packet,
                       parse_server_info, split_packet)
from .modeldef import ModelDefs, parse_model_defs
from .wire import ParseError

SUPPORTED = ((3, 0), (3, 1), (4, 0), (4, 1))
RECV_BYTES = 65536
KEEPALIVE_PERIOD_S = 1.0
RESEND_PERIOD_S = 0.25


class NatNetError(FlotillaError):
    """The NatNet server cannot be reached or streams something unusable."""


class NatNetTimeout(NatNetError):
    exit_status = 4


def _is_loopback(host):
    try:
        return socket.inet_aton(socket.gethostbyname(host))[0] == 127
    except OSError:
        return False


class NatNetClient:
    """Client for one Motive (or virtual) NatNet server.

    ``transport``: "multicast", "unicast" or None (follow the server's reply).
    ``local``: local interface address (binding and multicast membership);
    default 127.0.0.1 for a loopback server, else 0.0.0.0.
    ``clock``: seconds, monotonic; used for keepalives and timeouts.
    """

    def __init__(self, server="127.0.0.1", local=None, command_port=DEFAULT_COMMAND_PORT,
                 data_port=DEFAULT_DATA_PORT, transport=None, multicast_group=DEFAULT_MULTICAST_GROUP,
                 requested_version=None, clock=time.monotonic):
        if transport not in (None, "multicast", "unicast"):
            raise NatNetError(f"transport must be multicast or unicast, not {transport!r}")
        self.server = server
        self.local = local or ("127.0.0.1" if _is_loopback(server) else "0.0.0.0")
        self.command_port = int(command_port)
        self.data_port = int(data_port)
        self.transport = transport
        self.multicast_group = multicast_group
        self.requested_version = requested_version
        self.clock = clock
        self.server_info = None
        self.model_defs = ModelDefs()
        self.version = None
        self.stats = {"frames": 0, "datagrams": 0, "dropped": {}, "messages": {}}
        self.notes = []
        self._cmd = None
        self._data = None
        self._server_addr = None
        self._next_keepalive = 0.0

    # ------------------------------------------------------------ setup

    @property
    def where(self):
        return f"{self.server} command port {self.command_port}"

    def connect(self, timeout_s=2.0):
        """Handshake, read model defs, open the data path. Returns the ServerInfo."""
        try:
            self._server_addr = (socket.gethostbyname(self.server), self.command_port)
        except OSError as err:
            raise NatNetError(f"cannot resolve NatNet server {self.server!r}: {err}") from None
        self._cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._cmd.setblocking(False)
        try:
            self._cmd.bind((self.local, 0))
        except OSError as err:
            self.close()
            raise NatNetError(f"cannot bind local address {self.local}: {err.strerror}") from None
        self.server_info = self._request(pack_connect(self.requested_version), NAT_SERVERINFO,
                                         timeout_s, "NAT_CONNECT", parse_server_info)
        self._adopt_server_info(self.server_info)
        self.model_defs = self._request(pack_packet(NAT_REQUEST_MODELDEF), NAT_MODELDEF, timeout_s,
                                        "NAT_REQUEST_MODELDEF",
                                        lambda p: parse_model_defs(p, self.version))
        self._open_data_path()
        self._next_keepalive = self.clock() + KEEPALIVE_PERIOD_S
        return self.server_info

    def _adopt_server_info(self, info):
        version = info.version
        if version[0] < 3:
            self.close()
            raise NatNetError(f"{self.where}: server streams NatNet {info.version_text}; "
                              "NatNet 3.0 or later is needed (Motive 2.0+)")
        if version not in SUPPORTED:
            self.notes.append(f"NatNet {info.version_text} is newer than 4.1; decoded as 4.1")
        self.version = version
        if info.data_port:
            self.data_port = info.data_port
        if info.multicast_group and info.multicast:
            self.multicast_group = info.multicast_group
        if info.multicast is not None:
            actual = "multicast" if info.multicast else "unicast"
            if self.transport is not None and self.transport != actual:
                self.close()
                raise NatNetError(
                    f"{self.where}: Motive streams {actual} but {self.transport} was asked for; "
                    f"set Transmission Type in Motive's streaming settings or use --{actual}")
            self.transport = actual
        elif self.transport is None:
            self.transport = "multicast"

    def _request(self, packet, reply_id, timeout_s, what, parse):
        deadline = self.clock() + timeout_s
        next_send = self.clock()
        while True:
            now = self.clock()
            if now >= deadline:
                self.close()
                raise NatNetTimeout(
                    f"no answer to {what} from NatNet server {self._server_addr[0]} "
                    f"command port {self.command_port} within {timeout_s:g} s: is Motive running, "
                    f"is Broadcast Frame Data on, and do Motive's streaming settings (local "
                    f"interface, command port) match?")
            if now >= next_send:
                self._send(packet)
                next_send = now + RESEND_PERIOD_S
            ready, _, _ = select.select([self._cmd], [], [], max(0.0, min(deadline, next_send) - now))
            if not ready:
                continue
            for data in self._drain(self._cmd):
                try:
                    message_id, payload = split_packet(data)
                except ParseError as err:
                    self._drop(err.reason)
                    continue
                if message_id != reply_id:
                    self._count_message(message_id)
                    continue
                try:
                    return parse(payload)
                except ParseError as err:
                    self._drop(f"{MESSAGE_NAMES[reply_id]}_{err.reason}")

    def _open_data_path(self):
        if self.transport == "multicast":
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                sock.bind(("", self.data_port))
                mreq = socket.inet_aton(self.multicast_group) + socket.inet_aton(self.local)
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
            except OSError as err:
                sock.close()
                self.close()
                raise NatNetError(f"cannot join multicast group {self.multicast_group} port "
                                  f"{self.data_port} on {self.local}: {err.strerror}; give the "
                                  f"interface facing Motive with --local") from None
        else:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind((self.local, self.data_port))
            except OSError as err:
                sock.close()
                sock = None
                self.notes.append(f"data port {self.data_port} not bound ({err.strerror}); "
                                  "unicast frames are read from the command socket only")
        if sock is not None:
            sock.setblocking(False)
        self._data = sock

    # ------------------------------------------------------------ running

    def _send(self, packet):
        if self._cmd is None:
            return
        try:
            self._cmd.sendto(packet, self._server_addr)
        except OSError as err:
            if err.errno not in (errno.ECONNREFUSED, errno.EAGAIN):
                raise NatNetError(f"cannot send to {self._server_addr[0]}:{self.command_port}: "
                                  f"{err.strerror}") from None

    def _drain(self, sock):
        while True:
            try:
                data, _ = sock.recvfrom(RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:
                continue   # ICMP port unreachable from an earlier send
            self.stats["datagrams"] += 1
            yield data

    def _drop(self, reason):
        dropped = self.stats["dropped"]
        dropped[reason] = dropped.get(reason, 0) + 1

    def _count_message(self, message_id):
        name = MESSAGE_NAMES.get(message_id, "other")      # bounded set of keys
        messages = self.stats["messages"]
        messages[name] = messages.get(name, 0) + 1

    @property
    def dropped_total(self):
        return sum(self.stats["dropped"].values())

    def _handle(self, data):
        """A decoded frame, or None (other messages update state or are counted)."""
        try:
            message_id, payload = split_packet(data)
        except ParseError as err:
            self._drop(err.reason)
            return None
        if message_id == NAT_FRAMEOFDATA:
            try:
                frame = parse_frame(payload, self.version)
            except ParseError as err:
                self._drop(err.reason)
                return None
            self.stats["frames"] += 1
            if frame.tracked_models_changed:
                self._send(pack_packet(NAT_REQUEST_MODELDEF))
            return frame
        if message_id == NAT_MODELDEF:
            try:
                self.model_defs = parse_model_defs(payload, self.version)
            except ParseError as err:
                self._drop(f"modeldef_{err.reason}")
            return None
        self._count_message(message_id)
        return None

    def poll(self, timeout_s=0.1):
        """The next frame of data, waiting at most ``timeout_s``; None if none came."""
        if self._cmd is None:
            raise NatNetError("NatNet client is not connected (call connect first)")
        deadline = self.clock() + timeout_s
        socks = [s for s in (self._data, self._cmd) if s is not None]
        while True:
            for sock in socks:
                for data in self._drain_one(sock):
                    frame = self._handle(data)
                    if frame is not None:
                        return frame
            now = self.clock()
            if self.transport == "unicast" and now >= self._next_keepalive:
                self._send(pack_packet(NAT_KEEPALIVE))
                self._next_keepalive = now + KEEPALIVE_PERIOD_S
            if now >= deadline:
                return None
            wait = deadline - now
            if self.transport == "unicast":
                wait = min(wait, max(0.0, self._next_keepalive - now))
            select.select(socks, [], [], wait)

    def _drain_one(self, sock):
        try:
            data, _ = sock.recvfrom(RECV_BYTES)
        except (BlockingIOError, InterruptedError, ConnectionRefusedError):
            return ()
        self.stats["datagrams"] += 1
        return (data,)

    def filenos(self):
        """The sockets' file descriptors (data, then command; empty before :meth:`connect`):
        an event loop may wait on them and call ``poll(0)`` when one is readable."""
        return tuple(s.fileno() for s in (self._data, self._cmd) if s is not None)

    @property
    def rigid_body_names(self):
        return self.model_defs.rigid_body_names

    def close(self):
        for sock in (self._cmd, self._data):
            if sock is not None:
                sock.close()
        self._cmd = self._data = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
