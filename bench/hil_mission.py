"""The 4-boat, 240 s tank mission in the lockstep HIL: wall time per agent kind.

Targets (issue 8): <= 8 s with host agents, <= 30 s with unix MicroPython,
<= 90 s with the firmware under simavr; and 50 boats (config/missions/hil_fleet50.yaml)
at >= 10x real time with host agents. The station sends the four boats to
the four tasks at 2 s and re-tasks one boat every 20 s (seeded), so the run
has transits, circles and command traffic like the paper's experiment.

    .venv/bin/python bench/hil_mission.py [--kinds host,micropython,wasm,firmware] [--duration 240]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ground_station.mission.loader import load_mission  # noqa: E402
from hil_tests.run import run_mission  # noqa: E402

MISSION = Path(__file__).resolve().parents[1] / "config" / "missions" / "tank_experiment.yaml"
TARGETS_S = {"host": 8.0, "micropython": 30.0, "firmware": 90.0}


def script(mission, duration_s, seed=1):
    rng = np.random.default_rng(seed)
    names = [b.name for b in mission.boats]
    tasks = mission.task_names
    cmds = [{"at_s": 2.0, "send": "go", "boat": b, "task": t} for b, t in zip(names, tasks)]
    t = 20.0
    while t < duration_s:
        cmds.append({"at_s": t, "send": "go", "boat": names[int(rng.integers(len(names)))],
                     "task": tasks[int(rng.integers(len(tasks)))]})
        t += 20.0
    return {"commands": cmds}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kinds", default="host,micropython,wasm,firmware")
    ap.add_argument("--duration", type=float, default=240.0, help="simulated seconds (240)")
    ap.add_argument("--fleet-seconds", type=float, default=30.0,
                    help="simulated seconds of the 50-boat fleet run with host agents (0: skip)")
    args = ap.parse_args()
    mission = load_mission(MISSION)
    sc = script(mission, args.duration)
    print(f"tank mission, {len(mission.boats)} boats, {args.duration:g} simulated s, 10 ms lockstep")
    for kind in args.kinds.split(","):
        t0 = time.perf_counter()
        res = run_mission(mission, sc, seed=1, agents=kind, duration_s=args.duration)
        wall = time.perf_counter() - t0
        target = TARGETS_S.get(kind)
        verdict = "" if target is None else (f"target <= {target:g} s: "
                                              + ("met" if wall <= target else "MISSED")
                                              + f" ({wall / target:.2f} of it)")
        print(f"  {kind:12s} {wall:7.2f} s wall, {args.duration / wall:6.1f}x real time  {verdict}")
        print(f"  {'':12s} station {res.summary()['station']}")
    if args.fleet_seconds > 0:
        fleet = load_mission(MISSION.parent / "hil_fleet50.yaml")
        t0, c0 = time.perf_counter(), time.process_time()
        run_mission(fleet, None, seed=1, agents="host", duration_s=args.fleet_seconds)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        x = args.fleet_seconds / wall
        # CPU time too: on a shared machine the wall time also counts other processes' turns
        print(f"50 boats, host agents, {args.fleet_seconds:g} simulated s: {wall:.2f} s wall, "
              f"{x:.1f}x real time (target >= 10x: {'met' if x >= 10 else 'MISSED'}, {x / 10:.2f} of it); "
              f"{cpu:.2f} s CPU, {args.fleet_seconds / cpu:.1f}x")


if __name__ == "__main__":
    main()
