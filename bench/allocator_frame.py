"""Allocator work per mocap frame (120 Hz), p50/p99/max, at 10, 100 and 1,000 boats on 4, 20 and 100 tasks.

Synthetic missions: a ring of M tasks 2 m apart, gain k (1/s) both ways on
every edge, no beta, boats spread evenly. The boats are simulated
kinematically (straight to their commanded task at 0.2 m/s, no physics),
so arrivals, transits and re-tasking happen as in the tank; telemetry at
1 Hz per boat, staggered. Per frame, in the daemon's order: allocator
``advance(t)``, then the frame's poses (one ``update_poses`` of arrays; and,
in a second run of the same configuration, the daemon's own intake: the bus
``MocapFrame``'s pose tuples, as the mocap bridge builds them, through the
allocation component's ``frame_to_fleet``) and telemetry, then
``fleet.tick(t)``. Timed: ``advance`` alone, and the whole
middle of the data path (poses -> X -> decisions), both as this thread's CPU
time (``time.thread_time_ns``: the work, free of preemption by other jobs on
a shared machine) and the frame's wall time (what preemption adds; the load
average is printed with it). Target (issue 9): <= 1 ms p99 at 1,000 boats
and 100 tasks, growing linearly.

    .venv/bin/python bench/allocator_frame.py [--seconds 60] [--k 0.01] [--seed 1]
"""

import argparse
import os
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.bus.messages import Pose  # noqa: E402
from ground_station.daemon.allocator import Allocator  # noqa: E402
from ground_station.daemon.components.allocation import body_lut, frame_to_fleet  # noqa: E402
from ground_station.daemon.fleet import Fleet  # noqa: E402
from ground_station.mission.loader import load_mission  # noqa: E402
from ground_station.mission.synthetic import ring_mission  # noqa: E402

FRAME_HZ = 120
SPEED_MPS = 0.2
SPACING_M = 2.0
CAPTURE_M = 0.5
BOATS = (10, 100, 1000)
TASKS = (4, 20, 100)
TARGET_US = 1000.0


def run(template, n_boats, n_tasks, seconds, k, seed, daemon=False):
    """One configuration; ``daemon``: the frame's poses go in as the daemon's allocation
    takes them (a tuple of bus ``Pose`` tuples through ``frame_to_fleet``, body ids 1..N)
    instead of one ``update_poses`` of arrays."""
    mission = ring_mission(template, n_tasks, n_boats, k)
    fleet = Fleet(mission, CAPTURE_M)
    task_xy = fleet.task_xy_m
    home = np.arange(n_boats) % n_tasks
    pos = task_xy[home].copy()
    goal = home.copy()
    ids = np.arange(n_boats)
    bodies = (ids + 1).tolist()
    lut = body_lut([SimpleNamespace(rigid_body_id=b) for b in bodies])
    tel_phase = (ids * FRAME_HZ) // n_boats            # staggered 1 Hz telemetry
    status = {"state": 2}
    step = SPEED_MPS / FRAME_HZ
    fleet.update_poses(ids, pos[:, 0], pos[:, 1], 0.0)
    for b in range(n_boats):
        fleet.update_telemetry(b, status, 0.0)
    fleet.tick(0.0)
    alloc = Allocator(mission, fleet, np.random.default_rng(seed))
    n_frames = int(seconds * FRAME_HZ)
    adv_ns = np.empty(n_frames, dtype=np.int64)
    all_ns = np.empty(n_frames, dtype=np.int64)
    wall_ns = np.empty(n_frames, dtype=np.int64)
    switches = changes = 0
    clock, wall = time.thread_time_ns, time.perf_counter_ns
    for f in range(1, n_frames + 1):
        t = f / FRAME_HZ
        # the simulated boats move (not timed)
        d = task_xy[goal] - pos
        dist = np.hypot(d[:, 0], d[:, 1])
        move = dist > 0.05
        pos[move] += d[move] * (np.minimum(step, dist[move]) / dist[move])[:, None]
        heard = np.flatnonzero(tel_phase == f % FRAME_HZ).tolist()
        if daemon:             # the bus frame, as the mocap bridge builds it (not timed)
            poses = tuple([Pose(b, x, y, 0.0, True)
                           for b, x, y in zip(bodies, pos[:, 0].tolist(), pos[:, 1].tolist())])
        v0 = fleet.version
        w0 = wall()
        t0 = clock()
        decisions = alloc.advance(t)
        t1 = clock()
        if daemon:
            frame_to_fleet(fleet, lut, poses, t)
        else:
            fleet.update_poses(ids, pos[:, 0], pos[:, 1], t)
        for b in heard:
            fleet.update_telemetry(b, status, t)
        fleet.tick(t)
        t2 = clock()
        wall_ns[f - 1] = wall() - w0
        adv_ns[f - 1] = t1 - t0
        all_ns[f - 1] = t2 - t0
        for dcs in decisions:
            goal[dcs.boat_index] = dcs.dst
        switches += len(decisions)
        changes += fleet.version - v0
    keep = slice(FRAME_HZ, None)                        # the first simulated second is warm-up
    adv, whole, w = adv_ns[keep] / 1e3, all_ns[keep] / 1e3, wall_ns[keep] / 1e3
    return {"boats": n_boats, "tasks": n_tasks, "switch_per_s": switches / seconds,
            "changes_per_frame": changes / n_frames,
            "adv_p50": np.percentile(adv, 50), "adv_p99": np.percentile(adv, 99),
            "p50": np.percentile(whole, 50), "p99": np.percentile(whole, 99), "max": whole.max(),
            "wall_p99": np.percentile(w, 99)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per configuration")
    ap.add_argument("--k", type=float, default=0.01, help="gain on every edge, both ways (1/s)")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    template = load_mission(Path(__file__).resolve().parents[1] / "config" / "missions" / "tank_experiment.yaml")
    print(f"{FRAME_HZ} Hz frames, {a.seconds:g} s simulated per row, ring gains k = {a.k:g} 1/s, no beta; "
          "CPU microseconds per frame (wall p99: the same frames on the wall clock); load average "
          + " ".join(f"{v:.1f}" for v in os.getloadavg()) + f" on {os.cpu_count()} cores")
    print("frame = allocator advance + the frame's poses into the fleet (one update_poses call) + telemetry + "
          "tick; daemon = the same with the poses as the bus frame's tuples through the allocation's "
          "frame_to_fleet, as the daemon takes them")
    print(f"{'boats':>6} {'tasks':>5} {'switch/s':>9} {'chg/frm':>8} {'adv p50':>8} {'adv p99':>8} "
          f"{'frame p50':>9} {'frame p99':>9} {'max':>8} {'p99/boat':>9} {'wall p99':>9} {'daemon p99':>10}")
    rows = []
    for n in BOATS:
        for m in TASKS:
            r = run(template, n, m, a.seconds, a.k, a.seed)
            r["daemon_p99"] = run(template, n, m, a.seconds, a.k, a.seed, daemon=True)["p99"]
            rows.append(r)
            print(f"{n:>6} {m:>5} {r['switch_per_s']:>9.2f} {r['changes_per_frame']:>8.3f} {r['adv_p50']:>8.1f} "
                  f"{r['adv_p99']:>8.1f} {r['p50']:>9.1f} {r['p99']:>9.1f} {r['max']:>8.0f} "
                  f"{r['p99'] / n:>9.3f} {r['wall_p99']:>9.0f} {r['daemon_p99']:>10.1f}", flush=True)
    at = {(r["boats"], r["tasks"]): r for r in rows}
    big = at[(1000, 100)]
    print(f"1,000 boats, 100 tasks: frame p99 {big['p99']:.0f} us CPU = {big['p99'] / TARGET_US:.2f} x the 1 ms "
          f"target (wall p99 {big['wall_p99']:.0f} us; the daemon's intake {big['daemon_p99']:.0f} us = "
          f"{big['daemon_p99'] / TARGET_US:.2f} x)")
    print("growth of the frame p99 (linear in the boats would be 10x per step of 10x boats):")
    for m in TASKS:
        g = [at[(n, m)]["p99"] for n in BOATS]
        print(f"  {m:>3} tasks: 10 -> 100 boats x{g[1] / g[0]:.1f}, 100 -> 1,000 boats x{g[2] / g[1]:.1f}, "
              f"10 -> 1,000 x{g[2] / g[0]:.1f}")
    for n in BOATS:
        g = [at[(n, m)]["p99"] for m in TASKS]
        print(f"  {n:>5} boats: 4 -> 100 tasks x{g[2] / g[0]:.2f}")


if __name__ == "__main__":
    main()
