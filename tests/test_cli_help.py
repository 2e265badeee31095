"""`flotilla --help` lists every sub-command, and each one's --help works.

Every module in ground_station/commands/ is a sub-command (cli.py discovers
them): a helper module dropped there broke `flotilla --help` for everyone
once (AttributeError: no NAME), and no test ran the top-level help.
"""

import pkgutil
import subprocess
import sys

import pytest

from ground_station import commands
from ground_station.cli import main

NAMES = sorted(m.name for m in pkgutil.iter_modules(commands.__path__) if not m.name.startswith("_"))


def test_top_level_help_lists_every_command():
    proc = subprocess.run([sys.executable, "-m", "ground_station.cli", "--help"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    for name in NAMES:
        assert name.replace("_", "-") in proc.stdout, name


@pytest.mark.parametrize("name", NAMES)
def test_each_command_has_help(name, capsys):
    with pytest.raises(SystemExit) as exc:
        main([name.replace("_", "-"), "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: flotilla ")
