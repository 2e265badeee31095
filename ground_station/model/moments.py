"""Mean and second-moment dynamics of the ensemble (docs/model.md, "Second moments").

Mean (paper eq. 7): ``dm/dt = K m``; it holds whatever beta is, reversal
included, because the net flux on an edge never depends on beta.

Second moments ``S = E[X X']`` close only while no rate is reversed::

    dS/dt = K S + S K' + sum_e w_e w_e' (K[j,i] m_i + K[i,j] m_j - 2 b_e S_ij)

with ``w_e = e_i - e_j`` for edge ``e = {i, j}``. Everything here is linear in
``(m, S)`` and solved exactly (matrix exponential, linear solve).

**When the closure is invalid.** The raw rate ``a_ij = X_i (K[j,i] - b X_j)``
is negative iff ``X_i >= 1`` and ``X_j > K[j,i] / b``; the smallest such count
is ``q_j = floor(K[j,i] / b) + 1``. Detection rule (:func:`check_closure`):

1. If ``q_j > N - 1`` for every edge end, reversal is impossible in every
   state, and the closed moments are exact (this is a guarantee).
2. Otherwise the moments are refused (:class:`ModelError`) when
   ``q_j <= c_j + z * sigma_j`` with ``z = 4``, for ``c_j`` the mean (and the
   target, when one is given) and ``sigma_j`` the closure's own standard
   deviation, at each time checked. This is a screen under a normal
   approximation of the marginals (a 4-sigma tail is about 3e-5), not a
   bound: when it passes, reversal states are far in the tails and the
   covariance is close to the exact one; the exact master equation
   (``model.master``) is the reference whenever the state space allows.
"""

import numpy as np
from scipy.linalg import expm

from ..errors import ModelError
from .gains import GainError, convergence_rate, stationary_mean

Z_SIGMA = 4.0


def gain_from_rates(rates):
    """The gain matrix K (1/s) that an :class:`EdgeRates` was built from."""
    m = rates.n_tasks
    K = np.zeros((m, m))
    K[rates.j, rates.i] = rates.k_ji
    K[rates.i, rates.j] = rates.k_ij
    np.fill_diagonal(K, -K.sum(axis=0))
    return K


def mean_ode(K, x0, times):
    """Mean counts ``expm(K t) x0`` at each of ``times`` (s): array (T, M)."""
    K = np.asarray(K, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    return np.array([expm(K * float(t)) @ x0 for t in np.atleast_1d(times)])


def burn_in_s(K, x0, runs, min_time_constants=5.0):
    """Burn-in (s) before time-averaged statistics of ``runs`` simulated replicas from ``x0``.

    The earliest time, at least ``min_time_constants / rate`` (``rate``: the
    slowest decay of the mean, 1/s) and stepped by half a time constant, at
    which the mean ODE from ``x0`` is within ``0.1 / runs`` robots of its
    long-run value at every task, so that all replicas together carry on
    average less than a tenth of a robot of leftover transient into the
    statistics. A fixed count of time constants is not enough: the leftover
    is ``N e^(-rate t)``, so a large team (Table 1, N = 52: 26 robots leave
    t4) biases a 1,000-run estimate visibly after 5 time constants. ``inf``
    when the mean does not converge (rate 0).
    """
    K = np.asarray(K, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    rate = convergence_rate(K)
    if not rate > 0:
        return float("inf")
    tol = 0.1 / max(int(runs), 1)
    limit = 200.0  # time constants: e^-200 is below any rounding
    far = expm(K * (limit / rate)) @ x0
    n = float(min_time_constants)
    while n < limit and np.abs(expm(K * (n / rate)) @ x0 - far).max() > tol:
        n += 0.5
    return n / rate


def _moment_generator(rates):
    """Matrix L with ``d/dt [m; vec S] = L [m; vec S]`` (row-major vec)."""
    m = rates.n_tasks
    K = gain_from_rates(rates)
    eye = np.eye(m)
    L = np.zeros((m + m * m, m + m * m))
    L[:m, :m] = K
    L[m:, m:] = np.kron(K, eye) + np.kron(eye, K)
    for e in range(len(rates.edges)):
        i, j = rates.i[e], rates.j[e]
        w = np.zeros(m)
        w[i], w[j] = 1.0, -1.0
        W = np.outer(w, w).ravel()
        rows = m + np.flatnonzero(W)
        L[rows, i] += W[W != 0] * rates.k_ji[e]
        L[rows, j] += W[W != 0] * rates.k_ij[e]
        L[rows, m + i * m + j] += -W[W != 0] * rates.b[e]  # -2 b S_ij, split over S_ij, S_ji
        L[rows, m + j * m + i] += -W[W != 0] * rates.b[e]
    return L


def check_closure(rates, mean, cov, n_robots, target=None, names=None, when="", z=Z_SIGMA):
    """Raise :class:`ModelError` when reversal makes the moment closure unreliable.

    ``mean`` (M,) and ``cov`` (M, M) describe one instant; see the module
    docstring for the rule and what it guarantees.
    """
    mean = np.asarray(mean, dtype=float)
    sigma = np.sqrt(np.maximum(np.diag(np.asarray(cov, dtype=float)), 0.0))
    centre = mean if target is None else np.maximum(mean, np.asarray(target, dtype=float))
    names = list(names) if names is not None else [f"task{k}" for k in range(rates.n_tasks)]
    counts = rates.reversal_counts()
    n_edges = len(rates.edges)
    for t in (t for e in range(n_edges) for t in (e, e + n_edges)):  # per edge, i->j then j->i
        src, dst, q = int(rates.src[t]), int(rates.dst[t]), counts[t]
        if q > n_robots - 1:
            continue
        q = int(q)
        if q <= centre[dst] + z * sigma[dst]:
            raise ModelError(
                f"moment closure invalid{when}: the {names[src]}->{names[dst]} rate reverses once "
                f"{names[dst]} holds {q} robots, within {z:g} sigma of its mean "
                f"({mean[dst]:.2f} +- {sigma[dst]:.2f}); use the exact solver or `flotilla simulate`")


def reversal_impossible(rates, n_robots):
    """True when no state of ``n_robots`` robots has a reversed rate (closure exact)."""
    return bool(np.all(rates.reversal_counts() > n_robots - 1))


def moment_ode(rates, x0, times, names=None, check=True):
    """Means (T, M) and covariances (T, M, M) from the deterministic start ``x0``.

    Valid only while no rate reverses; with ``check`` every time in ``times``
    (and the start) goes through :func:`check_closure`.
    """
    x0 = np.asarray(x0, dtype=float)
    m = rates.n_tasks
    n = float(x0.sum())
    L = _moment_generator(rates)
    z0 = np.concatenate([x0, np.outer(x0, x0).ravel()])
    times = np.atleast_1d(np.asarray(times, dtype=float))
    means = np.empty((times.size, m))
    covs = np.empty((times.size, m, m))
    for k, t in enumerate(times):
        z = expm(L * t) @ z0
        mu = z[:m]
        S = z[m:].reshape(m, m)
        C = S - np.outer(mu, mu)
        C = 0.5 * (C + C.T)
        means[k], covs[k] = mu, C
        if check:
            check_closure(rates, mu, C, int(round(n)), names=names, when=f" at t = {t:g} s")
    return means, covs


def stationary_moments(rates, n_robots, target=None, names=None, check=True):
    """Stationary mean (M,) and covariance (M, M) of the closed moment equations.

    Solves ``K C + C K' + D(C) = 0`` with ``C 1 = 0`` (the total never
    changes) and ``C = C'``; the mean is the null vector of K scaled to N.
    """
    K = gain_from_rates(rates)
    m = rates.n_tasks
    try:
        mu = stationary_mean(K, n_robots)
    except GainError as err:
        raise ModelError(f"no unique stationary moments: {err}") from None
    L = _moment_generator(rates)
    # In terms of S: L_SS s + L_Sm mu = 0; then C = S - mu mu'.
    A_s = L[m:, m:]
    rhs = -L[m:, :m] @ mu
    cons_rows, cons_rhs = [], []
    for a in range(m):  # S 1 = N mu  <=>  C 1 = 0
        row = np.zeros(m * m)
        row[a * m:(a + 1) * m] = 1.0
        cons_rows.append(row)
        cons_rhs.append(n_robots * mu[a])
    for a in range(m):  # symmetry
        for b in range(a + 1, m):
            row = np.zeros(m * m)
            row[a * m + b], row[b * m + a] = 1.0, -1.0
            cons_rows.append(row)
            cons_rhs.append(0.0)
    A = np.vstack([A_s, np.array(cons_rows)])
    y = np.concatenate([rhs, cons_rhs])
    s, _, rank, _ = np.linalg.lstsq(A, y, rcond=None)
    scale = max(1.0, np.abs(A).max()) * max(1.0, float(n_robots) ** 2)
    if rank < m * m or np.linalg.norm(A @ s - y) > 1e-8 * scale:
        raise ModelError("the stationary moment equations have no unique solution")
    S = s.reshape(m, m)
    C = S - np.outer(mu, mu)
    C = 0.5 * (C + C.T)
    if check:
        check_closure(rates, mu, C, n_robots, target=target, names=names, when=" at the stationary law")
    return mu, C
