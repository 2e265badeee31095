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

from ..errors import ModelError
from .gains import GainError, convergence_rate, stationary_mean

Z_SIGMA = 4.0
# moment_ode takes expm of a dense (M + M^2)-square matrix: 2,550 unknowns (M = 50)
# is 52 MB and about a second per time; M = 200 would be 13 GB.
MOMENT_ODE_MAX_UNKNOWNS = 2550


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
    from scipy.linalg import expm  # here: `flotilla simulate` must not pay scipy's import

    K = np.asarray(K, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    return np.array([expm(K * float(t)) @ x0 for t in np.atleast_1d(times)])


EIGENVECTOR_COND_MAX = 1e6   # above this, the mean path is taken from scipy's expm instead


def mean_path(K, x0):
    """``t -> expm(K t) x0`` (robots per task at t seconds), for many times at the cost of one.

    From the eigendecomposition ``K = V diag(w) V^-1``: ``V (e^(w t) * V^-1 x0)``,
    whenever ``V`` is well conditioned (condition number below
    :data:`EIGENVECTOR_COND_MAX`, so the error is below 1e-9 of the team size);
    a nearly defective K goes to scipy's ``expm``, which does not need ``V``.
    numpy alone, so that ``flotilla simulate``'s default burn-in costs no
    scipy import and no matrix exponential per step.
    """
    K = np.asarray(K, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    w, V = np.linalg.eig(K)
    if np.isfinite(w).all() and np.linalg.cond(V) < EIGENVECTOR_COND_MAX:
        c = np.linalg.solve(V, x0)
        return lambda t: (V @ (np.exp(w * float(t)) * c)).real
    from scipy.linalg import expm

    return lambda t: expm(K * float(t)) @ x0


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
    path = mean_path(K, x0)
    far = path(limit / rate)
    n = float(min_time_constants)
    while n < limit and np.abs(path(n / rate) - far).max() > tol:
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
    if m + m * m > MOMENT_ODE_MAX_UNKNOWNS:
        raise ModelError(f"the moment ODE of {m} tasks has {m + m * m:,} unknowns, more than the "
                         f"{MOMENT_ODE_MAX_UNKNOWNS:,} its dense matrix exponential handles")
    n = float(x0.sum())
    from scipy.linalg import expm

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


def _lyapunov_solver(K):
    """``solve(R)`` returning ``C`` with ``K C + C K' = R`` for every ``R`` with ``R 1 = 0``, ``1'R = 0``.

    ``K`` is singular (``1'K = 0``), so it is replaced by ``Kt = K - v 1'`` with
    ``1'v = s > 0``: only the zero eigenvalue moves (to ``-s``; ``1`` is then a
    left eigenvector), and for any ``C`` with ``C 1 = 0`` and ``1'C = 0``,
    ``Kt C + C Kt' = K C + C K'``. The Lyapunov equation in ``Kt`` has a unique
    solution (with one closed class every other eigenvalue of K has a negative
    real part, so no two eigenvalues of ``Kt`` sum to 0), and that solution has
    ``C 1 = 0``: multiplying by ``1`` gives ``(Kt - s I) C 1 = 0``, and
    ``Kt - s I`` is regular. ``s`` is the mean exit rate (1/s), which keeps
    ``Kt`` scaled like K. One real Schur form ``Kt = U T U'`` serves every
    solve, each a quasi-triangular Sylvester solve (LAPACK ``trsyl``), O(M^3).
    """
    from scipy.linalg import schur
    from scipy.linalg.lapack import dtrsyl

    m = K.shape[0]
    s = max(float(np.mean(-np.diag(K))), np.finfo(float).tiny)
    T, U = schur(K - np.full((m, m), s / m), output="real")

    def in_schur(R):  # Y with T Y + Y T' = R
        Y, scale, info = dtrsyl(T, T, R, tranb="T")
        if info < 0 or not scale > 0:
            raise ModelError("the stationary moment equations have no unique solution")
        return Y / scale

    def solve(R):
        return U @ in_schur(U.T @ R @ U) @ U.T

    return solve, in_schur, U


def _incidence(rates):
    """(M, E) matrix whose column e is ``w_e = e_i - e_j`` for edge e = {i, j}."""
    n_e = len(rates.edges)
    W = np.zeros((rates.n_tasks, n_e))
    W[rates.i, np.arange(n_e)] = 1.0
    W[rates.j, np.arange(n_e)] = -1.0
    return W


def stationary_covariance(rates, mu):
    """Stationary covariance (robots^2) of the closed moment equations, given the mean ``mu``.

    With ``S = C + mu mu'`` and ``K mu = 0`` the stationary second-moment
    equation (module docstring) reads::

        K C + C K' + sum_e w_e w_e' (d_e - 2 b_e C_ij) = 0,
        d_e = K[j,i] mu_i + K[i,j] mu_j - 2 b_e mu_i mu_j,

    a Lyapunov equation plus one rank-one term per edge with beta, whose
    weight is the unknown neighbour covariance ``c_e = C_ij``. With ``L`` the
    Lyapunov operator (:func:`_lyapunov_solver`),
    ``C = L^-1(-Q0) + sum_e 2 b_e c_e L^-1(w_e w_e')``; reading entry (i_f, j_f)
    of both sides gives a linear system of the size of the edges with beta,
    ``(I - A) c = c0``. One Schur form, one Sylvester solve per such edge and
    a last one for ``C``: O((E_b + 1) M^3) time and O(M^2 + E_b^2) memory,
    never the (M^2 x M^2) system.
    """
    m = rates.n_tasks
    K = gain_from_rates(rates)
    mu = np.asarray(mu, dtype=float)
    W = _incidence(rates)
    d = rates.k_ji * mu[rates.i] + rates.k_ij * mu[rates.j] - 2.0 * rates.b * mu[rates.i] * mu[rates.j]
    solve, in_schur, U = _lyapunov_solver(K)
    C0 = solve(-(W * d) @ W.T)
    with_b = np.flatnonzero(rates.b != 0)
    if with_b.size:
        P, R = U[rates.i[with_b]], U[rates.j[with_b]]   # rows of U at the two ends of each edge
        A = np.empty((with_b.size, with_b.size))
        for col, e in enumerate(with_b):
            g = U.T @ W[:, e]
            Y = in_schur(np.outer(g, g))   # L^-1(w_e w_e') = U Y U'
            A[:, col] = 2.0 * rates.b[e] * ((P @ Y) * R).sum(axis=1)   # U[i_f] Y U[j_f]'
        c0 = C0[rates.i[with_b], rates.j[with_b]]
        try:
            c = np.linalg.solve(np.eye(with_b.size) - A, c0)
        except np.linalg.LinAlgError:
            raise ModelError("the stationary moment equations have no unique solution") from None
        coef = d.copy()
        coef[with_b] -= 2.0 * rates.b[with_b] * c
        C = solve(-(W * coef) @ W.T)
    else:
        C = C0
    C = 0.5 * (C + C.T)
    # The equation itself, in full, as the check (O(M^3)).
    cij = C[rates.i, rates.j]
    res = K @ C + C @ K.T + (W * (d - 2.0 * rates.b * cij)) @ W.T
    scale = max(1.0, float(np.abs(K).max())) * max(1.0, float(np.abs(C).max()), float(np.abs(d).max()))
    if not np.all(np.isfinite(C)) or np.abs(res).max() > 1e-8 * scale or \
            np.abs(C.sum(axis=1)).max() > 1e-8 * max(1.0, float(np.abs(C).max())) * m:
        raise ModelError("the stationary moment equations have no unique solution")
    return C


def moment_switch_rate(rates, mu, cov):
    """Expected switches per second (all robots) for mean ``mu`` and covariance ``cov``.

    ``sum_e E[a_ij + a_ji] = sum_e K[j,i] mu_i + K[i,j] mu_j - 2 b_e E[X_i X_j]``:
    exact while no rate reverses (the closure's own condition).
    """
    mu = np.asarray(mu, dtype=float)
    cov = np.asarray(cov, dtype=float)
    second = cov[rates.i, rates.j] + mu[rates.i] * mu[rates.j]
    return float(np.sum(rates.k_ji * mu[rates.i] + rates.k_ij * mu[rates.j] - 2.0 * rates.b * second))


def stationary_moments(rates, n_robots, target=None, names=None, check=True):
    """Stationary mean (M,) and covariance (M, M) of the closed moment equations.

    Solves ``K C + C K' + D(C) = 0`` with ``C 1 = 0`` (the total never
    changes) and ``C = C'`` (:func:`stationary_covariance`); the mean is the
    null vector of K scaled to N.
    """
    K = gain_from_rates(rates)
    try:
        mu = stationary_mean(K, n_robots)
    except GainError as err:
        raise ModelError(f"no unique stationary moments: {err}") from None
    from threadpoolctl import threadpool_limits  # here: `flotilla simulate` needs only burn_in_s

    with threadpool_limits(1, "blas"):  # M x M products: threads cost more than they save here
        C = stationary_covariance(rates, mu)
    if check:
        check_closure(rates, mu, C, n_robots, target=target, names=names, when=" at the stationary law")
    return mu, C
