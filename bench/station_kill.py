"""How much of its record a SIGKILLed daemon leaves, and how long its boats take to stop.

`flotilla run` (the hardware path) in a child process against the wall-clock HIL
in this one (the tank mission, host agents, loopback NatNet, ptys); each round
starts a daemon, lets the mission run a random 0.3-1.5 s, kills it with SIGKILL
and reads the cut MCAP: the gap between the kill and the newest mocap frame in
the file (its stamp, on the HIL's clock, against the HIL's time at the kill), and
the time each boat took to enter FAILSAFE. Prints one line per round and a summary.

Round 0 is a fresh run; every later round resumes the record the round before
left (``--resume``), so it also runs a chain of kills and resumes.

    python bench/station_kill.py [--rounds 8] [--seed 0]
"""

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drivers.bus import free_loopback_endpoint  # noqa: E402
from ground_station.mission.loader import load_mission  # noqa: E402
from ground_station.recorder import read_mcap  # noqa: E402
from hil_tests.wallclock import WallClockWorld  # noqa: E402

TANK = ROOT / "config" / "missions" / "tank_experiment.yaml"
FAILSAFE = 3


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    print(f"load average {os.getloadavg()[0]:.1f}", flush=True)
    world = WallClockWorld(load_mission(TANK), seed=5, free_ports=True, external_station=True,
                           transport="unicast")
    done = threading.Event()
    th = threading.Thread(target=lambda: world.run(3600.0, stop=done.is_set), daemon=True)
    th.start()
    tmp = Path(tempfile.mkdtemp(prefix="station_kill_"))
    text = TANK.read_text().replace("port: /dev/ttyUSB0", f"port: {world.station_module.port}")
    text = text.replace("transport: multicast", "transport: unicast")
    text = text.replace("command_port: 1510", f"command_port: {world.publisher.command_port}")
    mission = tmp / "tank_here.yaml"
    mission.write_text(text + f"\nbus:\n  listen: [\"{free_loopback_endpoint()}\"]\n")
    key = tmp / "fleet.key"
    key.write_bytes(world.key)
    key.chmod(0o600)
    boats = [a.boat for a in world.agents]
    gaps, fails, starts = [], [], []
    try:
        for k in range(args.rounds):
            log = tmp / f"kill{k}.mcap"
            before = [b.cmd_id for b in boats]
            # the first round a fresh run, then each resumes the one killed before it
            how = ["--duration", "120"] if k == 0 else ["--resume", str(tmp / f"kill{k - 1}.mcap")]
            t0 = time.monotonic()
            p = subprocess.Popen([sys.executable, "-m", "ground_station.cli", "run", str(mission),
                                  "--key", str(key), "--seed", str(k), *how,
                                  "--log", str(log), "--quiet"], cwd=tmp,
                                 env=dict(os.environ, PYTHONPATH=str(ROOT)),
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            end = time.monotonic() + 60
            while not all(b.cmd_id != c for b, c in zip(boats, before)):
                assert time.monotonic() < end and p.poll() is None, p.stderr.read() if p.poll() is not None else "slow"
                time.sleep(0.005)
            starts.append(time.monotonic() - t0)
            time.sleep(float(rng.uniform(0.3, 1.5)))
            kill_us = world._k * world.step_us
            p.send_signal(signal.SIGKILL)
            p.wait()
            entries = read_mcap(log)
            # the newest mocap frame in the file against the HIL's time at the kill (a resumed
            # run's /daemon/clock is its signing clock, which runs ahead of the wall clock)
            newest_s = max(m["stamp_s"] for tp, _, m in entries if tp == "/mocap/frame")
            gap_ms = (kill_us / 1e6 - newest_s) * 1e3
            time.sleep(1.5)                      # the boats' pose failsafe (1 s) and some
            to_fs = []
            for b in world.boats:
                fs = [t for t, m in world.record.topic("/boat/state")
                      if m["boat"] == b.system_id and t > kill_us and m["state"] == FAILSAFE]
                to_fs.append((fs[0] - kill_us) / 1e3 if fs else float("nan"))
            gaps.append(gap_ms)
            fails.extend(to_fs)
            print(f"round {k}: newest frame in the record {gap_ms:5.1f} ms before the kill; boats in FAILSAFE "
                  f"{min(to_fs):.0f}-{max(to_fs):.0f} ms after it; process start to every boat's first "
                  f"command {starts[-1]:.2f} s", flush=True)
            time.sleep(2.0)                      # past the 3 s heartbeat timeout: all stopped
    finally:
        done.set()
        th.join(timeout=10)
        world.shutdown()
    g = np.array(gaps)
    print(f"newest frame in the record before the kill: median {np.median(g):.0f} ms, max {g.max():.0f} ms, "
          f"{(g < 100).sum()} of {len(g)} under 100 ms; kill to FAILSAFE: median "
          f"{np.nanmedian(fails):.0f} ms, max {np.nanmax(fails):.0f} ms; process start to the "
          f"boats' first commands (resumed rounds): median {np.median(starts[1:]):.2f} s; "
          f"load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
