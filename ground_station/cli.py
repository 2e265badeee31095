"""The ``flotilla`` command line: discovers sub-commands, owns error output."""

import argparse
import os
import importlib
import pkgutil
import sys

from . import __version__, commands
from .errors import FlotillaError

EPILOG = """\
Start with:  flotilla check config/missions/tank_experiment.yaml
Then:        flotilla design config/missions/tank_experiment.yaml
Each sub-command has its own --help with examples.
"""


def _command_modules():
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        yield importlib.import_module(f"{commands.__name__}.{info.name}")


def build_parser():
    parser = argparse.ArgumentParser(
        prog="flotilla",
        description="Flotilla: stochastic task allocation for a fleet of small boats "
        "(proportional control of Silva, Edwards and Hsieh).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"flotilla {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in _command_modules():
        p = sub.add_parser(
            module.NAME,
            help=module.HELP,
            description=getattr(module, "DESCRIPTION", module.HELP),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except FlotillaError as err:
        print(err.render(args.command), file=sys.stderr)
        return err.exit_status
    except BrokenPipeError:
        # `flotilla ... | head`: the reader left; say nothing more, as cat does.
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 141
    except KeyboardInterrupt:
        print(f"flotilla {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
