"""``flotilla recover RUN.mcap``: a run's MCAP whose writer was killed, made whole again."""

from pathlib import Path

from ..errors import UsageError
from ..recorder import read_mcap, recover_mcap

NAME = "recover"
HELP = "rewrite a run's MCAP left unfinished by a crash or kill as a finished, indexed file"
DESCRIPTION = """\
flotilla run streams its record to disk as it is made, closing an MCAP chunk
at least every 50 ms, so a daemon killed (SIGKILL, a crash, a power cut after
the OS wrote the file) leaves every message older than about 100 ms in the
file; only the summary and index at its end are missing. Tools that read
MCAP by streaming (mcap's StreamReader, flotilla's own readers) read such a
file as it is; Foxglove and indexed readers want the index. This command
reads every whole record of RUN.mcap and writes them with a summary and an
index to --out (default RUN.recovered.mcap), keeping the metadata, and
prints how many messages it kept and the last record time.

Examples:
  flotilla recover runs/tank_experiment-20270115T080000Z.mcap
  flotilla recover runs/trial1.mcap --out runs/trial1.fixed.mcap
"""


def add_arguments(parser):
    parser.add_argument("run", metavar="RUN.mcap", help="the (possibly unfinished) MCAP of a run")
    parser.add_argument("--out", metavar="PATH", default=None,
                        help="where to write the finished file (default RUN.recovered.mcap)")


def run(args):
    src = Path(args.run)
    if not src.is_file():
        raise UsageError(f"{src}: no such file")
    with open(src, "rb") as fh:
        if fh.read(8) != b"\x89MCAP0\r\n":
            raise UsageError(f"{src}: not an MCAP file (no MCAP magic at its start)")
    dst = Path(args.out) if args.out else src.with_name(src.stem + ".recovered.mcap")
    if dst.resolve() == src.resolve():
        raise UsageError(f"--out {dst}: the same file as the input")
    try:
        n, last_us = recover_mcap(src, dst)
    except OSError as err:
        raise UsageError(f"--out {dst}: cannot write ({err.strerror})") from None
    records = len(read_mcap(dst))
    when = "no messages" if last_us is None else f"last at {last_us / 1e6:.3f} s"
    print(f"{dst}: {n} messages ({records} record entries, the rest Foxglove poses), {when}")
    return 0
