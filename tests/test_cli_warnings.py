"""Warnings while a command runs (numpy's RuntimeWarning above all) are held: an error says
its one line alone; a command that succeeds shows them after its output, one line each;
the long-running commands show theirs as they come. And simulate refuses a run of more
switches than hours of simulation hold."""

import sys
import types
import warnings

import numpy as np
import pytest

from ground_station import cli
from ground_station.commands import simulate as simulate_cmd
from ground_station.errors import UsageError

EX1 = "config/missions/paper_example1.yaml"


def _overflow():
    return np.float64(1e308) * np.float64(10.0)           # RuntimeWarning: overflow


def _module(run, hold=True):
    m = types.SimpleNamespace(NAME="probe", HELP="a probe", add_arguments=lambda p: None, run=run)
    if not hold:
        m.HOLD_WARNINGS = False
    return m


@pytest.fixture
def probe(monkeypatch):
    def use(run, hold=True):
        monkeypatch.setattr(cli, "_command_modules", lambda only=None: iter([_module(run, hold)]))
    return use


def _main(argv):
    """cli.main with warnings shown as a plain ``python`` shows them (on stderr), not
    recorded by pytest."""
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = (lambda message, category, filename, lineno, file=None, line=None:
                                sys.stderr.write(warnings.formatwarning(message, category,
                                                                        filename, lineno, line)))
        return cli.main(argv)


def test_an_error_is_its_one_line_without_the_warnings_before_it(probe, capsys):
    def run(args):
        _overflow()
        raise UsageError("--thing must be positive, got -1")

    probe(run)
    assert _main(["probe"]) == 2
    err = capsys.readouterr().err
    assert err == "flotilla probe: --thing must be positive, got -1\n", err


def test_a_command_that_succeeds_shows_its_warnings_after_its_output(probe, capsys):
    def run(args):
        v = _overflow()
        print(f"value {v}")
        return 0

    probe(run)
    assert _main(["probe"]) == 0
    out, err = capsys.readouterr()
    assert out == "value inf\n"
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("flotilla probe: warning: overflow encountered in ")
    assert "(RuntimeWarning, tests/test_cli_warnings.py:" in lines[0]


def test_warnings_held_are_bounded_and_the_rest_counted(probe, capsys):
    def run(args):
        for k in range(25):
            warnings.warn(f"distinct warning {k}", UserWarning)
        return 0

    probe(run)
    assert _main(["probe"]) == 0
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 21
    assert lines[-1] == "flotilla probe: warning: 5 more warning(s) not shown"


def test_a_long_running_command_shows_warnings_as_they_come(probe, capsys):
    def run(args):
        warnings.warn("as it comes", UserWarning)
        raise UsageError("stopped")

    probe(run, hold=False)
    assert _main(["probe"]) == 2
    err = capsys.readouterr().err
    assert "UserWarning: as it comes" in err.splitlines()[0]         # Python's own showing
    assert err.endswith("flotilla probe: stopped\n")


def test_an_error_filter_still_raises(probe):
    probe(lambda args: _overflow())
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(RuntimeWarning):
            cli.main(["probe"])


def test_run_and_component_opt_out():
    from ground_station.commands import component, run

    assert run.HOLD_WARNINGS is False and component.HOLD_WARNINGS is False


def test_simulate_refuses_more_switches_than_hours_hold(capsys, monkeypatch):
    from ground_station.mission.loader import load_mission

    m = load_mission(EX1)
    with pytest.raises(UsageError, match=r"--horizon 1e\+308 s is more than 1e\+308 switches"):
        simulate_cmd._check_work(m, np.asarray(m.beta), 3, 1e308)   # called directly: no hang
    # the bound is the expected switches: Example 1 switches about 42.5 a second per run at
    # its start, so 2 runs x 10 s are about 850
    monkeypatch.setattr(simulate_cmd, "MAX_SWITCHES", 1000.0)
    assert cli.main(["simulate", EX1, "--runs", "2", "--horizon", "10", "--quiet", "--json"]) == 0
    capsys.readouterr()
    assert cli.main(["simulate", EX1, "--runs", "2", "--horizon", "12", "--quiet"]) == 2
    assert "about 1e+03 switches" in capsys.readouterr().err
