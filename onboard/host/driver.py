"""Run a Boat on a scripted byte stream: stdin in, stdout out (binary-safe records).

The same file runs under CPython, the unix MicroPython port and the
WebAssembly port; hil_tests/agents/process.py (ProcessAgent, re-exported as
tests/scenarios/runtimes.ProcessRunner) speaks to it.

Record = tag (1 byte) | length (u16 little-endian) | payload.

The motors are the boat's real ``hw_machine.Motor`` on a stand-in PWM
(onboard/host/pin_stand_in.py): M reports the per-mille command and the
pulse width the driver set on each pin.

Harness -> driver:
  I  JSON {"system_id": int, "key": hex or null,
           "start_ticks": int or null, "wrap_in_ms": int or null,
           "uart_any_one": bool (optional: UART.any() reports 1, not the count)}
     -> replies R with JSON {"runtime", "start", "period"}
  U  bytes arriving at the boat's UART (from the XBee)
  T  u32 milliseconds: advance the clock, then Boat.step()
  S  u32 milliseconds + bytes: U then T in one record (one read, one reply)
     -> T and S reply, in one write: U (bytes the boat wrote, when any) then
        M = int16 left, int16 right (per mille), u8 state, u8 failsafe, u32 ticks,
            int32 left pulse, int32 right pulse (ns on the pin; -1: none)
  J  u32 milliseconds (< 2**29): advance the clock only (the boat was not
     stepped for that long; tests of long silences across the tick wrap)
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


def _step(out, flush, uart, clock, boat, left, right, ms):
    clock.advance(ms)
    boat.step()
    tx = uart.take_tx()
    rec = struct.pack("<hhBBIii", left.value, right.value, boat.state(), boat.failsafe,
                      clock.now & 0xFFFFFFFF, left.pulse_ns(), right.pulse_ns())
    if tx:
        out.write(b"U" + struct.pack("<H", len(tx)) + tx + b"M" + struct.pack("<H", len(rec)) + rec)
    else:
        out.write(b"M" + struct.pack("<H", len(rec)) + rec)
    if flush:
        flush()


def main():
    ticks_add, ticks_diff = _clock_functions()
    from flotboat import hw_host
    from flotboat.boat import Boat
    import pin_stand_in

    motor_cls = pin_stand_in.motor_class(ticks_add, ticks_diff)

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
        elif tag == b"S":
            if len(payload) > 4:
                uart.inject(payload[4:])
            _step(out, flush, uart, clock, boat, left, right, struct.unpack("<I", payload[:4])[0])
        elif tag == b"T":
            _step(out, flush, uart, clock, boat, left, right, struct.unpack("<I", payload)[0])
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
            left = pin_stand_in.PinMotor(motor_cls, "left")
            right = pin_stand_in.PinMotor(motor_cls, "right")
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
