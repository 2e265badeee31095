"""Convergence of the tank experiment under radio loss: 0, 10, 30 and 50 % of frames lost.

The daemon on the lockstep HIL (host agents, the paper's beta), the same seeds at
every loss rate; a HIL fault script loses each frame on every link with
probability p for the whole run. Printed per loss rate: the time until the tank
first shows the target allocation within one boat (boats physically at the
tasks, from the mocap, not the counts X), its ratio to the loss-free time, and the radio
bridge's commands sent, retried, acknowledged and given up. "Reached" is the
first time the tank is at most one boat away from the target (from [4, 0, 0, 0]). Commands are
retried until the boat's ACK of their id and never run twice (the boat keeps
the last id); the allocation still converges, later.

    python bench/radio_loss.py [--seeds 3] [--duration 240]
"""

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ground_station.commands.run import run_sim  # noqa: E402
from ground_station.mission.loader import load_mission  # noqa: E402
from hil_tests.run import load_script  # noqa: E402

MISSION = ROOT / "config" / "missions" / "tank_experiment.yaml"
LOSSES = (0.0, 0.1, 0.3, 0.5)


def trial(mission, seed, p, duration_s):
    faults = ()
    if p > 0:
        faults, _ = load_script(mission, {"faults": [{"at_s": 0.0, "until_s": 1e6, "kind": "loss",
                                                      "node": "all", "p": p}]})
    target = np.asarray(mission.target)
    first = {}

    def progress(t_s, daemon):
        if "t" not in first and daemon.started_s is not None:
            if np.abs(daemon.fleet.arrived_counts() - target).sum() <= 2:   # one boat off at most
                first["t"] = t_s - daemon.started_s

    world, daemon = run_sim(mission, seed=seed, duration_s=duration_s, progress=progress,
                            faults=faults)
    st = daemon.summary()["commands"]
    return first.get("t"), st


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=240.0)
    args = ap.parse_args(argv)
    mission = load_mission(MISSION)
    print(f"tank experiment, {args.seeds} seeds, {args.duration:g} s, host agents, "
          f"load {os.getloadavg()[0]:.1f}")
    base = None
    for p in LOSSES:
        t0 = time.process_time()
        times, cmds = [], {"sent": 0, "retries": 0, "acked": 0, "failed": 0}
        for seed in range(1, args.seeds + 1):
            t, st = trial(mission, seed, p, args.duration)
            times.append(t)
            for k in cmds:
                cmds[k] += st[k]
        hit = [t for t in times if t is not None]
        mean = statistics.mean(hit) if hit else None
        base = mean if p == 0 else base
        ratio = f"{mean / base:.2f}x" if mean and base else "-"
        print(f"loss {p:4.0%}: target reached in {len(hit)}/{len(times)} runs, mean "
              f"{'-' if mean is None else f'{mean:6.1f}'} s ({ratio} of loss-free); commands sent "
              f"{cmds['sent']}, retries {cmds['retries']}, acked {cmds['acked']}, failed {cmds['failed']}"
              f"  [{time.process_time() - t0:.1f} s CPU]", flush=True)


if __name__ == "__main__":
    main()
