"""The reversal thresholds in rates.py agree with the rate formula itself."""

import itertools

import numpy as np

from ground_station.model.rates import EdgeRates, any_reversed, reversal_beta

RING = [(0, 1), (1, 2), (2, 3), (0, 3)]


def _rates(seed):
    rng = np.random.default_rng(seed)
    K = np.zeros((4, 4))
    B = np.zeros((4, 4))
    for i, j in RING:
        K[i, j], K[j, i] = rng.uniform(0.05, 2.0, size=2)
        B[i, j] = B[j, i] = rng.choice([0.0, rng.uniform(0.01, 0.5)])
    np.fill_diagonal(K, -K.sum(axis=0))
    return EdgeRates(K, B, RING), K


def test_reversal_counts_match_brute_force():
    for seed in range(20):
        er, _ = _rates(seed)
        counts = er.reversal_counts()
        k = np.concatenate([er.k_ji, er.k_ij])
        b = np.concatenate([er.b, er.b])
        for t in range(er.n_transitions):
            # raw rate of transition t with one robot at its source and y at its destination
            negative = [y for y in range(1000) if k[t] * 1 - b[t] * 1 * y < 0]
            assert counts[t] == (negative[0] if negative else np.inf)


def test_reversal_beta_is_where_any_reversed_switches_on():
    for seed in range(20):
        _, K = _rates(seed)
        for (i, j), (xi, xj) in itertools.product(RING, [(0, 3), (2, 5), (7, 1), (4, 4)]):
            onset = reversal_beta(K[j, i], K[i, j], xi, xj)
            if np.isinf(onset):
                assert not any_reversed(K[j, i], K[i, j], 1e6, xi, xj)
                continue
            assert not any_reversed(K[j, i], K[i, j], onset * (1 - 1e-9), xi, xj)
            assert any_reversed(K[j, i], K[i, j], onset * (1 + 1e-9), xi, xj)
