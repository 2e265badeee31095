"""E-stop latency of `flotilla ctl estop all`: the command line to every boat confirmed.

    .venv/bin/python bench/ctl_latency.py [--rounds 5]

The daemon's hardware path runs against the wall-clock HIL (the same set-up as
tests/test_daemon_ctl.py: a pty for the station's XBee, NatNet on loopback,
the bus on a free loopback port, four host-agent boats), and each round runs
`flotilla ctl estop all --json` then `flotilla ctl release all` as
subprocesses, once with ``--mission`` (which loads the mission file) and once
with ``--site --connect``. Printed per round and as median / max:

* process: the ctl process from its start to its exit (Python start-up,
  zenoh session, query, answer);
* request: inside ctl, from opening the bus to the final answer;
* daemon: from the step that applied the e-stop to the last boat's
  confirmation (its ACK of the broadcast or a status saying ESTOP).
"""

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from test_daemon_ctl import ctl, ctl_json, running_daemon  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp, running_daemon(tmp) as (mission, world, holder):
        ways = {"--mission": ["--mission", mission],
                "--connect": ["--site", "mcoste_tank", "--connect", holder["endpoint"]]}
        for k in range(args.rounds):
            for how, where in ways.items():
                s, wall = ctl_json("estop", "all", *where)
                assert s["status"] == "done", s
                daemon_s = max(v["after_s"] for v in s["boats"].values())
                rows.append((how, wall, s["elapsed_s"], daemon_s))
                print(f"round {k + 1} {how:9s}: process {wall * 1e3:7.1f} ms, request "
                      f"{s['elapsed_s'] * 1e3:6.1f} ms, daemon {daemon_s * 1e3:6.1f} ms", flush=True)
                rc, _, err, _ = ctl("release", "all", *where)
                assert rc == 0, err
                time.sleep(0.5)
    for how in ways:
        for name, col in (("process", 1), ("request", 2), ("daemon", 3)):
            v = [r[col] * 1e3 for r in rows if r[0] == how]
            print(f"{how:9s} {name:8s} median {statistics.median(v):7.1f} ms  max {max(v):7.1f} ms")


if __name__ == "__main__":
    main()
