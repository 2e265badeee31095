"""Rows of the reproduction table and their text, markdown and JSON forms."""

import math

QUANTITY_LABEL = {"mean": "E[X]", "variance": "Var[X]", "relative_variance": "RV = Var/E",
                  "five_trial_mean": "switches, mean of 5 trials", "single_trial": "switches, one trial",
                  "expected_switches": "expected switches"}


def _fmt(v, digits=3):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"


def _interval(est):
    if est is None:
        return "-"
    v, lo, hi = est
    if not math.isfinite(lo):
        return _fmt(v)
    return f"{_fmt(v)} [{_fmt(lo)}, {_fmt(hi)}]"


def _stationary_rows(res):
    sc, mission = res["scenario"], res["mission"]
    names = mission.task_names
    exact, sim = res["exact"], res["sim"]
    rows = []
    for q in sc.quantities:
        paper = sc.paper.get(q)
        for k, task in enumerate(names):
            p = paper[k] if paper is not None else None
            ex = exact[q][k]
            est = sim["estimates"][q][k] if ex is not None else None  # RV undefined where E[X] = 0
            single = sim["single_run"][q][k]
            rows.append({"scenario": sc.key, "label": sc.label, "quantity": q, "task": task,
                         "paper": p, "exact": ex, "simulation": est, "single_run_95": single,
                         "note": _stationary_note(res, q, k, p, ex, single)})
    return rows


def _stationary_note(res, q, k, paper, exact, single):
    sc, mission = res["scenario"], res["mission"]
    if paper is None:
        d = res["design"]
        if d is not None and d.absorbing:
            return "no paper figure; designed betas make the target absorbing (variance 0 once there)"
        if d is not None and q in ("variance", "relative_variance"):
            other = [f"beta = 0: {_fmt(float(getattr(d.zero, q)[k]))}"]
            if d.given is not None:
                other.insert(0, f"mission's betas: {_fmt(float(getattr(d.given, q)[k]))}")
            return "no paper figure (designed betas); exact with " + ", ".join(other)
        return "no paper figure (designed betas)"
    notes = []
    if q == "mean" and k == 0:
        total = sum(sc.paper["mean"])
        if abs(total - mission.n_robots) > 0.5:
            notes.append(f"the paper's means sum to {total:g}, not N = {mission.n_robots}")
    if exact is None:
        notes.append(f"{mission.task_names[k]} is empty in the long run with our K, so RV is undefined; "
                     "the paper's K evidently let robots in")
    elif abs(paper - exact) <= 0.005 + 0.01 * abs(exact):
        notes.append("agrees")
    else:
        lo, hi = single
        inside = lo - 1e-9 <= paper <= hi + 1e-9
        where = "inside" if inside else "outside"
        notes.append(f"paper's single-run sample is {where} the model's single-run 95% range "
                     f"[{_fmt(lo)}, {_fmt(hi)}]")
        if not inside and sc.reasons:
            notes.append(sc.reasons[0].split(":")[0].split(",")[0])
    return "; ".join(notes)


def _switch_rows(res):
    sc = res["scenario"]
    exact = res["exact"]["expected_switches"]
    sim = res["sim"]
    rows = []
    items = list(sc.paper.items()) or [("expected_switches", None)]
    for q, paper in items:
        spread = sim["five_trial_mean"] if q == "five_trial_mean" else sim["single_run"]
        if paper is None:
            d = res["design"]
            a = d.absorption if d is not None else {}
            note = "no paper figure (designed betas)"
            if d is not None and d.absorbing and a.get("unique_closed_class"):
                note = (f"no paper figure; target absorbing: reached after {a['expected_time_to_target_s']:.3g} s "
                        f"and {a['expected_switches_to_target']:.3g} switches on average, none after")
        else:
            lo, hi = spread
            inside = lo <= paper <= hi
            what = "a 5-trial mean" if q == "five_trial_mean" else "one trial"
            note = (f"{'inside' if inside else 'outside'} the model's 95% range of {what} "
                    f"[{_fmt(lo)}, {_fmt(hi)}]")
            if not inside and sc.reasons:
                note += "; " + sc.reasons[0].split(";")[0]
        rows.append({"scenario": sc.key, "label": sc.label, "quantity": q, "task": None, "paper": paper,
                     "exact": exact, "simulation": sim["estimate"], "single_run_95": spread, "note": note})
    return rows


def rows_of(res):
    return _stationary_rows(res) if res["scenario"].kind == "stationary" else _switch_rows(res)


HEADER = ("scenario", "quantity", "task", "paper", "exact", "simulation [95% CI]", "paper-style sample 95%", "note")


def _cells(row):
    sr = row["single_run_95"]
    paper = "-" if row["paper"] is None else f"{row['paper']:g}"
    return (row["label"], QUANTITY_LABEL.get(row["quantity"], row["quantity"]), row["task"] or "all",
            paper, _fmt(row["exact"], 4), _interval(row["simulation"]),
            f"[{_fmt(sr[0])}, {_fmt(sr[1])}]", row["note"])


def text_table(rows):
    cells = [HEADER] + [_cells(r) for r in rows]
    widths = [max(len(c[i]) for c in cells) for i in range(len(HEADER) - 1)]
    out = []
    for c in cells:
        out.append("  ".join(v.ljust(w) for v, w in zip(c[:-1], widths)) + "  " + c[-1])
    return "\n".join(out)


def markdown_table(rows):
    out = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    for r in rows:
        out.append("| " + " | ".join(c.replace("|", "/") for c in _cells(r)) + " |")
    return "\n".join(out)


def json_rows(rows):
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v

    return [{k: clean(v) for k, v in r.items()} for r in rows]
