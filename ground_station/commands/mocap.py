"""``flotilla mocap watch``: what the motion-capture system is streaming, right now."""

import argparse
import json
import math
import sys
import time

from ground_station.errors import FlotillaError, UsageError

from drivers.cli_args import port, positive

NAME = "mocap"
HELP = "watch the OptiTrack/Motive NatNet stream (server, rate, rigid bodies in tank frame)"
DESCRIPTION = """\
Connect to Motive's NatNet stream and print what arrives: the server and its
NatNet version, the measured frame rate, every rigid body with its name, its
position and yaw in the tank frame and whether Motive tracks it, and how many
packets were dropped or malformed. The first thing to run when the tank is
set up.

  flotilla mocap watch --server 192.168.1.20
      2 s of the multicast stream of the Motive PC at 192.168.1.20.
  flotilla mocap watch --server 192.168.1.20 --local 192.168.1.50 --unicast --frames 600
      unicast, this computer's interface 192.168.1.50, 600 frames.
  flotilla mocap watch --mission config/missions/tank_experiment.yaml --json
      settings from the mission's mocap section (flags override it); one
      JSON object on stdout.

Tank frame: x along the long side, y to its left, z up (metres); yaw in
degrees (radians in --json) counter-clockwise from +x. Motive's default Y-up
axes map as x_tank = x, y_tank = -z (--up-axis z if Motive streams Z-up).
Each boat's rigid body must have its local +x pointing to the bow.

Exit status: 0 when frames came all through the window; 4 when nothing
answers, no frame arrives, or the stream went silent inside the window for
longer than --gap (the report is still printed, with where the silence was:
the rate of the frames that came says nothing about the frames that did not).

If nothing answers: check in Motive's streaming settings that Broadcast Frame
Data is on, the Local Interface is the network facing this computer (not
loopback), the Transmission Type matches --unicast/--multicast, and the
command/data ports match (defaults 1510/1511).
"""


def add_arguments(parser):
    sub = parser.add_subparsers(dest="mocap_command", metavar="ACTION")
    sub.required = True
    p = sub.add_parser("watch", help="print server info, frame rate and rigid bodies as they arrive",
                       description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--server", metavar="HOST", help="Motive host (default: mission's, else 127.0.0.1)")
    p.add_argument("--local", metavar="ADDR", help="this computer's address on Motive's network "
                   "(default 127.0.0.1 for a local server, else any)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--unicast", dest="transport", action="store_const", const="unicast",
                       help="expect Motive to stream unicast")
    group.add_argument("--multicast", dest="transport", action="store_const", const="multicast",
                       help="expect Motive to stream multicast")
    p.add_argument("--command-port", type=port, metavar="PORT", help="NatNet command port (default 1510)")
    p.add_argument("--data-port", type=port, metavar="PORT", help="NatNet data port (default 1511; 3.0+ servers say theirs)")
    p.add_argument("--multicast-group", metavar="ADDR", help="default 239.255.42.99 (3.0+ servers say theirs)")
    p.add_argument("--up-axis", choices=("y", "z"), help="Motive's up axis (default y)")
    p.add_argument("--frames", type=positive(int), metavar="N", help="stop after N frames")
    p.add_argument("--seconds", type=positive(float), metavar="S",
                   help="stop after S seconds (default 2, or none when --frames is given)")
    p.add_argument("--timeout", type=positive(float), default=2.0, metavar="S",
                   help="give up when the server is silent this long (default 2 s)")
    p.add_argument("--gap", type=positive(float), default=0.25, metavar="S",
                   help="a silence longer than S seconds inside the window is the stream dying "
                        "(default 0.25 s: 30 frames at 120 Hz)")
    p.add_argument("--mission", metavar="MISSION", help="take defaults from this mission's mocap section")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")


def _settings(args):
    from drivers.natnet.messages import DEFAULT_COMMAND_PORT, DEFAULT_DATA_PORT, DEFAULT_MULTICAST_GROUP

    cfg = {"server": "127.0.0.1", "transport": None, "command_port": DEFAULT_COMMAND_PORT,
           "data_port": DEFAULT_DATA_PORT, "multicast_group": DEFAULT_MULTICAST_GROUP, "up_axis": "y"}
    boats = {}
    if args.mission:
        from ground_station.mission.loader import load_mission

        mission = load_mission(args.mission)
        cfg.update({k: mission.mocap[k] for k in cfg if k in mission.mocap})
        boats = {b.rigid_body_id: b.name for b in mission.boats}
    for key in ("server", "transport", "command_port", "data_port", "multicast_group", "up_axis"):
        value = getattr(args, key)
        if value is not None:
            cfg[key] = value
    if cfg["command_port"] == cfg["data_port"]:
        raise UsageError(f"command port and data port must differ (both {cfg['data_port']})")
    return cfg, boats


def watch(args, clock=time.monotonic):
    """Collect the report (a dict); raises FlotillaError when nothing streams."""
    from drivers.mocap import open_mocap
    from drivers.natnet.client import NatNetTimeout

    cfg, boats = _settings(args)
    seconds = args.seconds if args.seconds is not None else (None if args.frames else 2.0)
    source = open_mocap("natnet", local=args.local, connect_timeout_s=args.timeout, clock=clock, **cfg)
    bodies = {}
    frames = 0
    first = last = None          # (local s, mocap s, frame number)
    missed = 0
    stalled = False
    gaps = []                    # (start s into the window, length s) of silences > --gap
    try:
        info = source.connect()
        client = source.client
        start = clock()
        last_arrival = start
        while True:
            now = clock()
            if args.frames and frames >= args.frames:
                break
            if seconds is not None and now - start >= seconds:
                break
            if now - last_arrival >= args.timeout:
                stalled = True
                break
            budget = args.timeout - (now - last_arrival)
            if seconds is not None:
                budget = min(budget, seconds - (now - start))
            frame = source.poll(max(0.0, min(budget, 0.25)))
            if frame is None:
                continue
            if frame.received_s - last_arrival > args.gap and frames:
                gaps.append((last_arrival - start, frame.received_s - last_arrival))
            last_arrival = frame.received_s
            if last is not None and frame.frame_number > last[2] + 1:
                missed += frame.frame_number - last[2] - 1
            last = (frame.received_s, frame.timestamp_s, frame.frame_number)
            first = first or last
            frames += 1
            for rb_id, pose in frame.poses.items():
                b = bodies.setdefault(rb_id, {"frames": 0, "valid_frames": 0})
                b["frames"] += 1
                b["valid_frames"] += int(pose.valid)
                b["pose"] = pose
        end = clock()
        elapsed = end - start
        if frames and end - last_arrival > args.gap:       # silent up to the end (or the timeout)
            gaps.append((last_arrival - start, end - last_arrival))
        names = source.rigid_body_names
        stats = client.stats
        where = (f"{client.transport} {client.multicast_group}:{client.data_port}"
                 if client.transport == "multicast" else f"unicast to {client.local}")
        if frames == 0:
            raise NatNetTimeout(
                f"{info.app_name} {'.'.join(map(str, info.app_version))} at {cfg['server']}:"
                f"{cfg['command_port']} answered (NatNet {info.version_text}) but no frame of data "
                f"arrived in {elapsed:.1f} s ({where}): check Broadcast Frame Data, Transmission "
                f"Type and Local Interface in Motive's streaming settings")
    finally:
        source.close()

    def rate(i):
        span = last[i] - first[i]
        return (frames - 1) / span if frames > 1 and span > 0 else None

    stream_span = last[1] - first[1]
    report = {
        "server": {"host": cfg["server"], "command_port": cfg["command_port"], **info.as_dict()},
        "transport": client.transport,
        "data_port": client.data_port,
        "multicast_group": client.multicast_group if client.transport == "multicast" else None,
        "up_axis": cfg["up_axis"],
        "seconds": round(elapsed, 3),
        "frames": frames,
        "rate_hz": rate(0),
        "stream_rate_hz": ((last[2] - first[2]) / stream_span if stream_span > 0 else None),
        "missed_frames": missed,
        "dropped": sum(stats["dropped"].values()),
        "dropped_by_reason": dict(stats["dropped"]),
        "stalled": stalled,
        "window_rate_hz": frames / elapsed if elapsed > 0 else None,
        "gap_s": args.gap,
        "gaps": [{"from_s": round(a, 3), "length_s": round(b, 3)} for a, b in gaps],
        "notes": list(client.notes),
        "rigid_bodies": [],
    }
    for rb_id in sorted(set(bodies) | set(names)):
        b = bodies.get(rb_id, {"frames": 0, "valid_frames": 0})
        pose = b.get("pose")
        report["rigid_bodies"].append({
            "id": rb_id, "name": names.get(rb_id), "boat": boats.get(rb_id),
            "x_m": _num(pose.x_m) if pose else None, "y_m": _num(pose.y_m) if pose else None,
            "yaw_rad": _num(pose.yaw_rad) if pose else None,
            "tracked": bool(pose.valid) if pose else False,
            "frames": b["frames"], "valid_frames": b["valid_frames"],
        })
    return report


def _num(v):
    return float(v) if math.isfinite(v) else None


def _fmt(v, spec, none="-"):
    return none if v is None else format(v, spec)


def render(report):
    s = report["server"]
    lines = [
        f"server     {s['host']}:{s['command_port']}  {s['app_name']} {s['app_version']}  "
        f"NatNet {s['natnet_version']}",
        f"stream     {report['transport']}"
        + (f" {report['multicast_group']}" if report["multicast_group"] else "")
        + f"  data port {report['data_port']}  up axis {report['up_axis']}",
        f"frames     {report['frames']} in {report['seconds']:.2f} s  "
        f"rate {_fmt(report['rate_hz'], '.1f')} Hz (stream clock {_fmt(report['stream_rate_hz'], '.1f')} Hz,"
        f" window {_fmt(report['window_rate_hz'], '.1f')} Hz)"
        f"  missed {report['missed_frames']}",
        f"dropped    {report['dropped']}"
        + (" (" + ", ".join(f"{k} {v}" for k, v in sorted(report["dropped_by_reason"].items())) + ")"
           if report["dropped"] else ""),
    ]
    for g in report["gaps"]:
        lines.append(f"warning    no frame for {g['length_s']:.2f} s from {g['from_s']:.2f} s into the "
                     f"{report['seconds']:.2f} s window (over {report['gap_s']:g} s: the stream died"
                     + (" and did not come back)" if report["stalled"] else ")"))
    for note in report["notes"]:
        lines.append(f"note       {note}")
    lines.append("rigid bodies (tank frame: x, y metres; yaw degrees CCW from +x)")
    if not report["rigid_bodies"]:
        lines.append("  none: define rigid bodies in Motive and enable streaming them")
    else:
        lines.append(f"  {'id':>4}  {'name':<16} {'x_m':>8} {'y_m':>8} {'yaw_deg':>8}  {'state':<8} tracked/seen")
        for b in report["rigid_bodies"]:
            yaw = None if b["yaw_rad"] is None else math.degrees(b["yaw_rad"])
            name = b["name"] or "?"
            if b["boat"]:
                name = f"{name} ({b['boat']})"
            state = "tracked" if b["tracked"] else ("LOST" if b["frames"] else "absent")
            lines.append(f"  {b['id']:>4}  {name:<16} {_fmt(b['x_m'], '8.3f'):>8} {_fmt(b['y_m'], '8.3f'):>8} "
                         f"{_fmt(yaw, '8.1f'):>8}  {state:<8} {b['valid_frames']}/{b['frames']}")
    return "\n".join(lines)


def run(args):
    if args.mocap_command != "watch":
        raise FlotillaError(f"unknown mocap action {args.mocap_command!r}")
    report = watch(args)
    if args.json:
        print(json.dumps(report, sort_keys=True))
    else:
        print(render(report))
    if report["gaps"]:
        g = max(report["gaps"], key=lambda g: g["length_s"])
        print(f"flotilla mocap: the stream went silent for {g['length_s']:.2f} s, {g['from_s']:.2f} s "
              f"into the {report['seconds']:.2f} s window ({report['frames']} frames, "
              f"{_fmt(report['window_rate_hz'], '.1f')} Hz over the window)", file=sys.stderr)
        return 4
    return 0
