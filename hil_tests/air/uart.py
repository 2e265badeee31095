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
any other pair is sampled bit by bit. On an exact line a write keeps only its
start time: byte ``k`` of a write starting at ``t`` is ready at
``ceil((t + k * frame) / tick) * tick + ready``, evaluated when asked (no
per-byte work when 50 receivers get every broadcast).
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
        self._frame_us = 10 * self.bit_tx_us
        self._ready_us = STOP_LAST_TICK * self.tick_us
        # transmit schedule (kept only for the bit-by-bit receiver)
        self._starts: list[float] = []
        self._bytes = bytearray()
        self._sched_base = 0
        self.free_at_us = 0.0            # the transmitter is busy until then
        self._last_write_us = 0.0
        # receiver
        self._hunt_from = 0.0
        self._decoded = 0                # absolute index: bytes already reported by decode()
        self._arrivals: list[float] = []  # bit-by-bit lines: ready time of each byte of data
        self._seg_index: list[int] = []   # exact lines: absolute index of each write's first byte
        self._seg_t: list[float] = []     # exact lines: that write's start time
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
        frame = self._frame_us
        n = len(data)
        if self.exact:
            # every byte decodes as sent: its ready time is known now (see _arrival)
            self._seg_index.append(self._base + len(self.data))
            self._seg_t.append(t)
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
            self._arrivals.append(edge + STOP_LAST_TICK * tick)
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

    # -- ready times ------------------------------------------------------

    def _arrival(self, i: int) -> float:
        """Ready time of the byte at absolute index ``i`` (still held)."""
        if not self.exact:
            return self._arrivals[i - self._base]
        s = bisect_right(self._seg_index, i) - 1
        return (-(-(self._seg_t[s] + (i - self._seg_index[s]) * self._frame_us) // self.tick_us)
                * self.tick_us + self._ready_us)

    def arrival(self, i: int) -> float:
        """Ready time (us) of the byte at absolute index ``i`` (still held)."""
        return self._arrival(i)

    @property
    def arrival_us(self) -> list[float]:
        """Ready times of the bytes held (``data``), in order."""
        if not self.exact:
            return self._arrivals
        return self._arrivals_of(self._base, self._base + len(self.data))

    def _arrivals_of(self, start: int, end: int) -> list[float]:
        out = []
        idx, ts = self._seg_index, self._seg_t
        frame, tick, ready = self._frame_us, self.tick_us, self._ready_us
        s = bisect_right(idx, start) - 1
        i = start
        while i < end:
            stop = idx[s + 1] if s + 1 < len(idx) else end
            t, first = ts[s], idx[s]
            out += [-(-(t + k * frame) // tick) * tick + ready
                    for k in range(i - first, min(stop, end) - first)]
            i = stop
            s += 1
        return out

    def _first_after(self, i: int, t_us) -> int:
        """Absolute index of the first byte at or after ``i`` not ready by ``t_us`` (or the end).

        Ready times increase strictly along the line (a write starts no earlier than
        the previous one ends), so this is the bisection of the bit-by-bit lines."""
        end = self._base + len(self.data)
        if i >= end:
            return end
        if t_us != t_us:                 # NaN: bisect_right puts it after everything
            return end
        idx, ts = self._seg_index, self._seg_t
        frame, tick, ready = self._frame_us, self.tick_us, self._ready_us
        nseg = len(idx)
        s = bisect_right(idx, i) - 1
        while True:
            first = idx[s]
            stop = idx[s + 1] if s + 1 < nseg else end
            t = ts[s]
            if -(-(t + (stop - 1 - first) * frame) // tick) * tick + ready <= t_us:
                if s + 1 >= nseg:
                    return end
                s += 1
                continue
            # the first byte not ready is in this write, at or after i
            k0 = max(i - first, 0)
            q = (t_us - ready - t) / frame          # about the index of the first not ready
            k = k0 if q < k0 else min(int(q), stop - 1 - first)
            if -(-(t + k * frame) // tick) * tick + ready > t_us:
                while k > k0 and -(-(t + (k - 1) * frame) // tick) * tick + ready > t_us:
                    k -= 1
            else:
                k += 1
                while -(-(t + k * frame) // tick) * tick + ready <= t_us:
                    k += 1
            return first + k

    # -- host side --------------------------------------------------------

    def read(self, t_us: float) -> bytes:
        """Bytes ready by ``t_us`` not read before (decode first)."""
        base = self._base
        lo = self._read - base
        if lo >= len(self.data):
            return b""                   # nothing unread (most reads of most lines)
        if self.exact:
            hi = self._first_after(self._read, t_us) - base
        else:
            hi = bisect_right(self._arrivals, t_us, lo)
        out = bytes(self.data[lo:hi]) if hi > lo else b""
        self._read = base + hi
        if hi >= _TRIM:
            del self.data[:hi]
            self._base = base + hi
            if self.exact:
                keep = bisect_right(self._seg_index, self._base) - 1
                if keep > 0:
                    del self._seg_index[:keep]
                    del self._seg_t[:keep]
            else:
                del self._arrivals[:hi]
        return out

    def waiting(self, t_us: float) -> int:
        if self.exact:
            return self._first_after(self._read, t_us) - self._read
        lo = self._read - self._base
        return bisect_right(self._arrivals, t_us, lo) - lo

    def segment(self, start: int, end: int) -> tuple[list[float], bytes]:
        """Arrival times and bytes of the absolute range ``start..end`` (still held)."""
        a, b = start - self._base, end - self._base
        if self.exact:
            return self._arrivals_of(start, end), bytes(self.data[a:b])
        return self._arrivals[a:b], bytes(self.data[a:b])

    def stats(self) -> dict:
        return {"tx_baud": self.tx_baud, "rx_baud": self.rx_baud, "exact_pair": self.exact,
                "bytes_sent": self.bytes_sent, "bytes_received": self.bytes_received,
                "framing_errors": self.framing_errors, "false_starts": self.false_starts}
