"""The garbage collector on the wall-clock loops: between passes, never inside one.

CPython collects when allocations pass a threshold, wherever that happens;
in the daemon that can be the middle of the pass that relays a mocap frame,
between the NatNet datagram and the serial write. A young-generation
collection costs about 0.1 ms there and a generation-1 collection 1.2-1.9 ms
of CPU (measured in the hardware path, `bench/daemon_latency.py`: one every
10 s or so), the whole 2 ms budget of the relay.

:class:`PassCollector` takes the collector off while a loop runs and
collects at the end of each pass instead, by the collector's own rule (the
thresholds of ``gc.get_threshold()``: when generation 0's count is over the
first, the oldest generation whose count of younger collections is over its
threshold; CPython's extra condition for the oldest, a quarter of the
long-lived objects new, is left out), so the same collections happen,
after the write. It also freezes what exists
when the loop starts (``gc.freeze()``: the mission, the dialect's 1.8 MB of
classes, numpy and scipy), so the rare full collections do not scan them.
Threads other than the loop's allocate little (zenoh's callbacks, the
status drawing); their garbage is collected at the loop's next pass.
"""

from __future__ import annotations

import gc


class PassCollector:
    """``with PassCollector() as gcp: ... gcp.after_pass() ...``; ``collections`` counts
    the collections run per generation."""

    def __init__(self, freeze=True):
        self.freeze = bool(freeze)
        self.collections = [0, 0, 0]
        self._was_enabled = None

    def __enter__(self):
        self._was_enabled = gc.isenabled()
        if self.freeze:
            gc.freeze()
        gc.disable()
        return self

    def due(self):
        """The generation the collector would collect now (None: none yet)."""
        c0, c1, c2 = gc.get_count()
        t0, t1, t2 = gc.get_threshold()
        if t0 <= 0 or c0 <= t0:
            return None
        if c2 > t2:
            return 2
        return 1 if c1 > t1 else 0

    def after_pass(self):
        """A pass ended: collect what the collector would have collected during it."""
        gen = self.due()
        if gen is not None:
            gc.collect(gen)
            self.collections[gen] += 1
        return gen

    def __exit__(self, *exc):
        if self._was_enabled:
            gc.enable()
        if self.freeze:
            gc.unfreeze()


__all__ = ["PassCollector"]
