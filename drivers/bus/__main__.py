"""``python -m drivers.bus echo ...``: a stand-in boat on the bus, for tests and bench runs.

    python -m drivers.bus echo --site tank --boat boat1 --connect tcp/127.0.0.1:7447 --count 50

It subscribes to ``flotilla/<site>/cmd/<boat>``, waits until its telemetry
publisher sees a subscriber (readiness), prints ``ready`` on stdout, then
answers every Command with a Telemetry (state ``echo``, the command's task,
``last_seq`` = the command's seq, counters ``rx`` and ``rejected``). It exits
0 after ``--count`` commands, 1 with a one-line error when nothing arrives
for ``--idle-timeout`` seconds or readiness times out.
"""

import argparse
import sys
import time

from drivers.errors import FlotillaError

from . import keys
from .config import BusConfig
from .messages import Command, Telemetry
from .session import Bus


def echo(args):
    cfg = BusConfig.from_section({"mode": "peer", "listen": args.listen or [],
                                  "connect": args.connect or []})
    with Bus(cfg, site=args.site) as bus:
        bus.announce(f"echo-{args.boat}")
        cmds = bus.subscriber(keys.cmd(args.site, args.boat))
        tel = bus.publisher(keys.telemetry(args.site, args.boat))
        tel.wait_matched(args.ready_timeout)
        print("ready", flush=True)
        answered = 0
        while args.count is None or answered < args.count:
            got = cmds.recv(args.idle_timeout)
            if got is None:
                raise FlotillaError(f"echo: no command on {cmds.key} for {args.idle_timeout:g} s "
                                    f"(answered {answered})")
            if not isinstance(got.message, Command):
                cmds.rejected += 1
                continue
            answered += 1
            tel.put(Telemetry(t_s=time.monotonic(), state="echo", task=got.message.task,
                              last_seq=got.message.seq,
                              counters=(("rx", answered), ("rejected", cmds.rejected))))
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m drivers.bus", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="mode", required=True)
    p = sub.add_parser("echo", help="answer commands to one boat with telemetry")
    p.add_argument("--site", required=True)
    p.add_argument("--boat", required=True)
    p.add_argument("--connect", action="append", help="endpoint to dial (repeatable)")
    p.add_argument("--listen", action="append", help="endpoint to listen on (repeatable)")
    p.add_argument("--count", type=int, help="exit 0 after this many commands")
    p.add_argument("--idle-timeout", type=float, default=10.0, help="seconds (default 10)")
    p.add_argument("--ready-timeout", type=float, default=10.0, help="seconds (default 10)")
    args = parser.parse_args(argv)
    try:
        return echo(args)
    except FlotillaError as err:
        print(f"drivers.bus {args.mode}: {err}", file=sys.stderr)
        return err.exit_status
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
