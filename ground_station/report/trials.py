"""Several recorded runs as the paper's trial tables (``flotilla report A.mcap B.mcap ...``).

Runs are grouped by setting: the mission, the beta the allocator used
(recorded), the counting policy, transit-awareness, the boat code and the
window's length. Per setting: the trials' switches (mean, sd, each), the
paper's five-trial mean where the mission is the paper's tank experiment, the
model's expectation over the same window from the same X0 and its 95 % ranges
for one trial and for the mean of as many trials; then the allocation: the
trials' time-averaged mean and variance per task, averaged over the trials,
against the model's expectation and one trial's 95 % range.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..reproduce.scenarios import SCENARIOS


def beta_label(model):
    vals = sorted(set((model or {}).get("beta", {}).values()))
    if not vals:
        return "beta ?"
    if vals == [0.0]:
        return "beta = 0"
    if len(vals) == 1:
        return f"beta = {vals[0]:g}"
    return "beta " + ", ".join(f"{k} {v:g}" for k, v in model["beta"].items())


def paper_five_trial_mean(mission_path, beta):
    """The paper's five-trial mean of switches for this mission file and beta (or None)."""
    name = Path(mission_path or "").name
    for sc in SCENARIOS:
        if sc.kind == "switches" and sc.mission == name and sc.beta == "mission" \
                and "five_trial_mean" in sc.paper:
            return sc.paper["five_trial_mean"] if beta != "designed" else None
    return None


def setting_key(rep):
    return (rep["mission"], beta_label(rep["model"]), ",".join(sorted(set((rep["agents"] or "?")
                                                                         .split(",")))),
            rep["policy"] or "?", "?" if rep["transit_aware"] is None else bool(rep["transit_aware"]),
            round(rep["duration_s"] or 0.0, 3))     # "?": a recording from before /daemon/config


def _mean_sd(v):
    a = np.asarray(v, dtype=float)
    return float(a.mean()), (float(a.std(ddof=1)) if a.size > 1 else math.nan)


def tables(reports, models):
    """``{"settings": [...]}``: one entry per setting (module docstring). ``models``:
    {file: the model side with its ``per_run_switches``} of each report."""
    groups = {}
    for rep in reports:
        groups.setdefault(setting_key(rep), []).append(rep)
    out = []
    for key in sorted(groups, key=lambda k: (k[0], k[1] != "beta = 0", k[1], str(k[2:]))):
        reps = groups[key]
        sw = [r["switches"] for r in reps]
        mean, sd = _mean_sd(sw)
        m = models.get(reps[0]["file"]) or {}
        ex, ssa = m.get("exact"), m.get("ssa")
        n = len(reps)
        mean_range = None
        if ssa is not None:
            per = np.asarray(ssa["per_run_switches"], dtype=float)
            k = per.size // n * n
            if k >= n:
                mean_range = np.percentile(per[:k].reshape(-1, n).mean(axis=1), [2.5, 97.5]).tolist()
        tasks = reps[0]["tasks"]
        alloc = {}
        for t in tasks:
            alloc[t] = {
                "mean": float(np.mean([r["time_average"][t]["mean"] for r in reps])),
                "variance": float(np.mean([r["time_average"][t]["variance"] for r in reps])),
                "final_sum": int(sum((r["final_counts"] or {}).get(t, 0) for r in reps)),
                "model_mean": (ex["time_average_mean"][t] if ex else
                               (ssa["tasks"][t]["mean"] if ssa else None)),
                "model_mean_range": ssa["tasks"][t]["mean_range"] if ssa else None,
                "model_variance": ssa["tasks"][t]["variance"] if ssa else None,
                "model_variance_range": ssa["tasks"][t]["variance_range"] if ssa else None}
        out.append({
            "mission": key[0], "beta": key[1], "agents": key[2], "policy": key[3],
            "transit_aware": key[4], "duration_s": key[5], "trials": n,
            "files": [r["file"] for r in reps], "seeds": [r["seed"] for r in reps],
            "switches": sw, "switches_mean": mean, "switches_sd": None if math.isnan(sd) else sd,
            "paper_five_trial_mean": paper_five_trial_mean(reps[0]["mission_path"], None),
            "model_switches": ex["switches"] if ex else (ssa["switches"]["mean"] if ssa else None),
            "model_one_trial_range": ssa["switches"]["range"] if ssa else None,
            "model_mean_of_trials_range": mean_range,
            "complete": all(r["complete"] for r in reps),
            "allocation": alloc})
    return {"settings": out}


def _rng(r, d=1):
    return "-" if r is None else f"[{r[0]:.{d}f}, {r[1]:.{d}f}]"


def render_tables(tab):
    L = ["Switches per trial (each run's window; the model from the same X0 over the same time):", ""]
    head = ("setting", "agents", "variant", "trials", "switches mean (sd)", "per trial",
            "paper (5 trials)", "model E", "model 95%: mean of trials", "model 95%: one trial")
    rows = []
    for s in tab["settings"]:
        sd = "-" if s["switches_sd"] is None else f"{s['switches_sd']:.1f}"
        variant = _variant(s)
        rows.append((f"{s['mission']}, {s['beta']}", s["agents"], variant, str(s["trials"]),
                     f"{s['switches_mean']:.1f} ({sd})",
                     " ".join(map(str, s["switches"])),
                     "-" if s["paper_five_trial_mean"] is None else f"{s['paper_five_trial_mean']:g}",
                     "-" if s["model_switches"] is None else f"{s['model_switches']:.2f}",
                     _rng(s["model_mean_of_trials_range"]), _rng(s["model_one_trial_range"], 0)))
    L += _table(head, rows)
    L += ["", "Allocation (mean over trials of each trial's time-averaged mean and variance per task; "
          "final counts summed):", ""]
    head = ("setting", "variant", "trials", "task", "time-avg mean", "model E", "model 95% one trial",
            "time-avg variance", "model E", "model 95% one trial", "final (sum)")
    rows = []
    for s in tab["settings"]:
        for t, a in s["allocation"].items():
            rows.append((f"{s['mission']}, {s['beta']}", _variant(s), str(s["trials"]), t,
                         f"{a['mean']:.2f}",
                         "-" if a["model_mean"] is None else f"{a['model_mean']:.2f}",
                         _rng(a["model_mean_range"], 2), f"{a['variance']:.2f}",
                         "-" if a["model_variance"] is None else f"{a['model_variance']:.2f}",
                         _rng(a["model_variance_range"], 2), str(a["final_sum"])))
    L += _table(head, rows)
    cut = [f for s in tab["settings"] if not s["complete"] for f in s["files"]]
    if cut:
        L += ["", "cut short (reported up to their last record): " + ", ".join(cut)]
    return "\n".join(L)


def _variant(s):
    return s["policy"] + {True: ", transit-aware", False: "", "?": ", ?"}[s["transit_aware"]]


def _table(head, rows):
    w = [max(len(str(c)) for c in col) for col in zip(head, *rows)]
    fmt = "  ".join(f"{{:<{x}}}" for x in w)
    return [fmt.format(*head)] + [fmt.format(*r) for r in rows]
