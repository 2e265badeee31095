"""Run a mission in the lockstep HIL: mission + script in, record and summary out.

``python -m hil_tests MISSION [--script FILE] [--agents KIND] [--seed S]
[--duration S] [--out RUN.mcap] [--json]``, or :func:`run_mission` from
Python. The script file holds ``faults:`` (what fails when, see
:mod:`hil_tests.faults`) and ``commands:`` (what the scripted station
sends; the daemon's allocator takes that role in ``flotilla run --sim``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass

from ground_station.errors import FlotillaError
from ground_station.mission.loader import load_mission
from ground_station.mission.simulation import AGENT_KINDS

from .faults import parse_commands, parse_faults, read_script
from .world import LockstepWorld, fleet, station_names


@dataclass
class RunResult:
    world: LockstepWorld
    record: object
    wall_s: float

    @property
    def digest(self):
        return self.record.digest()

    def summary(self):
        return dict(world_summary(self.world, self.wall_s), air=self.world.air.stats())


def world_summary(w, wall_s):
    """What either world (lockstep or wall-clock) says at the end of a run."""
    st = w.station.stats
    return {
        "mission": w.mission.name, "seed": w.seed, "agents": w.kinds,
        "duration_s": w.time(), "wall_s": round(wall_s, 3),
        "realtime_factor": round(w.time() / wall_s, 2) if wall_s else None,
        "digest": w.record.digest(),
        "boats": {b.name: {"state": (w.station.boats[b.name].last_status or {}).get("state"),
                           "task": (w.station.boats[b.name].last_status or {}).get("task"),
                           "wall_contacts": int(w.physics.wall_contacts[i])}
                  for i, b in enumerate(w.boats)},
        "boat_contacts": int(w.physics.boat_contacts),
        "station": {"relays": st.relays_sent, "heartbeats": st.heartbeats_sent,
                    "commands": st.commands_sent, "retries": st.command_retries,
                    "acked": st.commands_acked, "failed": st.commands_failed},
    }


def load_script(mission, script):
    """(faults, commands) of ``script``: a path, plain data or None."""
    if isinstance(script, (str, bytes)) or hasattr(script, "__fspath__"):
        return script_for(mission, read_script(script), str(script))
    return script_for(mission, script or {}, "script")


def script_for(mission, data, where):
    boats = fleet(mission)
    nodes = station_names(mission) + [b.name for b in boats]
    faults = parse_faults(data, where=where, bodies=tuple(b.rigid_body_id for b in boats),
                          nodes=nodes, boats=[b.name for b in boats])
    commands = parse_commands(data, where=where, boats=[b.name for b in boats],
                              tasks=mission.task_names)
    return faults, commands


def run_mission(mission, script=None, seed=0, agents=None, duration_s=None, out=None,
                progress=None, truth_every=10, ready_timeout_s=5.0):
    """Run ``mission`` (a path or a loaded Mission) with ``script`` (a path, plain data or None)."""
    if not hasattr(mission, "tasks"):
        mission = load_mission(mission)
    faults, commands = load_script(mission, script)
    t0 = time.perf_counter()
    world = LockstepWorld(mission, seed=seed, agents=agents, faults=faults, script=commands,
                          truth_every=truth_every, ready_timeout_s=ready_timeout_s)
    try:
        world.run(mission.duration_s if duration_s is None else duration_s, progress)
    finally:
        world.shutdown()
    result = RunResult(world, world.record, time.perf_counter() - t0)
    if out:
        world.record.write_mcap(out, metadata={"mission": mission.source, "seed": seed,
                                               "agents": ",".join(world.kinds)})
    return result


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m hil_tests",
        description="Run a mission in the lockstep hardware-in-the-loop harness: simulated tank, "
                    "virtual OptiTrack, virtual XBee air, the boats' real code. Prints a summary.",
        epilog="example: python -m hil_tests config/missions/tank_experiment.yaml "
               "--script hil_tests/scripts/go_all.yaml --agents micropython --seed 3 --out run.mcap")
    ap.add_argument("mission", help="mission YAML file")
    ap.add_argument("--script", help="YAML with faults: and commands: (default: none)")
    ap.add_argument("--agents", choices=AGENT_KINDS, help="boat code for every boat (default: the "
                    "mission's simulation.agents, else host)")
    ap.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")
    ap.add_argument("--duration", type=float, help="simulated seconds (default: the mission's duration_s)")
    ap.add_argument("--out", help="write the record as MCAP here")
    ap.add_argument("--json", action="store_true", help="print the summary as JSON")
    ap.add_argument("--wall-clock", action="store_true", help="run on the wall clock with the real "
                    "transports (NatNet over UDP loopback on the mission's mocap ports, one pty per "
                    "XBee); not lockstep: docs/hil_wallclock.md")
    args = ap.parse_args(argv)
    if args.duration is not None and not 0 < args.duration < 1e7:
        ap.error(f"--duration: {args.duration} must be > 0 simulated seconds (and < 1e7)")
    tty = sys.stderr.isatty()

    def progress(t):
        if tty:
            print(f"\rsimulated {t:8.1f} s", end="", file=sys.stderr, flush=True)
    try:
        if args.wall_clock:
            from .wallclock import run_wall_clock
            res = run_wall_clock(args.mission, args.script, args.seed, args.agents, args.duration,
                                 args.out, progress)
        else:
            res = run_mission(args.mission, args.script, args.seed, args.agents, args.duration,
                              args.out, progress)
    except FlotillaError as err:
        print(f"python -m hil_tests: {err}", file=sys.stderr)
        return err.exit_status
    except KeyboardInterrupt:
        print("\ninterrupted", file=sys.stderr)
        return 130
    if tty:
        print(file=sys.stderr)
    s = res.summary()
    if args.json:
        print(json.dumps(s, indent=2, default=str))
    else:
        print(f"{s['mission']}: {s['duration_s']:.1f} simulated s in {s['wall_s']:.2f} s "
              f"({s['realtime_factor']}x real time), agents {', '.join(sorted(set(s['agents'])))}")
        for name, b in s["boats"].items():
            print(f"  {name}: state {b['state']} task {b['task']} wall contacts {b['wall_contacts']}")
        print(f"  station: {s['station']}")
        print(f"  record digest {s['digest'][:16]}")
    return 0
