"""The in-process bus: the components of one process, stepped on one clock.

What is published during a step is delivered at the start of the next
(:meth:`LockstepBus.step`), to every matching subscriber, in publish order:
a one-step hop, like a network's latency, and the same whatever order the
components are stepped in. No threads, no clock of its own; two runs with
the same inputs deliver the same messages at the same steps.

``wire=True`` encodes every message at ``put`` and decodes it at delivery,
as the Zenoh bus does (tests: a component that publishes something the wire
cannot carry fails here, not in the field). Off by default: in the 50-boat
HIL the mocap frames are the hot path and need not be copied.

Key expressions: chunks separated by ``/``; ``*`` matches one chunk, ``**``
any number (zenoh's rules, for the keys of ``drivers.bus.keys``).
"""

from __future__ import annotations

from drivers.bus import keys as K
from drivers.bus.messages import decode, encode


def key_matches(expr, key):
    """True when the key expression ``expr`` matches the concrete ``key``."""
    return _match(expr.split("/"), key.split("/"))


def _match(e, k):
    if not e:
        return not k
    if e[0] == "**":
        return any(_match(e[1:], k[i:]) for i in range(len(k) + 1))
    return bool(k) and (e[0] == "*" or e[0] == k[0]) and _match(e[1:], k[1:])


class _Publisher:
    __slots__ = ("bus", "key", "sent")

    def __init__(self, bus, key):
        self.bus, self.key, self.sent = bus, key, 0

    def put(self, message):
        self.bus._outbox.append((self.key, encode(message) if self.bus.wire else message))
        self.sent += 1


class _Subscriber:
    __slots__ = ("key", "_items", "received")

    def __init__(self, key):
        self.key, self._items, self.received = key, [], 0

    def drain(self):
        """Every ``(key, message)`` delivered since the last call, in order."""
        items, self._items = self._items, []
        return items


class _Token:
    def __init__(self, bus, node):
        self.bus, self.node = bus, node

    def close(self):
        if self.node in self.bus._alive:
            self.bus._alive.discard(self.node)
            self.bus._alive_changes.append((self.node, False))
            self.node = None


class _AliveWatch:
    """Liveliness changes of the site's nodes: ``drain()`` -> [(node, alive)]."""

    def __init__(self, bus):
        self._items = [(n, True) for n in sorted(bus._alive)]

    def drain(self):
        items, self._items = self._items, []
        return items


class LockstepBus:
    """See the module docstring."""

    def __init__(self, site, wire=False):
        self.site = K.check_name(site, "site")
        self.wire = bool(wire)
        self._outbox = []
        self._subs = []
        self._routes = {}            # key -> the subscribers matching it
        self._alive = set()
        self._alive_changes = []
        self._watches = []
        self.delivered = 0

    def publisher(self, key, **_options):
        return _Publisher(self, key)

    def subscriber(self, key, **_options):
        sub = _Subscriber(key)
        self._subs.append(sub)
        self._routes.clear()
        return sub

    def announce(self, node):
        node = K.check_name(node, "node")
        self._alive.add(node)
        self._alive_changes.append((node, True))
        return _Token(self, node)

    def watch_alive(self):
        w = _AliveWatch(self)
        self._watches.append(w)
        return w

    def step(self):
        """Deliver what was published since the last step."""
        out, self._outbox = self._outbox, []
        routes = self._routes
        for key, msg in out:
            subs = routes.get(key)
            if subs is None:
                subs = routes[key] = [s for s in self._subs if key_matches(s.key, key)]
            if self.wire:
                msg = decode(msg)
            for s in subs:
                s._items.append((key, msg))
                s.received += 1
            self.delivered += 1
        if self._alive_changes:
            changes, self._alive_changes = self._alive_changes, []
            for w in self._watches:
                w._items.extend(changes)

    def close(self):
        self._subs.clear()
        self._routes.clear()
