"""Exact master equation: conservation, beta-free mean, multinomial law, switch counts."""

import math

import numpy as np
import pytest
from scipy.integrate import simpson
from scipy.stats import binom, multinomial

from ground_station.errors import ModelError
from ground_station.model.gains import gain_matrix, stationary_mean
from ground_station.model.master import (MasterEquation, check_size, enumerate_states, n_states,
                                         state_index)
from ground_station.model.rates import EdgeRates

from paper_cases import EXAMPLE1_K

RING = [(0, 1), (1, 2), (2, 3), (0, 3)]
# Printed Example 1 gains, k_ij = K[i, j] (flow from j to i), 0-based here.
EX1 = EXAMPLE1_K  # the printed Example 1 gains


def edge_beta(per_edge):
    B = np.zeros((4, 4))
    for (i, j), b in zip(RING, per_edge):
        B[i, j] = B[j, i] = b
    return B


def paper_beta():
    bt = [0.05, 0.20, 0.11, 0.052]
    return edge_beta([(bt[i] + bt[j]) / 2 for i, j in RING])


def test_enumeration_is_the_whole_simplex_and_index_inverts_it():
    for n, m in ((0, 3), (5, 1), (7, 4), (12, 3)):
        s = enumerate_states(n, m)
        assert s.shape == (math.comb(n + m - 1, m - 1), m)
        assert np.all(s.sum(axis=1) == n) and np.all(s >= 0)
        assert len({tuple(r) for r in s}) == len(s)
        np.testing.assert_array_equal(state_index(s, n), np.arange(len(s)))


def test_generator_conserves_probability_and_every_jump_keeps_n():
    me = MasterEquation(EdgeRates(EX1, paper_beta(), RING), 12)
    G = me.generator
    np.testing.assert_allclose(np.asarray(G.sum(axis=0)).ravel(), 0.0, atol=1e-12)
    coo = G.tocoo()
    off = coo.row != coo.col
    assert np.all(coo.data[off] > 0)
    d = me.states[coo.row[off]] - me.states[coo.col[off]]
    # every transition moves exactly one robot along an edge of the ring
    assert np.all(d.sum(axis=1) == 0) and np.all(np.abs(d).sum(axis=1) == 2)
    moved = {tuple(sorted((int(np.argmin(r)), int(np.argmax(r))))) for r in d}
    assert moved == set(RING)
    # transient law keeps its mass and N robots
    p = me.transient(me.point_mass([5, 4, 2, 1]), [0.5, 2.0])
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(p @ me.states.sum(axis=1), 12.0, atol=1e-9)


@pytest.mark.parametrize("scale", [0.0, 0.001, 0.02, 1.0, 1.0e3])
def test_exact_stationary_mean_ignores_beta_even_when_rates_reverse(scale):
    n = 18
    rates = EdgeRates(EX1, scale * paper_beta() / 0.1, RING)
    me = MasterEquation(rates, n)
    if scale >= 1.0:  # these betas do reverse rates in states the chain visits
        assert np.any(rates.reversed_anywhere(me.states))
    pi = me.stationary(me.point_mass([5, 5, 4, 4]))
    np.testing.assert_allclose(me.mean(pi), stationary_mean(EX1, n), rtol=1e-8, atol=1e-8)


def test_beta_zero_stationary_law_is_multinomial():
    n = 14
    me = MasterEquation(EdgeRates(EX1, np.zeros((4, 4)), RING), n)
    pi = me.stationary()
    q = stationary_mean(EX1, n) / n
    expected = multinomial(n, q).pmf(me.states)
    np.testing.assert_allclose(pi, expected, atol=1e-12, rtol=1e-8)
    np.testing.assert_allclose(me.marginal(pi, 3), binom(n, q[3]).pmf(np.arange(n + 1)), atol=1e-12)
    np.testing.assert_allclose(me.covariance(pi), n * (np.diag(q) - np.outer(q, q)), atol=1e-9)


def test_beta_changes_the_variance_not_the_mean():
    n = 30
    small = MasterEquation(EdgeRates(EX1, np.zeros((4, 4)), RING), n)
    paper = MasterEquation(EdgeRates(EX1, paper_beta(), RING), n)
    v0 = np.diag(small.covariance(small.stationary()))
    v1 = np.diag(paper.covariance(paper.stationary()))
    assert np.all(v1 < v0)


def test_absorbing_target_is_handled_from_the_initial_allocation():
    # Balanced K on the ring with Xd = [1, 1, 1, 1] and b = k / Xd_j: Xd absorbs.
    k = 0.01
    K = gain_matrix(4, {(i, j): k for a, b in RING for i, j in ((a, b), (b, a))})
    me = MasterEquation(EdgeRates(K, edge_beta([k] * 4), RING), 4)
    pi = me.stationary(me.point_mass([4, 0, 0, 0]))
    assert pi[me.index([1, 1, 1, 1])] == pytest.approx(1.0, abs=1e-9)


def test_expected_switches_match_integrated_rates_along_the_transient():
    n, T = 10, 3.0
    me = MasterEquation(EdgeRates(EX1, paper_beta(), RING), n)
    p0 = me.point_mass([0, 10, 0, 0])
    exact = me.expected_switches(p0, T)
    times = np.linspace(0.0, T, 301)
    rate_along = me.transient(p0, times) @ me.exit_rate
    independent = simpson(rate_along, x=times)
    assert exact == pytest.approx(independent, rel=1e-6)
    # and the long-run slope is the stationary switch rate
    pi = me.stationary()
    late = me.expected_switches(p0, T + 5.0) - me.expected_switches(p0, T + 4.0)
    assert late == pytest.approx(me.switch_rate(pi), rel=1e-3)


def test_refuses_above_the_state_limit_and_points_to_simulation():
    assert n_states(52, 4) == 26235 and n_states(30, 4) == 5456
    with pytest.raises(ModelError, match=r"exceed the limit of 200,000 states.*flotilla simulate"):
        check_size(200, 5)
    with pytest.raises(ModelError, match="exceed the limit of 100"):
        MasterEquation(EdgeRates(EX1, paper_beta(), RING), 30, limit=100)
