"""The optional ``switching`` setting: who draws the switches.

::

    switching: station            # default: the daemon's allocator draws them, go commands carry them
    switching: onboard            # the boats draw their own from the broadcast counts
    switching:                    # the same, with the broadcast rates written out
      mode: onboard
      counts_rate_hz: 2           # FLOTILLA_COUNTS repeated this often (and at once on every change)
      setup_period_s: 2           # the switching configuration repeated this often

Returns a dict with every key present. Onboard switching is limited by the
boats' tables (drivers/mavlink/switching.py: 8 tasks, 8 edges, 255 boats per
task, task centres within +-32.767 m).
"""

from drivers.mavlink.switching import MAX_EDGES, MAX_TASKS

from . import fields as f

MODES = ("station", "onboard")
SWITCHING_DEFAULTS = {"mode": "station", "counts_rate_hz": 2.0, "setup_period_s": 2.0}


def read_switching(node, tasks, edges, n_robots):
    out = dict(SWITCHING_DEFAULTS)
    if node is None:
        return out
    if node.kind == "scalar":
        out["mode"] = f.string(node, choices=MODES)
        where = node
    else:
        m = f.mapping(node, tuple(SWITCHING_DEFAULTS), what="station, onboard or a mapping {mode, ...}")
        if "mode" in m:
            out["mode"] = f.string(m["mode"], choices=MODES)
        if "counts_rate_hz" in m:
            out["counts_rate_hz"] = f.number(m["counts_rate_hz"], 0, 50, lo_open=True, unit="Hz")
        if "setup_period_s" in m:
            out["setup_period_s"] = f.number(m["setup_period_s"], 0.1, 60, unit="s")
        where = m.get("mode", node)
    if out["mode"] == "onboard":
        if len(tasks) > MAX_TASKS:
            raise where.error(f"onboard: {len(tasks)} tasks, the boats' switching table holds {MAX_TASKS}")
        if len(edges) > MAX_EDGES:
            raise where.error(f"onboard: {len(edges)} edges, the boats' switching table holds {MAX_EDGES}")
        if n_robots > 255:
            raise where.error(f"onboard: {n_robots} boats, FLOTILLA_COUNTS carries at most 255 per task")
        for t in tasks:
            if any(abs(c) > 32.767 for c in t.position_m):
                raise where.error(f"onboard: task {t.name} at {t.position_m} m is outside +-32.767 m "
                                  "(FLOTILLA_SWITCH_TASKS sends mm in int16)")
    return out


__all__ = ["read_switching", "SWITCHING_DEFAULTS", "MODES"]
