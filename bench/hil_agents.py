"""Cost of stepping boat agents in lockstep (hil_tests/agents), per kind.

Four boats, 10 ms steps (the world's), the tank mission's radio traffic as
each boat's UART sees it: the station's 20 Hz pose relay of all four boats,
its 1 Hz heartbeat, a go command to every boat at 1 s (so the control law and
the telemetry run as in a mission).  Each kind is stepped with step_many
(every child process works at once) and, for the round trip alone, one boat
on its own.  Prints microseconds per boat step and the projected wall time
of the 4-boat, 240 s mission (24,000 steps per boat), agents only (physics,
air and mocap not included), against the issue's targets.

    .venv/bin/python bench/hil_agents.py [--seconds S] [--kinds host,cpython,...]
"""

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from drivers.mavlink import messages as P  # noqa: E402
from hil_tests.agents import KINDS, make_agent, step_many  # noqa: E402
from scenarios.harness import GroundStation  # noqa: E402

DT_MS = 10
BOATS = (3, 4, 5, 6)
MISSION_S = 240
TARGET_S = {"host": 8.0, "micropython": 30.0, "firmware": 90.0}


def streams(seconds):
    """Per step, per boat: the bytes its UART receives (the same broadcast relay for all)."""
    gs = GroundStation()
    steps = int(seconds * 1000 // DT_MS)
    out = []
    for k in range(steps):
        t = k * DT_MS
        common = b""
        if t % 1000 == 0:
            common += gs.frame(P.gcs_heartbeat())[0]
        if t % 50 == 0:
            s = t / 1000.0
            poses = {b: (0.6 + 0.7 * i + 0.05 * math.cos(s), 1.0 + 0.05 * math.sin(s), 0.2 * s)
                     for i, b in enumerate(BOATS)}
            for m in P.pose_relay_messages(poses, t // 50):
                common += gs.frame(m)[0]
        per = [common] * len(BOATS)
        if t == 1000:
            per = [common + gs.frame(P.go_command(b, 1, 0.8 + 0.7 * i, 2.0, 0.25))[0]
                   for i, b in enumerate(BOATS)]
        out.append(per)
    return out


def bench(kind, rx, boats):
    agents = [make_agent(kind, system_id=b) for b in BOATS[:boats]]
    try:
        for a in agents:
            a.start()
        t0 = time.perf_counter()
        for per in rx:
            step_many(agents, DT_MS, per[:boats])
        return time.perf_counter() - t0
    finally:
        for a in agents:
            a.close()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="boat time per run, s (default 20)")
    ap.add_argument("--kinds", default=",".join(KINDS), help="comma-separated agent kinds")
    args = ap.parse_args(argv)
    rx = streams(args.seconds)
    steps = len(rx)
    print(f"{len(BOATS)} boats, {steps} steps of {DT_MS} ms ({args.seconds:g} s of boat time), "
          f"{sum(map(len, (r[0] for r in rx))) / args.seconds:.0f} B/s into each UART")
    print(f"{'kind':12s} {'1 boat us/step':>15s} {'4 boats us/boat-step':>21s} "
          f"{'240 s mission':>14s}  target")
    for kind in args.kinds.split(","):
        one = bench(kind, rx, 1) / steps * 1e6
        wall4 = bench(kind, rx, len(BOATS))
        per_boat = wall4 / steps / len(BOATS) * 1e6
        projected = wall4 / args.seconds * MISSION_S
        target = TARGET_S.get(kind)
        verdict = f"<= {target:g} s {'met' if projected <= target else 'MISSED'}" if target else "-"
        print(f"{kind:12s} {one:15.1f} {per_boat:21.1f} {projected:12.1f} s  {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
