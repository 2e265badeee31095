"""In-process virtual radios: a shared medium (VirtualAir) and RadioLinks on it.

The air delivers every packet at once; optional loss is drawn from a seeded
``numpy.random.Generator`` passed in (no hidden randomness).  Unicast to an
address nobody listens on, or a lost unicast, yields a failed delivery report
(802.15.4 status 0x01 "no ACK", Zigbee delivery 0x21 "network ACK failure"),
just as a real module reports it.  Broadcasts are never acknowledged: their
report always says sent.

The virtual XBee module on a pseudo-terminal
(:mod:`drivers.xbee.virtual_module`) attaches to the same air, so a real
:class:`~drivers.xbee.serial_link.XBeeSerialLink` (or the onboard code) on a
pty can talk to in-process virtual radios.
"""

from __future__ import annotations

import threading
import time

from . import frames as fr
from .link import (DEFAULT_RX_QUEUE, RadioError, RadioLink, Received, check_module,
                   report_from_frame, tx_status_frame_data)

DEFAULT_RSSI_DBM = -40


class VirtualAir:
    """The shared radio medium: nodes by 64-bit address."""

    def __init__(self, rng=None, loss: float = 0.0, rssi_dbm: int = DEFAULT_RSSI_DBM):
        if not 0.0 <= loss <= 1.0:
            raise RadioError(f"virtual air loss: {loss} outside 0..1")
        if loss > 0.0 and rng is None:
            raise RadioError("virtual air loss > 0 needs a seeded numpy.random.Generator (rng=)")
        self._rng = rng
        self.loss = float(loss)
        self.rssi_dbm = int(rssi_dbm)
        self._nodes: dict[int, object] = {}
        self._lock = threading.RLock()
        self.sent = 0
        self.lost = 0

    def attach(self, address64: int, deliver) -> None:
        """Listen at ``address64``; ``deliver(source64, payload, rssi_dbm)`` is called per packet."""
        address64 = fr.address64(address64)
        if address64 == fr.BROADCAST64:
            raise RadioError("virtual radio address: 000000000000FFFF is the broadcast address")
        with self._lock:
            if address64 in self._nodes:
                raise RadioError(f"virtual radio address {fr.format64(address64)} already in use")
            self._nodes[address64] = deliver

    def detach(self, address64: int) -> None:
        with self._lock:
            self._nodes.pop(address64, None)

    def addresses(self) -> list[int]:
        with self._lock:
            return sorted(self._nodes)

    def _lost(self) -> bool:
        return self.loss > 0.0 and float(self._rng.random()) < self.loss

    def transmit(self, source64: int, dest64: int, payload: bytes) -> bool:
        """Deliver one packet; True when a unicast was acknowledged (broadcast: True)."""
        with self._lock:
            self.sent += 1
            if dest64 == fr.BROADCAST64:
                targets = [(a, d) for a, d in self._nodes.items() if a != source64]
            else:
                deliver = self._nodes.get(dest64)
                targets = [] if deliver is None or dest64 == source64 else [(dest64, deliver)]
            heard = []
            for addr, deliver in targets:
                if self._lost():
                    self.lost += 1
                else:
                    heard.append(deliver)
        for deliver in heard:
            deliver(source64, bytes(payload), self.rssi_dbm)
        return dest64 == fr.BROADCAST64 or bool(heard)


class VirtualRadioLink(RadioLink):
    """A RadioLink on a VirtualAir at ``address64``."""

    def __init__(self, air: VirtualAir, address64, module: str = "xbee-802.15.4",
                 rx_queue: int = DEFAULT_RX_QUEUE, clock=time.monotonic):
        super().__init__(clock=clock, rx_queue=rx_queue)
        if not isinstance(air, VirtualAir):
            raise RadioError("virtual radio: air= must be a VirtualAir")
        self.module = check_module(module)
        self.air = air
        self._address64 = fr.address64(address64)
        self._closed = False
        air.attach(self._address64, self._deliver)

    @property
    def address64(self) -> int:
        return self._address64

    def _deliver(self, source64, payload, rssi_dbm):
        self._push_received(Received(source64, payload,
                                     rssi_dbm if self.module == "xbee-802.15.4" else None))

    def _transmit(self, frame_id, dest64, payload):
        if self._closed:
            raise RadioError(f"virtual radio {fr.format64(self._address64)}: link is closed")
        delivered = self.air.transmit(self._address64, dest64, payload)
        if frame_id:
            frame = fr.parse_frame_data(tx_status_frame_data(self.module, frame_id, delivered,
                                                             dest64 == fr.BROADCAST64))
            self._record_report(report_from_frame(frame))

    def _is_closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.air.detach(self._address64)
        with self._rx_cv:
            self._rx_cv.notify_all()


def virtual_pair(address_a=0x0013A20040000001, address_b=0x0013A20040000002,
                 module: str = "xbee-802.15.4", air: VirtualAir | None = None):
    """Two VirtualRadioLinks on one (new or given) air: ``(a, b, air)``."""
    air = air if air is not None else VirtualAir()
    a = VirtualRadioLink(air, address_a, module=module)
    b = VirtualRadioLink(air, address_b, module=module)
    return a, b, air
