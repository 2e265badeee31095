"""Exercise the onboard codecs on a batch of requests (for the cross-check tests).

Reads one JSON list of requests from stdin, writes one JSON list of results
to stdout.  Runs unchanged on CPython and MicroPython (unix, wasm).  Bytes
travel as hex strings.  Requests:

  {"op": "mav_encode", "msgid", "values", "sysid", "compid", "seq", "key", "timestamp"}
      -> hex of the frame (key/timestamp: signed, with that signing timestamp)
  {"op": "mav_parse", "hex", "key"} -> {"msgs": [[msgid, sysid, compid, seq, values]], "drops": [...]}
  {"op": "crc16", "hex", "crc_extra"} -> int
  {"op": "xbee_tx64", "dest", "payload", "frame_id"} -> hex of the whole API-2 frame
  {"op": "xbee_decode", "chunks": [hex, ...], "max_len"} ->
      {"frames": [hex, ...], "dropped", "junk", "rx64": [[src, rssi, options, payload hex] | null]}
  {"op": "boat_feed", "sysid", "key", "chunks": [hex, ...], "step_ms"} -> counters and state
      after feeding each chunk to a Boat's UART and stepping it
  {"op": "mix", "cases": [[speed m/s, yaw rate rad/s], ...]} -> [[left, right], ...]
  {"op": "bench", "steps", "frames": [hex, ...]} -> microseconds per Boat.step() with one
      radio frame (cycled from ``frames``) arriving before each step
  {"op": "ticks", "start", "steps": [ms, ...]} -> [[ticks, diff_from_start], ...] with the
      runtime's own ticks_add/ticks_diff
"""

import binascii
import json
import sys

if sys.implementation.name != "micropython":
    import cpython_shim
    cpython_shim.install()
    _ticks_add = cpython_shim.ticks_add
    _ticks_diff = cpython_shim.ticks_diff
else:
    import time
    _ticks_add = time.ticks_add
    _ticks_diff = time.ticks_diff

import mavlink_table as T


def _now_us():
    if sys.implementation.name == "micropython":
        import time
        return time.ticks_us()   # the bench runs far shorter than a ticks_us wrap
    import time
    return time.perf_counter() * 1e6

from flotboat import mavlink, xbee


def _hex(b):
    return binascii.hexlify(b).decode()


def _unhex(s):
    return binascii.unhexlify(s)


def _key(req):
    k = req.get("key")
    return _unhex(k) if k else None


def handle(req):
    op = req["op"]
    if op == "mav_encode":
        enc = mavlink.Encoder(req["sysid"], req["compid"], _key(req))
        enc.seq = req["seq"]
        if req.get("timestamp") is not None:
            enc.timestamp = req["timestamp"] - 1
        msgid = req["msgid"]
        return _hex(enc.frame(msgid, T.MESSAGES[msgid], req["values"]))
    if op == "mav_parse":
        p = mavlink.Parser(T.MESSAGES, _key(req))
        out = []
        for msgid, sysid, compid, seq, payload in p.parse(_unhex(req["hex"])):
            out.append([msgid, sysid, compid, seq, mavlink.unpack(T.MESSAGES[msgid], payload)])
        return {"msgs": out, "drops": p.drops}
    if op == "crc16":
        c = mavlink.crc16(_unhex(req["hex"]))
        if req.get("crc_extra") is not None:
            c = mavlink.crc16(bytes((req["crc_extra"],)), c)
        return c
    if op == "xbee_tx64":
        fd = xbee.tx64(req["dest"], _unhex(req["payload"]), req.get("frame_id", 0))
        return _hex(xbee.encode(fd))
    if op == "xbee_decode":
        frames = []
        d = xbee.Decoder(frames.append, req.get("max_len", 128))
        for c in req["chunks"]:
            d.feed(_unhex(c))
        rx = []
        for f in frames:
            r = xbee.parse_rx64(f)
            rx.append(None if r is None else [r[0], r[1], r[2], _hex(r[3])])
        return {"frames": [_hex(f) for f in frames], "dropped": d.dropped, "junk": d.junk,
                "rx64": rx}
    if op == "boat_feed":
        from flotboat import hw_host
        from flotboat.boat import Boat
        uart = hw_host.HostUart()
        clock = hw_host.HostClock(_ticks_add, _ticks_diff, 0)
        left = hw_host.HostMotor()
        right = hw_host.HostMotor()
        boat = Boat(uart, left, right, clock, req["sysid"], _key(req))
        for c in req["chunks"]:
            uart.inject(_unhex(c))
            clock.advance(req.get("step_ms", 20))
            boat.step()
            uart.take_tx()
        return {"xbee_frames": boat.decoder.frames, "xbee_dropped": boat.decoder.dropped,
                "xbee_junk": boat.decoder.junk, "mav_good": boat.parser.good,
                "mav_drops": boat.parser.drops, "ignored": boat.ignored, "state": boat.state(),
                "task": boat.task, "motors": [left.value, right.value], "rx_left": len(uart.rx)}
    if op == "bench":
        from flotboat import hw_host
        from flotboat.boat import Boat
        frames = [_unhex(f) for f in req["frames"]]
        uart = hw_host.HostUart()
        clock = hw_host.HostClock(_ticks_add, _ticks_diff, 0)
        boat = Boat(uart, hw_host.HostMotor(), hw_host.HostMotor(), clock, req["sysid"],
                    _key(req))
        n = req["steps"]
        t0 = _now_us()
        for i in range(n):
            uart.inject(frames[i % len(frames)])
            clock.advance(50)
            boat.step()
            uart.take_tx()
        return (_now_us() - t0) / n
    if op == "mix":
        from flotboat import guidance
        return [list(guidance.mix(v, w)) for v, w in req["cases"]]
    if op == "ticks":
        t0 = _ticks_add(0, req["start"])
        t = t0
        out = []
        for ms in req["steps"]:
            t = _ticks_add(t, ms)
            out.append([t, _ticks_diff(t, t0)])
        return out
    raise ValueError("unknown op " + op)


def main():
    reqs = json.loads(sys.stdin.buffer.read())
    out = [handle(r) for r in reqs]
    sys.stdout.write(json.dumps(out))
    sys.stdout.write("\n")


main()
