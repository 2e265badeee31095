"""``flotilla run MISSION --sim``: the daemon on the lockstep HIL, a summary at the end."""

import argparse
import json
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..mission.loader import load_mission
from ..mission.simulation import AGENT_KINDS

NAME = "run"
HELP = "run a mission: live stochastic allocation of the fleet (--sim: in the HIL harness)"
DESCRIPTION = """\
Run the ground-station daemon on a mission: motion-capture poses give each
boat's place, the fleet's counts X per task feed the model's rates
(a_ij = K[j,i] X_i - beta_ij X_i X_j, negative rates reversed), an exact
event-driven scheduler draws the switches, and each switch goes to the boat
as a go command with a command id, retried until the boat acknowledges it.

--sim puts the hardware-in-the-loop harness in place of the tank, OptiTrack
and the radios: a simulated tank, a virtual OptiTrack, a virtual 802.15.4
air with one XBee per boat, and the boats' real code (--agents: host
CPython, unix MicroPython, WebAssembly MicroPython, or the Arduino firmware
under simavr), all on one simulated clock, as fast as it goes. The mission
starts when every rigid body is seen and every boat is heard, runs
duration_s, then holds every boat. --seed replays the switching and the
simulation exactly.

Prints switches (total and per boat), the final counts and the time
averaged mean and variance per task; --json prints one object with
switches, switches_per_boat, final_counts, time_average {task: {mean,
variance}}, duration_s, wall_s, log. The whole run is recorded as MCAP
(--log, default runs/MISSION-UTCTIME.mcap).

Without --sim the daemon talks to the hardware the mission names: the
station's XBee on radio.port at radio.baud (pyserial), the Motive stream of
the mocap section (NatNet), on the wall clock; --key FILE gives the fleet's
32-byte signing key when radio.signing (the file must be mode 600). Ctrl-C
holds every boat, then writes the log. While it runs, `flotilla ctl` pauses
the switching, holds, e-stops and releases boats over the mission's bus.

Exit status 0 when the mission ran, 2 for bad input or a fleet that is not
ready (one line names each problem), 1 otherwise.

Examples:
  flotilla run config/missions/tank_experiment.yaml --sim
  flotilla run config/missions/tank_experiment.yaml --sim --agents micropython --seed 3 --json
  flotilla run config/missions/tank_experiment.yaml --sim --log runs/trial1.mcap
"""

MAX_DURATION_S = 24 * 3600.0
SETTLE_S = 10.0           # after duration_s: time for the final holds to be acknowledged


def add_arguments(parser):
    parser.add_argument("mission", metavar="MISSION", help="mission YAML file")
    parser.add_argument("--sim", action="store_true",
                        help="run in the lockstep HIL harness instead of on the hardware")
    parser.add_argument("--agents", choices=AGENT_KINDS, default=None,
                        help="boat code in the HIL for every boat (default: the mission's "
                             "simulation.agents, else host)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the switching and the simulation (0)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="seconds of allocation (default: the mission's duration_s)")
    parser.add_argument("--policy", choices=("commanded", "arrivals"), default=None,
                        help="what X counts: the commanded task (the paper's) or arrivals only "
                             "(default: the mission's daemon.policy, else commanded)")
    parser.add_argument("--transit-aware", action=argparse.BooleanOptionalAction, default=None,
                        help="a boat in transit is not eligible to switch until it arrives "
                             "(default: the mission's daemon.transit_aware, else off)")
    parser.add_argument("--log", metavar="PATH", default=None,
                        help="MCAP recording of the run (default runs/MISSION-UTCTIME.mcap)")
    parser.add_argument("--key", metavar="FILE", default=None,
                        help="the fleet's 32-byte signing key (hardware runs with radio.signing; mode 600)")
    parser.add_argument("--json", action="store_true", help="print one JSON object at the end")


def _log_path(args, mission):
    if args.log:
        path = Path(args.log)
    else:
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        path = Path("runs") / f"{mission.name}-{stamp}.mcap"
    if path.exists() and path.is_dir():
        raise UsageError(f"--log {path}: is a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "ab"):
            pass
    except OSError as err:
        raise UsageError(f"--log {path}: cannot write ({err.strerror})") from None
    return path


def run_sim(mission, seed=0, agents=None, duration_s=None, policy=None, transit_aware=None,
            progress=None):
    """The daemon on the lockstep HIL; returns (world, daemon)."""
    from hil_tests.world import LockstepWorld

    from ..daemon.station import DaemonStation

    seq = np.random.SeedSequence([int(seed), 0x0D4E])     # the daemon's own stream

    def station(mission, serial, mocap, clock, record, key):
        return DaemonStation(mission, serial, mocap, clock, record, key=key,
                             rng=np.random.default_rng(seq), duration_s=duration_s, policy=policy,
                             transit_aware=transit_aware, module=mission.radio["module"])

    world = LockstepWorld(mission, seed=seed, agents=agents, station=station)
    daemon = world.station
    limit_s = daemon.ready_timeout_s + daemon.duration_s + SETTLE_S
    try:
        while not daemon.done and world.time() < limit_s:
            world.step()
            if progress is not None and world._steps % 100 == 0:
                progress(world.time(), daemon)
    finally:
        world.shutdown()
    return world, daemon


def run(args):
    mission = load_mission(args.mission)
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    if args.duration is not None and not 0 < args.duration <= MAX_DURATION_S:
        raise UsageError(f"--duration must be in (0, {MAX_DURATION_S:g}] s, got {args.duration:g}")
    log = _log_path(args, mission)
    tty = sys.stderr.isatty()

    def progress(t, daemon):
        if tty:
            phase = "waiting for the fleet" if daemon.started_s is None else \
                f"{t - daemon.started_s:6.1f} s of {daemon.duration_s:g}, {sum(daemon.switches.values())} switches"
            print(f"\rrun: {phase}   ", end="", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    if args.sim:
        if args.key:
            raise UsageError("--key is for hardware runs: the HIL draws the fleet key from --seed")
        world, daemon = run_sim(mission, args.seed, args.agents, args.duration, args.policy,
                                args.transit_aware, progress)
        record, agents = world.record, sorted(set(world.kinds))
    else:
        from ..daemon.hardware import read_key, run_hardware
        from ..recorder import Record

        if args.agents:
            raise UsageError("--agents picks the boat code of the HIL: it goes with --sim")
        key = read_key(args.key) if args.key else None
        record, agents = Record(), ["hardware"]
        try:
            daemon = run_hardware(mission, record, key=key, seed=args.seed, duration_s=args.duration,
                                  policy=args.policy, transit_aware=args.transit_aware,
                                  progress=progress)
        finally:
            record.write_mcap(log, metadata={"mission": mission.source, "seed": args.seed})
    wall = time.perf_counter() - t0
    if tty:
        print(file=sys.stderr)
    if args.sim:
        record.write_mcap(log, metadata={"mission": mission.source, "seed": args.seed,
                                         "agents": ",".join(world.kinds)})
    summary = daemon.summary()
    summary.update({"wall_s": round(wall, 3), "log": str(log), "seed": args.seed,
                    "agents": agents})
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"{mission.name}: {summary['duration_s']:.1f} s of allocation in {wall:.1f} s wall "
          f"({', '.join(summary['agents'])} agents, seed {args.seed})")
    print(f"  switches {summary['switches']} (per boat: "
          + ", ".join(f"{k} {v}" for k, v in summary["switches_per_boat"].items()) + ")")
    target = dict(zip(mission.task_names, (int(v) for v in mission.target)))
    print("  task   final  target  time-average mean  variance")
    for name in mission.task_names:
        ta = summary["time_average"][name]
        print(f"  {name:<6} {summary['final_counts'][name]:5d}  {target[name]:6d}  "
              f"{ta['mean']:17.2f}  {ta['variance']:8.2f}")
    c = summary["commands"]
    print(f"  commands: {c['sent']} sent, {c['retries']} retries, {c['acked']} acknowledged, "
          f"{c['failed']} failed")
    print(f"  log {log}")
    return 0
