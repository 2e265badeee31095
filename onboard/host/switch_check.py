"""Exercise the onboard switching code on a batch of requests (tests/test_onboard_switching*.py).

Reads one JSON list of requests from stdin, writes one JSON list of results
to stdout; runs unchanged on CPython and MicroPython (unix, wasm). Floats
come back as the hex of their IEEE-754 double (struct "<d"), so no digit is
lost in printing. Requests:

  {"op": "rates", "table": [[a, b, kf, kr, beta], ...], "x": [...], "task": i}
      -> [[j, hex rate per robot], ...]   (switching.leave_rates)
  {"op": "draws", "seed", "sysid", "total", "n"}
      -> [[state, hex delay_ms], ...]     (seed_state, then n x xorshift32 + delay_ms)
  {"op": "pick", "states": [...], "rates": [[j, r], ...]} -> [j, ...]
"""

import binascii
import json
import struct
import sys

if sys.implementation.name != "micropython":
    import cpython_shim
    cpython_shim.install()

from flotboat import switching as S


def _h(v):
    return binascii.hexlify(struct.pack("<d", v)).decode()


def run(req):
    op = req["op"]
    if op == "rates":
        table = [tuple(e) for e in req["table"]]
        return [[j, _h(r)] for j, r in S.leave_rates(table, req["x"], req["task"])]
    if op == "draws":
        s = S.seed_state(req["seed"], req["sysid"])
        out = []
        for _ in range(req["n"]):
            s = S.xorshift32(s)
            out.append([s, _h(S.delay_ms(s, req["total"]))])
        return out
    if op == "pick":
        rates = [tuple(r) for r in req["rates"]]
        total = 0.0
        for _j, r in rates:
            total += r
        return [S.pick(s, rates, total) for s in req["states"]]
    raise ValueError("unknown op " + op)


def main():
    reqs = json.loads(sys.stdin.read())
    sys.stdout.write(json.dumps([run(r) for r in reqs]))


main()
