"""The one rate function of the ensemble (docs/model.md, "The beta term, edge by edge").

Every consumer (exact master equation, moment checks, the stochastic
simulator, the live allocator) takes its transition rates from here, so the
beta term and the reversal of Remark 1 exist in exactly one place.

For an undirected edge ``{i, j}`` with coefficient ``b = beta_ij = beta_ji``::

    a_ij = K[j, i] * X_i - b * X_i * X_j        (i -> j)
    a_ji = K[i, j] * X_j - b * X_i * X_j        (j -> i)
    rate(i -> j) = max(a_ij, 0) + max(-a_ji, 0)
    rate(j -> i) = max(a_ji, 0) + max(-a_ij, 0)

Rates are in events per second. ``edge_rate_pair`` uses only arithmetic and
``abs`` so the same source works on Python floats, on numpy arrays of any
shape, and inside numba-compiled kernels (``numba.njit(edge_rate_pair)``).
"""

import numpy as np


def edge_rate_pair(k_ji, k_ij, b, x_i, x_j):
    """Rates (1/s) of one robot moving i -> j and j -> i on the edge {i, j}.

    ``k_ji`` is ``K[j, i]`` (flow from i to j), ``k_ij`` is ``K[i, j]``,
    ``b`` the edge's beta, ``x_i`` and ``x_j`` the counts at the two ends.
    Negative raw rates are reversed (paper, Remark 1). Works elementwise.
    """
    both = b * x_i * x_j
    a_ij = k_ji * x_i - both
    a_ji = k_ij * x_j - both
    # max(a, 0) == (a + |a|) / 2 and max(-a, 0) == (|a| - a) / 2, branch-free.
    rate_ij = 0.5 * (a_ij + abs(a_ij)) + 0.5 * (abs(a_ji) - a_ji)
    rate_ji = 0.5 * (a_ji + abs(a_ji)) + 0.5 * (abs(a_ij) - a_ij)
    return rate_ij, rate_ji


def any_reversed(k_ji, k_ij, b, x_i, x_j):
    """True where a raw rate of the edge is negative (Remark 1 reversal acts)."""
    both = b * x_i * x_j
    return (k_ji * x_i - both < 0) | (k_ij * x_j - both < 0)


def reversal_count(k, b):
    """Smallest count at the far end from which a raw rate ``x (k - b y)`` is negative.

    ``k`` is the gain (1/s) of one direction, ``b`` the edge's beta; the raw
    rate turns negative once the destination holds more than ``k / b``
    robots, i.e. from ``floor(k / b) + 1``. Infinite when ``b == 0``.
    """
    return np.inf if b <= 0 else float(np.floor(k / b) + 1)


def reversal_beta(k_ji, k_ij, x_i, x_j):
    """Smallest beta (1/(s*robot)) at which a raw rate of the edge is negative at ``(x_i, x_j)``.

    ``a_ij < 0`` iff ``x_i > 0`` and ``b > K[j,i] / x_j`` (and symmetrically);
    infinite when an end is empty, since no beta reverses anything there.
    """
    if x_i <= 0 or x_j <= 0:
        return np.inf
    return float(min(k_ji / x_j, k_ij / x_i))


class EdgeRates:
    """The directed transitions of a task graph and their rates.

    Transitions are numbered ``0..2E-1``: transition ``e`` is ``src[e] -> dst[e]``
    for ``e < E`` (edge ``e`` as listed, i -> j with i < j) and the reverse for
    ``e >= E``. ``jumps[t]`` is the change of the count vector (length M) when
    transition ``t`` fires: -1 at its source, +1 at its destination.
    """

    def __init__(self, K, beta, edges):
        K = np.asarray(K, dtype=float)
        beta = np.asarray(beta, dtype=float)
        m = K.shape[0]
        if K.shape != (m, m) or beta.shape != (m, m):
            raise ValueError(f"K and beta must both be {m} x {m}, got {K.shape} and {beta.shape}")
        edges = [tuple(sorted(map(int, e))) for e in edges]
        if not edges:
            raise ValueError("the task graph has no edges")
        self.n_tasks = m
        self.edges = tuple(edges)
        self.i = np.array([e[0] for e in edges], dtype=np.int64)
        self.j = np.array([e[1] for e in edges], dtype=np.int64)
        self.k_ji = K[self.j, self.i].copy()  # flow i -> j
        self.k_ij = K[self.i, self.j].copy()  # flow j -> i
        self.b = beta[self.i, self.j].copy()
        if not np.allclose(beta[self.i, self.j], beta[self.j, self.i]):
            raise ValueError("beta must be symmetric: one coefficient serves both directions of an edge")
        self.src = np.concatenate([self.i, self.j])
        self.dst = np.concatenate([self.j, self.i])
        jumps = np.zeros((2 * len(edges), m), dtype=np.int64)
        jumps[np.arange(2 * len(edges)), self.src] = -1
        jumps[np.arange(2 * len(edges)), self.dst] = 1
        self.jumps = jumps

    @property
    def n_transitions(self):
        return 2 * len(self.edges)

    def rates(self, x):
        """Rates (1/s) of all directed transitions; ``x`` is (..., M) counts -> (..., 2E)."""
        x = np.asarray(x, dtype=float)
        xi = x[..., self.i]
        xj = x[..., self.j]
        r_ij, r_ji = edge_rate_pair(self.k_ji, self.k_ij, self.b, xi, xj)
        return np.concatenate([r_ij, r_ji], axis=-1)

    def reversal_counts(self):
        """Per transition (2E,), the count at its destination from which its raw rate is negative."""
        k = np.concatenate([self.k_ji, self.k_ij])
        b = np.concatenate([self.b, self.b])
        return np.array([reversal_count(k[t], b[t]) for t in range(self.n_transitions)])

    def reversed_anywhere(self, x):
        """True (per leading index) where Remark 1 reversal acts on some edge."""
        x = np.asarray(x, dtype=float)
        return np.any(any_reversed(self.k_ji, self.k_ij, self.b, x[..., self.i], x[..., self.j]), axis=-1)
