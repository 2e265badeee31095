"""``flotilla reproduce``: the paper's figures next to exact and simulated values."""

import json
import sys
import time
from pathlib import Path

from ..errors import FlotillaError, UsageError
from ..plotting import check_plot_dir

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


def run(args):
    if args.runs < 2:
        raise UsageError(f"--runs must be >= 2 (the 95% intervals need two replicas), got {args.runs}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    from ..sim.ensemble import MAX_MEMORY_BYTES, bytes_per_run

    need = args.runs * bytes_per_run(2, 4)      # every scenario: 4 tasks, 2 time points per run
    if need > MAX_MEMORY_BYTES:                 # before any scenario works for minutes
        raise UsageError(f"--runs {args.runs} would hold {need / 1024 ** 3:.3g} GiB in memory per "
                         f"simulation (limit {MAX_MEMORY_BYTES / 1024 ** 3:g} GiB): lower --runs")
    if args.markdown and not Path(args.markdown).resolve().parent.is_dir():
        raise UsageError(f"--markdown {args.markdown}: cannot write: no directory "
                         f"{str(Path(args.markdown).parent)!r}")
    if args.plot_dir:
        check_plot_dir(args.plot_dir, "--plot-dir")
    from ..reproduce.document import designs, markdown
    from ..reproduce.plots import plots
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
            Path(args.markdown).write_text(markdown(results, rows, args.runs, args.seed, wall))
        except OSError as err:
            raise UsageError(f"--markdown {args.markdown}: cannot write: {err.strerror or err}") from None
    if args.json:
        json.dump({"runs": args.runs, "seed": args.seed, "rows": json_rows(rows), "designs": designs(results),
                   "plots": written, "wall_s": wall}, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(text_table(rows))
        for path in written + ([args.markdown] if args.markdown else []):
            print(f"written: {path}")
    return 0
