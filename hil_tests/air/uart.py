"""One UART line, 8N1, modelled bit by bit: a transmitter at its baud, a receiver at its own.

The transmitter puts each byte on the line as 10 bits (start 0, 8 data bits
LSB first, stop 1) of ``1e6 / tx_baud`` microseconds, back to back while it
has bytes queued. The receiver runs a free-running 16x sampling clock of its
own bit time: it takes the first tick at which the line is low as the start
edge, then reads bit ``i`` (0 = start .. 9 = stop) as the majority of the
samples at ticks ``16 i + 7, 8, 9`` after that edge, the scheme of the
ATmega328P and of the usual 16x UARTs. A start bit read high is a false
start (ignored); a stop bit read low is a framing error. The byte is ready at
the stop bit's last sample.

So a baud mismatch shifts the sampling points by the accumulated error and
bytes are corrupted once a sample crosses into the neighbouring bit: the
Fio's 58,824 baud against an XBee's 57,600 (+2.1 %) is read exactly; a pair
4-5 % apart or 57,600 against 115,200 corrupts. A pair whose every sample of
every bit stays inside its bit whatever the sampling phase (within about
-4.6 % .. +3.9 %) is decoded by an exact shortcut, computed once per byte;
any other pair is sampled bit by bit.
(The first tick is
``ceil(edge / tick)``, a free-running clock from time 0.) Deterministic: no randomness.

Framing-error bytes are kept (counted), as the Arduino core's
HardwareSerial keeps them.
"""

from __future__ import annotations

from bisect import bisect_right

TICKS = 16
STOP_LAST_TICK = TICKS * 9 + 9          # the stop bit's third sample
_TRIM = 1 << 16


def exact_pair(tx_baud: float, rx_baud: float) -> bool:
    """True when every sample of every bit lands inside that bit for any sampling phase."""
    t_tx, t_rx = 1.0 / tx_baud, 1.0 / rx_baud
    tick = t_rx / TICKS
    for i in range(10):
        lo = (TICKS * i + 7) * tick
        hi = (TICKS * i + 9) * tick + tick      # + the start-detection phase, < 1 tick
        if not (i * t_tx <= lo and hi < (i + 1) * t_tx):
            return False
    return True


class UartLine:
    """TX at ``tx_baud`` -> line -> RX at ``rx_baud``; times in microseconds (floats)."""

    def __init__(self, tx_baud: float, rx_baud: float, name: str = "uart"):
        if not (tx_baud > 0 and rx_baud > 0):
            raise ValueError(f"uart {name}: baud rates must be > 0, got {tx_baud} / {rx_baud}")
        self.name = name
        self.tx_baud = float(tx_baud)
        self.rx_baud = float(rx_baud)
        self.bit_tx_us = 1e6 / self.tx_baud
        self.bit_rx_us = 1e6 / self.rx_baud
        self.tick_us = self.bit_rx_us / TICKS
        self.exact = exact_pair(self.tx_baud, self.rx_baud)
        # transmit schedule (kept only for the bit-by-bit receiver)
        self._starts: list[float] = []
        self._bytes = bytearray()
        self._sched_base = 0
        self.free_at_us = 0.0            # the transmitter is busy until then
        self._last_write_us = 0.0
        # receiver
        self._hunt_from = 0.0
        self._decoded = 0                # absolute index: bytes already reported by decode()
        self.arrival_us: list[float] = []
        self.data = bytearray()
        self._base = 0                   # absolute index of data[0]
        self._read = 0                   # absolute index of the next unread byte
        # counters
        self.bytes_sent = 0
        self.bytes_received = 0
        self.framing_errors = 0
        self.false_starts = 0

    # -- transmitter ------------------------------------------------------

    def write(self, t_us: float, data: bytes) -> float:
        """Queue ``data`` at ``t_us``; returns the time the last stop bit ends."""
        if t_us < self._last_write_us:
            raise ValueError(f"uart {self.name}: write at {t_us} us is before the previous "
                             f"write at {self._last_write_us} us (time runs forward)")
        self._last_write_us = t_us
        if not data:
            return self.free_at_us
        t = max(float(t_us), self.free_at_us)
        frame = 10 * self.bit_tx_us
        n = len(data)
        if self.exact:
            # every byte decodes as sent: its ready time is known now
            tick = self.tick_us
            ready = STOP_LAST_TICK * tick
            self.arrival_us += [-(-(t + k * frame) // tick) * tick + ready for k in range(n)]
            self.data += data
            self.bytes_received += n
        else:
            self._starts += [t + k * frame for k in range(n)]
            self._bytes += data
        t += n * frame
        self.free_at_us = t
        self.bytes_sent += n
        return t

    # -- receiver ---------------------------------------------------------

    def decode(self, horizon_us: float) -> tuple[int, int]:
        """Decode every byte whose samples are final before ``horizon_us``.

        The line is known up to the end of the queued bytes and, since writes
        never go back in time, up to ``horizon_us`` (the caller's now).
        Returns the absolute index range ``(start, end)`` of the new bytes.
        """
        start = self._decoded
        if not self.exact:
            self._decode_bits(max(float(horizon_us), self.free_at_us))
            self._trim_schedule()
        self._decoded = self._base + len(self.data)
        return start, self._decoded

    def _level(self, t: float) -> int:
        k = bisect_right(self._starts, t) - 1
        if k < 0:
            return 1
        bit = int((t - self._starts[k]) / self.bit_tx_us)
        if bit == 0:
            return 0
        if 1 <= bit <= 8:
            return (self._bytes[k] >> (bit - 1)) & 1
        return 1

    def _next_low_tick(self, h: float, final: float):
        """First receiver tick >= h at which the line is low, or None before ``final``."""
        tick = self.tick_us
        starts = self._starts
        k = max(0, bisect_right(starts, h) - 1)
        while k < len(starts):
            s = starts[k]
            b = self._bytes[k]
            for bit in range(10):
                level = 0 if bit == 0 else (1 if bit == 9 else (b >> (bit - 1)) & 1)
                if level:
                    continue
                lo = s + bit * self.bit_tx_us
                hi = lo + self.bit_tx_us
                if hi <= h:
                    continue
                n = -(-max(lo, h) // tick)
                t = n * tick
                if t < hi:
                    return t if t < final else None
            k += 1
        return None

    def _decode_bits(self, final: float):
        tick = self.tick_us
        while True:
            edge = self._next_low_tick(self._hunt_from, final)
            if edge is None:
                return
            if edge + STOP_LAST_TICK * tick >= final:
                return
            bits = []
            for i in range(10):
                votes = sum(self._level(edge + (TICKS * i + j) * tick) for j in (7, 8, 9))
                bits.append(1 if votes >= 2 else 0)
            if bits[0]:
                self.false_starts += 1
                self._hunt_from = edge + 9 * tick
                continue
            value = sum(bit << n for n, bit in enumerate(bits[1:9]))
            if not bits[9]:
                self.framing_errors += 1
            self.arrival_us.append(edge + STOP_LAST_TICK * tick)
            self.data.append(value)
            self.bytes_received += 1
            self._hunt_from = edge + STOP_LAST_TICK * tick

    def _trim_schedule(self):
        keep_from = bisect_right(self._starts, self._hunt_from - 10 * self.bit_tx_us) - 1
        drop = max(0, keep_from)
        if drop >= _TRIM:
            del self._starts[:drop]
            del self._bytes[:drop]
            self._sched_base += drop

    # -- host side --------------------------------------------------------

    def read(self, t_us: float) -> bytes:
        """Bytes ready by ``t_us`` not read before (decode first)."""
        lo = self._read - self._base
        hi = bisect_right(self.arrival_us, t_us, lo)
        out = bytes(self.data[lo:hi])
        self._read = self._base + hi
        if hi >= _TRIM:
            del self.data[:hi]
            del self.arrival_us[:hi]
            self._base += hi
        return out

    def waiting(self, t_us: float) -> int:
        lo = self._read - self._base
        return bisect_right(self.arrival_us, t_us, lo) - lo

    def segment(self, start: int, end: int) -> tuple[list[float], bytes]:
        """Arrival times and bytes of the absolute range ``start..end`` (still held)."""
        a, b = start - self._base, end - self._base
        return self.arrival_us[a:b], bytes(self.data[a:b])

    def stats(self) -> dict:
        return {"tx_baud": self.tx_baud, "rx_baud": self.rx_baud, "exact_pair": self.exact,
                "bytes_sent": self.bytes_sent, "bytes_received": self.bytes_received,
                "framing_errors": self.framing_errors, "false_starts": self.false_starts}
