"""A recorded run's figures: what ``flotilla report`` prints, as plain data.

All from the record, in seconds of the record's clock (simulated in
``--sim``, the daemon's monotonic clock on hardware), robots, metres:

* the window: the mission's start (``/daemon/alloc`` start, else
  ``/daemon/phase`` started), its end (``/daemon/phase`` finished
  ``end_s``, else its record time; a file cut short ends at its last
  record) and the pauses (``/daemon/phase`` paused / resumed, at their
  ``time_s``: the allocation's step, which on the wall clock comes a little
  before the record's time);
* switches: ``/daemon/switch``, total, per boat, their times;
* occupancy: ``/daemon/counts``, X as a step function from each record's
  ``time_s`` (the step it holds from), and its time average and variance over
  the window without the paused time, exactly as the daemon's summary
  integrates it;
* travel: per switch, the go command to the first mocap pose (``/mocap/frame``)
  within the capture radius of its task, per pair of tasks, and the
  boat-time in transit;
* link health: ``/daemon/link_stats`` over time;
* events: every operator request (``/daemon/operator``), pause, stall, link
  outage (``/daemon/link``), lost peer (``/daemon/peer``), the radio bridge's
  safety holds (``/daemon/safety``), failed or unanswered commands
  (``/daemon/command``) and each boat's failsafes and e-stops as its telemetry
  reported them (``/station/rx`` FLOTILLA_BOAT_STATUS).
"""

from __future__ import annotations

import math

import numpy as np

BOAT_STATES = ("IDLE", "GO", "CIRCLE", "FAILSAFE", "ESTOP")
FAILSAFE_BITS = ((1, "POSE_LOST"), (2, "GCS_LOST"))
COMMAND_TROUBLE = ("failed", "unresponsive")    # superseded: a newer go replaced it (normal)


def _s(t_us):
    return t_us / 1e6


def window(run):
    """``{"start_s", "end_s", "finished", "pauses": [[a, b], ...], "paused_s",
    "duration_s"}``: the time of switching (end minus start minus the pauses, as the
    summary's ``duration_s``); None when the mission never started."""
    start = None
    for _t, m in run.topic("/daemon/alloc"):
        if m.get("call") == "start":
            start = float(m["time_s"])
    phases = run.topic("/daemon/phase")
    for t, m in phases:
        if m.get("phase") == "started" and start is None:
            start = m.get("started_s", _s(t))
    if start is None:
        return None
    fin = [(t, m) for t, m in phases if m.get("phase") == "finished"]
    if fin:
        t, m = fin[-1]
        end = float(m.get("end_s", _s(t)))
    else:
        end = _s(run.last_us)
    pauses, open_at = [], None
    for t, m in phases:
        ph = m.get("phase")
        if ph == "paused" and open_at is None:
            open_at = m.get("time_s", _s(t))
        elif ph == "resumed" and open_at is not None:
            pauses.append([open_at, m.get("time_s", _s(t))])
            open_at = None
    if open_at is not None:
        pauses.append([open_at, end])
    clipped = [[max(a, start), min(b, end)] for a, b in pauses if min(b, end) > max(a, start)]
    paused = sum(b - a for a, b in clipped)
    return {"start_s": start, "end_s": end, "finished": bool(fin), "pauses": clipped,
            "paused_s": paused, "duration_s": max(end - start - paused, 0.0)}


def counts_series(run):
    """(times s, X rows): every recorded X, in record order."""
    rows = run.topic("/daemon/counts")
    return (np.array([m.get("time_s", _s(t)) for t, m in rows]),
            np.array([m["x"] for _t, m in rows], dtype=float).reshape(len(rows), -1))


def time_average(run, win, n_tasks):
    """Per task (mean, variance) of X over the window without the pauses (robots, robots^2)."""
    t, x = counts_series(run)
    if win is None or win["duration_s"] <= 0 or not len(t):
        return np.full(n_tasks, math.nan), np.full(n_tasks, math.nan)
    # breakpoints: record times of X inside the window, pause edges, the window's ends
    edges = sorted({win["start_s"], win["end_s"], *[v for p in win["pauses"] for v in p],
                    *[v for v in t if win["start_s"] < v < win["end_s"]]})
    area, area2 = np.zeros(n_tasks), np.zeros(n_tasks)
    for a, b in zip(edges[:-1], edges[1:]):
        if any(p0 <= a < p1 for p0, p1 in win["pauses"]):
            continue
        k = np.searchsorted(t, a, side="right") - 1
        if k < 0:
            continue
        xa = x[k]
        area += xa * (b - a)
        area2 += xa * xa * (b - a)
    span = win["duration_s"]
    mean = area / span
    return mean, np.maximum(area2 / span - mean * mean, 0.0)


def switches(run, mission):
    """``{"total", "per_boat" {boat: n}, "times_s", "list": [(t_s, boat, src, dst)]}``."""
    sw = [(_s(t), m["boat"], int(m["src"]), int(m["dst"])) for t, m in run.topic("/daemon/switch")]
    names = [b.name for b in mission.boats] or sorted({b for _t, b, _s0, _d in sw})
    per = {n: 0 for n in (run.config or {}).get("boats", names)}
    for _t, b, _a, _d in sw:
        per[b] = per.get(b, 0) + 1
    return {"total": len(sw), "per_boat": per, "times_s": [s[0] for s in sw], "list": sw}


def poses(run):
    """{system id: array (n, 3) of t_s, x_m, y_m}: every valid mocap pose per rigid body."""
    out = {}
    for t, m in run.topic("/mocap/frame"):
        ts = _s(t)
        for sid, x, y, ok in zip(m["boat"], m["x_m"], m["y_m"], m["valid"]):
            if ok:
                out.setdefault(sid, []).append((ts, x, y))
    return {k: np.array(v, dtype=float).reshape(-1, 3) for k, v in out.items()}


def travel(run, mission, win, capture_radius_m, pose_table=None):
    """Travel as the record shows it (each switch's go command to the first pose inside
    the capture radius of its task). ``transits``, ``arrived``, ``retasked_in_transit``
    (the next command came first), ``transit_s`` {mean, median, max}, ``by_pair``
    {"t1->t2": {n, mean_s, max_s}}, ``transit_fraction`` (boat-seconds in transit over
    boat-seconds of the window) and ``legs`` [(boat, t0, t_arrival or None, src, dst)]."""
    names = {b.rigid_body_id: b.name for b in mission.boats}
    pose_table = poses(run) if pose_table is None else pose_table
    by_boat = {n: pose_table.get(sid, np.zeros((0, 3))) for sid, n in names.items()}
    task_xy = np.array([t.position_m for t in mission.tasks])
    cmds = {n: [] for n in names.values()}
    for t, b, src, dst in switches(run, mission)["list"]:
        cmds.setdefault(b, []).append((t, src, dst))
    end_s = win["end_s"] if win else _s(run.last_us)
    tasks = mission.task_names
    durations, pairs, legs, retasked, in_transit, n = [], {}, [], 0, 0.0, 0
    for name, cs in cmds.items():
        p = by_boat.get(name, np.zeros((0, 3)))
        for k, (t0, src, dst) in enumerate(cs):
            n += 1
            t_next = cs[k + 1][0] if k + 1 < len(cs) else math.inf
            after = p[p[:, 0] >= t0]
            inside = np.hypot(after[:, 1] - task_xy[dst, 0], after[:, 2] - task_xy[dst, 1]) <= capture_radius_m
            t_arr = float(after[np.argmax(inside), 0]) if inside.any() else math.inf
            if t_arr <= t_next:
                if t_arr < math.inf:
                    durations.append(t_arr - t0)
                    d = pairs.setdefault(f"{tasks[src]}->{tasks[dst]}", [])
                    d.append(t_arr - t0)
            else:
                retasked += 1
            legs.append((name, t0, t_arr if t_arr <= t_next and t_arr < math.inf else None, src, dst))
            in_transit += max(0.0, min(t_arr, t_next, end_s) - t0)
    d = np.array(durations)
    boat_s = len(names) * (win["end_s"] - win["start_s"]) if win else 0.0
    return {"transits": n, "arrived": int(d.size), "retasked_in_transit": retasked,
            "transit_s": {"mean": float(d.mean()) if d.size else None,
                          "median": float(np.median(d)) if d.size else None,
                          "max": float(d.max()) if d.size else None},
            "by_pair": {k: {"n": len(v), "mean_s": float(np.mean(v)), "max_s": float(np.max(v))}
                        for k, v in sorted(pairs.items())},
            "in_transit_s": in_transit,
            "transit_fraction": float(in_transit / boat_s) if boat_s > 0 else None,
            "legs": legs}


def link(run, radio=0):
    """``/daemon/link_stats`` of one radio (``radio``: its index; a mission with several
    records one row per radio a period) as columns (``t_s``, ``mocap_hz``,
    ``bytes_out_per_s``, ``bytes_in_per_s``, ``tx_failures``, ``mocap_frames_lost``,
    ``no_ack``: totals) and the run's extremes; ``radios``: how many radios recorded."""
    every = run.topic("/daemon/link_stats")
    radios = sorted({m.get("radio", 0) for _t, m in every})
    rows = [(t, m) for t, m in every if m.get("radio", 0) == radio]
    col = {k: [m.get(k) for _t, m in rows] for k in ("mocap_hz", "bytes_out_per_s", "bytes_in_per_s",
                                                     "tx_failures", "mocap_frames_lost")}
    col["t_s"] = [_s(t) for t, _m in rows]
    col["no_ack"] = [sum((m.get("no_ack") or {}).values()) for _t, m in rows]
    last = rows[-1][1] if rows else {}
    hz = [v for v in col["mocap_hz"] if v is not None]
    return {"series": col, "samples": len(rows), "radio": radio, "radios": len(radios),
            "mocap_hz_min": min(hz) if hz else None, "mocap_hz_mean": float(np.mean(hz)) if hz else None,
            "bytes_out_per_s_max": max((v for v in col["bytes_out_per_s"] if v is not None), default=None),
            "bytes_in_per_s_max": max((v for v in col["bytes_in_per_s"] if v is not None), default=None),
            "tx_failures": last.get("tx_failures", 0), "mocap_frames_lost": last.get("mocap_frames_lost", 0),
            "no_ack": sum((last.get("no_ack") or {}).values()),
            "bytes_in": last.get("bytes_in"), "bytes_out": last.get("bytes_out")}


def _failsafe_names(bits):
    return "+".join(n for b, n in FAILSAFE_BITS if bits & b) or "none"


def events(run, mission):
    """Every failsafe, e-stop, operator action, pause, stall, link outage, lost peer, safety
    hold and troubled command, as ``[(t_s, kind, one-line text)]`` in time order."""
    boats = {b.system_id: b.name for b in mission.boats}
    out = []
    for t, m in run.topic("/daemon/operator"):
        who = m.get("sender") or "?"
        tgt = m.get("target") or "all"
        detail = f": {m['detail']}" if m.get("detail") else ""
        out.append((_s(t), "operator", f"{m.get('action')} {tgt} from {who}: {m.get('result')}{detail}"))
    for t, m in run.topic("/daemon/phase"):
        ph = m.get("phase")
        if ph in ("paused", "resumed", "stalled"):
            why = f" ({m['reason']})" if m.get("reason") else ""
            out.append((_s(t), ph, f"switching {ph}{why}, X = {m.get('x')}"))
        elif ph in ("started", "finished"):
            out.append((_s(t), ph, f"mission {ph}, X = {m.get('x')}"))
    for t, m in run.topic("/daemon/link"):
        out.append((_s(t), "link", " ".join(f"{k}={v}" for k, v in m.items())))
    for t, m in run.topic("/daemon/peer"):
        if not m.get("alive"):
            out.append((_s(t), "peer", f"{m.get('node')}: lost {m.get('peer')} ({m.get('why')})"))
    for t, m in run.topic("/daemon/safety"):
        out.append((_s(t), "safety", " ".join(f"{k}={v}" for k, v in m.items())))
    for t, m in run.topic("/daemon/command"):
        if m.get("event") in COMMAND_TROUBLE:
            name = boats.get(m.get("boat"), m.get("boat"))
            out.append((_s(t), "command", f"{name}: {m.get('command')} id {m.get('command_id')} "
                        f"{m.get('event')} after {m.get('attempts')} attempt(s)"))
    last = {}
    for t, m in run.topic("/station/rx"):
        if m.get("message") != "FLOTILLA_BOAT_STATUS":
            continue
        sid = m.get("boat")
        state, fs = int(m.get("state", 0)), int(m.get("failsafe", 0) or 0)
        bad = (state >= 3, fs)
        prev = last.get(sid, (False, 0))
        last[sid] = bad
        if bad == prev:
            continue
        name = boats.get(sid, f"boat{sid}")
        sname = BOAT_STATES[state] if 0 <= state < len(BOAT_STATES) else str(state)
        if bad[0] or bad[1]:
            out.append((_s(t), "failsafe", f"{name}: {sname}" + (f", failsafe {_failsafe_names(fs)}"
                                                                     if fs else "")))
        else:
            out.append((_s(t), "failsafe", f"{name}: back to {sname} (failsafe cleared)"))
    out.sort(key=lambda e: e[0])
    return out


def figures(run, mission):
    """Everything above for one run (no model): a dict of plain values."""
    from ..daemon.components.allocation import daemon_settings

    win = window(run)
    cfg = run.config or {}
    capture = cfg.get("capture_radius_m",
                      mission.circle_radius_m + daemon_settings(mission)["capture_margin_m"])
    mean, var = time_average(run, win, mission.n_tasks)
    t, x = counts_series(run)
    names = mission.task_names
    with np.errstate(divide="ignore", invalid="ignore"):
        rv = np.where(mean > 0, var / np.where(mean > 0, mean, 1.0), math.nan)
    x0 = None
    for _t, m in run.topic("/daemon/phase"):
        if m.get("phase") == "started":
            x0 = [int(v) for v in m["x"]]
    return {
        "window": win,
        "x0": x0,
        "switches": switches(run, mission),
        "final_counts": dict(zip(names, (int(v) for v in x[-1]))) if len(x) else None,
        "time_average": {n: {"mean": float(a), "variance": float(b),
                             "relative_variance": None if math.isnan(c) else float(c)}
                         for n, a, b, c in zip(names, mean, var, rv)},
        "travel": travel(run, mission, win, capture),
        "link": link(run),
        "links": [link(run, k) for k in sorted({m.get("radio", 0) for _t, m in
                                                run.topic("/daemon/link_stats")})],
        "events": events(run, mission),
        "capture_radius_m": capture,
    }
