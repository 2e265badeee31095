"""``flotilla report RUN.mcap ...``: a recorded run's figures beside the model's; several runs: the trial tables."""

import json
import math

from ..errors import UsageError

NAME = "report"
HELP = "what a recorded run did, against the model (several runs: the paper's trial tables)"
DESCRIPTION = """\
Read the MCAP of a `flotilla run` (finished, or cut short by a kill or crash:
it reports up to the last whole record) and print what the run did, beside
the exact model for the same mission, the beta the allocator used and the
run's own window from its X0:

  switches: total and per boat, the model's expectation and one run's 95%
    range; the switch log with --json;
  occupancy: the final counts, the time-averaged mean, variance and RV per
    task over the time of switching (paused time left out, as the run's own
    summary does), the model's expectation of each over the same window
    and one run's 95% range (an exact SSA ensemble, --replicas runs), and
    the stationary band (mean +-2 sd);
  travel: go command to the first mocap pose within the capture radius,
    per pair of tasks, re-tasked in transit, boat-time in transit;
  link health: mocap rate, UART load, lost frames, TX failures, no-ACKs;
  events: every failsafe and e-stop the boats reported, every operator
    request and its answer, pauses, stalls, link outages, lost components,
    safety holds, failed commands.

The mission comes from the recording itself (its text is recorded at the
start), so a report does not depend on the mission file as it is now.
--plot-dir DIR writes the figures as PNG (column width, 300 dpi): switches
over time, occupancy per task with target and band, trajectories coloured
by time, time averages against the model, travel times, link health.

Several runs give the paper's trial tables instead: per setting (mission,
beta, agents, policy) the mean switches over the trials with and without
beta, the paper's five-trial mean for the tank experiment, the model's
expectation and its 95% ranges for one trial and for the mean of as many
trials; and the mean allocation over the trials against the model.

Exit status 0; 2 for a file that is not a daemon recording (one line).

Examples:
  flotilla report runs/tank_experiment-20270115T080000Z.mcap
  flotilla report runs/trial1.mcap --plot-dir figures/trial1
  flotilla report runs/trial1.mcap --json > trial1.json
  flotilla report runs/nobeta-*.mcap runs/beta-*.mcap        # the trial tables
"""


def add_arguments(parser):
    parser.add_argument("runs", nargs="+", metavar="RUN.mcap", help="MCAP recordings of flotilla run")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plot-dir", metavar="DIR", default=None,
                        help="write the figures as PNG into DIR (one run: DIR/NAME.png; "
                             "several: DIR/RUNSTEM-NAME.png)")
    parser.add_argument("--replicas", type=int, default=None, metavar="N",
                        help="exact SSA runs behind the model's 95%% ranges (default 4000; 0: "
                             "no ranges, the exact expectations only)")
    parser.add_argument("--model-seed", type=int, default=0, metavar="S",
                        help="seed of the model's SSA ensemble (0)")


def _plain(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if hasattr(v, "item") and not isinstance(v, (list, tuple, dict)):
        return _plain(v.item())
    return v


def run(args):
    from pathlib import Path

    from ..plotting import check_plot_dir
    from ..report.model_side import REPLICAS
    from ..report.summary import report_run

    replicas = REPLICAS if args.replicas is None else args.replicas
    if replicas < 0:
        raise UsageError(f"--replicas must be >= 0, got {replicas}")
    if args.plot_dir:
        check_plot_dir(args.plot_dir, "--plot-dir")
    reps, models = [], {}
    for path in args.runs:
        rep, extras = report_run(path, replicas=replicas, model_seed=args.model_seed)
        reps.append(rep)
        models[rep["file"]] = extras["model"]
        if args.plot_dir:
            from ..report.figures import poses
            from ..report.plots import write_plots

            prefix = "" if len(args.runs) == 1 else f"{Path(path).stem}-"
            rep["plots"] = write_plots(extras["figures"], extras["mission"], extras["model"],
                                       poses(extras["run"]), args.plot_dir, prefix)
    if len(reps) == 1:
        rep = reps[0]
        if args.json:
            print(json.dumps(_plain(rep), indent=2))
        else:
            from ..report.text import render_run

            print(render_run(rep))
            for p in rep.get("plots", []):
                print(f"  plot {p}")
        return 0
    from ..report.trials import render_tables, tables

    tab = tables(reps, models)
    if args.json:
        print(json.dumps(_plain({"runs": reps, **tab}), indent=2))
    else:
        print(render_tables(tab))
        for rep in reps:
            for p in rep.get("plots", []):
                print(f"plot {p}")
    return 0
