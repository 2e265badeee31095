"""A lockstep XBee module: two UART lines to its host, the module core, an 802.15.4 MAC.

Host -> module: the host's TX at ``host_baud`` sampled by the module's UART
at its BD rate (:class:`~hil_tests.air.uart.UartLine`); each API frame is
handled the moment its last byte is in (AT answers at once, TX requests
queued for the MAC). Module -> host: TX status and RX frames written at the
module's rate, sampled at the host's.

The MAC sends one frame at a time, unslotted CSMA-CA as IEEE 802.15.4-2006
with the module's RN as macMinBE (Digi default 0: the first CCA has no
random delay): backoff ``U{0 .. 2^BE - 1}`` x 320 us, CCA 128 us, busy ->
BE + 1 (max 5), up to 4 more backoffs, then CCA failure (status 0x02);
clear -> 192 us turnaround, then the frame. A unicast asks for a MAC ACK
(MM 0/2): the receiver answers 192 us after the frame, without CCA; no ACK
within 864 us -> up to 3 MAC retries, each with a fresh CSMA-CA; then XBee
retries (RR, with the Digi header: MM 0) after a random 0..48 ms, each
again with 3 MAC retries. TX status: 0x00 success, 0x01 no ACK (RR = 0),
0x21 (RR > 0 exhausted), 0x02 CCA failure, 0x74 payload too large.
Broadcasts go to 0xFFFF without ACK (RR > 0: RR + 2 copies), status 0x00.
"""

from __future__ import annotations

from collections import deque

from drivers.xbee import airtime as A
from drivers.xbee import frames as fr
from drivers.xbee.module_core import TX_OPTION_BROADCAST_PAN, TX_OPTION_NO_ACK, STATUS_TOO_LARGE, ModuleCore

from .uart import UartLine

DEFAULT_RSSI_DBM = -40


class _Job:
    __slots__ = ("job", "serial", "psdu", "ack", "copies", "sent", "mac_try", "app_try",
                 "nb", "be", "tx", "acked", "retries", "queued_us")

    def __init__(self, job, serial, psdu, ack, copies, queued_us):
        self.job, self.serial, self.psdu, self.ack, self.copies = job, serial, psdu, ack, copies
        self.sent = 0
        self.mac_try = 0
        self.app_try = 0
        self.nb = 0
        self.be = 0
        self.tx = None
        self.acked = False
        self.retries = 0
        self.queued_us = queued_us


class Heard:
    """The sender's side of one transmission, read once for all its receivers: PAN id,
    Digi header (MM 0/3), 16-bit source address (or None), and the host bytes
    (``ModuleCore.rx_to_host``, a pure function) per receiving configuration."""

    __slots__ = ("pan_id", "pan_bytes", "digi_header", "source16", "host_bytes")

    def __init__(self, sender):
        core = sender.core
        self.pan_id = core.pan_id
        self.pan_bytes = core.settings["ID"]     # equal bytes: equal PAN ids, read faster
        self.digi_header = core.mm in (0, 3)
        self.source16 = core.my16 if core.short_source else None
        self.host_bytes = {}


class LockstepModule:
    """One virtual XBee on a lockstep :class:`~hil_tests.air.air.Air` (made by ``air.add_module``)."""

    def __init__(self, air, channel, core: ModuleCore, host_baud: float, name: str,
                 rssi_dbm: int = DEFAULT_RSSI_DBM):
        self.air = air
        self.channel = channel
        self.core = core
        self.name = name
        self.address64 = core.address64
        self.rssi_dbm = int(rssi_dbm)
        self.host_baud = float(host_baud)
        self.to_module = UartLine(host_baud, core.baud, f"{name} host->module")
        self.to_host = UartLine(core.baud, host_baud, f"{name} module->host")
        self._queue: deque[_Job] = deque()
        self._current: _Job | None = None
        self._serial = 0
        self._seen: dict = {}                  # duplicate filter (Digi header): src -> serial
        self._transparent = bytearray()
        self._transparent_last = -1.0
        self.spoofing = False                  # forging another node's address (Air.add_module)
        self.mac = {"queued": 0, "sent": 0, "acked": 0, "mac_retries": 0, "app_retries": 0,
                    "no_ack": 0, "cca_failures": 0, "too_large": 0, "broadcasts": 0,
                    "received": 0, "lost": 0, "corrupted": 0, "down": 0, "duplicates": 0,
                    "not_for_me": 0, "collided_rx": 0, "max_queue": 0}
        self.uart_corrupted = {"to_module": 0, "to_host": 0}   # bytes hit by uart_corrupt

    # -- the host side ----------------------------------------------------

    def host_write(self, t_us, data: bytes) -> None:
        """Bytes the host puts on its UART TX at ``t_us`` (queued at the host's baud)."""
        self.air._check_write(t_us, self)
        self.to_module.write(float(t_us), bytes(data))
        self._schedule_uart(t_us)

    def host_read(self, t_us) -> bytes:
        """Bytes on the host's RX line fully arrived by ``t_us`` (advances the air to ``t_us``)."""
        if t_us > self.air.now_us:
            self.air.advance(t_us)
        line = self.to_host
        if line.exact and line._read - line._base >= len(line.data):
            return b""          # nothing unread: what decode() and read() would conclude
        line.decode(t_us)
        return line.read(t_us)

    def host_waiting(self, t_us) -> int:
        if t_us > self.air.now_us:
            self.air.advance(t_us)
        self.to_host.decode(t_us)
        return self.to_host.waiting(t_us)

    def serial(self):
        """A pyserial-like endpoint on this module's host lines at the air's current time."""
        from .serial_port import LockstepSerial
        return LockstepSerial(self)

    # -- UART -> core -----------------------------------------------------

    def _schedule_uart(self, horizon_us):
        start, end = self.to_module.decode(horizon_us)
        if end <= start:
            return
        line = self.to_module
        if self.core.api_mode in (1, 2):
            # one event per 0x7E-delimited piece: a frame completes at its last byte
            data = line.data
            base = line._base
            cut = start - base
            while True:
                j = data.find(fr.START, cut + 1, end - base)
                if j < 0:
                    self.air._at(line.arrival(end - 1), self._uart_in)
                    break
                self.air._at(line.arrival(base + j - 1), self._uart_in)
                cut = j
        else:
            self.air._at(line.arrival(end - 1), self._uart_in)

    def _uart_in(self, t):
        data = self.to_module.read(t)
        if not data:
            return
        if self.air.faults.uart:
            data, n = self.air.faults.garble((self.name, self.address64), t, data)
            self.uart_corrupted["to_module"] += n
        core = self.core
        if core.api_mode not in (1, 2):
            self._transparent += data
            self._transparent_last = t
            limit = core.rf_limit("unicast")
            while len(self._transparent) >= limit:
                self._submit(t, core.transparent_job(self._transparent[:limit]))
                del self._transparent[:limit]
            if self._transparent:
                char_us = 10e6 / core.baud
                self.air._at(t + max(core.ro, 1) * char_us, self._packetize, t)
            return
        for frame in core.feed(data):
            reply, job = core.handle(frame)
            if reply is not None:
                self._to_host(t, core.encode(reply))
            if job is not None:
                self._submit(t, job)
            if core.api_mode not in (1, 2):
                break

    def _packetize(self, t, stamp):
        if self._transparent and self._transparent_last == stamp:
            self._submit(t, self.core.transparent_job(bytes(self._transparent)))
            self._transparent.clear()

    def _to_host(self, t, data: bytes):
        if data:
            if self.air.faults.uart:
                data, n = self.air.faults.garble((self.name, self.address64), t, data)
                self.uart_corrupted["to_host"] += n
            self.to_host.write(t, data)

    # -- MAC ---------------------------------------------------------------

    def _submit(self, t, job):
        core = self.core
        if core.too_large(job):
            self.mac["too_large"] += 1
            self._to_host(t, core.encode(core.tx_status(job, STATUS_TOO_LARGE) or b""))
            return
        broadcast = job.broadcast
        dest16 = job.dest64 is None
        psdu = len(job.payload) + A.mac_overhead(core.module, broadcast, core.my16, dest16)
        ack = (not broadcast) and core.mac_acks and not (job.options & TX_OPTION_NO_ACK)
        copies = core.app_retries + 2 if (broadcast and core.app_retries > 0) else 1
        self._serial += 1
        self._queue.append(_Job(job, self._serial, psdu, ack, copies, t))
        self.mac["queued"] += 1
        self.mac["max_queue"] = max(self.mac["max_queue"], len(self._queue))
        if self._current is None:
            self._next(t)

    def _next(self, t):
        if not self._queue:
            self._current = None
            return
        self._current = j = self._queue.popleft()
        self._csma(t, j)

    def _csma(self, t, j):
        j.nb = 0
        j.be = self.core.rn
        self._backoff(t, j)

    def _backoff(self, t, j):
        slots = int(self.air.rng.integers(0, 2 ** j.be)) if j.be > 0 else 0
        self.air._at(t + slots * A.UNIT_BACKOFF_US + A.CCA_US, self._cca_done, j, t + slots * A.UNIT_BACKOFF_US)

    def _cca_done(self, t, j, t0):
        if self.channel.busy(t0, t):
            j.nb += 1
            j.be = min(j.be + 1, A.MAC_MAX_BE)
            if j.nb > A.MAC_MAX_CSMA_BACKOFFS:
                self.mac["cca_failures"] += 1
                self._finish(t, j, 0x02)
                return
            self._backoff(t, j)
            return
        self.air._at(t + A.TURNAROUND_US, self._tx_start, j)

    def _tx_start(self, t, j):
        kind = "data_broadcast" if j.job.broadcast else "data_unicast"
        j.tx = self.channel.start(t, A.frame_us(j.psdu), self, kind, j)
        j.acked = False
        self.mac["sent"] += 1
        self.air._at(j.tx.end, self._tx_end, j)

    def _tx_end(self, t, j):
        tx = j.tx
        self.channel.end(tx)
        self.air._deliver(self, j, tx)
        if j.ack:
            self.air._at(t + A.ACK_WAIT_US, self._ack_timeout, j, tx)
            return
        j.sent += 1
        if j.job.broadcast:
            self.mac["broadcasts"] += 1
        if j.sent < j.copies:
            self._csma(t, j)
        else:
            self._finish(t, j, 0x00)

    def _ack_heard(self, t, j, tx):
        if self._current is j and j.tx is tx and not j.acked:
            j.acked = True
            self.mac["acked"] += 1
            self._finish(t, j, 0x00)

    def _ack_timeout(self, t, j, tx):
        if self._current is not j or j.tx is not tx or j.acked:
            return
        if j.mac_try < A.MAC_MAX_FRAME_RETRIES:
            j.mac_try += 1
            j.retries += 1
            self.mac["mac_retries"] += 1
            self._csma(t, j)
            return
        if j.app_try < self.core.app_retries:
            j.app_try += 1
            j.mac_try = 0
            self.mac["app_retries"] += 1
            delay = int(self.air.rng.integers(0, A.XBEE_APP_RETRY_JITTER_US + 1))
            self.air._at(t + delay, self._csma, j)
            return
        self.mac["no_ack"] += 1
        self._finish(t, j, 0x21 if self.core.app_retries > 0 else 0x01)

    def _finish(self, t, j, status):
        frame = self.core.tx_status(j.job, status, j.retries)
        if frame is not None:
            self._to_host(t, self.core.encode(frame))
        self.air._record("tx_done", t, node=self.name, serial=j.serial, status=status,
                         retries=j.retries, latency_us=t - j.queued_us)
        self._next(t)

    # -- receiving -------------------------------------------------------

    def _receive(self, t, sender, j, verdict, latency_us, heard=None):
        """A frame from ``sender`` ended at ``t``; returns True when this module ACKs it.

        ``heard``: the sender's side of this frame (:class:`Heard`), shared by every
        receiver of one transmission (made here when not given)."""
        job = j.job
        core = self.core
        if heard is None:
            heard = Heard(sender)
        if (core.settings["ID"] != heard.pan_bytes and heard.pan_id != core.pan_id
                and not (job.options & TX_OPTION_BROADCAST_PAN)):
            return False
        # a broadcast (to 0xFFFF) is for every module: core.accepts(None, BROADCAST16)
        if not job.broadcast and (not core.accepts(job.dest64, job.dest16) or self.spoofing):
            self.mac["not_for_me"] += 1      # a spoofer hears broadcasts, and the owner's unicasts are the owner's
            return False
        if verdict is not None:
            self.mac[verdict] += 1
            return False
        ack = j.ack
        if heard.digi_header:                  # the Digi header filters duplicates
            if self._seen.get(sender.address64) == j.serial:
                self.mac["duplicates"] += 1
                return ack
            self._seen[sender.address64] = j.serial
        self.mac["received"] += 1
        # the host bytes depend on this module only through AP, the module type and RSSI
        # (AP as set, its bytes: the api_mode property's source, read without the call)
        key = (core.settings["AP"], core.module, self.rssi_dbm)
        data = heard.host_bytes.get(key)
        if data is None:
            data = heard.host_bytes[key] = core.rx_to_host(
                sender.address64, heard.source16, job.payload, self.rssi_dbm, job.broadcast)
        if latency_us > 0:
            self.air._at(t + latency_us, self._to_host, data)
        else:
            self._to_host(t, data)
        return ack

    # -- stats -----------------------------------------------------------

    def stats(self) -> dict:
        return {"name": self.name, "address64": fr.format64(self.address64),
                "uart": {"host_to_module": self.to_module.stats(),
                         "module_to_host": self.to_host.stats()},
                "uart_corrupted": dict(self.uart_corrupted),
                "mac": dict(self.mac)}
