"""One shared half-duplex 802.15.4 channel: who is on the air when, and what that cost.

Every node hears every other (a tank is a few metres across): a
transmission is a collision at every receiver if any other transmission
overlaps it in time (no capture effect), and a node cannot receive while it
transmits. Clear channel assessment (energy detection) sees the channel busy
when any transmission overlaps the 128 us CCA window; a node still in its
192 us CCA-to-TX turnaround radiates nothing, so a second node whose CCA
falls there sees the channel clear and collides with it.
"""

from __future__ import annotations

from collections import deque

KEEP_US = 20_000          # transmissions kept for overlap checks (longest frame 4.3 ms)


class Transmission:
    __slots__ = ("start", "end", "sender", "kind", "frame", "overlapped")

    def __init__(self, start, end, sender, kind, frame):
        self.start, self.end, self.sender, self.kind, self.frame = start, end, sender, kind, frame
        self.overlapped = False


class Channel:
    """Transmissions on one channel number (11..26) and its busy-time accounting."""

    def __init__(self, number: int):
        self.number = int(number)
        self.nodes: list = []              # modules on this channel, in address order
        self._recent: deque[Transmission] = deque()
        self._union_end = 0.0
        self.busy_us = {"data_unicast": 0.0, "data_broadcast": 0.0, "ack": 0.0}
        self.busy_union_us = 0.0           # time with energy on the air, overlaps once
        self.counts = {"frames": 0, "acks": 0, "collided": 0, "acks_collided": 0}

    def attach(self, node):
        self.nodes.append(node)
        self.nodes.sort(key=lambda m: m.address64)

    def start(self, t_us, duration_us, sender, kind, frame=None) -> Transmission:
        tx = Transmission(float(t_us), float(t_us) + duration_us, sender, kind, frame)
        while self._recent and self._recent[0].end < t_us - KEEP_US:
            self._recent.popleft()
        for other in self._recent:
            if other.end > tx.start:
                other.overlapped = True
                tx.overlapped = True
        self._recent.append(tx)
        self.busy_us[kind] += duration_us
        self.busy_union_us += max(0.0, tx.end - max(tx.start, self._union_end))
        self._union_end = max(self._union_end, tx.end)
        if kind == "ack":
            self.counts["acks"] += 1
        else:
            self.counts["frames"] += 1
        return tx

    def end(self, tx: Transmission):
        """Count a finished transmission's collision (call at its end)."""
        if tx.overlapped:
            self.counts["acks_collided" if tx.kind == "ack" else "collided"] += 1

    def busy(self, t0, t1) -> bool:
        """Energy on the channel at any time in ``[t0, t1)``."""
        return any(tx.start < t1 and tx.end > t0 for tx in reversed(self._recent))

    def transmitting(self, node, t0, t1) -> bool:
        """``node`` had its own transmitter on at some time in ``[t0, t1]``."""
        return any(tx.sender is node and tx.start <= t1 and tx.end >= t0
                   for tx in reversed(self._recent))

    def stats(self, now_us: float) -> dict:
        span = max(now_us, 1.0)
        return {"channel": self.number, "busy_us": dict(self.busy_us),
                "busy_union_us": self.busy_union_us, "occupancy": self.busy_union_us / span,
                **self.counts}
