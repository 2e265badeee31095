"""Faults on the radio links: random and bursty loss, corruption, extra latency, link down.

Every fault has a window in simulated time (``start_us`` .. ``end_us``) and a
node (a module's name or 64-bit address; None: every link). A fault on a
node acts on every frame to or from it. Kinds (the fault-script names of
:mod:`hil_tests.faults`):

* ``loss``: each frame on the link is lost with probability ``p``;
* ``burst_loss``: Gilbert's two-state channel per directed link, stepped once
  per frame: good -> bad with ``p_enter``, bad -> good with ``p_leave``; a
  frame is lost in the bad state (mean burst ``1 / p_leave`` frames, loss
  fraction ``p_enter / (p_enter + p_leave)``);
* ``corrupt``: a bit flips with probability ``p`` per frame; the FCS catches
  it, so on the air it is a loss (counted apart);
* ``air_latency``: ``latency_s`` more before the receiver hands the frame to
  its host (the channel timing is unchanged);
* ``link_down``: nothing gets through;
* ``uart_corrupt``: noise on the node's UART lines, not on the air: each byte
  between the module and its host (both ways) is replaced by another value
  with probability ``p`` (an XOR with a uniform non-zero byte). Nothing on the
  line checks it: the receiving parser (the module's API frame checksum, the
  host's XBee decoder, MAVLink's CRC and signature) must drop what it breaks
  and find the next frame. A window of a few hundred milliseconds is a burst.

All draws come from the air's seeded generator, in event order.
"""

from __future__ import annotations

import math

KINDS = ("loss", "burst_loss", "corrupt", "air_latency", "link_down", "uart_corrupt")
_PARAMS = {"loss": ("p",), "burst_loss": ("p_enter", "p_leave"), "corrupt": ("p",),
           "air_latency": ("latency_s",), "link_down": (), "uart_corrupt": ("p",)}


class AirFaultError(ValueError):
    pass


class LinkFault:
    def __init__(self, kind, node=None, start_s=0.0, end_s=math.inf, **params):
        if kind not in KINDS:
            raise AirFaultError(f"air fault: unknown kind {kind!r}; known: {', '.join(KINDS)}")
        need = set(_PARAMS[kind])
        if set(params) != need:
            raise AirFaultError(f"air fault {kind}: parameters {sorted(params)} "
                                f"(needs {sorted(need)})")
        for key, value in params.items():
            value = float(value)
            if key != "latency_s" and not 0.0 <= value <= 1.0:
                raise AirFaultError(f"air fault {kind}: {key}={value} outside 0..1")
            if key == "latency_s" and not 0.0 <= value < math.inf:
                raise AirFaultError(f"air fault {kind}: latency_s={value} must be >= 0")
        if not 0 <= start_s < end_s:
            raise AirFaultError(f"air fault {kind}: window {start_s}..{end_s} s is empty or negative")
        self.kind = kind
        self.node = node
        self.start_us = float(start_s) * 1e6
        self.end_us = float(end_s) * 1e6
        self.params = {k: float(v) for k, v in params.items()}
        self._bad: dict = {}          # Gilbert state per directed link

    def on_line(self, node, t_us) -> bool:
        """Whether this UART fault holds for ``node`` ((name, address64)) at ``t_us``."""
        return self.start_us <= t_us < self.end_us and (self.node is None or self.node in node)

    def applies(self, src, dst, t_us) -> bool:
        if not self.start_us <= t_us < self.end_us:
            return False
        return self.node is None or self.node in src or self.node in dst


class LinkFaults:
    """The faults of one air; ``verdict`` decides one frame on one directed link."""

    def __init__(self, rng):
        self.rng = rng
        self.faults: list[LinkFault] = []       # frame verdicts on the air
        self.uart: list[LinkFault] = []         # byte noise on the UART lines

    def add(self, fault: LinkFault):
        if self.rng is None and fault.kind in ("loss", "burst_loss", "corrupt", "uart_corrupt"):
            raise AirFaultError(f"air fault {fault.kind}: needs the air's seeded "
                                "numpy.random.Generator (Air(rng=...))")
        (self.uart if fault.kind == "uart_corrupt" else self.faults).append(fault)

    def garble(self, node, t_us, data):
        """``(data, n)``: ``data`` as it crosses ``node``'s UART at ``t_us`` with ``n`` bytes
        replaced (``node``: (name, address64)). One draw per byte while a fault holds."""
        p = 0.0
        for f in self.uart:
            if f.on_line(node, t_us):
                p = 1.0 - (1.0 - p) * (1.0 - f.params["p"])
        if p <= 0.0 or not data:
            return data, 0
        hit = self.rng.random(len(data)) < p
        n = int(hit.sum())
        if not n:
            return data, 0
        out = bytearray(data)
        for i, x in zip(hit.nonzero()[0].tolist(), self.rng.integers(1, 256, n).tolist()):
            out[i] ^= x
        return bytes(out), n

    def verdict(self, src, dst, t_us):
        """``(None | "down" | "lost" | "corrupted", extra_latency_us)``.

        ``src`` and ``dst`` are the names a fault may give: (name, address64).
        """
        out, latency = None, 0.0
        for f in self.faults:
            if not f.applies(src, dst, t_us):
                continue
            kind = f.kind
            if kind == "link_down":
                out = out or "down"
            elif kind == "loss":
                if self.rng.random() < f.params["p"]:
                    out = out or "lost"
            elif kind == "burst_loss":
                key = (src[1], dst[1])
                bad = f._bad.get(key, False)
                step = self.rng.random()
                bad = step >= f.params["p_leave"] if bad else step < f.params["p_enter"]
                f._bad[key] = bad
                if bad:
                    out = out or "lost"
            elif kind == "corrupt":
                if self.rng.random() < f.params["p"]:
                    out = out or "corrupted"
            elif kind == "air_latency":
                latency += f.params["latency_s"] * 1e6
        return out, latency
