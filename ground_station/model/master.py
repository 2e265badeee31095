"""The exact master equation of the ensemble (docs/model.md) on the count simplex.

States are the count vectors ``x`` with ``sum(x) = N`` over ``M`` tasks:
``C(N+M-1, M-1)`` of them. Each state has an index (its colex rank, see
:func:`state_index`), and the chain's generator ``G`` is a sparse matrix with
``dp/dt = G p`` (``G[to, from]`` = rate in 1/s, columns sum to zero), built
for all states at once from :meth:`EdgeRates.rates` -- the one rate function.

Above :data:`MAX_STATES` states the solver refuses (:class:`ModelError`)
and points to the simulator: 200,000 states keep the sparse LU of the
stationary solve within a few seconds and well under a gigabyte.
"""

from itertools import chain, combinations
from math import comb

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import expm_multiply, spsolve

from ..errors import ModelError
from .gains import GainError, stationary_mean
from .moments import gain_from_rates

MAX_STATES = 200_000


def n_states(n_robots, n_tasks):
    """Number of count vectors of ``n_robots`` over ``n_tasks``: C(N+M-1, M-1)."""
    return comb(n_robots + n_tasks - 1, n_tasks - 1)


def check_size(n_robots, n_tasks, limit=MAX_STATES):
    """Raise :class:`ModelError` when the simplex has more than ``limit`` states."""
    s = n_states(n_robots, n_tasks)
    if s > limit:
        raise ModelError(f"N={n_robots} robots on M={n_tasks} tasks give {s:,} states, which exceed "
                         f"the limit of {limit:,} states of the exact solver; use `flotilla simulate`")
    return s


def _binomials(n_robots, n_tasks):
    top = n_robots + n_tasks
    return np.array([[comb(n, k) for k in range(n_tasks)] for n in range(top)], dtype=np.int64)


def state_index(x, n_robots, table=None):
    """Index (colex rank of the stars-and-bars bar positions) of counts ``x`` (..., M)."""
    x = np.asarray(x, dtype=np.int64)
    m = x.shape[-1]
    table = _binomials(n_robots, m) if table is None else table
    bars = np.cumsum(x[..., :-1], axis=-1) + np.arange(m - 1)
    return table[bars, np.arange(1, m)].sum(axis=-1)


def enumerate_states(n_robots, n_tasks):
    """All count vectors, shape (S, M), row ``s`` being the state of index ``s``."""
    m, n = n_tasks, n_robots
    s = n_states(n, m)
    if m == 1:
        return np.array([[n]], dtype=np.int64)
    bars = np.fromiter(chain.from_iterable(combinations(range(n + m - 1), m - 1)),
                       dtype=np.int64, count=s * (m - 1)).reshape(s, m - 1)
    x = np.empty((s, m), dtype=np.int64)
    x[:, 0] = bars[:, 0]
    x[:, 1:-1] = np.diff(bars, axis=1) - 1
    x[:, -1] = n + m - 2 - bars[:, -1]
    out = np.empty_like(x)
    out[state_index(x, n)] = x
    return out


def _dot(a, b):
    # Not np.dot: a threaded BLAS dot on a loaded machine costs more than it saves.
    return float(np.add.reduce(a * b))


def _bicgstab_jacobi(A, b, tol=1e-13, maxiter=5000):
    """BiCGSTAB on ``(A D^-1) y = b``, ``x = D^-1 y`` (D = diag A); None if it fails.

    The diagonal scaling turns the generator block into the embedded jump
    chain, which evens out exit rates that differ by orders of magnitude
    between states (the beta terms grow like X_i X_j).
    """
    d = A.diagonal()
    if np.any(d == 0):
        return None
    AD = (A @ sp.diags(1.0 / d)).tocsr()
    y = np.zeros_like(b)
    r = b.copy()
    rh = r.copy()
    rho = alpha = omega = 1.0
    v = np.zeros_like(b)
    p = np.zeros_like(b)
    bn = np.sqrt(_dot(b, b))
    if bn == 0:
        return np.zeros_like(b)
    for _ in range(maxiter):
        rho_new = _dot(rh, r)
        if rho_new == 0 or omega == 0:
            return None
        p = r + (rho_new / rho) * (alpha / omega) * (p - omega * v)
        rho = rho_new
        v = AD @ p
        den = _dot(rh, v)
        if den == 0:
            return None
        alpha = rho / den
        s = r - alpha * v
        t = AD @ s
        tt = _dot(t, t)
        omega = _dot(t, s) / tt if tt > 0 else 0.0
        y += alpha * p + omega * s
        r = s - omega * t
        if np.sqrt(_dot(r, r)) <= tol * bn:
            return y / d
    return None


def _sparse_solve(A, b):
    """Solve ``A x = b`` for a (column diagonally dominant) generator block.

    First Jacobi-preconditioned BiCGSTAB (about 70 iterations for N = 52,
    M = 4); if it breaks down or stalls, a sparse LU (SuperLU). Either way
    the residual is checked against a tight bound, so both give the same
    answer to rounding; a failure is an error, never a silent answer.
    """
    A = A.tocsc()
    x = _bicgstab_jacobi(A.tocsr(), b) if A.shape[0] > 500 else None
    if x is None:
        x = spsolve(A, b, permc_spec="MMD_AT_PLUS_A")
    scale = np.abs(b).max() + abs(A).max() * np.abs(x).max()
    if not np.all(np.isfinite(x)) or np.abs(A @ x - b).max() > 1e-10 * max(scale, 1e-300):
        raise ModelError("the sparse solve of the master equation failed (generator near singular)")
    return x


class MasterEquation:
    """Exact law of the counts for given :class:`EdgeRates` and team size ``n_robots``."""

    def __init__(self, rates, n_robots, limit=MAX_STATES):
        self.rates = rates
        self.n_robots = int(n_robots)
        m = rates.n_tasks
        self.n_states = check_size(self.n_robots, m, limit)
        self._table = _binomials(self.n_robots, m)
        self.states = enumerate_states(self.n_robots, m)
        r = rates.rates(self.states)                              # (S, 2E) 1/s
        r = np.where(self.states[:, rates.src] > 0, r, 0.0)
        frm, tr = np.nonzero(r > 0)
        to = state_index(self.states[frm] + rates.jumps[tr], self.n_robots, self._table)
        val = r[frm, tr]
        self.exit_rate = r.sum(axis=1)                             # total switch rate per state, 1/s
        s = self.n_states
        off = sp.csr_matrix((val, (to, frm)), shape=(s, s))
        self.generator = (off - sp.diags(self.exit_rate)).tocsr()  # dp/dt = G p
        self._edges_from, self._edges_to = frm, to

    def index(self, x):
        """State index of counts ``x`` (..., M)."""
        x = np.asarray(x, dtype=np.int64)
        if np.any(x < 0) or np.any(x.sum(axis=-1) != self.n_robots):
            raise ModelError(f"counts {x.tolist()} are not a state of {self.n_robots} robots")
        return state_index(x, self.n_robots, self._table)

    def point_mass(self, x0):
        """Distribution concentrated on counts ``x0``."""
        p = np.zeros(self.n_states)
        p[self.index(x0)] = 1.0
        return p

    # ---- long run -------------------------------------------------------
    def closed_classes(self):
        """List of index arrays, one per closed communicating class of states."""
        s = self.n_states
        adj = sp.csr_matrix((np.ones(len(self._edges_from)), (self._edges_from, self._edges_to)), shape=(s, s))
        n_cls, label = connected_components(adj, directed=True, connection="strong")
        leaks = label[self._edges_from] != label[self._edges_to]
        open_ = np.zeros(n_cls, dtype=bool)
        open_[label[self._edges_from[leaks]]] = True
        return [np.flatnonzero(label == c) for c in np.flatnonzero(~open_)]

    def _class_law(self, idx):
        if idx.size == 1:
            return np.ones(1)
        # Fix p[r] = 1 at a reference state r and solve the other rows:
        # G[-r, -r] p[-r] = -G[-r, r]. (Replacing a row by ones would add a
        # dense row and ruin the sparse LU.) r is the class state nearest the
        # mean of eq. 7, so that p[r] is among the largest and the solution
        # neither overflows nor loses the bulk of the law to rounding.
        G = self.generator[idx][:, idx].tocsc()
        r = self._reference(idx)
        keep = np.r_[0:r, r + 1:idx.size]
        A = G[keep][:, keep].tocsc()
        b = -G[keep, r].toarray().ravel()
        p = np.empty(idx.size)
        p[r] = 1.0
        p[keep] = _sparse_solve(A, b)
        if not np.all(np.isfinite(p)):
            raise ModelError("the stationary solve of the master equation failed (singular generator)")
        p = np.maximum(p, 0.0)
        return p / p.sum()

    def _reference(self, idx):
        """Position in ``idx`` of the state nearest the stationary mean of eq. 7."""
        try:
            mu = stationary_mean(gain_from_rates(self.rates), self.n_robots)
        except GainError:
            mu = self.states[idx].mean(axis=0)
        return int(np.argmin(np.abs(self.states[idx] - mu).sum(axis=1)))

    def stationary(self, p0=None):
        """Long-run distribution over states.

        With one closed class of states it is the unique stationary law
        (``p0`` ignored). With several (for example an absorbing target plus
        another closed set) the long-run law depends on where the chain
        starts: each class gets the probability of being absorbed there from
        ``p0`` (from the expected time spent in the transient states), then
        its own stationary law; ``p0`` is required then.
        """
        classes = self.closed_classes()
        pi = np.zeros(self.n_states)
        if len(classes) == 1:
            pi[classes[0]] = self._class_law(classes[0])
            return pi
        if p0 is None:
            raise ModelError(f"the chain has {len(classes)} closed classes of states: "
                             "its long-run law depends on the initial allocation; give one")
        p0 = np.asarray(p0, dtype=float)
        in_closed = np.zeros(self.n_states, dtype=bool)
        for c in classes:
            in_closed[c] = True
        tr = np.flatnonzero(~in_closed)
        tau = np.zeros(0)
        if tr.size:
            G_tt = self.generator[tr][:, tr].tocsc()
            tau = spsolve(G_tt, -p0[tr])  # expected time (s) spent in each transient state
        for c in classes:
            mass = p0[c].sum()
            if tr.size:
                mass += float(np.asarray(self.generator[c][:, tr] @ tau).sum())
            pi[c] = mass * self._class_law(c)
        return pi / pi.sum()

    # ---- finite time ----------------------------------------------------
    def transient_cost(self, duration_s):
        """Rough work (multiply-adds) of a transient solve over ``duration_s``.

        expm_multiply needs about ``||G||_1 T`` sparse products, and
        ``||G||_1`` is twice the largest exit rate of any state, however
        unlikely that state is: large betas on large teams make it costly.
        """
        return 2.0 * float(self.exit_rate.max()) * float(duration_s) * self.generator.nnz

    def transient(self, p0, times):
        """Distributions at ``times`` (seconds, >= 0, any order) from ``p0``: (T, S)."""
        times = np.asarray(times, dtype=float)
        if np.any(times < 0):
            raise ModelError("transient times must be >= 0 s")
        order = np.argsort(times)
        out = np.empty((times.size, self.n_states))
        p, t_now = np.asarray(p0, dtype=float), 0.0
        for k in order:
            dt = times[k] - t_now
            if dt > 0:
                p = np.maximum(expm_multiply(self.generator * dt, p), 0.0)
                p /= p.sum()
                t_now = times[k]
            out[k] = p
        return out

    def transient_grid(self, p0, t_end, num):
        """Distributions at ``num`` evenly spaced times from 0 to ``t_end`` s: (num, S).

        One expm_multiply call for the whole grid (cheaper than
        :meth:`transient` on the same times).
        """
        if t_end < 0:
            raise ModelError("transient times must be >= 0 s")
        P = expm_multiply(self.generator, np.asarray(p0, dtype=float), start=0.0, stop=float(t_end),
                          num=int(num), endpoint=True)
        P = np.maximum(P, 0.0)
        return P / P.sum(axis=1, keepdims=True)

    def expected_switches(self, p0, duration_s):
        """Expected number of robot switches over [0, T] from ``p0``.

        ``integral_0^T sum_x p_t(x) exit_rate(x) dt``, computed exactly as
        the last component of ``expm(T [[G, 0], [exit_rate', 0]]) [p0; 0]``.
        """
        if duration_s < 0:
            raise ModelError("duration must be >= 0 s")
        s = self.n_states
        aug = sp.bmat([[self.generator, sp.csr_matrix((s, 1))],
                       [sp.csr_matrix(self.exit_rate[None, :]), sp.csr_matrix((1, 1))]]).tocsr()
        v = np.concatenate([np.asarray(p0, dtype=float), [0.0]])
        return float(expm_multiply(aug * float(duration_s), v)[-1])

    def switch_rate(self, p):
        """Expected switches per second under distribution ``p``."""
        return float(np.asarray(p) @ self.exit_rate)

    # ---- summaries --------------------------------------------------------
    def mean(self, p):
        """Expected counts per task under ``p`` (robots)."""
        return np.asarray(p) @ self.states

    def covariance(self, p):
        """Covariance matrix of the counts under ``p`` (robots^2)."""
        p = np.asarray(p)
        mu = p @ self.states
        second = (self.states * p[:, None]).T @ self.states
        c = second - np.outer(mu, mu)
        return 0.5 * (c + c.T)

    def marginal(self, p, task):
        """Distribution of the count at ``task``: array of length N+1."""
        return np.bincount(self.states[:, task], weights=np.asarray(p), minlength=self.n_robots + 1)
