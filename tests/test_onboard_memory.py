"""Bounded memory onboard: the signing replay table keeps at most SIGNING_STREAMS
(system, component, link id) streams on MicroPython, as the firmware does.

A flood of validly signed frames from new streams (a key holder's other links,
or many systems) must not grow the boat's heap; the station's own stream,
registered first, keeps working and its replays stay refused.
"""

import json
import subprocess

from drivers.mavlink import dialect
from drivers.mavlink import messages as P
from scenarios import runtimes

KEY = bytes(range(32))
FLOOD = 600   # new streams: (sysid, link id) pairs, none of them the station's

SCRIPT = r'''
import gc, json, sys, binascii
import mavlink_table as T
from flotboat import config as C
from flotboat import mavlink
req = json.loads(sys.stdin.read())
unhex = binascii.unhexlify
p = mavlink.Parser(T.MESSAGES, unhex(req["key"]))
out = {}
out["station"] = len(p.parse(unhex(req["station"][0])))
gc.collect()
before = gc.mem_alloc()
accepted = 0
peak = 0
for i, h in enumerate(req["flood"]):
    accepted += len(p.parse(unhex(h)))
    if i % 50 == 49:
        gc.collect()
        peak = max(peak, gc.mem_alloc() - before)
out["flood_accepted"] = accepted
out["streams"] = len(p.last_ts)
out["peak_growth"] = peak
out["station_next"] = len(p.parse(unhex(req["station"][1])))
out["station_replay"] = len(p.parse(unhex(req["station"][1])))
out["limit"] = C.SIGNING_STREAMS
print(json.dumps(out))
'''


def _signed(sysid, link_id, timestamp, msg):
    mav = dialect().MAVLink(None, srcSystem=sysid, srcComponent=190)
    mav.signing.secret_key = KEY
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp
    return msg.pack(mav).hex()


def _request():
    ts = 500_000_000
    station = [_signed(255, 0, ts, P.gcs_heartbeat()), _signed(255, 0, ts + 10, P.gcs_heartbeat())]
    flood = [_signed(1 + i % 250, 1 + i // 250, ts + 1 + i, P.gcs_heartbeat()) for i in range(FLOOD)]
    return {"key": KEY.hex(), "station": station, "flood": flood}


def test_replay_table_is_bounded_and_the_station_still_works(tmp_path):
    # the unix port: its gc.collect() frees what is unreachable, so gc.mem_alloc()
    # measures what is kept (the WebAssembly port's collect inside a script frees
    # nothing: it grows by ~780 B per parsed frame whatever the table holds)
    runtime = "micropython-unix"
    runtimes.ensure_table()
    script = tmp_path / "flood.py"
    script.write_text(SCRIPT)
    cmd, env = runtimes.command_for(runtime, script, heapsize="256k")
    proc = subprocess.run(cmd, input=json.dumps(_request()), capture_output=True, text=True,
                          env=env, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["station"] == 1
    # the table holds the station plus limit - 1 others; every later new stream is refused
    assert out["limit"] == 4
    # a few KB of parse garbage may live between collections; a table of 600
    # tuples and ints would be ~40 KB on the 64-bit port
    assert out["peak_growth"] < 4096, out
    assert out["streams"] == out["limit"]
    assert out["flood_accepted"] == out["limit"] - 1
    assert out["station_next"] == 1       # the station's stream still works
    assert out["station_replay"] == 0     # and its replays are still refused
