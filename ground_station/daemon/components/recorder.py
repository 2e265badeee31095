"""The recorder: everything on the site's bus into the record, topic by key.

In: ``flotilla/<site>/**`` (every message of every component) and the
liveliness of the others. Out: the record (``/bus/<key after the site>``,
e.g. ``/bus/mocap``, ``/bus/cmd/boat1``, ``/bus/heartbeat/radio``, one
entry per message with its fields; ``/bus/peer`` when a component is lost
or back), written as MCAP when the process ends. In one process the
components share the record directly and need no recorder; across
processes this is the one file that holds what every component said.
"""

from __future__ import annotations

import dataclasses

from drivers.bus import keys as K

from .liveness import Presence

NODE = "recorder"
WATCH = ("mocap", "radio", "allocation")


def message_fields(msg):
    """A bus message as plain fields (poses as lists, counters as a mapping)."""
    out = {f.name: getattr(msg, f.name) for f in dataclasses.fields(msg)}
    if "poses" in out:
        out["poses"] = [list(p) for p in out["poses"]]
    if "counters" in out:
        out["counters"] = [list(c) for c in out["counters"]]
    if "counts" in out:
        out["counts"] = list(out["counts"])
    return out


class BusRecorder:
    def __init__(self, bus, clock, record, node=NODE, watch=WATCH):
        self.clock = clock
        self.record = record
        self._prefix = f"{K.ROOT}/{bus.site}/"
        self.sub = bus.subscriber(K.all_keys(bus.site), capacity=65536)
        self.presence = Presence(bus, node, watch=watch)
        self.messages = 0

    def step(self):
        now = self.clock.monotonic()
        t_us = self.clock.now_us
        add, prefix = self.record.add, self._prefix
        for key, msg in self.sub.drain():
            add("/bus/" + key.removeprefix(prefix), t_us, type=type(msg).__name__,
                **message_fields(msg))
            self.messages += 1
        for ch in self.presence.step(now, ready=True):
            add("/bus/peer", t_us, peer=ch.node, alive=ch.alive, why=ch.why)

    def close(self):
        self.presence.close()
