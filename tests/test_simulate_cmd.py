"""``flotilla simulate``: JSON report, reproducibility, plot, and one-line errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

from ground_station.cli import main

EX1 = "config/missions/paper_example1.yaml"
TANK = "config/missions/tank_experiment.yaml"
TIMING = ("events_per_second", "wall_s", "threads")


def run_json(capsys, *argv):
    assert main(["simulate", *argv, "--json", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    return json.loads(out)


def test_json_report_has_every_field_and_they_are_consistent(capsys):
    rep = run_json(capsys, EX1, "--runs", "60", "--horizon", "6", "--after", "2", "--seed", "4")
    assert rep["tasks"] == ["t1", "t2", "t3", "t4"]
    assert (rep["seed"], rep["runs"], rep["horizon"], rep["after"]) == (4, 60, 6.0, 2.0)
    mean, var, rv = (np.array(rep[k]) for k in ("mean", "variance", "relative_variance"))
    assert mean.shape == var.shape == rv.shape == (4,)
    assert abs(mean.sum() - 30) < 1e-9
    assert np.all(var > 0) and np.allclose(rv, var / mean)
    per_run = rep["switches"]["per_run"]
    assert len(per_run) == 60 and all(isinstance(v, int) and v > 0 for v in per_run)
    assert rep["switches"]["mean"] == pytest.approx(np.mean(per_run))
    assert rep["events"] == sum(per_run)
    assert rep["events_per_second"] > 0
    assert rep["beta_per_edge"]["t1-t2"] == pytest.approx((0.05 + 0.20) / 2)


def test_same_seed_replays_and_another_seed_differs(capsys):
    args = (TANK, "--runs", "50", "--seed", "7")
    a, b = run_json(capsys, *args), run_json(capsys, *args, "--threads", "1")
    c = run_json(capsys, TANK, "--runs", "50", "--seed", "8")
    for k in TIMING:
        a.pop(k), b.pop(k), c.pop(k)
    assert a == b
    assert a["switches"]["per_run"] != c["switches"]["per_run"]


def test_defaults_come_from_the_mission(capsys):
    rep = run_json(capsys, TANK, "--runs", "20")
    assert rep["horizon"] == 240.0 and 0 < rep["after"] < 240.0
    assert rep["runs"] == 20 and rep["N"] == 4


def test_plot_writes_a_png(tmp_path, capsys):
    out = tmp_path / "fig2.png"
    assert main(["simulate", EX1, "--runs", "5", "--plot", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "t1" in text and "M events/s" in text and str(out) in text
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


@pytest.mark.parametrize("argv, needle", [
    (["--runs", "0"], "--runs"),
    (["--horizon", "5", "--after", "5"], "--after"),
    (["--horizon", "-1"], "--horizon"),
    (["--seed", "-3"], "--seed"),
    (["--points", "0"], "--points"),
    (["--runs", "100000000"], "GiB"),  # would allocate 151 GiB of output grid
])
def test_bad_arguments_give_one_line_and_exit_2(capsys, argv, needle):
    assert main(["simulate", EX1, *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and err.startswith("flotilla simulate:")


def test_unwritable_plot_is_a_one_line_error(capsys, tmp_path):
    status = main(["simulate", EX1, "--runs", "2", "--plot", str(tmp_path / "no" / "dir" / "f.png")])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "--plot" in err


@pytest.mark.parametrize("name", ["fig.txt", "fig", "."])
def test_plot_path_is_checked_before_simulating(capsys, tmp_path, monkeypatch, name):
    def no_run(*a, **k):
        raise AssertionError("simulated before checking --plot")

    monkeypatch.setattr("ground_station.sim.simulate", no_run)
    status = main(["simulate", EX1, "--plot", str(tmp_path / name)])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and err.startswith("flotilla simulate: --plot")


def test_bad_mission_is_a_mission_error(capsys, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\n")
    assert main(["simulate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(bad) in err


def test_auto_beta_uses_the_designers_betas(capsys):
    from ground_station.mission.loader import load_mission
    from ground_station.model.beta_design import design_beta

    mission = "config/missions/paper_table1_n16_auto.yaml"
    rep = run_json(capsys, mission, "--runs", "5")
    designed = design_beta(load_mission(mission)).beta
    assert rep["beta_per_edge"] == {"t1-t2": designed[0, 1], "t1-t4": designed[0, 3],
                                    "t2-t3": designed[1, 2], "t3-t4": designed[2, 3]}
    assert rep["beta_per_edge"]["t1-t2"] > 0


class _Tty:
    """A stderr that claims to be a terminal, so the progress bar is drawn."""

    def __init__(self):
        self.parts = []

    def write(self, text):
        self.parts.append(text)
        return len(text)

    def flush(self):
        pass

    def isatty(self):
        return True


def test_progress_bar_on_a_terminal_and_not_with_quiet(monkeypatch, capsys):
    tty = _Tty()
    monkeypatch.setattr("sys.stderr", tty)
    assert main(["simulate", EX1, "--runs", "200", "--horizon", "2"]) == 0
    drawn = "".join(tty.parts)
    assert "simulate:" in drawn and "/200 [" in drawn
    tty.parts.clear()
    assert main(["simulate", EX1, "--runs", "200", "--horizon", "2", "--quiet"]) == 0
    assert "/200 [" not in "".join(tty.parts)


def test_auto_beta_says_it_is_designing_on_a_terminal(monkeypatch, capsys):
    tty = _Tty()
    monkeypatch.setattr("sys.stderr", tty)
    assert main(["simulate", "config/missions/paper_table1_n16_auto.yaml", "--runs", "5"]) == 0
    assert "simulate: designing the betas" in "".join(tty.parts)
    tty.parts.clear()
    assert main(["design", "config/missions/paper_table1_n16_auto.yaml"]) == 0
    assert "design: designing the betas" in "".join(tty.parts)


def test_piped_progress_says_how_far_a_long_run_is(monkeypatch, capsys):
    """Into a pipe there is no bar; a long run still prints where it is (issue 11: an
    absurd horizon used to run on in silence)."""
    import ground_station.commands.simulate as cmd

    monkeypatch.setattr(cmd, "PIPE_AFTER_S", 0.0)
    monkeypatch.setattr(cmd, "PIPE_EVERY_S", 0.15)
    assert main(["simulate", EX1, "--runs", "2", "--horizon", "500000", "--threads", "1"]) == 0
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "of the simulated time" in ln]
    assert len(lines) >= 2, lines
    done = [float(ln.split("(")[1].split(" of ")[0]) for ln in lines]
    assert done == sorted(done) and 0 < done[-1] <= 2       # in runs, and it grows
    assert "s left" in lines[-1]


def test_ctrl_c_stops_a_simulation_inside_the_kernel():
    """SIGINT while the compiled kernel runs a 1e9 s horizon: exit 130 within seconds
    (before, only SIGTERM stopped it: the handler could not run inside the kernel).
    The first piped progress line (about 5 s in) proves the kernel is running."""
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-m", "ground_station.cli", "simulate", EX1, "--runs", "1",
                             "--horizon", "1e9"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        import selectors

        sel = selectors.DefaultSelector()
        sel.register(proc.stderr, selectors.EVENT_READ)
        assert sel.select(timeout=60), "no progress line within 60 s"
        first = proc.stderr.readline()          # the kernel ticks (or the process ended)
        assert "of the simulated time" in first, first
        proc.send_signal(signal.SIGINT)
        sent = time.monotonic()
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 130, err
    assert time.monotonic() - sent < 5.0
    assert "interrupted" in err
