"""``flotilla check``: help text, summaries, exit status."""

from pathlib import Path

import pytest

from ground_station.cli import main
from ground_station.mission.loader import load_mission

MISSIONS = Path(__file__).resolve().parents[1] / "config" / "missions"


def test_help_teaches_with_examples(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["check", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "flotilla check config/missions/tank_experiment.yaml" in out
    assert "FILE:LINE: field: problem" in out and "exit status 2" in out


def test_no_mission_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["check"])
    assert exc.value.code == 2


def test_designed_gains_summary_names_method_and_residual(capsys):
    path = MISSIONS / "paper_table1_n52.yaml"
    m = load_mission(path)
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    d = m.gain_design
    assert f"gains     designed ({d.method}; residual {d.residual:.3g} robots/s" in out
    assert f"convergence rate {d.convergence_rate:.3g} 1/s" in out
    assert "initial   [13, 13, 0, 26]" in out and "target    [26, 26, 0, 0]" in out


def test_summary_shows_per_edge_beta_and_boats(capsys):
    assert main(["check", str(MISSIONS / "paper_example1.yaml"), str(MISSIONS / "tank_experiment.yaml")]) == 0
    out = capsys.readouterr().out
    m = load_mission(MISSIONS / "paper_example1.yaml")
    names = m.task_names
    for i, j in m.edges:
        assert f"{names[i]}-{names[j]} {m.beta[i, j]:g}" in out
    assert "team      N=4 boats boat1 boat2 boat3 boat4" in out
    assert "beta      scalar: 0.005 1/(s*robot) on every edge" in out
