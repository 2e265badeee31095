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

Examples:
  flotilla replay runs/tank_experiment-20270115T080000Z.mcap
  flotilla replay runs/trial1.mcap && echo "the same decisions"
"""


class ReplayDiffers(FlotillaError):
    exit_status = 1


def add_arguments(parser):
    parser.add_argument("run", metavar="RUN.mcap", help="MCAP recording of flotilla run")


def run(args):
    from ..report.replay import replay
    from ..report.run import load_run

    rec = load_run(args.run)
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
