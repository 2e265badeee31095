"""A virtual NatNet server: Motive's streaming side, for tests and the HIL harness.

It answers NAT_CONNECT with server info, NAT_REQUEST_MODELDEF with the rigid
body descriptions, NAT_KEEPALIVE silently, and streams NAT_FRAMEOFDATA at
``rate_hz`` in the NatNet version it is given (3.0, 3.1, 4.0, 4.1): unicast to
every client that connected (to the address the connect came from), or
multicast to the group on ``data_port`` (loopback only: interface 127.0.0.1,
TTL 0). Rigid-body poses come from a callback ``poses(t_s) -> {id: BodyState}``
so a boat simulator can feed it; ``t_s`` is seconds since start on the
injectable ``clock``.

Use it threaded (``start()`` / ``stop()``, or as a context manager) or step it
by hand: ``serve_commands(timeout_s)`` and ``send_frame()``.
"""

import select
import socket
import struct
import threading
import time
from dataclasses import dataclass

from drivers.mocap.pose import tank_to_motive

from .frame import RB_TRACKING_VALID, FrameOfData, LabeledMarker, RigidBodySample, pack_frame
from .messages import (DEFAULT_MULTICAST_GROUP, NAT_CONNECT, NAT_KEEPALIVE, NAT_REQUEST_MODELDEF,
                       NAT_UNRECOGNIZED_REQUEST, ServerInfo, pack_packet,
                       pack_server_info, split_packet)
from .modeldef import (MarkerSetDescription, ModelDefs, RigidBodyDescription, RigidBodyMarkerDesc,
                       camera_body, pack_model_defs)
from .wire import ParseError, has_list_sizes

VERSIONS = {"3.0": (3, 0), "3.1": (3, 1), "4.0": (4, 0), "4.1": (4, 1)}
CLOCK_FREQUENCY_HZ = 10_000_000     # ticks per second of the virtual host clock
APP_VERSIONS = {(3, 0): (2, 1, 0, 0), (3, 1): (2, 2, 0, 0), (4, 0): (3, 0, 0, 0), (4, 1): (3, 1, 0, 0)}


@dataclass(frozen=True)
class BodyState:
    """What the pose callback returns for one rigid body (Motive axes)."""

    position_m: tuple
    orientation: tuple = (0.0, 0.0, 0.0, 1.0)
    tracking_valid: bool = True
    mean_error_m: float = 0.0002

    @classmethod
    def from_tank(cls, x_m, y_m, yaw_rad, up_axis="y", tracking_valid=True):
        pos, quat = tank_to_motive(x_m, y_m, yaw_rad, up_axis)
        return cls(pos, quat, tracking_valid)


def parse_version(text):
    if isinstance(text, tuple):
        return text
    if text not in VERSIONS:
        raise ValueError(f"virtual server speaks NatNet {', '.join(VERSIONS)}, not {text!r}")
    return VERSIONS[text]


class VirtualNatNetServer:
    def __init__(self, rigid_bodies, poses, version="4.1", rate_hz=120.0, host="127.0.0.1",
                 command_port=0, data_port=None, transport="unicast",
                 multicast_group=DEFAULT_MULTICAST_GROUP, clock=time.monotonic,
                 app_name="Motive", extras=True, client_timeout_s=10.0):
        """``rigid_bodies``: {id: name}; ``poses``: callable(t_s) -> {id: BodyState}.

        ``extras`` adds a marker set, a labeled marker and a camera description
        so clients must skip the data they do not use. ``data_port`` None picks
        a free port.
        """
        if transport not in ("unicast", "multicast"):
            raise ValueError("transport is unicast or multicast")
        self.version = parse_version(version)
        self.rigid_bodies = dict(rigid_bodies)
        self.poses = poses
        self.period_s = 1.0 / float(rate_hz)
        self.transport = transport
        self.multicast_group = multicast_group
        self.clock = clock
        self.extras = extras
        self.client_timeout_s = client_timeout_s
        self.app_name = app_name
        self._cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._cmd.bind((host, command_port))
        self._cmd.setblocking(False)
        self.host, self.command_port = self._cmd.getsockname()
        self._out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if transport == "multicast":
            self._out.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
            self._out.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
            self._out.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        self.data_port = data_port if data_port else _free_udp_port(host)
        self.clients = {}              # address -> last time heard (clock seconds)
        self.frame_number = 0
        self.frames_sent = 0
        self.requests = {}             # message name -> count
        self._models_changed = False
        self._t0 = clock()
        self._thread = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        # False: frames stop (Motive's Broadcast Frame Data turned off, a camera hub
        # unplugged) while commands are still answered
        self.streaming = True

    # ------------------------------------------------------------ content

    @property
    def server_info(self):
        return ServerInfo(self.app_name, APP_VERSIONS.get(self.version, (3, 1, 0, 0)),
                          self.version + (0, 0), CLOCK_FREQUENCY_HZ, self.data_port,
                          self.transport == "multicast", self.multicast_group)

    def model_defs(self):
        bodies = tuple(
            RigidBodyDescription(name, rb_id, -1, (0.0, 0.0, 0.0),
                                 (RigidBodyMarkerDesc((0.05, 0.0, 0.0), 0, "m1"),
                                  RigidBodyMarkerDesc((-0.05, 0.0, 0.02), 0, "m2")))
            for rb_id, name in sorted(self.rigid_bodies.items()))
        if not self.extras:
            return ModelDefs(rigid_bodies=bodies)
        msets = tuple(MarkerSetDescription(name, ("m1", "m2")) for name in
                      [*sorted(self.rigid_bodies.values()), "all"])
        return ModelDefs(rigid_bodies=bodies, marker_sets=msets, others=(camera_body("cam0"),))

    def set_rigid_bodies(self, rigid_bodies):
        """Change the described bodies; the next frame flags 'tracked models changed' (0x02)."""
        with self._lock:
            self.rigid_bodies = dict(rigid_bodies)
            self._models_changed = True

    def make_frame(self, t_s, states=None, frame_number=None):
        """The FrameOfData stamped ``t_s``: the poses callback's bodies unless ``states`` is given."""
        states = self.poses(t_s) if states is None else states
        bodies = []
        for rb_id in sorted(states):
            st = states[rb_id]
            if not isinstance(st, BodyState):
                st = BodyState(*st)
            params = RB_TRACKING_VALID if st.tracking_valid else 0
            bodies.append(RigidBodySample(int(rb_id), _f32s(st.position_m), _f32s(st.orientation),
                                          _f32s((st.mean_error_m,))[0], params))
        ticks = int(t_s * CLOCK_FREQUENCY_HZ)
        extras = {}
        if self.extras:
            extras = dict(
                marker_sets=tuple((self.rigid_bodies.get(b.id, str(b.id)), (b.position_m,)) for b in bodies),
                labeled_markers=tuple(LabeledMarker(1 << 16 | i, b.position_m, _f32s((0.014,))[0])
                                      for i, b in enumerate(bodies)))
        if has_list_sizes(self.version):
            extras.update(precision_timestamp_s=0, precision_timestamp_frac=0)
        with self._lock:
            if self._models_changed:
                extras["params"] = 0x02
                self._models_changed = False
        number = self.frame_number if frame_number is None else int(frame_number)
        return FrameOfData(number, tuple(bodies), timestamp_s=t_s,
                           stamp_camera_mid_exposure=ticks, stamp_data_received=ticks + 20_000,
                           stamp_transmit=ticks + 30_000, **extras)

    # ------------------------------------------------------------ protocol

    def serve_commands(self, timeout_s=0.0):
        """Answer every command datagram waiting (after waiting up to ``timeout_s``)."""
        ready, _, _ = select.select([self._cmd], [], [], timeout_s)
        if not ready:
            return
        while True:
            try:
                data, addr = self._cmd.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:
                continue
            self._answer(data, addr)

    def _answer(self, data, addr):
        try:
            message_id, _payload = split_packet(data)
        except ParseError:
            self._count("malformed")
            return
        now = self.clock()
        if message_id == NAT_CONNECT:
            self._count("connect")
            with self._lock:
                self.clients[addr] = now
            self._reply(pack_server_info(self.server_info), addr)
        elif message_id == NAT_REQUEST_MODELDEF:
            self._count("request_modeldef")
            self._reply(pack_model_defs(self.model_defs(), self.version), addr)
        elif message_id == NAT_KEEPALIVE:
            self._count("keepalive")
            with self._lock:
                if addr in self.clients:
                    self.clients[addr] = now
        else:
            self._count("other")
            self._reply(pack_packet(NAT_UNRECOGNIZED_REQUEST), addr)

    def _count(self, name):
        self.requests[name] = self.requests.get(name, 0) + 1

    def _reply(self, packet, addr):
        try:
            self._cmd.sendto(packet, addr)
        except OSError:
            pass    # the client went away; UDP has no one to tell

    def send_frame(self, t_s=None, states=None, frame_number=None):
        """Build and send one frame now to every destination; returns the FrameOfData.

        By default the next frame number, stamped now on the clock, with the
        poses callback's bodies. A simulator that makes its own frames (the
        HIL's virtual mocap: gaps, rate changes, lost bodies) gives the
        timestamp ``t_s`` (seconds), ``states`` ({id: BodyState}, absent ids
        are not in the frame) and ``frame_number``; numbering goes on from it.
        """
        now = self.clock()
        frame = self.make_frame(now - self._t0 if t_s is None else t_s, states, frame_number)
        packet = pack_frame(frame, self.version)
        if self.transport == "multicast":
            self._out.sendto(packet, (self.multicast_group, self.data_port))
        else:
            with self._lock:
                stale = [a for a, seen in self.clients.items() if now - seen > self.client_timeout_s]
                for a in stale:
                    del self.clients[a]
                targets = list(self.clients)
            for addr in targets:
                self._reply(packet, addr)
        self.frame_number = frame.frame_number + 1
        self.frames_sent += 1
        return frame

    # ------------------------------------------------------------ threading

    def _run(self):
        next_due = self.clock()
        while not self._stop.is_set():
            now = self.clock()
            if now >= next_due:
                if self.streaming:
                    self.send_frame()
                next_due += self.period_s
                if now - next_due > self.period_s:
                    next_due = now + self.period_s      # fell behind: do not burst
            self.serve_commands(max(0.0, min(next_due - self.clock(), 0.05)))

    def start(self):
        self._thread = threading.Thread(target=self._run, name="virtual-natnet", daemon=True)
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._cmd.close()
        self._out.close()

    def __enter__(self):
        if self._thread is None:
            self.start()
        return self

    def __exit__(self, *exc):
        self.stop()


def _f32s(values):
    """Values as float32 would carry them, so a frame compares equal to its decoding."""
    return struct.unpack(f"<{len(values)}f", struct.pack(f"<{len(values)}f", *values))


def _free_udp_port(host):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((host, 0))
    port = s.getsockname()[1]
    s.close()
    return port
