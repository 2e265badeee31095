"""Zenoh sessions, publishers and subscribers with the Flotilla conventions.

    with Bus(BusConfig.from_section(mission.bus), site=mission.site) as bus:
        cmd = bus.publisher(keys.cmd(bus.site, "boat1"))
        tel = bus.subscriber(keys.telemetry_all(bus.site))
        cmd.wait_matched(timeout_s=5)          # readiness: the boat side is subscribed
        cmd.put(Command(seq=1, task=0, x_m=1.0, y_m=0.5, radius_m=0.25))
        got = tel.recv(timeout_s=1.0)          # Received(key, message) or None

Facts this module is built around (eclipse-zenoh 1.10):

* Declarations take a while (about 0.3 s across processes) to reach the other
  side; a put before that is silently lost. ``Publisher.wait_matched`` blocks
  until zenoh reports a matching subscriber (or times out with BusTimeout),
  and ``Bus.wait_alive`` waits for another process's liveliness token.
* Callbacks run on a zenoh thread holding the GIL, so the subscriber callback
  only copies the payload into a bounded deque (and calls the subscriber's
  ``on_arrival``, if set: a loop that waits on something else as well, a
  socket or a deadline, is woken so); decoding happens in ``recv``
  on the caller's thread. When the deque is full the oldest sample is dropped
  and counted (``dropped``): for poses the newest matters most.
* Everything is undeclared and the session closed explicitly by ``close``
  (also on leaving the ``with`` block), newest first.
"""

import collections
import socket
import threading
import time
from typing import NamedTuple

import zenoh

from drivers.errors import MissionError

from . import keys
from .config import BusConfig, bus_config_from_mission, zenoh_message
from .errors import BusError, BusTimeout, DecodeError
from .messages import decode, encode

DEFAULT_CAPACITY = 1024


class Received(NamedTuple):
    key: str        # the concrete key the sample was published on
    message: object  # a drivers.bus.messages dataclass


class Publisher:
    """Publishes encoded messages on one key."""

    def __init__(self, bus, key, pub):
        self.bus = bus
        self.key = key
        self._pub = pub
        self.sent = 0

    @property
    def matched(self):
        """True when zenoh knows at least one subscriber matching this key."""
        return self._pub.matching_status.matching

    def wait_matched(self, timeout_s, poll_s=0.005):
        """Block until a subscriber matches (readiness); BusTimeout after ``timeout_s`` seconds."""
        deadline = self.bus.clock() + timeout_s
        while not self._pub.matching_status.matching:
            if self.bus.clock() >= deadline:
                raise BusTimeout(f"no subscriber for {self.key} within {timeout_s:g} s "
                                 f"(is the other process up and connected to {self._where()}?)")
            time.sleep(poll_s)

    def _where(self):
        cfg = self.bus.config
        return ", ".join(cfg.listen + cfg.connect) or "nothing"

    def put(self, message):
        """Encode and publish ``message`` (EncodeError if it is not representable)."""
        self.put_raw(encode(message))

    def put_raw(self, payload):
        self._pub.put(payload)
        self.sent += 1

    def close(self):
        if self._pub is not None:
            self._pub.undeclare()
            self._pub = None
            self.bus._forget(self)


class Subscriber:
    """Receives samples on a key expression into a bounded queue; ``recv`` decodes."""

    def __init__(self, bus, key, capacity):
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        self.bus = bus
        self.key = key
        self.capacity = capacity
        self._items = collections.deque()
        self._cond = threading.Condition()
        self._closed = False
        self.received = 0   # samples handed over by zenoh
        self.dropped = 0    # oldest samples discarded because the queue was full
        self.rejected = 0   # samples that did not decode
        self.last_error = None
        self.on_arrival = None  # optional f(), called on the zenoh thread after each sample is queued
        self._sub = None

    def _on_sample(self, sample):
        # Runs on a zenoh thread with the GIL held: copy and hand over, nothing more.
        item = (str(sample.key_expr), sample.payload.to_bytes())
        with self._cond:
            if len(self._items) >= self.capacity:
                self._items.popleft()
                self.dropped += 1
            self._items.append(item)
            self.received += 1
            self._cond.notify()
        wake = self.on_arrival
        if wake is not None:
            wake()             # e.g. wake a loop that takes the sample with recv(0)

    def recv_raw(self, timeout_s):
        """The next (key, payload bytes), or None after ``timeout_s`` seconds."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not self._items:
                if self._closed:
                    raise BusError(f"subscriber on {self.key} is closed")
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(remaining)
            return self._items.popleft()

    def recv(self, timeout_s):
        """The next decodable message as Received(key, message), or None after ``timeout_s`` s.

        Undecodable samples are skipped and counted in ``rejected`` (with the
        reason in ``last_error``), so garbage on the bus cannot stop a daemon.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            item = self.recv_raw(max(0.0, deadline - time.monotonic()))
            if item is None:
                return None
            try:
                return Received(item[0], decode(item[1]))
            except DecodeError as err:
                self.rejected += 1
                self.last_error = f"{item[0]}: {err}"

    def pending(self):
        with self._cond:
            return len(self._items)

    def close(self):
        if self._sub is not None:
            self._sub.undeclare()
            self._sub = None
            self.bus._forget(self)
        with self._cond:
            self._closed = True
            self._cond.notify_all()


class Bus:
    """One zenoh session for one Flotilla process (a context manager)."""

    def __init__(self, config=None, site="local", clock=time.monotonic):
        self.config = config if config is not None else BusConfig()
        self.site = keys.check_name(site, "site")
        self.clock = clock
        self._session = None
        self._entities = []

    @classmethod
    def for_mission(cls, mission, clock=time.monotonic):
        """A Bus (not yet open) for ``mission.bus`` on ``mission.site``; MissionError if bad."""
        try:
            site = keys.check_name(mission.site, "site")
        except BusError as err:
            raise MissionError(mission.source, 0, "site", str(err)) from None
        return cls(bus_config_from_mission(mission), site=site, clock=clock)

    # -- lifecycle
    def open(self):
        if self._session is not None:
            return self
        try:
            self._session = zenoh.open(self.config.to_zenoh())
        except zenoh.ZError as err:
            raise BusError(f"cannot open zenoh session ({self.config.mode}, "
                           f"listen {list(self.config.listen)}, connect {list(self.config.connect)}): "
                           f"{zenoh_message(err)}") from None
        return self

    def close(self):
        """Undeclare everything (newest first) and close the session; safe to call twice."""
        while self._entities:
            self._entities[-1].close()
        if self._session is not None:
            self._session.close()
            self._session = None

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()

    @property
    def session(self):
        if self._session is None:
            raise BusError("bus is not open")
        return self._session

    def _forget(self, entity):
        if entity in self._entities:
            self._entities.remove(entity)

    # -- declarations
    def publisher(self, key, *, drop_when_congested=False, express=True):
        """A Publisher on ``key``.

        ``drop_when_congested``: drop rather than block when the link is
        saturated (right for poses, wrong for commands). ``express``: send at
        once instead of batching (lower latency for small messages).
        """
        cc = zenoh.CongestionControl.DROP if drop_when_congested else zenoh.CongestionControl.BLOCK
        pub = Publisher(self, key, self.session.declare_publisher(
            key, congestion_control=cc, express=express))
        self._entities.append(pub)
        return pub

    def subscriber(self, key, *, capacity=DEFAULT_CAPACITY):
        """A Subscriber on ``key`` (may contain ``*``), keeping at most ``capacity`` samples."""
        sub = Subscriber(self, key, capacity)
        sub._sub = self.session.declare_subscriber(key, sub._on_sample)
        self._entities.append(sub)
        return sub

    # -- liveliness
    def announce(self, node):
        """Declare this process alive as ``node`` (``flotilla/<site>/alive/<node>``) until close."""
        token = _Token(self, self.session.liveliness().declare_token(keys.alive(self.site, node)))
        self._entities.append(token)
        return token

    def alive(self, timeout_s=0.5):
        """Names of the nodes currently alive on this site."""
        names = []
        for reply in self.session.liveliness().get(keys.alive_all(self.site), timeout=timeout_s):
            if reply.ok is not None:
                names.append(str(reply.ok.key_expr).rsplit("/", 1)[-1])
        return sorted(set(names))

    def wait_alive(self, node, timeout_s, poll_s=0.05):
        """Block until ``node`` has announced itself; BusTimeout after ``timeout_s`` seconds."""
        key = keys.alive(self.site, node)
        deadline = self.clock() + timeout_s
        while True:
            for reply in self.session.liveliness().get(key, timeout=max(poll_s, 0.05)):
                if reply.ok is not None:
                    return
            if self.clock() >= deadline:
                raise BusTimeout(f"node {node!r} not alive on site {self.site!r} "
                                 f"within {timeout_s:g} s")
            time.sleep(poll_s)


class _Token:
    def __init__(self, bus, token):
        self.bus = bus
        self._token = token

    def close(self):
        if self._token is not None:
            self._token.undeclare()
            self._token = None
            self.bus._forget(self)


def free_loopback_endpoint():
    """``tcp/127.0.0.1:PORT`` with a port that was free a moment ago (for tests and benches).

    Pair it with :func:`open_listening`, which retries when the port was
    taken in between.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def open_listening(site, attempts=5, clock=time.monotonic):
    """An open peer Bus listening on a fresh loopback port (``bus.config.listen[0]``)."""
    last = None
    for _ in range(attempts):
        cfg = BusConfig.from_section({"mode": "peer", "listen": [free_loopback_endpoint()]})
        try:
            return Bus(cfg, site=site, clock=clock).open()
        except BusError as err:
            last = err
    raise BusError(f"no free loopback port after {attempts} attempts: {last}")
