"""The Zenoh bus with the lockstep bus's interface: components run on either unchanged.

A thin layer over :class:`drivers.bus.Bus` (docs/bus.md): ``publisher(key)``
``.put(msg)``, ``subscriber(expr).drain()`` (what arrived since the last call,
decoded on the caller's thread; undecodable samples skipped and counted),
``announce(node)`` (a liveliness token) and ``watch_alive().drain()``
(liveliness changes of the site's nodes: a token appears, or is gone because
its process closed it, died, or stopped answering for the transport lease,
``drivers.bus.config.LEASE_MS``). ``step()`` does nothing: zenoh delivers
on its own threads, a component takes what is there when it is stepped.
"""

from __future__ import annotations

import collections
import threading

import zenoh

from drivers.bus import Bus
from drivers.bus import keys as K


class _Subscriber:
    def __init__(self, sub):
        self._sub = sub
        self.key = sub.key

    def drain(self):
        out = []
        while True:
            got = self._sub.recv(0.0)
            if got is None:
                return out
            out.append((got.key, got.message))

    @property
    def on_data(self):
        return self._sub.on_arrival

    @on_data.setter
    def on_data(self, wake):
        """``wake()`` on a zenoh thread after each message arrives (the wall-clock loop's
        alarm, :class:`~ground_station.daemon.components.wake.Wake`); None: nothing."""
        self._sub.on_arrival = wake

    @property
    def rejected(self):
        return self._sub.rejected

    @property
    def dropped(self):
        return self._sub.dropped


class _AliveWatch:
    def __init__(self, session, site):
        self._items = collections.deque()
        self._lock = threading.Lock()
        self._sub = session.liveliness().declare_subscriber(K.alive_all(site), self._on_sample,
                                                            history=True)

    def _on_sample(self, sample):
        # a zenoh thread: record and return
        node = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            self._items.append((node, sample.kind == zenoh.SampleKind.PUT))

    def drain(self):
        with self._lock:
            out = list(self._items)
            self._items.clear()
        return out

    def close(self):
        if self._sub is not None:
            self._sub.undeclare()
            self._sub = None


class ZenohBus:
    """An open :class:`drivers.bus.Bus` behind the components' bus interface."""

    def __init__(self, bus):
        if not isinstance(bus, Bus):
            raise TypeError("ZenohBus wraps a drivers.bus.Bus")
        self.bus = bus.open()
        self.site = bus.site
        self._watches = []

    @classmethod
    def for_mission(cls, mission, config=None):
        bus = Bus(config, site=mission.site) if config is not None else Bus.for_mission(mission)
        return cls(bus)

    def publisher(self, key, drop_when_congested=False):
        return self.bus.publisher(key, drop_when_congested=drop_when_congested)

    def subscriber(self, key, capacity=4096):
        return _Subscriber(self.bus.subscriber(key, capacity=capacity))

    def announce(self, node):
        return self.bus.announce(node)

    def watch_alive(self):
        w = _AliveWatch(self.bus.session, self.site)
        self._watches.append(w)
        return w

    def step(self):
        """Nothing to do: zenoh delivers on its own threads."""

    def close(self):
        while self._watches:
            self._watches.pop().close()
        self.bus.close()
