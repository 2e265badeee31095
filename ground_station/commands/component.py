"""``flotilla component NAME MISSION``: one component of the daemon in its own process."""

import argparse
import json
import sys
import time

from ..errors import UsageError
from ..mission.loader import load_mission

NAME = "component"
HOLD_WARNINGS = False      # runs for hours: its warnings show as they come (held_warnings.py)
HELP = "run one component of the daemon (mocap, radio, allocation, recorder) on the Zenoh bus"
DESCRIPTION = """\
Run one component of the ground-station daemon in this process, on the
wall clock, talking to the others over the Zenoh bus of the mission's bus
section (docs/bus.md), so that each can run on its own host:

  mocap       the Motive stream of the mocap section -> flotilla/SITE/mocap
  radio       the station's XBee on radio.port: pose relay, heartbeat,
              commands from flotilla/SITE/cmd/*, operator orders for its
              boats, telemetry/* out (and the onboard switching broadcasts
              and reports under switching: onboard); with a radios list,
              one process per radio: --radio K bridges radio K's port and
              only its boats (bus node radioK)
  allocation  the fleet state and the allocator: mocap and telemetry in,
              commands and the counts (flotilla/SITE/state) out; the
              operator desk (answers `flotilla ctl` on flotilla/SITE/ctl,
              sends holds and e-stops to the radio bridges)
  recorder    everything on flotilla/SITE/** into an MCAP file (--log)

Each announces a liveliness token (flotilla/SITE/alive/NAME) and a
heartbeat every 0.1 s; a component whose heartbeats stop for 0.5 s is
lost to the others (docs/daemon.md, "Processes", says who does what then:
the allocation stops issuing switches without a radio or mocap bridge, the
radio bridge holds every boat when the allocation is gone for 1 s).

The allocation ends when its mission has run and every boat acknowledged
its hold (--json prints the summary then); the other components run until
SIGTERM or Ctrl-C (the radio bridge holds every boat first). `flotilla run
MISSION --processes` starts all four as children of one supervisor.

--listen/--connect replace the bus section's endpoints (a radio bridge on
the computer beside the tank dials the ground station's router, say).

Exit status 0 when it ran, 2 for bad input or a fleet that is not ready,
1 otherwise.

Examples:
  flotilla component mocap config/missions/tank_experiment.yaml
  flotilla component radio config/missions/tank_experiment.yaml --key fleet.key \\
      --connect tcp/192.168.1.10:7447
  flotilla component radio config/missions/example1_30_two_radios.yaml --radio 1 --key fleet.key
  flotilla component allocation config/missions/tank_experiment.yaml --seed 3 --json
  flotilla component recorder config/missions/tank_experiment.yaml --log runs/trial1.mcap
"""


def add_arguments(parser):
    from ..daemon.components.process import NAMES

    parser.add_argument("name", metavar="NAME", choices=NAMES, help=" | ".join(NAMES))
    parser.add_argument("mission", metavar="MISSION", help="mission YAML file")
    parser.add_argument("--listen", action="append", metavar="ENDPOINT", default=None,
                        help="listen here instead of bus.listen (repeatable; e.g. tcp/127.0.0.1:0)")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT", default=None,
                        help="dial this peer or router instead of bus.connect (repeatable)")
    parser.add_argument("--key", metavar="FILE", default=None,
                        help="the fleet's 32-byte signing key (radio, with radio.signing; mode 600)")
    parser.add_argument("--radio", type=int, default=None, metavar="K",
                        help="radio: which of the mission's radios (0-based index into radios) "
                             "this bridge drives; required when the mission lists several")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of the switching (allocation) or command ids (radio); default fresh")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="seconds of allocation (default: the mission's duration_s)")
    parser.add_argument("--policy", choices=("commanded", "arrivals"), default=None,
                        help="what X counts (allocation; default: the mission's daemon.policy)")
    parser.add_argument("--transit-aware", action=argparse.BooleanOptionalAction, default=None,
                        help="a boat in transit is not eligible to switch (allocation; default: "
                             "the mission's daemon.transit_aware)")
    parser.add_argument("--ready-timeout", type=float, default=None, metavar="S",
                        help="seconds to wait for the fleet to be ready (default: the mission's "
                             "daemon.ready_timeout_s, 10)")
    parser.add_argument("--for", dest="for_s", type=float, default=None, metavar="S",
                        help="stop after S seconds (default: allocation when done, others never)")
    parser.add_argument("--log", metavar="PATH", default=None,
                        help="write this component's record as MCAP here at the end")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object at the end (allocation: the run's summary)")


def _bus(mission, args):
    from drivers.bus import bus_config_from_mission

    cfg = bus_config_from_mission(mission)
    if args.listen is not None or args.connect is not None:
        from drivers.bus import BusConfigError

        try:
            cfg = cfg.with_endpoints(listen=args.listen, connect=args.connect)
        except BusConfigError as err:
            raise UsageError(f"--listen/--connect: {err.problem}") from None
    return cfg


def run(args):
    from ..daemon.components import process
    from ..daemon.components.zenoh_bus import ZenohBus
    from ..recorder import Record

    mission = load_mission(args.mission)
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    if args.for_s is not None and args.for_s <= 0:
        raise UsageError(f"--for must be > 0 s, got {args.for_s:g}")
    if args.name == "radio":
        process.radio_index(mission, args.radio)          # one line before any bus is opened
    elif args.radio is not None:
        raise UsageError(f"--radio is for the radio component, not {args.name}")
    if args.name == "recorder" and not args.log:
        raise UsageError("the recorder needs --log PATH (the MCAP file it writes)")
    key = None
    if args.key:
        from ..daemon.hardware import read_key

        key = read_key(args.key)
    cfg = _bus(mission, args)
    record = Record()
    bus = ZenohBus.for_mission(mission, cfg)
    built = None
    try:
        clock = process.WallClock()
        built = process.build(args.name, mission, bus, clock, record, key=key, seed=args.seed,
                              duration_s=args.duration, policy=args.policy,
                              transit_aware=args.transit_aware, ready_timeout_s=args.ready_timeout,
                              radio=args.radio)
        limit = args.for_s
        if limit is None and args.name == "allocation":
            a = built.component
            limit = a.ready_timeout_s + a.duration_s + process.SETTLE_S
        print(f"component {args.name}: up on site {mission.site} (listen "
              f"{', '.join(cfg.listen) or 'nothing'}; connect {', '.join(cfg.connect) or 'nothing'})",
              file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        with process.StopFlag() as stop:
            process.run(built, clock, stop=stop, limit_s=limit)
        wall = time.perf_counter() - t0
    finally:
        if built is not None:
            built.close()
        bus.close()
        if args.log:
            record.write_mcap(args.log, metadata={"mission": mission.source, "component": args.name,
                                                  "seed": args.seed})
    if args.json:
        out = {"component": args.name, "wall_s": round(wall, 3), "log": args.log,
               "stopped_by": stop.set_by}
        if args.name == "allocation":
            out.update(built.component.summary())
            out["done"] = built.component.done
        print(json.dumps(out, indent=2))
    return 0
