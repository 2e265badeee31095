"""Comparison plots of the reproduction (``flotilla reproduce --plot-dir``).

One PNG per group of scenarios: Example 1 (variance per task), Table 1 (RV
per task, a 3 x 3 grid) and the tank (histogram of switch counts): exact
values as bars, simulation 95% intervals as points, the paper's figures next
to them.
"""

from pathlib import Path

import numpy as np

from ..plotting import check_plot_dir, pyplot, save_figure

UNIT = {"mean": "robots", "variance": "robots^2", "relative_variance": "robots"}
PLOT_COLUMNS = 3


def _stationary_panel(ax, res):
    """Exact bars, SSA 95% intervals and the paper's bars for the scenario's spread quantity."""
    sc = res["scenario"]
    q = sc.quantities[-1]  # variance (Example 1) or RV (Table 1); the mean is in the table
    names = res["mission"].task_names
    x = np.arange(len(names))
    exact = res["exact"][q]
    ex = [v if v is not None else np.nan for v in exact]
    # No SSA point where the exact value is undefined (RV of a task that is empty in the long run).
    est = [e if (e is not None and v is not None) else None for e, v in zip(res["sim"]["estimates"][q], exact)]
    mid = [e[0] if e else np.nan for e in est]
    err = [[e[0] - e[1] if e else 0 for e in est], [e[2] - e[0] if e else 0 for e in est]]
    ax.bar(x - 0.2, ex, 0.4, label="exact")
    ax.errorbar(x - 0.2, mid, yerr=err, fmt="k.", ms=3, label="SSA 95%")
    if sc.paper.get(q):
        ax.bar(x + 0.2, sc.paper[q], 0.4, label="paper")
    ax.set_xticks(x, names)
    ax.set_ylim(bottom=0.0)
    ax.set_ylabel(f"{q.replace('_', ' ')} ({UNIT[q]})")


def _switch_panel(ax, res):
    """Histogram of the simulated switch counts with the exact and the paper's figures."""
    sc = res["scenario"]
    sw = res["sim"]["per_run"]
    ax.hist(sw, bins=np.arange(sw.max() + 2) - 0.5, color="0.7", density=True, label="SSA runs")
    ax.axvline(res["exact"]["expected_switches"], color="b", label="exact mean")
    for name, v in sc.paper.items():
        ax.axvline(v, color="r", ls="--" if name == "single_trial" else "-",
                   label=f"paper {name.replace('_', ' ')}")
    ax.set_xlabel(f"switches in {res['mission'].duration_s:g} s")
    ax.set_ylabel("fraction of runs")


def plots(results, directory):
    """One PNG per group of scenarios (Example 1, Table 1, tank), at most 3 panels a row."""
    plt = pyplot()

    directory = Path(directory)
    check_plot_dir(directory, "--plot-dir")
    written = []
    for group in ("example1", "table1", "tank"):
        chosen = [r for r in results if r["scenario"].key.startswith(group)]
        if not chosen:
            continue
        cols = min(PLOT_COLUMNS, len(chosen))
        rows = -(-len(chosen) // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.0 * rows), squeeze=False)
        for ax in axes.flat[len(chosen):]:
            ax.set_visible(False)
        for ax, res in zip(axes.flat, chosen):
            if res["scenario"].kind == "stationary":
                _stationary_panel(ax, res)
            else:
                _switch_panel(ax, res)
            ax.set_title(res["scenario"].label, fontsize=8)
            ax.legend(fontsize=6)
        fig.tight_layout()
        path = directory / f"{group}.png"
        save_figure(fig, path, "--plot-dir")
        written.append(str(path))
    return written
