"""The printed report of one run (plain text, one screen a section)."""

from __future__ import annotations


MAX_BOATS_LISTED = 12      # more boats: only those that switched are named


def _r(v, d=2):
    return "-" if v is None else f"{v:.{d}f}"


def _rng(r, d=2):
    return "-" if r is None else f"[{r[0]:.{d}f}, {r[1]:.{d}f}]"


def render_run(rep):
    L = []
    win = rep["window"]
    state = "complete" if rep["complete"] else (
        f"CUT SHORT: reported up to its last record at {rep['last_record_s']:.3f} s")
    L.append(f"{rep['file']}: {rep['mission']} ({rep['mission_path']}), seed {rep['seed']}, "
             f"{rep['switching']} switching, policy {rep['policy']}"
             + (", transit-aware" if rep["transit_aware"] else "") + f"; {state}")
    if win is None:
        L.append("  the mission never started: nothing to report beyond the events below")
    else:
        L.append(f"  window {win['start_s']:.3f} s to {win['end_s']:.3f} s: {win['duration_s']:.1f} s "
                 f"of switching, {win['paused_s']:.1f} s paused; X0 {rep['x0']}")
    m = rep["model"] or {}
    ex, ssa = m.get("exact"), m.get("ssa")
    per = rep["switches_per_boat"]
    shown = per if len(per) <= MAX_BOATS_LISTED else {k: v for k, v in per.items() if v}
    rest = "" if len(shown) == len(per) else f"; {len(per) - len(shown)} others 0"
    line = f"  switches {rep['switches']} (per boat: " + ", ".join(
        f"{k} {v}" for k, v in shown.items()) + rest + ")"
    if ex:
        line += f"; model E {ex['switches']:.2f}"
    if ssa:
        line += f", 95% one run {_rng(ssa['switches']['range'], 0)}"
    L.append(line)
    if rep["final_counts"]:
        L.append("  final counts " + ", ".join(f"{k} {v}" for k, v in rep["final_counts"].items())
                 + "; target " + ", ".join(f"{k} {v}" for k, v in zip(rep["tasks"], rep["target"])))
    L.append("")
    L.append("  time averages over the window (boats; variance boats^2), against the model from X0 "
             f"over the same {_r(rep['duration_s'], 1)} s"
             + (f" ({m['replicas']} SSA runs for E and the 95% range of one run):" if ssa else ":"))
    L.append("  task  mean  model E  95% one run     variance  model E  95% one run     "
             "RV    model E  95% one run     band (stationary)")
    for t in rep["tasks"]:
        ta = rep["time_average"][t]
        s = (ssa or {}).get("tasks", {}).get(t, {})
        band = ((m.get("band") or {}).get("tasks") or {}).get(t)
        e_mean = ex["time_average_mean"][t] if ex else s.get("mean")
        L.append(f"  {t:<5} {_r(ta['mean']):>5} {_r(e_mean):>8}  {_rng(s.get('mean_range')):<14} "
                 f"{_r(ta['variance']):>8} {_r(s.get('variance')):>8}  {_rng(s.get('variance_range')):<14} "
                 f"{_r(ta['relative_variance']):>5} {_r(s.get('relative_variance')):>8}  "
                 f"{_rng(s.get('relative_variance_range')):<14} "
                 + ("-" if band is None else f"{band['mean']:.2f} +- 2 sd: {_rng(band['band'])}"))
    tr = rep["travel"]
    L.append("")
    ts = tr["transit_s"]
    L.append(f"  travel: {tr['transits']} go commands, {tr['arrived']} arrived "
             f"(mean {_r(ts['mean'], 1)} s, median {_r(ts['median'], 1)} s, max {_r(ts['max'], 1)} s), "
             f"{tr['retasked_in_transit']} re-tasked in transit; boat-time in transit "
             + ("-" if tr["transit_fraction"] is None else f"{100 * tr['transit_fraction']:.1f}%")
             + f" ({tr['in_transit_s']:.1f} boat-s)")
    for pair, v in tr["by_pair"].items():
        L.append(f"    {pair:<10} {v['n']:3d} x  mean {v['mean_s']:5.1f} s  max {v['max_s']:5.1f} s")
    L.append("")
    for lk in rep["links"] or [rep["link"]]:
        _link_line(L, lk)
    L.append("")
    L.append(f"  events ({len(rep['events'])}): failsafes, e-stops, operator actions, pauses, outages")
    for e in rep["events"]:
        L.append(f"    {e['t_s']:9.3f} s  {e['kind']:<9} {e['text']}")
    return "\n".join(L)


def _link_line(L, lk):
    radio = f" (radio {lk['radio']})" if lk.get("radios", 1) > 1 else ""
    L.append(f"  link{radio}: {lk['samples']} samples; mocap mean {_r(lk['mocap_hz_mean'], 1)} Hz, "
             f"min {_r(lk['mocap_hz_min'], 1)} Hz, {lk['mocap_frames_lost']} frames lost; UART peak "
             f"{_r(lk['bytes_out_per_s_max'], 0)} B/s out, {_r(lk['bytes_in_per_s_max'], 0)} B/s in; "
             f"{lk['tx_failures']} TX failures, {lk['no_ack']} no-ACK reports")
