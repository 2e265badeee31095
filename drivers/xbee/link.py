"""The radio-link seam: what the ground station and the HIL harness talk to.

``RadioLink`` is the one interface; implementations:

* ``"xbee"``: :class:`drivers.xbee.serial_link.XBeeSerialLink`, a real module
  on a serial port (pyserial), API mode 1 or 2.
* ``"virtual"``: :class:`drivers.xbee.virtual.VirtualRadioLink`, an in-process
  radio on a shared :class:`drivers.xbee.virtual.VirtualAir` (tests, HIL).

Open either with :func:`open_radio`::

    link = open_radio("xbee", port="/dev/ttyUSB0", baud=57600, api_mode=2,
                      module="xbee-802.15.4")
    air = VirtualAir()
    a = open_radio("virtual", air=air, address64=0x0013A20040000001)

Delivery reports: every ``send`` / ``broadcast`` with ``ack=True`` gets a
frame id 1..255 (wrapping); the module's TX status (0x89 / 0x8B) for it becomes
a :class:`DeliveryReport`, fetched with :meth:`RadioLink.delivery` (wait for
one id) or :meth:`RadioLink.deliveries` (drain all).  ``ack=False`` uses
frame id 0: the module sends no status.
"""

from __future__ import annotations

import abc
import threading
import time
from collections import OrderedDict, deque
from typing import NamedTuple

from drivers.errors import FlotillaError

from . import frames as fr

MODULES = ("xbee-802.15.4", "xbee-zigbee")

# Largest RF payload of one frame (bytes), no fragmentation, encryption off
# (Digi docs): 802.15.4 firmware 100 either way; Zigbee NP 84 unicast, 92
# broadcast. The link budget (drivers.mavlink.budget) reads the same table.
RF_PAYLOAD_LIMIT = {
    "xbee-802.15.4": {"unicast": 100, "broadcast": 100},
    "xbee-zigbee": {"unicast": 84, "broadcast": 92},
}

# Received frames kept when nobody reads them; the oldest are dropped first.
DEFAULT_RX_QUEUE = 1024
# Delivery reports kept (frame ids wrap at 255).
MAX_REPORTS = 255


class RadioError(FlotillaError):
    """A radio link problem the user can act on (port, module, payload)."""


class Received(NamedTuple):
    """One received RF packet. ``rssi_dbm`` is None when the frame type has none (0x90)."""

    source64: int
    payload: bytes
    rssi_dbm: int | None


class DeliveryReport(NamedTuple):
    """The module's verdict on one transmitted frame."""

    frame_id: int
    delivered: bool
    status: int          # 0x89 status or 0x8B delivery status
    status_text: str
    retries: int | None  # 0x8B only


def check_module(module: str) -> str:
    if module not in MODULES:
        raise RadioError(f"radio module: {module!r} is not one of {', '.join(MODULES)}")
    return module


def tx_frame_data(module: str, frame_id: int, dest64, payload: bytes) -> bytes:
    """The transmit request ``module`` takes: 0x00 TX64 (802.15.4) or 0x10 TX (Zigbee)."""
    if module == "xbee-802.15.4":
        return fr.tx64_request(frame_id, dest64, payload)
    return fr.tx_request(frame_id, dest64, payload)


def rx_frame_data(module: str, source64, payload: bytes, rssi_dbm: int = -40,
                  source16: int = fr.UNKNOWN16) -> bytes:
    """What ``module`` hands its host for a received packet: 0x80 RX64 (802.15.4,
    with RSSI in dBm) or 0x90 RX (Zigbee, with the 16-bit source)."""
    if module == "xbee-802.15.4":
        return fr.rx64_packet(source64, payload, rssi_dbm=rssi_dbm)
    return fr.rx_packet(source64, payload, source16=source16)


def tx_status_frame_data(module: str, frame_id: int, delivered: bool, broadcast: bool) -> bytes:
    """The TX status ``module`` reports for one transmission: 0x89 (802.15.4) or 0x8B
    (Zigbee; a failure as 2 retries and network ACK failure 0x21)."""
    if module == "xbee-802.15.4":
        return fr.tx_status_802(frame_id, 0 if delivered else 0x01)
    return fr.tx_status(frame_id, fr.UNKNOWN16 if broadcast else 0x0000,
                        retries=0 if delivered else 2, delivery=0 if delivered else 0x21)


def report_from_frame(frame) -> DeliveryReport | None:
    """DeliveryReport for a 0x89 / 0x8B frame object, None for other frames."""
    if isinstance(frame, fr.TxStatus802):
        return DeliveryReport(frame.frame_id, frame.delivered, frame.status, frame.status_text, None)
    if isinstance(frame, fr.TxStatus):
        return DeliveryReport(frame.frame_id, frame.delivered, frame.delivery,
                              frame.status_text, frame.retries)
    return None


class RadioLink(abc.ABC):
    """A radio reachable by 64-bit address; thread-safe."""

    module: str = "xbee-802.15.4"

    def __init__(self, clock=time.monotonic, rx_queue: int = DEFAULT_RX_QUEUE):
        self._clock = clock
        self._id_lock = threading.Lock()
        self._next_id = 1
        self._reports: OrderedDict[int, DeliveryReport] = OrderedDict()
        self._reports_cv = threading.Condition()
        self._rx: deque[Received] = deque()
        self._rx_limit = int(rx_queue)
        self._rx_cv = threading.Condition()
        self.rx_overflow = 0       # received packets dropped because nobody read them

    # -- to implement -----------------------------------------------------

    @abc.abstractmethod
    def _transmit(self, frame_id: int, dest64: int, payload: bytes) -> None:
        """Hand one packet to the radio (frame id 0: no delivery report)."""

    @abc.abstractmethod
    def _is_closed(self) -> bool:
        """True once close() ran (receive then stops waiting)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the radio; idempotent."""

    @property
    @abc.abstractmethod
    def address64(self) -> int | None:
        """This radio's own 64-bit address (None when not known)."""

    # -- shared -----------------------------------------------------------

    def receive(self, timeout_s: float = 0.0) -> Received | None:
        """Next received packet, waiting up to ``timeout_s`` seconds; None if none."""
        deadline = self._clock() + max(0.0, timeout_s)
        with self._rx_cv:
            while True:
                if self._rx:
                    return self._rx.popleft()
                self._raise_if_failed()
                left = deadline - self._clock()
                if left <= 0 or self._is_closed():
                    return None
                self._rx_cv.wait(min(left, 0.1))

    def _raise_if_failed(self) -> None:
        """Raise the RadioError that ended the link, if any (none by default)."""

    def _push_received(self, item: Received) -> None:
        """Queue one received packet; the oldest is dropped (and counted) when full."""
        with self._rx_cv:
            if len(self._rx) >= self._rx_limit:
                self._rx.popleft()
                self.rx_overflow += 1
            self._rx.append(item)
            self._rx_cv.notify_all()

    @property
    def max_payload(self) -> int:
        """Largest unicast payload in bytes (broadcasts may carry more on Zigbee)."""
        return RF_PAYLOAD_LIMIT[self.module]["unicast"]

    def send(self, dest64, payload: bytes, ack: bool = True) -> int:
        """Unicast ``payload`` to ``dest64``; returns the frame id (0 if ``ack=False``)."""
        return self._send(fr.address64(dest64), payload, ack)

    def broadcast(self, payload: bytes, ack: bool = False) -> int:
        """Broadcast ``payload`` to every radio in range; frame id as for send.

        Broadcasts are never acknowledged over the air; with ``ack=True`` the
        module still reports that it sent the frame.
        """
        return self._send(fr.BROADCAST64, payload, ack)

    def _send(self, dest64: int, payload, ack: bool) -> int:
        if not isinstance(payload, (bytes, bytearray, memoryview)):
            raise RadioError(f"payload: expected bytes, got {type(payload).__name__}")
        payload = bytes(payload)
        cast = "broadcast" if dest64 == fr.BROADCAST64 else "unicast"
        limit = RF_PAYLOAD_LIMIT[self.module][cast]
        if len(payload) > limit:
            raise RadioError(f"payload: {len(payload)} bytes exceeds the {limit}-byte "
                             f"limit of one {self.module} {cast} frame")
        frame_id = self._allocate_id() if ack else 0
        self._transmit(frame_id, dest64, payload)
        return frame_id

    def _allocate_id(self) -> int:
        with self._id_lock:
            frame_id = self._next_id
            self._next_id = frame_id % 255 + 1
        with self._reports_cv:
            self._reports.pop(frame_id, None)  # an old report for a reused id
        return frame_id

    def _record_report(self, report: DeliveryReport) -> None:
        with self._reports_cv:
            self._reports.pop(report.frame_id, None)
            self._reports[report.frame_id] = report
            while len(self._reports) > MAX_REPORTS:
                self._reports.popitem(last=False)
            self._reports_cv.notify_all()

    def delivery(self, frame_id: int, timeout_s: float = 0.0) -> DeliveryReport | None:
        """The delivery report for ``frame_id``, waiting up to ``timeout_s``; None if none yet."""
        deadline = self._clock() + max(0.0, timeout_s)
        with self._reports_cv:
            while True:
                report = self._reports.pop(frame_id, None)
                if report is not None:
                    return report
                left = deadline - self._clock()
                if left <= 0:
                    return None
                self._reports_cv.wait(min(left, 0.1))

    def deliveries(self) -> list[DeliveryReport]:
        """All delivery reports not yet fetched, oldest first."""
        with self._reports_cv:
            out = list(self._reports.values())
            self._reports.clear()
            return out

    def stats(self) -> dict:
        """Counters of what the link dropped (names stable; implementations add keys)."""
        return {"rx_overflow": self.rx_overflow}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def radio_kwargs(section: dict) -> dict:
    """``open_radio("xbee", **radio_kwargs(mission.radio))``: the serial-link keys of a
    mission's ``radio`` section (port, baud, api_mode, module)."""
    return {key: section[key] for key in ("port", "baud", "api_mode", "module") if key in section}


def open_radio(kind: str, **kw) -> RadioLink:
    """A RadioLink by name: ``"xbee"`` (serial module) or ``"virtual"`` (in-process)."""
    if kind == "xbee":
        from .serial_link import XBeeSerialLink
        return XBeeSerialLink(**kw)
    if kind == "virtual":
        from .virtual import VirtualRadioLink
        return VirtualRadioLink(**kw)
    raise RadioError(f"radio kind: {kind!r} is not one of xbee, virtual")
