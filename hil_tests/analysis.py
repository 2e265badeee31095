"""What a HIL record says: circles held, failsafes, pose rates, link bytes.

Every function reads a :class:`~hil_tests.record.Record` (or its entries
read back from MCAP), so a recorded run is judged the same way as a live
one.
"""

from __future__ import annotations

import math
from collections import defaultdict

CIRCLE_TOLERANCE_M = 0.03


def truth_by_boat(record):
    """``{system_id: [(t_s, x, y, yaw)]}`` from ``/truth/pose``."""
    out = defaultdict(list)
    for t, m in record.topic("/truth/pose"):
        out[m["boat"]].append((t / 1e6, m["x_m"], m["y_m"], m["yaw_rad"]))
    return dict(out)


def go_commands(record, mission):
    """``[(t_s, boat name, task index, radius m)]`` of every go the station sent."""
    names = {t.name: i for i, t in enumerate(mission.tasks)}
    out = []
    for t, m in record.topic("/station/tx"):
        if m["kind"] == "go":
            out.append((t / 1e6, m["boat"], names[m["task"]], m.get("radius_m") or mission.circle_radius_m))
    return out


def circle_report(record, mission, boats, hold_s=5.0):
    """Per go command: when the boat settled on its circle and how well it held it.

    ``reached_s``: the start of the first stretch of at least ``hold_s`` in
    which the radius error stayed within the tolerance (passing through the
    circle on the way in does not count); None if never. ``max_error_m``:
    the largest radius error from then until the next command to that boat
    or the end; ``turned_rad``: the angle swept around the centre over that
    time (its sign is the direction: + counter-clockwise)."""
    truth = truth_by_boat(record)
    sysid = {b.name: b.system_id for b in boats}
    gos = go_commands(record, mission)
    out = []
    for k, (t0, name, task, radius) in enumerate(gos):
        later = [g[0] for g in gos[k + 1:] if g[1] == name]
        t_end = later[0] if later else math.inf
        cx, cy = mission.tasks[task].position_m
        rows = [(t, abs(math.hypot(x - cx, y - cy) - radius), math.atan2(y - cy, x - cx))
                for t, x, y, _yaw in truth.get(sysid[name], []) if t0 <= t < t_end]
        reached = None
        start = None
        for t, err, _a in rows:
            if err <= CIRCLE_TOLERANCE_M:
                start = t if start is None else start
                if t - start >= hold_s:
                    reached = start
                    break
            else:
                start = None
        worst, turned, samples = None, 0.0, 0
        if reached is not None:
            after = [(err, ang) for t, err, ang in rows if t >= reached]
            worst = max(err for err, _ in after)
            samples = len(after)
            for (_, a0), (_, a1) in zip(after, after[1:]):
                turned += math.atan2(math.sin(a1 - a0), math.cos(a1 - a0))
        out.append({"boat": name, "task": task, "sent_s": t0, "reached_s": reached,
                    "max_error_m": worst, "turned_rad": turned, "samples": samples})
    return out


def pose_rate_at_boat(record, boat_name, t0_s, t1_s):
    """Pose relays the boat's UART received per second in [t0, t1) (XBee frames whose
    MAVLink message is FLOTILLA_POSE_RELAY, decoded with the reference decoders)."""
    from drivers.mavlink import dialect
    from drivers.xbee.decoder import FrameDecoder

    dec = FrameDecoder(escaped=True)
    mav = dialect().MAVLink(None)
    mav.robust_parsing = True
    n = 0
    for t, m in record.topic("/uart"):
        if m["node"] != boat_name or m["direction"] != "host_rx":
            continue
        frames = dec.feed(bytes.fromhex(m["data"]))
        if not t0_s <= t / 1e6 < t1_s:
            continue
        for fr in frames:
            payload = getattr(fr, "payload", None)
            if payload is None:
                continue
            for msg in mav.parse_buffer(payload) or []:
                if msg.get_type() == "FLOTILLA_POSE_RELAY":
                    n += 1
    return n / (t1_s - t0_s)


def uart_bytes(record, node, direction, t0_s=0.0, t1_s=math.inf):
    return sum(len(m["data"]) // 2 for t, m in record.topic("/uart")
               if m["node"] == node and m["direction"] == direction and t0_s <= t / 1e6 < t1_s)


def motors_off_between(record, boat_id, t0_s, t1_s):
    """True when every motor record of the boat in [t0, t1] is neutral or no pulse,
    and the last one before t0 was too (the pins held that value)."""
    last = None
    for t, m in record.topic("/boat/motors"):
        if m["boat"] != boat_id:
            continue
        ts = t / 1e6
        off = all(v is None or abs(v - 1500.0) < 1e-6 for v in (m["left_us"], m["right_us"]))
        if ts <= t0_s:
            last = off
        elif ts <= t1_s and not off:
            return False
    return last is not False
