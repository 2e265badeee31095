"""How the objective depends on each edge's beta, warnings, and the design report.

:func:`sweep` varies one edge's beta at a time with the others at the
designed values and records the largest and the per-task relative variance
(Var/mean) and the expected switch rate; :func:`plot_sweep` draws it with
the reversal onset at the target marked. :func:`given_warnings` says when a
mission's own betas reverse rates at the target or sit past the optimum.
:func:`report` turns a :class:`~.beta_design.BetaDesign` into JSON-ready data
and text lines for ``flotilla design``.
"""

import math

import numpy as np

from .beta_objective import ExactObjective, edge_values
from .master import MAX_STATES, n_states
from ..plotting import pyplot, save_figure

SWEEP_POINTS = 21
PAST_OPTIMUM_STEP = 0.9     # a beta is "past its optimum" when 0.9 x beta scores lower


def _finite(v):
    return None if v is None or not math.isfinite(v) else float(v)


def _edge_names(names, edges):
    return [f"{names[i]}-{names[j]}" for i, j in edges]


def sweep(design, names, points=SWEEP_POINTS):
    """Per-edge curves of the objective against that edge's beta (others as designed)."""
    obj = design.objective_fn
    edges = obj.edges
    his = []
    for e in range(len(edges)):
        cands = [design.bounds[e], 1.5 * design.values[e], 2.0 * design.onset_target[e],
                 2.0 * design.onset_mean[e]]
        if design.given is not None:
            cands.append(1.5 * design.given.beta[e])
        his.append(max([c for c in cands if math.isfinite(c)] + [0.0]))
    fallback = max(his) if max(his) > 0 else 1.0
    out = []
    for e, name in enumerate(_edge_names(names, edges)):
        hi = his[e] if his[e] > 0 else fallback
        # An edge fixed at 0 because it cannot reach the long-run law gets a coarse grid.
        grid = set(np.linspace(0.0, hi, points if e not in design.fixed else min(points, 5)).tolist())
        grid.add(design.values[e])
        if math.isfinite(design.onset_target[e]) and design.onset_target[e] <= hi:
            grid.add(design.onset_target[e])
        if design.given is not None:
            grid.add(design.given.beta[e])
        grid = sorted(grid)
        rows = []
        for b in grid:
            x = list(design.values)
            x[e] = b
            rows.append(obj(x))
        out.append({
            "edge": name,
            "beta": [float(b) for b in grid],
            "max_relative_variance": [r.objective for r in rows],
            "relative_variance": [[float(v) for v in r.relative_variance] for r in rows],
            "switch_rate": [r.switch_rate for r in rows],
            "designed": float(design.values[e]),
            "given": None if design.given is None else float(design.given.beta[e]),
            "onset_at_target": _finite(design.onset_target[e]),
            "method": rows[0].method,
            "fixed": design.fixed.get(e),
        })
    return out


def _warnings(obj, given, zero, onset, edge_names, n_robots, designed_objective=None):
    """Warning lines about a mission's own betas ``given`` (an evaluation of ``obj``).

    Rates reversing at the target, betas past the optimum (a small cut on
    one edge lowers the objective), and a variance above beta = 0 (``zero``).
    """
    lines = [f"warning: the mission's beta {given.beta[e]:.4g} on edge {name} reverses rates at the "
             f"target (onset {onset[e]:.4g} 1/(s*robot) for N={n_robots})"
             for e, name in enumerate(edge_names) if given.beta[e] > onset[e]]
    past = []
    for e, name in enumerate(edge_names):
        if given.beta[e] > 0:
            x = list(given.beta)
            x[e] *= PAST_OPTIMUM_STEP
            if obj(x).score < given.score - 1e-12:
                past.append(name)
    if past:
        lines.append(f"warning: the mission's betas are past the optimum on {', '.join(past)}: "
                     f"lowering them lowers the objective (max RV {given.objective:.4g})")
    if given.objective > zero.objective + 1e-12:
        versus = (f" and {designed_objective:.4g} with designed betas" if designed_objective is not None
                  else "")
        lines.append(f"warning: the mission's betas raise the variance above beta = 0: max RV "
                     f"{given.objective:.4g} vs {zero.objective:.4g} without beta{versus}; "
                     f"they are too large for N={n_robots}" + ("" if versus else " (try --beta auto)"))
    return lines


def given_warnings(design, names, n_robots):
    """Warning lines for the mission's own betas (empty when there are none or all is well)."""
    if design.given is None:
        return []
    obj = design.objective_fn
    return _warnings(obj, design.given, design.zero, design.onset_target, _edge_names(names, obj.edges),
                     n_robots, design.objective)


def _evaluation_json(ev, names):
    if ev is None:
        return None
    return {"beta_per_edge": list(ev.beta), "objective": ev.objective,
            "mean": [float(v) for v in ev.mean], "variance": [float(v) for v in ev.variance],
            "relative_variance": [float(v) for v in ev.relative_variance],
            "expected_switch_rate": ev.switch_rate, "method": ev.method,
            "objective_stderr": ev.objective_stderr}


def report(design, names, n_robots, sweep_points=SWEEP_POINTS):
    """(JSON-ready dict, text lines) describing a beta design, with the per-edge sweep."""
    obj = design.objective_fn
    edge_names = _edge_names(names, obj.edges)
    data = {
        "objective": design.objective_text,
        "method": design.method,
        "per_edge": dict(zip(edge_names, design.values)),
        "designed": _evaluation_json(design.evaluation, names),
        "zero": _evaluation_json(design.zero, names),
        "given": _evaluation_json(design.given, names),
        "absorbing": design.absorbing,
        "absorption": design.absorption,
        "onset_at_target": [_finite(v) for v in design.onset_target],
        "onset_at_mean": [_finite(v) for v in design.onset_mean],
        "fixed_at_zero": {edge_names[e]: why for e, why in design.fixed.items()},
        "evaluations": design.evaluations,
        "notes": list(design.notes),
        "warnings": given_warnings(design, names, n_robots),
        "sweep": sweep(design, names, sweep_points) if sweep_points else [],
    }
    ev = design.evaluation
    lines = [f"beta design ({design.method}):",
             f"  objective: {design.objective_text}"]
    for e, name in enumerate(edge_names):
        extra = f"  (fixed: {design.fixed[e]})" if e in design.fixed else ""
        onset = design.onset_target[e]
        onset_s = f"{onset:.4g}" if math.isfinite(onset) else "never"
        lines.append(f"  {name:>12}  beta {design.values[e]:9.4g}   reversal onset at target {onset_s}{extra}")
    lines.append(f"  designed: max RV {ev.objective:.4g}, expected switch rate {ev.switch_rate:.4g} 1/s "
                 f"({ev.method}{', +- %.2g' % ev.objective_stderr if ev.method == 'simulation' else ''})")
    lines.append(f"  beta = 0: max RV {design.zero.objective:.4g}, expected switch rate "
                 f"{design.zero.switch_rate:.4g} 1/s")
    if design.given is not None:
        lines.append(f"  mission's betas: max RV {design.given.objective:.4g}, expected switch rate "
                     f"{design.given.switch_rate:.4g} 1/s")
    lines.append(f"  {'task':>8} {'mean':>9} {'variance':>9} {'RV':>7}")
    for k, name in enumerate(names):
        lines.append(f"  {name:>8} {ev.mean[k]:9.3f} {ev.variance[k]:9.3f} {ev.relative_variance[k]:7.3f}")
    if design.absorbing:
        a = design.absorption
        lines.append("  the target is absorbing: once every task holds its target count no rate is left, "
                     "so the variance and the switch rate are 0 from then on")
        if a.get("unique_closed_class"):
            lines.append(f"  it is the only closed class: reached from X0 after {a['expected_time_to_target_s']:.3g} s "
                         f"and {a['expected_switches_to_target']:.3g} switches on average")
    for note in design.notes:
        lines.append(f"  note: {note}")
    lines.extend(data["warnings"])
    return data, lines


def check_mission_betas(mission, limit=MAX_STATES):
    """Warning lines for a mission's given betas, without a full design (exact solver only).

    Uses the same checks as :func:`given_warnings` but compares against beta = 0
    only (no search). Returns [] when the state space exceeds ``limit``.
    """
    if mission.beta_auto or n_states(mission.n_robots, mission.n_tasks) > limit:
        return []
    from .beta_design import reversal_onset

    obj = ExactObjective(mission.K, mission.edges, mission.n_robots, mission.initial, limit=limit)
    return _warnings(obj, obj(edge_values(mission.beta, mission.edges)), obj([0.0] * len(mission.edges)),
                     reversal_onset(mission.K, mission.edges, mission.target),
                     _edge_names(mission.task_names, mission.edges), mission.n_robots)


def plot_sweep(path, sweep_data, names, title):
    """RV (max and per task) and switch rate against each edge's beta, onset marked."""
    plt = pyplot()

    n = len(sweep_data)
    cols = min(2, n)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(6 * cols, 3.6 * rows), squeeze=False)
    for ax, s in zip(axes.flat, sweep_data):
        b = np.asarray(s["beta"])
        rv = np.asarray(s["relative_variance"])
        ax.plot(b, s["max_relative_variance"], color="k", lw=2.2, label="max RV (objective)")
        for k, name in enumerate(names):
            if np.any(rv[:, k] > 0):
                ax.plot(b, rv[:, k], lw=1, label=f"RV {name}")
        ax.axvline(s["designed"], color="g", ls="-", lw=1, label=f"designed {s['designed']:.3g}")
        if s["given"] is not None:
            ax.axvline(s["given"], color="r", ls="--", lw=1, label=f"mission {s['given']:.3g}")
        if s["onset_at_target"] is not None:
            ax.axvline(s["onset_at_target"], color="m", ls=":", lw=1.5,
                       label=f"reversal onset at target {s['onset_at_target']:.3g}")
        ax.set_xlabel(f"beta on {s['edge']} (1/(s*robot)), others as designed")
        if s.get("fixed"):
            ax.set_title("fixed at 0: " + s["fixed"][:70], fontsize=7)
        ax.set_ylabel("Var / mean (robots)")
        ax2 = ax.twinx()
        ax2.plot(b, s["switch_rate"], color="0.6", lw=0.8, ls="-.")
        ax2.set_ylabel("switch rate (1/s, grey)", color="0.5")
        ax.legend(fontsize=6, loc="upper left")
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, "--plot-beta")


def command_extras(mission, design=None, plot_path=None):
    """What ``flotilla design`` adds about beta: (JSON keys, text lines).

    With a design (``--beta auto`` or ``beta: auto``): key ``beta_design`` (the
    designed betas, objective, predicted law, sweep, warnings) and, with
    ``plot_path``, the sweep plot. Without: key ``beta_warnings`` for the
    mission's own betas.
    """
    if design is None:
        warnings = check_mission_betas(mission)
        return {"beta_warnings": warnings}, warnings
    data, lines = report(design, mission.task_names, mission.n_robots)
    if plot_path:  # an unwritable path is save_figure's one-line UsageError
        plot_sweep(plot_path, data["sweep"], mission.task_names,
                   f"{mission.name}: stationary Var/mean against each edge's beta "
                   f"(N={mission.n_robots}, others as designed)")
        lines.append(f"beta sweep plot written to {plot_path}")
    return {"beta_design": data}, lines
