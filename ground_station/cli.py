"""The ``flotilla`` command line: discovers sub-commands, owns error output."""

import argparse
import os
import importlib
import pkgutil
import sys

from . import __version__, commands
from .errors import FlotillaError
from .held_warnings import HeldWarnings

EPILOG = """\
Start with:  flotilla check config/missions/tank_experiment.yaml
Then:        flotilla design config/missions/tank_experiment.yaml
Each sub-command has its own --help with examples.
"""


def _command_modules(only=None):
    names = [info.name for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name)
             if not info.name.startswith("_")]
    if only is not None and only.replace("-", "_") in names:
        # `flotilla ctl ...` imports ctl alone, not every command's libraries (an
        # e-stop must not wait for scipy); `flotilla --help` still lists them all
        module = importlib.import_module(f"{commands.__name__}.{only.replace('-', '_')}")
        if module.NAME == only:
            yield module
            return
    for name in names:
        yield importlib.import_module(f"{commands.__name__}.{name}")


def build_parser(only=None):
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
    for module in _command_modules(only):
        p = sub.add_parser(
            module.NAME,
            help=module.HELP,
            description=getattr(module, "DESCRIPTION", module.HELP),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run, _hold_warnings=getattr(module, "HOLD_WARNINGS", True))
    return parser


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    first = argv[0] if argv and not argv[0].startswith("-") else None
    parser = build_parser(only=first)
    args = parser.parse_args(argv)
    held = HeldWarnings() if args._hold_warnings else None
    try:
        if held is None:
            return int(args._run(args) or 0)
        with held:
            status = int(args._run(args) or 0)
        held.show(args.command)          # after the output: it succeeded, but say what warned
        return status
    except FlotillaError as err:         # the one line; warnings on the way to it are dropped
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
    except Exception:
        if held is not None:
            held.show(args.command)      # a bug: what warned on the way may help
        raise


if __name__ == "__main__":
    sys.exit(main())
