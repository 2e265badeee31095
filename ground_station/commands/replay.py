"""``flotilla replay RUN.mcap``: the allocator re-run on a run's recorded inputs, decision by decision."""

from ..errors import FlotillaError

NAME = "replay"
HELP = "re-run the allocator on a recorded run's inputs and check it makes the same decisions"
DESCRIPTION = """\
The daemon records what its allocator consumed: every change of the fleet
(the boats counted and eligible at each task, in the order they changed),
each time the allocator looked at those changes and how far it had
advanced, the generator's state and the beta at the start, and the
mission's text and the seed. replay builds the allocator again from that,
with the recorded seed's generator, feeds it the same inputs in the same
order and compares every decision it draws with the run's: the time (to the
microsecond), the boat and the tasks. It also checks that the recorded seed
gives the generator the daemon started from.

Exit status 0 when every decision matches (one line: how many); 1 at the
first difference, one line naming it (which switch, its time, boat and
tasks, what the replay drew instead); 2 when the file cannot be replayed
(not an MCAP file, no daemon records, recorded before replay existed,
switching: onboard, where the boats drew the switches themselves). A file
cut short by a kill is checked up to its last whole record.

--dashboard shows the run on the live dashboard's page
(http://127.0.0.1:8750/, --dashboard-port P): the tank from above with the
recorded poses, the counts per task against the target and the model's
band, the switch log of the decisions as the replay re-made them, each
boat's state, pose age and link health, played on the run's own clock at
--speed X (default 1: as it happened; 10: ten times faster). The replay
runs first, whole; the page shows each decision from its instant and, if
the replay differs, the difference from the instant of the decision that
differs. Playing starts when the first page connects (--no-wait: at once);
at the end the last picture stays until Ctrl-C (--exit: the command ends
there). The page's buttons are refused: a recording takes no commands.

Examples:
  flotilla replay runs/tank_experiment-20270115T080000Z.mcap
  flotilla replay runs/trial1.mcap && echo "the same decisions"
  flotilla replay runs/trial1.mcap --dashboard --speed 5
"""


class ReplayDiffers(FlotillaError):
    exit_status = 1


def _speed(text):
    import argparse
    import math

    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not (math.isfinite(v) and 0 < v <= 10_000):
        raise argparse.ArgumentTypeError(f"{text!r}: give the play speed as a number above 0 "
                                         "and at most 10000 (1: as it happened)")
    return v


def add_arguments(parser):
    parser.add_argument("run", metavar="RUN.mcap", help="MCAP recording of flotilla run")
    parser.add_argument("--dashboard", action="store_true",
                        help="show the run on the dashboard's page while it is replayed")
    parser.add_argument("--dashboard-port", type=int, default=None, metavar="P",
                        help="the page's port on 127.0.0.1 (default 8750; 0: a free one)")
    parser.add_argument("--speed", type=_speed, default=1.0, metavar="X",
                        help="play the run X times as fast as it happened (default 1)")
    parser.add_argument("--no-wait", action="store_true",
                        help="start playing at once, not when the first page connects")
    parser.add_argument("--exit", action="store_true",
                        help="end when the run has played (default: keep the page until Ctrl-C)")


def run(args):
    from ..report.replay import replay
    from ..report.run import load_run

    rec = load_run(args.run)
    if args.dashboard:
        return _on_dashboard(rec, args)
    if args.dashboard_port is not None or args.no_wait or args.exit or args.speed != 1.0:
        from ..errors import UsageError

        raise UsageError("--dashboard-port, --speed, --no-wait and --exit go with --dashboard")
    res = replay(rec)
    if res.seed[0] is False:
        raise ReplayDiffers(f"{rec.path}: {res.seed[1]}")
    if res.mismatch is not None:
        step = res.mismatch.step
        raise ReplayDiffers(f"{rec.path}: first difference after {step.n - 1} matching "
                            f"decision(s): {res.mismatch.why}")
    cut = "" if res.complete else " (the file was cut short: checked up to its last record)"
    seed = "" if res.seed[0] is None else f"; {res.seed[1]}"
    print(f"{rec.path}: {res.decisions} decision(s) replayed, all the same{cut}{seed}")
    return 0


def _on_dashboard(rec, args):
    """Play ``rec`` on the dashboard's page (see the description); the exit status is the
    replay's (0 all the same, 1 a difference), also after Ctrl-C once it was shown."""
    import sys
    import time

    from ..dashboard.replay_view import ReplayView
    from ..dashboard.server import DEFAULT_PORT, Dashboard
    from ..report.replay import check_seed

    t0 = time.monotonic()
    seed = check_seed(rec)
    if seed[0] is False:
        raise ReplayDiffers(f"{rec.path}: {seed[1]}")
    view = ReplayView(rec, speed=args.speed)
    print(f"flotilla replay: {rec.path}: {view.verdict()} ({time.monotonic() - t0:.1f} s)",
          file=sys.stderr)
    port = DEFAULT_PORT if args.dashboard_port is None else args.dashboard_port
    status = 0 if view.mismatch is None else 1
    with Dashboard(port=port) as dash:
        print(f"flotilla replay: the run on {dash.url} at {args.speed:g}x"
              + ("" if args.no_wait else ": it plays when a page connects"), file=sys.stderr,
              flush=True)
        try:
            while not args.no_wait and dash.pages == 0:
                dash.show(view)
                time.sleep(0.05)
            w0, r0 = time.monotonic(), view.t_us
            done = False
            while not done:
                done = view.advance_to(r0 + int((time.monotonic() - w0) * args.speed * 1e6))
                dash.show(view)
                time.sleep(min(dash.period_s, 0.05))
            dash.final_view(view)
            print(f"flotilla replay: played to {view.t_us / 1e6:.2f} s of the run"
                  + ("" if args.exit else "; the page stays until Ctrl-C"), file=sys.stderr, flush=True)
            while not args.exit:
                time.sleep(0.2)
        except KeyboardInterrupt:
            if not view.finished:
                print(f"flotilla replay: stopped at {view.t_us / 1e6:.2f} s of the run",
                      file=sys.stderr)
    if status:
        raise ReplayDiffers(f"{rec.path}: {view.verdict()}")
    print(f"{rec.path}: {view.verdict()}" + ("" if seed[0] is None else f"; {seed[1]}"))
    return 0
