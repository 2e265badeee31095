"""`flotilla design`: text, JSON and plot output on the shipped and on temporary missions."""

import json
from pathlib import Path

import numpy as np
import pytest

from ground_station.cli import main
from ground_station.mission.loader import load_mission
from ground_station.model.gains import stationary_mean

MISSIONS = Path(__file__).resolve().parent.parent / "config" / "missions"

RING_MISSION = """\
name: big_ring
site: simulation
duration_s: 5
circle_radius_m: 0.25
tasks:
  - {{name: a, position_m: [1.0, 0.75]}}
  - {{name: b, position_m: [3.5, 0.75]}}
  - {{name: c, position_m: [3.5, 2.25]}}
  - {{name: d, position_m: [1.0, 2.25]}}
graph: [[a, b], [b, c], [c, d], [d, a]]
team: {{N: {n}}}
initial: {{fractions: [0.25, 0.25, 0.25, 0.25]}}
target: {{fractions: [0.4, 0.3, 0.2, 0.1]}}
gains:
  design: {{min_outflow: 1.5}}
beta: {beta}
"""


def run_json(capsys, *argv):
    assert main(["design", *map(str, argv), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_tank_experiment_text_names_the_exact_method_and_every_task(capsys):
    assert main(["design", str(MISSIONS / "tank_experiment.yaml")]) == 0
    out = capsys.readouterr().out
    assert "exact master equation, 35 states" in out
    assert "rule: scalar" in out and "residual ||K Xd|| = 0" in out
    for name in ("t1", "t2", "t3", "t4"):
        assert f"\n        {name}       1" in out
    assert "over 240 s from X0" in out


def test_json_has_the_agreed_keys_and_consistent_numbers(capsys):
    path = MISSIONS / "paper_example1.yaml"
    obj = run_json(capsys, path)
    mission = load_mission(path)
    for key in ("tasks", "K", "beta", "target", "residual", "convergence_rate", "stationary"):
        assert key in obj
    assert obj["tasks"] == ["t1", "t2", "t3", "t4"]
    K = np.array(obj["K"])
    np.testing.assert_allclose(K, mission.K)
    assert K[0, 1] == pytest.approx(2.1)  # k12: rate from t2 to t1
    beta = np.array(obj["beta"])
    np.testing.assert_allclose(beta, beta.T)
    assert beta[0, 2] == 0 and beta[1, 3] == 0  # off the ring
    assert beta[0, 1] == pytest.approx((0.05 + 0.20) / 2)
    st = obj["stationary"]
    assert st["method"] == "exact"
    np.testing.assert_allclose(st["mean"], stationary_mean(mission.K, 30), atol=1e-8)
    np.testing.assert_allclose(st["mean"], [13.59, 9.16, 5.47, 1.78], atol=0.01)
    C = np.array(st["covariance"])
    np.testing.assert_allclose(np.diag(C), st["variance"])
    np.testing.assert_allclose(C.sum(axis=1), 0, atol=1e-9)
    np.testing.assert_allclose(st["relative_variance"], np.array(st["variance"]) / np.array(st["mean"]))
    assert obj["residual"] == pytest.approx(np.linalg.norm(mission.K @ [13, 9, 6, 2]))
    assert st["expected_switch_rate"] > 0


def test_designed_table1_mission_reports_zero_tasks_with_rv_zero(capsys):
    obj = run_json(capsys, MISSIONS / "paper_table1_n16.yaml")
    assert obj["gain_source"] == "designed" and "balanced" in obj["gain_method"]
    assert obj["balanced"] is True and obj["residual"] == 0
    st = obj["stationary"]
    assert st["mean"][2] == 0 and st["relative_variance"][2] == 0 and st["relative_variance"][3] == 0
    assert sum(st["mean"]) == pytest.approx(16)


def test_large_team_uses_moments_when_no_rate_reverses(tmp_path, capsys):
    path = tmp_path / "big.yaml"
    path.write_text(RING_MISSION.format(n=400, beta=0.0001))  # 11.5M states; k/b >= 15000 > N
    obj = run_json(capsys, path)
    st = obj["stationary"]
    assert st["method"] == "moments" and "exceed the exact limit" in st["note"]
    np.testing.assert_allclose(st["mean"], [160, 120, 80, 40], atol=1e-6)
    np.testing.assert_allclose(np.array(st["covariance"]).sum(axis=1), 0, atol=1e-6)
    assert main(["design", str(path)]) == 0
    assert "closed second moments" in capsys.readouterr().out


def test_large_team_with_reversal_says_nothing_can_be_predicted(tmp_path, capsys):
    path = tmp_path / "big.yaml"
    path.write_text(RING_MISSION.format(n=400, beta=0.05))
    obj = run_json(capsys, path)
    st = obj["stationary"]
    assert st["method"] is None and st["mean"] is None
    assert "moment closure invalid" in st["note"] and "flotilla simulate" in st["note"]
    assert main(["design", str(path)]) == 0
    assert "stationary law: not predicted" in capsys.readouterr().out


def test_plot_writes_a_png_with_exact_and_moment_bands(tmp_path, capsys):
    png = tmp_path / "tank.png"
    assert main(["design", str(MISSIONS / "tank_experiment.yaml"), "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    mission = tmp_path / "big.yaml"
    mission.write_text(RING_MISSION.format(n=400, beta=0.0001))
    png2 = tmp_path / "big.png"
    assert main(["design", str(mission), "--plot", str(png2), "--json"]) == 0
    assert png2.stat().st_size > 10_000
    capsys.readouterr()
    assert main(["design", str(MISSIONS / "tank_experiment.yaml"), "--plot",
                 str(tmp_path / "missing" / "x.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("flotilla design: --plot") and "\n" not in err


@pytest.mark.parametrize("option", ["--plot", "--plot-beta"])
def test_plot_with_an_unknown_image_format_is_a_one_line_error(tmp_path, capsys, option):
    status = main(["design", str(MISSIONS / "tank_experiment.yaml"), "--beta", "auto", option,
                   str(tmp_path / "x.txt")])
    err = capsys.readouterr().err.strip()
    assert status == 2 and err.startswith(f"flotilla design: {option}") and "image format" in err
    assert "\n" not in err


def test_malformed_mission_is_exit_2_with_file_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(RING_MISSION.format(n=4, beta=0.0).replace("team: {N: 4}", "team: {N: -4}"))
    assert main(["design", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(str(bad) + ":") and "\n" not in err


def test_help_teaches_beta_design_and_the_json_keys(capsys):
    with pytest.raises(SystemExit):
        main(["design", "--help"])
    text = capsys.readouterr().out
    assert "--beta auto --plot-beta" in text  # an example of the beta designer
    for key in ("tasks", "K (K[i][j] = rate from task j to task i", "residual", "convergence_rate",
                "stationary {method"):
        assert key in text
