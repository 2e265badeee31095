"""The lockstep air: every virtual XBee, their UART lines and the shared channel, on one clock.

::

    air = Air(rng=np.random.default_rng(seed), channel=12, loss=0.0)
    gs = air.add_module(0x0013A20040A1B2C0, name="station")
    boat = air.add_module(0x0013A20040A1B2C1, name="boat1", host_baud=58824)
    gs.host_write(t_us, frame_bytes)     # the host's UART TX at t_us
    air.advance(t_us + 10_000)           # run lines, modules and channel up to then
    data = boat.host_read(t_us + 10_000) # what reached the host's RX by then

Simulated time is in integer microseconds at the interface (floats inside,
UART bit times are not whole microseconds). Nothing sleeps; events run in
time order, ties in the order they were scheduled, and every random draw
(CSMA backoff, XBee retry jitter, faults) comes from the one generator
passed in, so a seed gives a bit-identical run. A write may not go back
before the air's current time.
"""

from __future__ import annotations

import heapq
import math

from drivers.xbee import airtime as A
from drivers.xbee import frames as fr
from drivers.xbee.module_core import TX_OPTION_BROADCAST_PAN, ModuleCore

from .channel import Channel
from .faults import LinkFault, LinkFaults
from .module import Heard, LockstepModule


class AirError(ValueError):
    """Misuse of the lockstep air (one clear line)."""


class Air:
    """One medium; modules on the same CH share a :class:`Channel`, others hear nothing of them."""

    def __init__(self, rng=None, channel: int = 0x0C, loss: float = 0.0, burst_loss=None,
                 corrupt: float = 0.0, latency_s: float = 0.0, link_down=(), record=None):
        if not 0x0B <= int(channel) <= 0x1A:
            raise AirError(f"air channel: {channel} is not an 802.15.4 2.4 GHz channel 11..26")
        self.rng = rng
        self.default_channel = int(channel)
        self.now_us = 0.0
        self._heap: list = []
        self._seq = 0
        self._channels: dict[int, Channel] = {}
        self.modules: list[LockstepModule] = []
        self._by_address: dict[int, LockstepModule] = {}
        self.faults = LinkFaults(rng)
        self._record_fn = record
        if loss:
            self.add_fault("loss", p=loss)
        if burst_loss:
            p_enter, p_leave = burst_loss
            self.add_fault("burst_loss", p_enter=p_enter, p_leave=p_leave)
        if corrupt:
            self.add_fault("corrupt", p=corrupt)
        if latency_s:
            self.add_fault("air_latency", latency_s=latency_s)
        for start_s, end_s in link_down:
            self.add_fault("link_down", start_s=start_s, end_s=end_s)

    # -- building ---------------------------------------------------------

    def add_module(self, address64, module: str = "xbee-802.15.4", api_mode: int = 2,
                   baud: int = 57600, my16: int = 0xFFFE, pan_id: int = 0x3332,
                   channel: int | None = None, rr: int = 0, mm: int = 2, rn: int = 0,
                   host_baud: float | None = None, name: str | None = None,
                   node_id: str = "FLOTILLA", dest64: int = fr.BROADCAST64,
                   rssi_dbm: int = -40, spoofing: bool = False, **core_kw) -> LockstepModule:
        """A module at ``address64``; ``host_baud`` is the host's real UART rate (default ``baud``).

        ``spoofing``: a transmitter that forges ``address64`` as its source (an
        attacker's radio with another node's address: a real XBee's is burned in,
        an SDR's is not). It may share an address already on the air, and frames
        sent to that address still go to the real owner only."""
        channel = self.default_channel if channel is None else int(channel)
        if not 0x0B <= channel <= 0x1A:
            raise AirError(f"module {name or address64}: CH={channel} is not a channel 11..26 (0x0B..0x1A)")
        core = ModuleCore(address64, module=module, api_mode=api_mode, baud=baud, my16=my16,
                          pan_id=pan_id, channel=channel, rr=rr, mm=mm, rn=rn, node_id=node_id,
                          dest64=dest64, **core_kw)
        if (core.address64 in self._by_address and not spoofing) or core.address64 == fr.BROADCAST64:
            raise AirError(f"module address {fr.format64(core.address64)} is "
                           + ("the broadcast address" if core.address64 == fr.BROADCAST64 else "already on the air"))
        name = name or fr.format64(core.address64)
        if any(m.name == name for m in self.modules):
            raise AirError(f"module name {name!r} is already on the air")
        ch = self._channels.setdefault(channel, Channel(channel))
        m = LockstepModule(self, ch, core, host_baud if host_baud is not None else baud, name, rssi_dbm)
        ch.attach(m)
        self.modules.append(m)
        m.spoofing = bool(spoofing)
        if not spoofing:
            self._by_address[core.address64] = m
        return m

    def add_fault(self, kind, node=None, start_s=0.0, end_s=math.inf, **params):
        """A link fault (see :mod:`hil_tests.air.faults`); ``node``: a module name or address."""
        if node is not None and not isinstance(node, str):
            node = fr.address64(node)
        self.faults.add(LinkFault(kind, node, start_s, end_s, **params))

    def module(self, key) -> LockstepModule:
        for m in self.modules:
            if m.name == key or (not isinstance(key, str) and m.address64 == key):
                return m
        raise AirError(f"no module {key!r} on the air")

    # -- running ----------------------------------------------------------

    def _check_write(self, t_us, m):
        if t_us < self.now_us:
            raise AirError(f"{m.name}: host_write at {t_us} us is before the air's time "
                           f"{self.now_us:.0f} us (time runs forward)")

    def _at(self, t, fn, *args):
        if t < self.now_us:
            t = self.now_us
        self._seq += 1
        heapq.heappush(self._heap, (t, self._seq, fn, args))

    def advance(self, t_us) -> None:
        """Run every event up to and including ``t_us``."""
        if t_us < self.now_us:
            raise AirError(f"air.advance({t_us}) is before the air's time {self.now_us:.0f} us")
        for m in self.modules:
            if not m.to_module.exact:
                m._schedule_uart(t_us)
        heap = self._heap
        while heap and heap[0][0] <= t_us:
            t, _, fn, args = heapq.heappop(heap)
            self.now_us = t
            fn(t, *args)
        self.now_us = float(t_us)

    # -- delivery ----------------------------------------------------------

    def _deliver(self, sender, j, tx):
        """The frame ``tx`` of ``sender`` ended: every other node on its channel decides."""
        t = tx.end
        nodes = tx.sender.channel.nodes
        if tx.overlapped:
            for r in nodes:
                if r is not sender:
                    r.mac["collided_rx"] += 1
            return
        src = (sender.name, sender.address64)
        faults = self.faults if self.faults.faults else None
        heard = Heard(sender)
        job = j.job
        if (faults is None and not job.broadcast and job.dest64 is not None
                and job.dest16 != fr.BROADCAST16):
            # a unicast without faults: only the module at dest64 may take it; every other
            # one on the PAN counts it "not for me" (what LockstepModule._receive does)
            dest64, pan_id, pan_bytes = job.dest64, heard.pan_id, heard.pan_bytes
            any_pan = job.options & TX_OPTION_BROADCAST_PAN
            for r in nodes:
                if r is sender:
                    continue
                core = r.core
                if core.address64 != dest64:
                    if any_pan or core.settings["ID"] == pan_bytes or core.pan_id == pan_id:
                        r.mac["not_for_me"] += 1
                    continue
                if r._receive(t, sender, j, None, 0.0, heard):
                    self._at(t + A.TURNAROUND_US, self._ack_start, r, sender, j, tx)
            return
        for r in nodes:
            if r is sender:
                continue
            if faults is None:
                verdict, latency = None, 0.0          # what verdict() says with no faults
            else:
                verdict, latency = faults.verdict(src, (r.name, r.address64), t)
            if r._receive(t, sender, j, verdict, latency, heard):
                self._at(t + A.TURNAROUND_US, self._ack_start, r, sender, j, tx)

    def _ack_start(self, t, receiver, sender, j, data_tx):
        ack = receiver.channel.start(t, A.ACK_US, receiver, "ack", None)
        self._at(ack.end, self._ack_end, receiver, sender, j, data_tx, ack)

    def _ack_end(self, t, receiver, sender, j, data_tx, ack):
        receiver.channel.end(ack)
        if ack.overlapped:
            return
        verdict, _ = self.faults.verdict((receiver.name, receiver.address64),
                                         (sender.name, sender.address64), t)
        if verdict is None:
            sender._ack_heard(t, j, data_tx)

    def _record(self, kind, t, **fields):
        if self._record_fn is not None:
            self._record_fn(kind, t, fields)

    # -- figures -----------------------------------------------------------

    def stats(self) -> dict:
        """Channel occupancy and counters, and every module's UART and MAC counters."""
        return {"now_us": self.now_us,
                "channels": {n: c.stats(self.now_us) for n, c in sorted(self._channels.items())},
                "modules": {m.name: m.stats() for m in self.modules}}
