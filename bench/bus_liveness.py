"""How soon a component that stops answering on the bus is noticed (docs/bus.md, docs/daemon.md).

A child process announces itself and heartbeats every 0.1 s on loopback
Zenoh (what every component does, ground_station.daemon.components.liveness);
this process watches it the way the components watch each other and times,
per trial: SIGSTOP -> heartbeats missed (SILENT_S), SIGSTOP -> liveliness
token gone (the transport lease), SIGCONT -> heard again, and SIGKILL ->
token gone.

    .venv/bin/python bench/bus_liveness.py [--trials 5]
"""

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.bus import open_listening  # noqa: E402
from drivers.bus.config import KEEP_ALIVE, LEASE_MS  # noqa: E402
from ground_station.daemon.components.liveness import HEARTBEAT_S, SILENT_S, Presence  # noqa: E402
from ground_station.daemon.components.zenoh_bus import ZenohBus  # noqa: E402

CHILD = """
import sys, time
from drivers.bus import config
config.LEASE_MS = int(sys.argv[2])
from drivers.bus import Bus, BusConfig
from ground_station.daemon.components.liveness import Presence
from ground_station.daemon.components.zenoh_bus import ZenohBus
cfg = BusConfig.from_section({"listen": ["tcp/127.0.0.1:0"], "connect": [sys.argv[1]]})
bus = ZenohBus(Bus(cfg, site="bench"))
p = Presence(bus, "child")
t0 = time.monotonic()
while True:
    p.step(time.monotonic() - t0)
    time.sleep(0.01)
"""


def until(cond, watch, limit_s=10.0):
    t0 = time.monotonic()
    while not cond():
        watch()
        if time.monotonic() - t0 > limit_s:
            return None
        time.sleep(0.002)
    return time.monotonic()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--lease-ms", type=int, default=LEASE_MS,
                    help=f"transport lease of both ends (default {LEASE_MS}; zenoh's own: 10000)")
    args = ap.parse_args()
    from drivers.bus import config

    config.LEASE_MS = args.lease_ms
    hub = open_listening("bench")
    bus = ZenohBus(hub)
    me = Presence(bus, "watcher", watch=("child",))
    raw = bus.watch_alive()
    tokens = []
    peer = me.peers["child"]

    def watch():
        me.step(time.monotonic())
        tokens.extend((time.monotonic(), n, up) for n, up in raw.drain() if n == "child")

    def token_down_since(t):
        return any(not up and ts >= t for ts, _, up in tokens)

    print(f"lease {args.lease_ms} ms, keep-alive {KEEP_ALIVE} per lease; heartbeat {HEARTBEAT_S:g} s, "
          f"lost after {SILENT_S:g} s silent; {args.trials} trials, load average "
          f"{os.getloadavg()[0]:.1f}")
    rows = {"stop_hb": [], "stop_token": [], "cont_hb": [], "kill_token": []}
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    for _ in range(args.trials):
        child = subprocess.Popen([sys.executable, "-c", CHILD, hub.config.listen[0],
                                  str(args.lease_ms)], env=env)
        try:
            until(lambda: peer.alive, watch, 30.0)
            time.sleep(0.5)
            t = time.monotonic()
            os.kill(child.pid, signal.SIGSTOP)
            hb = until(lambda: not peer.alive, watch)
            tok = until(lambda: token_down_since(t), watch, 15.0)
            rows["stop_hb"].append(hb - t)
            rows["stop_token"].append(tok - t if tok else float("nan"))
            t = time.monotonic()
            os.kill(child.pid, signal.SIGCONT)
            back = until(lambda: peer.alive, watch)
            rows["cont_hb"].append(back - t if back else float("nan"))
            until(lambda: peer.alive and any(up for _, _, up in tokens[-1:]), watch, 5.0)
            time.sleep(0.5)
            t = time.monotonic()
            child.kill()
            tok = until(lambda: token_down_since(t), watch)
            rows["kill_token"].append(tok - t if tok else float("nan"))
        finally:
            child.kill()
            child.wait()
        watch()
    names = {"stop_hb": "SIGSTOP -> heartbeats missed", "stop_token": "SIGSTOP -> token gone",
             "cont_hb": "SIGCONT -> heard again", "kill_token": "SIGKILL -> token gone"}
    for k, v in rows.items():
        v = sorted(v)
        print(f"  {names[k]:30s} median {1000 * v[len(v) // 2]:6.0f} ms, max {1000 * v[-1]:6.0f} ms")
    bus.close()


if __name__ == "__main__":
    main()
