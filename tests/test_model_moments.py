"""Closed moment equations against the exact master equation, and the reversal screen."""

import numpy as np
import pytest

from ground_station.errors import ModelError
from ground_station.model.gains import gain_matrix
from ground_station.model.master import MasterEquation
from ground_station.model.moments import (mean_ode, moment_ode, reversal_impossible,
                                          stationary_moments)
from ground_station.model.rates import EdgeRates

from paper_cases import EXAMPLE1_K

RING = [(0, 1), (1, 2), (2, 3), (0, 3)]
EX1 = EXAMPLE1_K  # the printed Example 1 gains


def edge_beta(b):
    B = np.zeros((4, 4))
    for i, j in RING:
        B[i, j] = B[j, i] = b
    return B


# b = 0.003: the smallest gain over b is 0.1 / 0.003 = 33.3 > N - 1, so no
# state of N = 30 robots reverses a rate and the closure is exact: the
# moments must equal the exact solver's to rounding, while beta (nonzero)
# still shrinks the variance, so the -2 b E[X_i X_j] term is exercised.
@pytest.mark.parametrize("b", [0.0, 0.003])
def test_stationary_moments_equal_the_exact_covariance_without_reversal(b):
    n = 30
    rates = EdgeRates(EX1, edge_beta(b), RING)
    assert reversal_impossible(rates, n)
    me = MasterEquation(rates, n)
    pi = me.stationary()
    mu, C = stationary_moments(rates, n)
    np.testing.assert_allclose(mu, me.mean(pi), atol=1e-9)
    np.testing.assert_allclose(C, me.covariance(pi), atol=1e-9)
    np.testing.assert_allclose(C.sum(axis=1), 0.0, atol=1e-9)  # the total never changes


def test_moment_ode_equals_the_exact_transient_without_reversal():
    n, x0, times = 30, [5, 15, 5, 5], [0.0, 0.2, 1.0, 4.0]
    rates = EdgeRates(EX1, edge_beta(0.003), RING)
    me = MasterEquation(rates, n)
    P = me.transient(me.point_mass(x0), times)
    means, covs = moment_ode(rates, x0, times)
    for k in range(len(times)):
        np.testing.assert_allclose(means[k], me.mean(P[k]), atol=1e-8)
        np.testing.assert_allclose(covs[k], me.covariance(P[k]), atol=1e-8)
    np.testing.assert_allclose(mean_ode(EX1, x0, times), means, atol=1e-9)


def test_the_paper_noise_term_without_cross_terms_would_be_wrong():
    # Guard against eq. 8's diagonal-only noise: the exact covariance has
    # nonzero neighbour entries of the sign the cross terms give.
    rates = EdgeRates(EX1, edge_beta(0.0), RING)
    _, C = stationary_moments(rates, 20)
    assert C[0, 1] < -1e-3 and C[2, 3] < -1e-3


def test_reversal_near_the_stationary_law_is_refused():
    bt = [0.05, 0.20, 0.11, 0.052]
    B = np.zeros((4, 4))
    for i, j in RING:
        B[i, j] = B[j, i] = (bt[i] + bt[j]) / 2
    rates = EdgeRates(EX1, B, RING)
    with pytest.raises(ModelError, match="moment closure invalid at the stationary law.*reverses"):
        stationary_moments(rates, 30, names=["t1", "t2", "t3", "t4"])
    with pytest.raises(ModelError, match="moment closure invalid at t = "):
        moment_ode(rates, [5, 15, 5, 5], [0.0, 1.0, 3.0])
    # and the exact solver confirms the closure would have been wrong there
    me = MasterEquation(rates, 30)
    pi = me.stationary()
    _, C_closed = stationary_moments(rates, 30, check=False)
    assert np.max(np.abs(C_closed - me.covariance(pi))) > 0.05


def test_reversal_one_robot_from_the_target_is_refused():
    # Tank experiment: k = 0.01, b = 0.005, N = 4, Xd = [1, 1, 1, 1]: a rate
    # reverses once a task holds 3 robots, within 4 sigma of the target.
    K = gain_matrix(4, {(i, j): 0.01 for a, b in RING for i, j in ((a, b), (b, a))})
    rates = EdgeRates(K, edge_beta(0.005), RING)
    with pytest.raises(ModelError, match="reverses once t2 holds 3 robots"):
        stationary_moments(rates, 4, target=[1, 1, 1, 1], names=["t1", "t2", "t3", "t4"])


def test_absorbing_target_closure_gives_the_exact_zero_covariance():
    # b = k / Xd_j makes Xd absorbing; the law ends as a point mass on Xd,
    # where no rate reverses, so the closure is right and the screen passes.
    k = 0.01
    K = gain_matrix(4, {(i, j): k for a, b in RING for i, j in ((a, b), (b, a))})
    rates = EdgeRates(K, edge_beta(k), RING)
    mu, C = stationary_moments(rates, 4, target=[1, 1, 1, 1])
    me = MasterEquation(rates, 4)
    pi = me.stationary(me.point_mass([4, 0, 0, 0]))
    np.testing.assert_allclose(C, me.covariance(pi), atol=1e-9)
    np.testing.assert_allclose(mu, [1, 1, 1, 1], atol=1e-12)


@pytest.mark.parametrize("runs", [10, 1000, 100000])
def test_burn_in_leaves_less_than_a_tenth_of_a_robot_of_transient_over_all_runs(runs):
    from ground_station.model.gains import convergence_rate
    from ground_station.model.moments import burn_in_s

    x0 = [0, 0, 0, 30]
    t0 = burn_in_s(EX1, x0, runs)
    rate = convergence_rate(EX1)
    assert t0 >= 5.0 / rate
    far, at_t0, earlier = mean_ode(EX1, x0, [400.0 / rate, t0, t0 - 0.5 / rate])
    assert runs * np.abs(at_t0 - far).max() <= 0.1
    if t0 > 5.0 / rate:  # and no earlier step would have done
        assert runs * np.abs(earlier - far).max() > 0.1
