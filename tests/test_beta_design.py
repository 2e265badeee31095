"""Beta design: never worse than beta = 0, mean untouched, absorbing targets, warnings."""

import json
from pathlib import Path

import numpy as np
import pytest

from ground_station.cli import main
from ground_station.mission.loader import load_mission
from ground_station.model.beta_design import absorbing_betas, design_beta, design_beta_for, reversal_onset
from ground_station.model.beta_objective import beta_matrix
from ground_station.model.beta_sweep import check_mission_betas, report
from ground_station.model.gains import gain_matrix, stationary_mean
from ground_station.model.master import MasterEquation
from ground_station.model.rates import EdgeRates

from paper_cases import EXAMPLE1_K

MISSIONS = Path(__file__).resolve().parents[1] / "config" / "missions"
RING = ((0, 1), (0, 3), (1, 2), (2, 3))
EX1_K = EXAMPLE1_K  # the printed Example 1 gains


def exact_law(K, beta, edges, n, x0):
    """(mean, variance, switch rate) of the long-run law from x0, computed here independently."""
    me = MasterEquation(EdgeRates(K, beta, edges), n)
    pi = me.stationary(me.point_mass(x0))
    return me.mean(pi), np.diag(me.covariance(pi)), me.switch_rate(pi), me


def max_rv(mean, var):
    pos = mean > 1e-9
    return float(np.max(var[pos] / mean[pos]))


def _three_ring():
    """3-task ring with circulation and a fractional stationary mean (no absorbing target)."""
    K = gain_matrix(3, {(0, 1): 1.0, (1, 2): 0.8, (2, 0): 1.3, (1, 0): 0.4, (2, 1): 0.5, (0, 2): 0.2})
    return K, ((0, 1), (1, 2), (0, 2))


CASES = {
    "example1_gains_N12": (EX1_K, RING, 12, [2, 6, 2, 2]),
    "three_ring_N10": _three_ring() + (10, [10, 0, 0]),
}


@pytest.fixture(scope="module")
def searched():
    out = {}
    for name, (K, edges, n, x0) in CASES.items():
        mu = stationary_mean(K, n)
        out[name] = design_beta_for(K, edges, n, x0, np.round(mu).astype(int))
    return out


@pytest.mark.parametrize("name", sorted(CASES))
def test_search_never_worse_than_zero_and_keeps_the_mean(searched, name):
    K, edges, n, x0 = CASES[name]
    d = searched[name]
    assert not d.absorbing and "search on the exact objective" in d.method
    mean_d, var_d, sw_d, _ = exact_law(K, d.beta, edges, n, x0)
    mean_0, var_0, sw_0, _ = exact_law(K, np.zeros_like(K), edges, n, x0)
    # the designer's claim matches an independent exact solve
    assert max_rv(mean_d, var_d) == pytest.approx(d.objective, rel=1e-9, abs=1e-12)
    # never worse than beta = 0; here strictly better
    assert max_rv(mean_d, var_d) < max_rv(mean_0, var_0)
    # beta cannot move the mean: designed, zero and the null vector of K agree
    np.testing.assert_allclose(mean_d, mean_0, atol=1e-8)
    np.testing.assert_allclose(mean_d, stationary_mean(K, n), atol=1e-8)
    assert np.all(np.asarray(d.values) >= 0)
    assert np.allclose(d.beta, d.beta.T)


def test_search_is_coordinatewise_optimal_on_the_sweep(searched):
    d = searched["example1_gains_N12"]
    data, _ = report(d, ["a", "b", "c", "d"], 12, sweep_points=15)
    for s in data["sweep"]:
        assert s["designed"] in s["beta"]
        assert d.objective <= min(s["max_relative_variance"]) + 1e-6, s["edge"]


def test_mission_designs_never_worse_than_zero():
    for name in ("paper_table1_n16.yaml", "paper_table1_n26_auto.yaml", "tank_experiment.yaml"):
        m = load_mission(MISSIONS / name)
        d = design_beta(m)
        mean_d, var_d, _, _ = exact_law(m.K, d.beta, m.edges, m.n_robots, m.initial)
        mean_0, var_0, _, _ = exact_law(m.K, np.zeros_like(m.K), m.edges, m.n_robots, m.initial)
        assert max_rv(mean_d, var_d) <= max_rv(mean_0, var_0)
        np.testing.assert_allclose(mean_d, mean_0, atol=1e-8)


def test_tank_betas_make_the_target_absorbing():
    m = load_mission(MISSIONS / "tank_experiment.yaml")
    d = design_beta(m)
    assert d.absorbing and "absorbing target" in d.method
    np.testing.assert_allclose(d.values, [0.01] * 4, rtol=1e-12)   # k / Xd = 0.01 / 1
    rates = EdgeRates(m.K, d.beta, m.edges)
    assert np.all(rates.rates(m.target) == 0)                      # both rates of every edge vanish
    mean, var, sw, me = exact_law(m.K, d.beta, m.edges, 4, m.target)
    np.testing.assert_allclose(var, 0, atol=1e-12)
    assert sw == pytest.approx(0, abs=1e-12)
    classes = me.closed_classes()                                   # and it is reached from anywhere
    assert len(classes) == 1 and list(classes[0]) == [me.index(m.target)]
    mean0, var0, _, _ = exact_law(m.K, d.beta, m.edges, 4, m.initial)
    np.testing.assert_allclose(var0, 0, atol=1e-9)
    assert d.absorption["expected_time_to_target_s"] > 0
    assert d.absorption["expected_switches_to_target"] >= 3        # at least three boats must move


def test_absorbing_betas_on_random_balanced_gains():
    rng = np.random.default_rng(5)
    target = np.array([3, 1, 4, 2])
    rates = {}
    for i, j in RING:
        flux = rng.uniform(0.5, 2.0)                                # robots/s both ways at the target
        rates[(i, j)] = flux / target[i]
        rates[(j, i)] = flux / target[j]
    K = gain_matrix(4, rates)
    values, why = absorbing_betas(K, RING, target)
    assert why == "" and values is not None
    assert np.all(EdgeRates(K, beta_matrix(4, RING, values), RING).rates(target) < 1e-12)
    d = design_beta_for(K, RING, 10, [10, 0, 0, 0], target)
    assert d.absorbing and d.objective == 0.0
    _, var, _, _ = exact_law(K, d.beta, RING, 10, [10, 0, 0, 0])
    np.testing.assert_allclose(var, 0, atol=1e-9)
    # one gain off balance: no absorbing target, so the designer searches
    K2 = K.copy()
    K2[1, 0] *= 1.2
    K2[0, 0] = -K2[1:, 0].sum()
    assert absorbing_betas(K2, RING, target)[0] is None


def test_reversal_onset_matches_the_rate_function():
    m = load_mission(MISSIONS / "paper_example1.yaml")
    onset = reversal_onset(m.K, m.edges, m.target)
    for e, (i, j) in enumerate(m.edges):
        for factor, expect in ((0.999, False), (1.001, True)):
            B = beta_matrix(4, m.edges, [onset[e] * factor if k == e else 0.0 for k in range(4)])
            assert bool(EdgeRates(m.K, B, m.edges).reversed_anywhere(m.target)) is expect


def test_paper_betas_at_n52_reverse_and_raise_the_variance():
    m = load_mission(MISSIONS / "paper_table1_n52.yaml")
    mean_p, var_p, _, _ = exact_law(m.K, m.beta, m.edges, 52, m.initial)
    mean_0, var_0, _, _ = exact_law(m.K, np.zeros_like(m.K), m.edges, 52, m.initial)
    worse = max_rv(mean_p, var_p) > max_rv(mean_0, var_0)        # what the exact numbers say
    assert worse
    lines = check_mission_betas(m)
    assert any("reverses rates at the target" in ln and "t1-t2" in ln for ln in lines)
    assert any("raise the variance above beta = 0" in ln for ln in lines) is worse
    # at N = 16 the same betas stay below the onset and help: no warning
    m16 = load_mission(MISSIONS / "paper_table1_n16.yaml")
    assert check_mission_betas(m16) == []


def test_simulation_search_beyond_the_state_limit():
    n, x0 = 8, [2, 2, 2, 2]                                          # 165 states; limit forced to 100
    target = np.round(stationary_mean(EX1_K, n)).astype(int)
    d = design_beta_for(EX1_K, RING, n, x0, target, limit=100, sim_runs=100, seed=3)
    assert "simulation search" in d.method and d.evaluation.method == "simulation"
    assert "100 SSA runs" in d.objective_text and "exact" not in d.objective_text
    mean_d, var_d, _, _ = exact_law(EX1_K, d.beta, RING, n, x0)
    mean_0, var_0, _, _ = exact_law(EX1_K, np.zeros((4, 4)), RING, n, x0)
    assert max_rv(mean_d, var_d) < max_rv(mean_0, var_0)          # judged by the exact solver
    again = design_beta_for(EX1_K, RING, n, x0, target, limit=100, sim_runs=100, seed=3)
    assert again.values == d.values                                   # deterministic given the seed


def test_design_command_json_and_plot(tmp_path, capsys):
    png = tmp_path / "beta.png"
    assert main(["design", str(MISSIONS / "paper_table1_n16.yaml"), "--beta", "auto", "--json",
                 "--plot-beta", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    bd = out["beta_design"]
    assert bd["per_edge"]["t1-t2"] == pytest.approx(1.5 / 8)
    assert bd["absorbing"] is True
    assert [s["edge"] for s in bd["sweep"]] == ["t1-t2", "t1-t4", "t2-t3", "t3-t4"]
    assert bd["designed"]["objective"] == 0.0 and bd["zero"]["objective"] == pytest.approx(0.5)
    assert png.stat().st_size > 1000
    assert main(["design", str(MISSIONS / "paper_table1_n52.yaml")]) == 0
    text = capsys.readouterr().out
    assert "warning: the mission's beta 0.125 on edge t1-t2 reverses rates at the target" in text


def test_plot_beta_needs_designed_betas(capsys):
    assert main(["design", str(MISSIONS / "paper_table1_n16.yaml"), "--plot-beta", "x.png"]) == 2
    assert "--plot-beta needs designed betas" in capsys.readouterr().err
