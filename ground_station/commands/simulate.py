"""``flotilla simulate MISSION``: exact stochastic simulation of the ensemble."""

import json
import math
import sys
import time

import numpy as np

from ..errors import UsageError
from ..mission.loader import load_mission
from ..model.moments import burn_in_s
from ..plotting import check_plot_path, pyplot, save_figure

NAME = "simulate"
HELP = "exact stochastic simulation (Gillespie) of a mission's robot ensemble"
DESCRIPTION = """\
Run many independent replicas of the mission's ensemble with the exact
stochastic simulation algorithm (Gillespie's direct method: every robot
switch is one event, no tau-leaping), with the mission's gains K, its beta
(and Remark 1 reversal), from its initial allocation. Prints, per task, the
time-averaged mean, variance and relative variance (variance / mean) over
[--after, --horizon], each with its standard error (each run's time average
is one independent sample), the switches per run and the speed (events/s).

A seed replays bit for bit, whatever the number of threads; run r of a seed
is the same whatever --runs is. With `beta: auto` the betas are the beta
designer's (as `flotilla design` reports them). --points sets the output
grid (the dots of --plot); the statistics use the whole path, not the grid.
--json prints tasks, mean, variance, relative_variance, their standard
errors, switches {mean, per_run}, events_per_second, seed, runs, horizon, after.

Examples:
  flotilla simulate config/missions/paper_example1.yaml
  flotilla simulate config/missions/paper_example1.yaml --runs 2000 --horizon 100 --after 10
  flotilla simulate config/missions/tank_experiment.yaml --json
  flotilla simulate config/missions/paper_example1.yaml --plot fig2.png   # one run + mean ODE
"""

DEFAULT_RUNS = 1000
DEFAULT_POINTS = 101
PIPE_AFTER_S = 5.0     # a piped run says nothing for this long ...
PIPE_EVERY_S = 10.0    # ... then one progress line this often
MAX_GRID_BYTES = 2 * 1024 ** 3  # the (runs, points, tasks) int32 output grid is held in memory
# switches a run may be asked for, all runs together: at the kernel's 2.5e7 a second on two
# cores (measured, Example 1) 1e12 is 11 hours; more is a mistyped --horizon or --runs
MAX_SWITCHES = 1e12


def add_arguments(parser):
    parser.add_argument("mission", metavar="MISSION", help="mission YAML file")
    parser.add_argument("--runs", type=int, default=DEFAULT_RUNS, help=f"independent replicas (default {DEFAULT_RUNS})")
    parser.add_argument("--horizon", type=float, default=None, metavar="T",
                        help="simulated time per run, s (default: the mission's duration_s)")
    parser.add_argument("--after", type=float, default=None, metavar="T0",
                        help="burn-in, s: statistics are time averages over [T0, T] (default: at least "
                             "5 time constants of the mean, until its leftover transient is below "
                             "0.1 robot over all runs; at most T/2)")
    parser.add_argument("--seed", type=int, default=0, help="random seed, >= 0 (default 0)")
    parser.add_argument("--points", type=int, default=DEFAULT_POINTS, metavar="P",
                        help=f"output time grid points from 0 to T inclusive (default {DEFAULT_POINTS})")
    parser.add_argument("--threads", type=int, default=None, help="CPU threads (default: all cores)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    parser.add_argument("--plot", metavar="FILE.png", default=None,
                        help="draw run 0 as dots and the mean ODE as lines (as the paper's Figure 2)")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress (a bar on a terminal; a line every 10 s into a pipe after 5 s)")


def _beta(mission, quiet=False):
    """The mission's per-edge betas, designed ones for ``beta: auto``."""
    if not mission.beta_auto:
        return np.asarray(mission.beta, dtype=float)
    from ..model.beta_design import design_beta

    if not quiet and sys.stderr.isatty():
        print("simulate: designing the betas (beta: auto), a few seconds ...", file=sys.stderr, flush=True)

    return design_beta(mission).beta


def _check_args(args, horizon, after, n_tasks):
    if args.runs < 1:
        raise UsageError(f"--runs must be >= 1, got {args.runs}")
    if args.points < 1:
        raise UsageError(f"--points must be >= 1, got {args.points}")
    grid = 4 * args.runs * args.points * n_tasks
    if grid > MAX_GRID_BYTES:
        raise UsageError(f"--runs {args.runs} x --points {args.points} x {n_tasks} tasks would hold "
                         f"{grid / 1024 ** 3:.3g} GiB of counts in memory (limit "
                         f"{MAX_GRID_BYTES / 1024 ** 3:g} GiB): lower --runs or --points")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    if args.threads is not None and args.threads < 1:
        raise UsageError(f"--threads must be >= 1, got {args.threads}")
    if not (math.isfinite(horizon) and horizon > 0):
        raise UsageError(f"--horizon must be a positive number of seconds, got {horizon:g}")
    if not (math.isfinite(after) and 0 <= after < horizon):
        raise UsageError(f"--after must be in [0, horizon) = [0, {horizon:g}) s, got {after:g}")


def _check_work(mission, beta, runs, horizon):
    """Refuse a simulation of more than ``MAX_SWITCHES`` expected switches (all runs): the
    ensemble's total rate at the mission's start and at its target (1/s, per run) times
    the runs and the horizon (s)."""
    from ..model.rates import EdgeRates

    er = EdgeRates(mission.K, beta, mission.edges)
    rate = max(float(er.rates(mission.initial).sum()), float(er.rates(mission.target).sum()))
    switches = rate * horizon * runs
    if switches > MAX_SWITCHES:
        about = f"about {switches:.2g}" if math.isfinite(switches) else "more than 1e+308"
        raise UsageError(f"--runs {runs} x --horizon {horizon:g} s is {about} switches "
                         f"(the mission switches about {rate:.3g} times a second per run), over "
                         f"{MAX_SWITCHES:.0e}: hours to days of simulation; lower --horizon or --runs")


def _default_after(mission, runs, horizon):
    """(default burn-in, settling time) in s; the default is at most half the horizon."""
    settle = burn_in_s(mission.K, mission.initial, max(runs, 1))
    return min(settle, horizon / 2), settle


def _progress(args, runs, clock=time.monotonic):
    """(watch callback or None, closer): progress of the simulated time, on stderr.

    A terminal gets a bar (runs, fractional while a run is under way); a pipe or
    a file gets one line every :data:`PIPE_EVERY_S` once the run has taken
    longer than :data:`PIPE_AFTER_S`, so a long simulation is never silent.
    ``--quiet`` turns both off.
    """
    if args.quiet:
        return None, lambda: None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=runs, unit="run", file=sys.stderr, desc="simulate", leave=False,
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total_fmt} [{elapsed}<{remaining}]")

        def draw(done):
            bar.n = min(done, runs)
            bar.refresh()
        return draw, bar.close
    start = clock()
    said = [start + PIPE_AFTER_S - PIPE_EVERY_S]

    def say(done):
        now = clock()
        if now - said[0] >= PIPE_EVERY_S:
            said[0] = now
            frac = done / runs
            left = f", about {(now - start) * (1 - frac) / frac:.3g} s left" if frac > 0 else ""
            print(f"simulate: {100.0 * frac:.3g}% of the simulated time ({done:.3g} of {runs} runs) "
                  f"in {now - start:.0f} s{left}", file=sys.stderr, flush=True)
    return say, lambda: None


def _nan_to_none(values):
    return [None if not math.isfinite(v) else float(v) for v in values]


def report(mission, result, beta, settle_s):
    """The JSON-ready summary of a simulation."""
    st = result.stationary()
    return {
        "mission": mission.name,
        "source": mission.source,
        "tasks": mission.task_names,
        "N": int(mission.n_robots),
        "initial": [int(v) for v in mission.initial],
        "beta_rule": mission.beta_rule,
        "beta_per_edge": {f"{mission.task_names[i]}-{mission.task_names[j]}": float(beta[i, j])
                          for i, j in mission.edges},
        "seed": result.seed,
        "runs": result.runs,
        "horizon": result.horizon_s,
        "after": result.after_s,
        "settled": bool(result.after_s >= settle_s),
        "mean": [float(v) for v in st.mean],
        "mean_stderr": _nan_to_none(st.mean_stderr),
        "variance": [float(v) for v in st.variance],
        "variance_stderr": _nan_to_none(st.variance_stderr),
        "relative_variance": _nan_to_none(st.relative_variance),
        "switches": {
            "mean": float(result.switches.mean()),
            "per_run": result.switches.tolist(),
            "rate_after_per_s": result.switch_rate(),
        },
        "events": result.events,
        "events_per_second": float(result.events_per_second),
        "threads": result.threads,
        "wall_s": float(result.wall_s),
    }


def _print_table(rep):
    print(f"{rep['mission']}: N={rep['N']}, {rep['runs']} runs of {rep['horizon']:g} s from "
          f"{rep['initial']}, seed {rep['seed']}, beta {rep['beta_rule']}")
    edges = ", ".join(f"{e} {b:.4g}" for e, b in rep["beta_per_edge"].items())
    print(f"beta per edge (1/(s*robot)): {edges}")
    print(f"time averages over [{rep['after']:g}, {rep['horizon']:g}] s (+- one standard error):")
    print(f"  {'task':<10} {'mean':>16} {'variance':>16} {'var/mean':>9}")
    for k, name in enumerate(rep["tasks"]):
        rv = rep["relative_variance"][k]
        mse, vse = rep["mean_stderr"][k], rep["variance_stderr"][k]
        mean = f"{rep['mean'][k]:.3f}" + (f" +- {mse:.3f}" if mse is not None else "")
        var = f"{rep['variance'][k]:.3f}" + (f" +- {vse:.3f}" if vse is not None else "")
        print(f"  {name:<10} {mean:>16} {var:>16} {'-' if rv is None else f'{rv:.3f}':>9}")
    sw = rep["switches"]
    print(f"switches per run: {sw['mean']:.2f} over [0, {rep['horizon']:g}] s; "
          f"{sw['rate_after_per_s']:.3g} 1/s after the burn-in")
    print(f"speed: {rep['events_per_second'] / 1e6:.2f} M events/s on {rep['threads']} thread(s), "
          f"{rep['events']:,} events in {rep['wall_s']:.2f} s")


def plot(mission, result, path):
    """One realization (run 0) as dots and the mean ODE as lines, per task."""
    plt = pyplot()

    from ..model.moments import mean_ode

    fine = np.linspace(0.0, result.horizon_s, 400)
    mean = mean_ode(mission.K, mission.initial, fine)
    fig, ax = plt.subplots(figsize=(8, 4))
    for k, name in enumerate(mission.task_names):
        colour = f"C{k}"
        ax.plot(fine, mean[:, k], color=colour, lw=1.5, label=f"{name} mean ODE")
        ax.plot(result.times, result.counts[0, :, k], ".", color=colour, ms=4, label=f"{name} run 0")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("robots at task")
    ax.set_title(f"{mission.name}: one SSA run (dots) and E[X] from dE[X]/dt = K E[X] (lines)")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    save_figure(fig, path, "--plot", dpi=120)


def run(args):
    if args.plot:
        check_plot_path(args.plot, "--plot")
    mission = load_mission(args.mission)
    horizon = float(args.horizon) if args.horizon is not None else float(mission.duration_s)
    default_after, settle = _default_after(mission, args.runs, horizon)
    after = float(args.after) if args.after is not None else default_after
    _check_args(args, horizon, after, mission.n_tasks)
    beta = _beta(mission, args.quiet)
    _check_work(mission, beta, args.runs, horizon)

    from ..sim import simulate

    watch, close = _progress(args, args.runs)
    try:
        result = simulate(mission.K, beta, mission.edges, mission.initial, horizon, args.runs, args.seed,
                          points=args.points, after_s=after, threads=args.threads, watch=watch)
    finally:
        close()
    rep = report(mission, result, beta, settle)
    if args.plot:
        plot(mission, result, args.plot)
    if args.json:
        json.dump(rep, sys.stdout)
        sys.stdout.write("\n")
    else:
        _print_table(rep)
        if not rep["settled"]:
            print(f"note: the mean settles in about {settle:.3g} s; statistics after {after:g} s "
                  "still include the transient (give a longer --horizon)", file=sys.stderr)
        if args.plot:
            print(f"plot: {args.plot}")
    return 0
