"""Run a Boat on a scripted byte stream: stdin in, stdout out (binary-safe records).

The same file runs under CPython, the unix MicroPython port and the
WebAssembly port; tests/scenarios/runtimes.py (ProcessRunner) speaks to it.

Record = tag (1 byte) | length (u16 little-endian) | payload.

Harness -> driver:
  I  JSON {"system_id": int, "key": hex or null,
           "start_ticks": int or null, "wrap_in_ms": int or null,
           "uart_any_one": bool (optional: UART.any() reports 1, not the count)}
     -> replies R with JSON {"runtime", "start", "period"}
  U  bytes arriving at the boat's UART (from the XBee)
  T  u32 milliseconds: advance the clock, then Boat.step()
  J  u32 milliseconds (< 2**29): advance the clock only (the boat was not
     stepped for that long; tests of long silences across the tick wrap)
     -> replies U (bytes the boat wrote, when any) then
        M = int16 left, int16 right (per mille), u8 state, u8 failsafe, u32 ticks
  Q  stop
"""

import json
import struct
import sys


def _clock_functions():
    if sys.implementation.name == "micropython":
        import time
        return time.ticks_add, time.ticks_diff
    import cpython_shim
    cpython_shim.install()
    return cpython_shim.ticks_add, cpython_shim.ticks_diff


def _read_exact(inp, n):
    buf = b""
    while len(buf) < n:
        chunk = inp.read(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return buf


def _put(out, tag, payload):
    out.write(tag + struct.pack("<H", len(payload)) + payload)


def main():
    ticks_add, ticks_diff = _clock_functions()
    from flotboat import hw_host
    from flotboat.boat import Boat

    inp = sys.stdin.buffer
    out = sys.stdout.buffer
    flush = getattr(out, "flush", None)
    boat = None
    uart = clock = left = right = None
    while True:
        head = _read_exact(inp, 3)
        if head is None:
            break
        tag = head[0:1]
        n = head[1] | (head[2] << 8)
        payload = _read_exact(inp, n) if n else b""
        if payload is None:
            break
        if tag == b"U":
            uart.inject(payload)
        elif tag == b"T":
            clock.advance(struct.unpack("<I", payload)[0])
            boat.step()
            tx = uart.take_tx()
            if tx:
                _put(out, b"U", tx)
            _put(out, b"M", struct.pack("<hhBBI", left.value, right.value, boat.state(),
                                         boat.failsafe, clock.now & 0xFFFFFFFF))
            if flush:
                flush()
        elif tag == b"J":
            clock.advance(struct.unpack("<I", payload)[0])
        elif tag == b"I":
            cfg = json.loads(payload)
            period = ticks_add(0, -1) + 1
            if cfg.get("start_ticks") is not None:
                start = ticks_add(0, cfg["start_ticks"])
            else:
                start = ticks_add(0, -int(cfg.get("wrap_in_ms") or 0))
            uart = hw_host.HostUart(bool(cfg.get("uart_any_one")))
            left = hw_host.HostMotor()
            right = hw_host.HostMotor()
            clock = hw_host.HostClock(ticks_add, ticks_diff, start)
            key = cfg.get("key")
            key = bytes.fromhex(key) if key else None
            boat = Boat(uart, left, right, clock, cfg["system_id"], key)
            info = {"runtime": sys.implementation.name, "start": start, "period": period,
                    "maxsize_bits": 64 if sys.maxsize > (1 << 32) else 32}
            _put(out, b"R", json.dumps(info).encode())
            if flush:
                flush()
        elif tag == b"Q":
            break


main()
