"""One run's report as plain data: the record's figures beside the model's.

:func:`report_run` reads the file, computes :mod:`.figures` and
:mod:`.model_side`, and returns ``(report, extras)``: ``report`` JSON-able
(``flotilla report --json``), ``extras`` what the plots need besides
(the counts series, the poses, the mission).
"""

from __future__ import annotations

from . import figures as F
from .model_side import REPLICAS, prediction
from .run import load_run


def report_run(path, replicas=REPLICAS, model_seed=0, model=True):
    run = load_run(path)
    mission = run.mission()
    fig = F.figures(run, mission)
    win = fig["window"]
    pred = None
    if model and win is not None and fig["x0"] is not None:
        pred = prediction(run, mission, fig["x0"], win["duration_s"], replicas, model_seed)
    cfg = run.config or {}
    sw = fig["switches"]
    tr = dict(fig["travel"])
    legs = tr.pop("legs")
    out = {
        "file": str(run.path),
        "complete": run.finished and bool(win and win["finished"]),
        "last_record_s": run.last_us / 1e6,
        "mission": mission.name,
        "mission_path": mission.source,
        "seed": run.seed,
        "policy": cfg.get("policy"),
        "transit_aware": cfg.get("transit_aware"),
        "switching": cfg.get("switching", "station"),
        "agents": run.metadata.get("flotilla", {}).get("agents"),
        "tasks": list(mission.task_names),
        "target": [int(v) for v in mission.target],
        "window": win,
        "duration_s": None if win is None else win["duration_s"],
        "paused_s": None if win is None else win["paused_s"],
        "x0": fig["x0"],
        "switches": sw["total"],
        "switches_per_boat": sw["per_boat"],
        "switch_log": [{"t_s": t, "boat": b, "src": mission.task_names[s], "dst": mission.task_names[d]}
                       for t, b, s, d in sw["list"]],
        "final_counts": fig["final_counts"],
        "time_average": fig["time_average"],
        "travel": tr,
        "legs": [{"boat": b, "t_s": t0, "arrived_s": ta, "src": mission.task_names[s],
                  "dst": mission.task_names[d]} for b, t0, ta, s, d in legs],
        "link": {k: v for k, v in fig["link"].items() if k != "series"},
        "links": [{k: v for k, v in lk.items() if k != "series"} for lk in fig["links"]],
        "events": [{"t_s": t, "kind": k, "text": s} for t, k, s in fig["events"]],
        "model": None if pred is None else {k: v for k, v in pred.items() if k != "ssa"},
    }
    if pred is not None and pred["ssa"] is not None:
        out["model"]["ssa"] = {k: v for k, v in pred["ssa"].items() if k != "per_run_switches"}
    fig["_counts"] = F.counts_series(run)
    extras = {"run": run, "mission": mission, "figures": fig, "model": pred}
    return out, extras
