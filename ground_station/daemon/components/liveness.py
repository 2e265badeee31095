"""Who is there: each component's heartbeat and liveliness token, and its view of the others.

Two signals, because they catch different failures (measured in docs/daemon.md):

* the **liveliness token** ``alive/<node>`` goes when its process closes it,
  dies (its TCP link resets) or stops answering for the transport lease
  (``drivers.bus.config.LEASE_MS``, 1 s): zenoh then closes the link;
* the **heartbeat** ``heartbeat/<node>`` every ``HEARTBEAT_S`` (0.1 s): a
  peer whose heartbeats stop for ``SILENT_S`` (0.5 s) is lost, whatever its
  link says. A frozen process (SIGSTOP, a livelocked loop) keeps its TCP
  link open; only the lease or the missing heartbeats tell.

A peer is **alive** from its first heartbeat until a token loss or
``SILENT_S`` without one, **lost** then, and alive again at its next
heartbeat. Times are the receiver's clock (hosts' clocks differ).

What each component does about a lost peer is its own rule (docs/daemon.md,
"Processes"): the allocation stops issuing switches while the radio bridge
or the mocap bridge is lost; the radio bridge holds every boat once the
allocation has been lost ``ALLOCATION_GRACE_S`` and sends each boat back to
its last task when it returns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.bus import keys as K
from drivers.bus.messages import Heartbeat

HEARTBEAT_S = 0.1
SILENT_S = 0.5


@dataclass
class Peer:
    node: str
    heard_s: float = -math.inf       # receiver's clock at its last heartbeat (kept when lost)
    ready: bool = False              # its last heartbeat's readiness
    alive: bool = False
    lost_s: float | None = None      # when it was last found lost
    why: str = ""


@dataclass(frozen=True)
class PeerChange:
    node: str
    alive: bool
    t_s: float
    why: str                 # "heartbeat", "silent", "token"


class Presence:
    """This component's heartbeat and token on ``bus``, and the peers it ``watch``es."""

    def __init__(self, bus, node, watch=(), heartbeat_s=HEARTBEAT_S, silent_s=SILENT_S):
        self.node = K.check_name(node, "node")
        self.heartbeat_s, self.silent_s = float(heartbeat_s), float(silent_s)
        self._pub = bus.publisher(K.heartbeat(bus.site, node))
        self._token = bus.announce(node)
        self.peers = {n: Peer(n) for n in watch}
        self._hb = bus.subscriber(K.heartbeat_all(bus.site)) if watch else None
        self._alive = bus.watch_alive() if watch else None
        self._seq = 0
        self._next_s = -math.inf
        self._ready = False
        self._last_step_s = None

    def step(self, now, ready=False):
        """Heartbeat if due (or readiness changed); returns the peers' changes since the last call.

        After a gap of its own longer than ``silent_s`` (this component did not run: a
        stopped process, or in one process the whole loop held up) a peer is judged silent
        only from now: it could not have been heard meanwhile."""
        stalled = self._last_step_s is not None and now - self._last_step_s > self.silent_s
        self._last_step_s = now
        if now + 1e-9 >= self._next_s or ready != self._ready:
            self.beat(now, ready)
        if self._hb is None:
            return []
        if stalled:
            for p in self.peers.values():
                if p.alive:
                    p.heard_s = max(p.heard_s, now)
        changes = []
        for key, msg in self._hb.drain():
            p = self.peers.get(key.rsplit("/", 1)[-1])
            if p is None or not isinstance(msg, Heartbeat):
                continue
            p.heard_s, p.ready = now, msg.ready
            if not p.alive:
                p.alive, p.why = True, "heartbeat"
                changes.append(PeerChange(p.node, True, now, "heartbeat"))
        for node, up in self._alive.drain():
            p = self.peers.get(node)
            if p is not None and not up and p.alive:
                self._lose(p, now, "token", changes)
        for p in self.peers.values():
            if p.alive and now - p.heard_s > self.silent_s:
                self._lose(p, now, "silent", changes)
        return changes

    def _lose(self, p, now, why, changes):
        p.alive, p.lost_s, p.why, p.ready = False, now, why, False
        changes.append(PeerChange(p.node, False, now, why))

    def beat(self, now, ready=False):
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        self._ready = bool(ready)
        self._pub.put(Heartbeat(float(now), self._seq, self._ready))
        self._next_s = now + self.heartbeat_s

    def alive(self, node):
        return self.peers[node].alive

    def close(self):
        if self._token is not None:
            self._token.close()
            self._token = None
