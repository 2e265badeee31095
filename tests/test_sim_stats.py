"""The simulator against the exact model: mean ODE, master-equation stationary law, switches.

Intervals: each replica's time average is one independent sample (batch
means over replicas), so the standard errors carry the time correlation.
Every comparison family is held at 99% with a Bonferroni split.
"""

import numpy as np
from scipy.stats import norm

from ground_station.mission.loader import load_mission
from ground_station.model.master import MasterEquation
from ground_station.model.moments import mean_ode
from ground_station.model.rates import EdgeRates
from ground_station.sim import simulate, stationary_stats

from paper_cases import EXAMPLE1_BETA, EXAMPLE1_K, N, RING, X0


def z99(n_comparisons):
    """Two-sided z of a 99% family of ``n_comparisons`` intervals (Bonferroni)."""
    return norm.ppf(1 - 0.01 / (2 * n_comparisons))


def exact_stationary(K, beta, edges, n):
    me = MasterEquation(EdgeRates(K, beta, edges), n)
    pi = me.stationary()
    return me.mean(pi), np.diag(me.covariance(pi))


def _stationary_run(beta, seed):
    # slowest mode of K decays at 1.61 1/s: 8 s of burn-in leave e**-12.8 of the start
    return simulate(EXAMPLE1_K, beta, RING, X0, horizon_s=33.0, runs=1000, seed=seed, points=2, after_s=8.0)


def _check_stationary(beta, seed):
    st = _stationary_run(beta, seed).stationary()
    mean, var = exact_stationary(EXAMPLE1_K, beta, RING, N)
    z = z99(8)
    assert np.all(st.mean_stderr < 0.02) and np.all(st.variance_stderr < 0.05 * var)  # the test has teeth
    assert np.all(np.abs(st.mean - mean) <= z * st.mean_stderr), (st.mean, mean, st.mean_stderr)
    assert np.all(np.abs(st.variance - var) <= z * st.variance_stderr), (st.variance, var, st.variance_stderr)
    return st


def test_stationary_mean_and_variance_match_the_exact_solver_without_beta():
    _check_stationary(np.zeros((4, 4)), seed=101)


def test_stationary_mean_and_variance_match_the_exact_solver_with_the_papers_beta():
    st = _check_stationary(EXAMPLE1_BETA, seed=202)
    # and beta really acts: the variance is far below the beta = 0 one
    _, var0 = exact_stationary(EXAMPLE1_K, np.zeros((4, 4)), RING, N)
    assert np.all(st.variance < 0.7 * var0)


def test_beta_never_moves_the_simulated_stationary_mean():
    a = _stationary_run(np.zeros((4, 4)), 303).stationary()
    b = _stationary_run(EXAMPLE1_BETA * 3.0, 304).stationary()  # reversal included
    se = np.hypot(a.mean_stderr, b.mean_stderr)
    assert np.all(np.abs(a.mean - b.mean) <= z99(4) * se)


def test_simulated_mean_path_follows_the_mean_ode_with_and_without_beta():
    times = np.linspace(0.0, 4.0, 21)
    ode = mean_ode(EXAMPLE1_K, X0, times)
    z = z99(2 * (times.size - 1) * 4)
    for beta, seed in ((np.zeros((4, 4)), 1), (EXAMPLE1_BETA, 2), (EXAMPLE1_BETA * 3.0, 3)):
        res = simulate(EXAMPLE1_K, beta, RING, X0, horizon_s=4.0, runs=2000, seed=seed, times=times)
        mean = res.counts.mean(axis=0)
        se = res.counts.std(axis=0, ddof=1) / np.sqrt(res.runs)
        assert np.array_equal(mean[0], X0)
        assert np.all(se[1:] > 0.01)
        assert np.all(np.abs(mean[1:] - ode[1:]) <= z * se[1:]), np.max(np.abs(mean - ode) / np.maximum(se, 1e-9))
        # the path moves a lot, so agreement is not trivial
        assert np.max(np.abs(ode[-1] - X0)) > 5


def test_expected_switches_of_the_tank_experiment_match_the_exact_solver():
    mission = load_mission("config/missions/tank_experiment.yaml")
    for beta, seed in ((mission.beta, 5), (np.zeros_like(mission.beta), 6)):
        me = MasterEquation(EdgeRates(mission.K, beta, mission.edges), mission.n_robots)
        exact = me.expected_switches(me.point_mass(mission.initial), mission.duration_s)
        res = simulate(mission.K, beta, mission.edges, mission.initial, mission.duration_s, 4000, seed, points=2)
        se = res.switches.std(ddof=1) / np.sqrt(res.runs)
        assert abs(res.switches.mean() - exact) <= z99(2) * se, (res.switches.mean(), exact, se)


def test_pooled_variance_and_its_standard_error():
    rng = np.random.default_rng(0)
    m = rng.normal(3.0, 0.2, size=(500, 2))
    s = m**2 + rng.gamma(2.0, 0.5, size=(500, 2))
    st = stationary_stats(m, s)
    assert np.allclose(st.mean, m.mean(axis=0))
    assert np.allclose(st.variance, s.mean(axis=0) - m.mean(axis=0) ** 2)
    assert np.allclose(st.relative_variance, st.variance / st.mean)
    # delta-method standard error of the variance against the jackknife
    n = m.shape[0]
    loo = np.array([(np.delete(s, k, 0).mean(0) - np.delete(m, k, 0).mean(0) ** 2) for k in range(n)])
    jack = np.sqrt((n - 1) / n * ((loo - loo.mean(0)) ** 2).sum(0))
    assert np.allclose(st.variance_stderr, jack, rtol=0.05)
    assert np.allclose(st.mean_stderr, m.std(axis=0, ddof=1) / np.sqrt(n))


def test_relative_variance_stderr_matches_a_jackknife():
    from ground_station.sim import stationary_stats

    rng = np.random.default_rng(11)
    n = 400
    m = rng.gamma(20.0, 0.25, (n, 3))
    s = m**2 + rng.gamma(4.0, 0.5, (n, 3))
    st = stationary_stats(m, s)
    rv = lambda mm, ss: (ss.mean(0) - mm.mean(0) ** 2) / mm.mean(0)
    loo = np.array([rv(np.delete(m, r, 0), np.delete(s, r, 0)) for r in range(n)])
    jack = np.sqrt((n - 1) / n * ((loo - loo.mean(0)) ** 2).sum(0))
    assert np.allclose(st.relative_variance, rv(m, s))
    assert np.allclose(st.relative_variance_stderr, jack, rtol=0.05)
    zero = stationary_stats(np.zeros((5, 1)), np.zeros((5, 1)))
    assert np.isnan(zero.relative_variance_stderr[0])
