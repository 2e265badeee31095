"""``flotilla ctl ACTION [TARGET]``: operator control of a running daemon over the bus."""

import dataclasses
import getpass
import json
import os
import socket
import time

from drivers.bus import Bus, BusConfig, CtlReply, CtlRequest, bus_config_from_mission, keys
from drivers.bus.errors import BusConfigError, BusError, DecodeError
from drivers.bus.messages import decode, encode

from ..daemon.operator import ACTIONS, FLEET_ONLY
from ..errors import FlotillaError, UsageError

NAME = "ctl"
HELP = "operator control of a running daemon: pause, resume, hold, estop, release"
DESCRIPTION = """\
Send one operator action to a running `flotilla run` daemon over the Zenoh
bus (a query on flotilla/SITE/ctl) and print its answer.

  pause [all]       stop drawing switches; boats keep circling where they are
                    (paused time is left out of the run's time averages)
  resume [all]      draw switches again (the allocator's clock is redrawn)
  hold BOAT|all     motors off, task kept; the boat is out of the counts X
  estop BOAT|all    e-stop: all is a broadcast sent 15 times; BOAT a unicast
                    retried until acknowledged; latched on the boat
  release BOAT|all  back to work: a resume where e-stopped, then a go to the
                    task the boat is commanded to

hold, estop and release answer per boat: held / confirmed / released once
the boat's own ACK or telemetry says so, or denied, failed, timeout. Every
request is recorded in the run's log (/daemon/operator) with who sent it
(user@host and pid) and when.

Where the daemon is: --mission MISSION takes the site and the bus section of
the mission the daemon runs (this command dials the daemon's listen
endpoints, or the router a client-mode mission names); --site S --connect
ENDPOINT say it directly (--connect may repeat; either overrides the
mission's). For the quickest e-stop use --site and --connect: --mission reads
the whole mission file first (over a second on a busy machine).

Exit status 0 when the action is done, 1 when the daemon did not answer or
some boat did not do it (each named), 2 for bad input (also when the daemon
refuses the request, e.g. an unknown boat).

Examples:
  flotilla ctl estop all --mission config/missions/tank_experiment.yaml
  flotilla ctl pause --mission config/missions/tank_experiment.yaml
  flotilla ctl hold boat2 --site mcoste_tank --connect tcp/192.168.1.10:7447
  flotilla ctl release all --mission config/missions/tank_experiment.yaml --json
"""

DEFAULT_TIMEOUT_S = 5.0
MAX_TIMEOUT_S = 600.0
FINAL = ("done", "incomplete", "refused")


class NoAnswer(FlotillaError):
    """The daemon did not answer (exit 1)."""


class Refused(FlotillaError):
    """The daemon refused the request as given (exit 2, like bad input)."""

    exit_status = 2


def add_arguments(parser):
    parser.add_argument("action", metavar="ACTION", help="pause, resume, hold, estop or release")
    parser.add_argument("target", metavar="BOAT|all", nargs="?", default=None,
                        help="a boat of the mission, or all (pause and resume: all, the default)")
    parser.add_argument("--mission", metavar="MISSION", default=None,
                        help="the mission the daemon runs: its site and bus section")
    parser.add_argument("--site", metavar="S", default=None, help="the site (overrides the mission's)")
    parser.add_argument("--connect", metavar="ENDPOINT", action="append", default=None,
                        help="the daemon's (or its router's) endpoint, e.g. tcp/127.0.0.1:7447; "
                             "may repeat (overrides the mission's)")
    parser.add_argument("--timeout", metavar="S", type=float, default=DEFAULT_TIMEOUT_S,
                        help=f"seconds to wait for the daemon's final answer ({DEFAULT_TIMEOUT_S:g})")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def where(args):
    """(site, BusConfig of this client) from --mission / --site / --connect."""
    site, endpoints = args.site, args.connect
    if args.mission is not None:
        from ..mission.loader import load_mission     # only here: it imports scipy

        mission = load_mission(args.mission)
        cfg = bus_config_from_mission(mission)
        site = site or mission.site
        if endpoints is None:
            endpoints = list(cfg.connect if cfg.mode == "client" else cfg.listen + cfg.connect)
    if site is None or not endpoints:
        raise UsageError("say where the daemon is: --mission MISSION, or --site S --connect ENDPOINT")
    try:
        keys.check_name(site, "--site")
        cfg = BusConfig.from_section({"mode": "peer", "listen": [], "connect": list(endpoints)})
    except BusConfigError as err:
        raise UsageError(f"--connect: {err.problem}") from None
    except BusError as err:
        raise UsageError(str(err)) from None
    return site, cfg


def request_for(args):
    action = args.action
    if action not in ACTIONS:
        raise UsageError(f"ACTION {action!r} is not one of {', '.join(ACTIONS)}")
    target = args.target
    if target is None:
        if action not in FLEET_ONLY:
            raise UsageError(f"{action} needs a target: a boat name, or all")
        target = "all"
    try:
        keys.check_name(target, "BOAT")
    except BusError as err:
        raise UsageError(str(err)) from None
    if not 0 < args.timeout <= MAX_TIMEOUT_S:
        raise UsageError(f"--timeout must be in (0, {MAX_TIMEOUT_S:g}] s, got {args.timeout:g}")
    return CtlRequest(int.from_bytes(os.urandom(4), "little"), action, target, _sender(), os.getpid(),
                      time.time(), float(args.timeout))


def _sender():
    try:
        user = getpass.getuser()
    except (KeyError, OSError):          # no passwd entry (containers): the uid says who
        user = f"uid{os.getuid()}"
    return f"{user}@{socket.gethostname()}"[:255]


def ask(site, cfg, request):
    """Send ``request``; returns (replies, seconds from the start to the final one).
    NoAnswer when no daemon answers (the key and endpoints named)."""
    import zenoh

    key = keys.ctl(site)
    at = ", ".join(cfg.connect)
    t0 = time.monotonic()
    timeout = request.timeout_s
    deadline = t0 + timeout
    try:
        bus = Bus(cfg, site=site).open()
    except BusError as err:
        raise NoAnswer(f"no daemon answering on {key}: cannot reach {at} ({err})") from None
    querier = None
    try:
        querier = bus.session.declare_querier(key)          # for its matching status only
        while not querier.matching_status.matching:
            if time.monotonic() >= deadline:
                raise NoAnswer(f"no daemon answering on {key} at {at} within "
                               f"{timeout:g} s (is `flotilla run` up with this site and bus?)")
            time.sleep(0.005)
        # what is left of the timeout goes in the request: the daemon answers before it runs out
        left = deadline - time.monotonic()
        request = dataclasses.replace(request, timeout_s=max(left, 0.05))
        replies = []
        for reply in bus.session.get(key, payload=encode(request), timeout=max(left, 0.05),
                                     consolidation=zenoh.ConsolidationMode.NONE):
            if reply.ok is None:
                raise NoAnswer(f"{key}: the daemon answered with an error: "
                               f"{reply.err.payload.to_string()}")
            try:
                msg = decode(reply.ok.payload.to_bytes())
            except DecodeError as err:
                raise NoAnswer(f"{key}: an answer that does not decode ({err})") from None
            if isinstance(msg, CtlReply) and msg.request_id == request.request_id:
                replies.append((time.monotonic() - t0, msg))
                if msg.status in FINAL:
                    break
        if not replies or replies[-1][1].status not in FINAL:
            raise NoAnswer(f"{request.action} {request.target}: "
                           + ("accepted, but " if replies else "") + f"no final answer on {key} "
                           f"at {at} within {timeout:g} s")
        return replies, replies[-1][0]
    finally:
        if querier is not None:
            querier.undeclare()
        bus.close()


def run(args):
    request = request_for(args)
    site, cfg = where(args)
    replies, elapsed = ask(site, cfg, request)
    final = replies[-1][1]
    what = f"{request.action} {request.target}"
    if args.json:
        print(json.dumps({
            "action": request.action, "target": request.target, "request_id": request.request_id,
            "sender": request.sender, "pid": request.pid, "status": final.status,
            "detail": final.detail, "elapsed_s": round(elapsed, 6),
            "boats": {b.boat: {"outcome": b.outcome, "after_s": round(b.after_s, 6)}
                      for b in final.boats},
            "replies": [{"after_s": round(t, 6), "status": m.status, "detail": m.detail,
                         "daemon_t_s": m.t_s} for t, m in replies]}, indent=2))
    elif final.status != "refused":
        print(f"{what}: {final.status} in {elapsed:.3f} s: {final.detail}")
        for b in final.boats:
            print(f"  {b.boat:<12} {b.outcome:<10} after {b.after_s:.3f} s")
    if final.status == "refused":
        raise Refused(f"{what}: refused by the daemon: {final.detail}")
    if final.status == "incomplete":
        raise NoAnswer(f"{what}: not every boat did it: {final.detail}")
    return 0
