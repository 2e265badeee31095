"""``flotilla reproduce``: the paper's figures next to exact and simulated values."""

import json
import sys
import time
from pathlib import Path

import numpy as np

from ..errors import FlotillaError, UsageError
from ..plotting import check_plot_dir, pyplot, save_figure

NAME = "reproduce"
HELP = "the paper's Example 1, Table 1 and tank experiment, side by side with exact and simulated values"
DESCRIPTION = """\
Runs the paper's scenarios from the shipped missions (config/missions/):
Example 1 (N=30, with and without the paper's betas), Table 1 (N=52, 26, 16;
beta = 0, the paper's betas, and betas designed by `flotilla design --beta
auto`) and the tank experiment model (switches over 240 s from X0 =
[4,0,0,0]: beta = 0, the paper's 0.005 and designed). For every figure it
prints the paper's number, the exact value (master equation), a simulation
estimate with its 95% interval (independent SSA replicas, time averages
after a burn-in), the central 95% range of the statistic the paper actually
computed (one run's samples over t in [2, 10] s, or a mean of five trials)
under the model, and a one-line note where they differ. Nothing is tuned
to the paper.

examples:
  flotilla reproduce
  flotilla reproduce --runs 1000 --seed 7 --json > reproduction.json
  flotilla reproduce --markdown docs/reproduction.md --plot-dir docs/figures
"""

DEFAULT_RUNS = 1000


def add_arguments(parser):
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    parser.add_argument("--markdown", metavar="FILE", help="also write the table as a markdown document")
    parser.add_argument("--plot-dir", metavar="DIR", help="write comparison plots (PNG) into DIR")
    parser.add_argument("--runs", type=int, default=DEFAULT_RUNS,
                        help=f"SSA replicas per scenario (default {DEFAULT_RUNS}; switch counts use 10x)")
    parser.add_argument("--seed", type=int, default=0, help="random seed, >= 0 (default 0); scenario i uses seed + 10 i")
    parser.add_argument("--missions", metavar="DIR", help="directory of the paper missions (default config/missions)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def _progress(args, text):
    if not args.quiet:
        print(f"reproduce: {text}", file=sys.stderr, flush=True)


def compute_all(runs, seed, directory=None, progress=None):
    """(results, rows) for every scenario of the paper."""
    from ..reproduce.compute import compute_scenario
    from ..reproduce.scenarios import SCENARIOS
    from ..reproduce.table import rows_of

    results, rows = [], []
    for i, sc in enumerate(SCENARIOS):
        if progress:
            progress(f"[{i + 1}/{len(SCENARIOS)}] {sc.label}")
        res = compute_scenario(sc, runs, seed + 10 * i, directory)
        results.append(res)
        rows.extend(rows_of(res))
    return results, rows


def _designs(results):
    out = []
    for res in results:
        d = res["design"]
        if d is None:
            continue
        m = res["mission"]
        out.append({"scenario": res["scenario"].key, "mission": m.name,
                    "per_edge": {f"{m.task_names[i]}-{m.task_names[j]}": v for (i, j), v in zip(m.edges, d.values)},
                    "method": d.method, "objective": d.objective, "absorbing": d.absorbing,
                    "absorption": d.absorption})
    return out


def _tank_ratio(results):
    by = {r["scenario"].key: r for r in results}
    on, off = by.get("tank_beta"), by.get("tank_nobeta")
    if not (on and off):
        return []
    exact = on["exact"]["expected_switches"] / off["exact"]["expected_switches"]
    paper = on["scenario"].paper["five_trial_mean"] / off["scenario"].paper["five_trial_mean"]
    return [f"- Tank: the model's expected switches are lower than the paper's five-trial means in both "
            f"settings, but the ratio with beta / without beta is {exact:.3f} exactly against the paper's "
            f"{paper:.3f}: the beta term removes about the same share of switches in the model as in the tank."]


def _max_rv(res):
    rv = [v for v in res["exact"]["relative_variance"] if v is not None]
    return max(rv) if rv else 0.0


def _beta_vs_n(results):
    from ..model.beta_design import reversal_onset

    by = {r["scenario"].key: r for r in results}
    lines = []
    for n in (16, 26, 52):
        zero, paper, designed = (by.get(f"table1_n{n}_{k}") for k in ("zero", "paper", "designed"))
        if not (zero and paper and designed):
            continue
        m = paper["mission"]
        e = m.edges.index((0, 1))
        onset = reversal_onset(m.K, m.edges, m.target)[e]
        lines.append(f"| {n} | {paper['beta'][0, 1]:.4g} | {onset:.4g} | {_max_rv(zero):.3g} | "
                     f"{_max_rv(paper):.3g} | {_max_rv(designed):.3g} |")
    return lines


def markdown(results, rows, args, wall_s):
    from ..reproduce import compute
    from ..reproduce.table import markdown_table

    lines = ["# The paper, side by side",
             "",
             "<!-- Generated by `flotilla reproduce --markdown docs/reproduction.md"
             f" --runs {args.runs} --seed {args.seed}`; do not edit by hand. -->",
             "",
             "Paper: Silva, Edwards, Hsieh, *Proportional Control for Stochastic Regulation on "
             "Allocation of Multi-Robots*. Model reading: MODEL.md. Missions: config/missions/.",
             "",
             "How each column is computed:",
             "",
             "- **paper**: the figure printed in the paper (Example 1 text, Table 1, Experiments section).",
             "- **exact**: master equation on all C(N+3, 3) states: stationary mean, variance and "
             "RV = variance / mean per task from the mission's X0, or the expected number of switches "
             "over [0, 240] s from X0.",
             f"- **simulation [95% CI]**: exact SSA, {args.runs} independent replicas per scenario "
             f"({compute.SWITCH_RUNS_FACTOR * args.runs} for switch counts), seed {args.seed} + 10 x scenario "
             f"index. Stationary figures are time averages over [T0, T0 + 30/r] s (r = slowest decay rate of "
             "the mean; burn-in T0 at least 5/r, longer until the mean's leftover transient is below 0.1 robot "
             "over all replicas); each replica's average is one sample; interval = estimate +- 1.96 standard errors "
             "across replicas (delta method for variance and RV). Switch counts: mean +- 1.96 sd / sqrt(replicas).",
             "- **paper-style sample 95%**: the central 95% range, across replicas, of the statistic the paper "
             "computed: one run's own mean / variance / RV over t in [2, 10] s (the paper samples t > 2 s and "
             "does not give the end; 10 s assumed), or the mean of five trials, or one trial's count.",
             "",
             markdown_table(rows),
             "",
             "## Why the numbers differ",
             ""]
    seen = set()
    for res in results:
        for reason in res["scenario"].reasons:
            if reason not in seen:
                seen.add(reason)
                lines.append(f"- {reason}.")
    lines += ["- The paper's figures come from short single-run samples (Example 1: 130 samples of one run "
              "for t > 2 s; Table 1: 160 samples) or five real trials: the paper-style column shows how "
              "far such a sample wanders under the model.",
              "- Table 1's paper betas are per task; each edge uses the mean of its two endpoints (MODEL.md).",
              ] + _tank_ratio(results) + [
              "",
              "## Beta against team size (Table 1, exact)",
              "",
              "The paper keeps its betas fixed while N changes. On edge t1-t2 (the only edge that matters in "
              "the long run: t3, t4 drain) rates start to reverse at the target once beta exceeds "
              "K[t2,t1] / Xd_t2; past that, reversal adds churn back and the variance rises.",
              "",
              "| N | paper's beta on t1-t2 | reversal onset at target | max RV, beta = 0 | max RV, paper's betas "
              "| max RV, designed |",
              "|---|---|---|---|---|---|"] + _beta_vs_n(results) + [
              "",
              "## Designed betas",
              "",
              "| scenario | per-edge beta (1/(s*robot)) | method | max RV | note |",
              "|---|---|---|---|---|"]
    for d in _designs(results):
        edges = ", ".join(f"{k} {v:.4g}" for k, v in d["per_edge"].items())
        a = d["absorption"]
        note = ""
        if d["absorbing"] and a.get("unique_closed_class"):
            note = (f"target absorbing and the only closed class; reached from X0 after "
                    f"{a['expected_time_to_target_s']:.3g} s and {a['expected_switches_to_target']:.3g} switches "
                    "on average; no switch after")
        lines.append(f"| {d['scenario']} | {edges} | {d['method'].split(':')[0]} | {d['objective']:.3g} | {note} |")
    lines += ["", f"Computed in {wall_s:.0f} s.", ""]
    return "\n".join(lines)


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


def run(args):
    if args.runs < 2:
        raise UsageError(f"--runs must be >= 2 (the 95% intervals need two replicas), got {args.runs}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    if args.markdown and not Path(args.markdown).resolve().parent.is_dir():
        raise UsageError(f"--markdown {args.markdown}: cannot write: no directory "
                         f"{str(Path(args.markdown).parent)!r}")
    if args.plot_dir:
        check_plot_dir(args.plot_dir, "--plot-dir")
    from ..reproduce.table import json_rows, text_table

    start = time.perf_counter()
    try:
        results, rows = compute_all(args.runs, args.seed, args.missions, lambda t: _progress(args, t))
    except ValueError as err:
        raise FlotillaError(str(err)) from None
    wall = time.perf_counter() - start
    written = plots(results, args.plot_dir) if args.plot_dir else []
    if args.markdown:
        try:
            Path(args.markdown).write_text(markdown(results, rows, args, wall))
        except OSError as err:
            raise UsageError(f"--markdown {args.markdown}: cannot write: {err.strerror or err}") from None
    if args.json:
        json.dump({"runs": args.runs, "seed": args.seed, "rows": json_rows(rows), "designs": _designs(results),
                   "plots": written, "wall_s": wall}, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(text_table(rows))
        for path in written + ([args.markdown] if args.markdown else []):
            print(f"written: {path}")
    return 0
