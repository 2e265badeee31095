"""The objective that beta design minimises, exact or estimated by simulation.

For per-edge betas ``b`` (one value per undirected edge, 1/(s*robot), the
same in both directions, docs/model.md) let ``pi_b`` be the long-run law of the
counts (the stationary law of the master equation; when the chain has
several closed classes, the long-run law reached from the mission's initial
allocation). The stationary mean ``mu`` does not depend on ``b`` (it is the
null vector of K scaled to N). The **objective** is

    f(b) = max over scored tasks k of  Var_pi_b(X_k) / mu_k       (robots)

where the scored tasks are those with ``mu_k > 0`` (the others are empty in
the long run and have no relative variance). Ties are broken by the expected
switch rate ``s(b) = sum_x pi_b(x) * (total rate out of x)`` (1/s): the
searches minimise the scalar ``score = f(b) + TIE_WEIGHT * s(b) / s(0)``, so
the tie-break can never move ``f`` by more than about ``TIE_WEIGHT``.

:class:`ExactObjective` evaluates ``f`` with :class:`~.master.MasterEquation`;
:class:`SimulatedObjective` estimates it with the exact SSA of
:mod:`ground_station.sim` (time averages over independent replicas, the same
seed for every ``b``: common random numbers).
"""

from dataclasses import dataclass

import numpy as np

from .gains import convergence_rate, stationary_mean
from .master import MAX_STATES, MasterEquation
from .moments import burn_in_s
from .rates import EdgeRates

TIE_WEIGHT = 1e-6
ROUNDING_FLOOR = 1e-9
SCORED_FRACTION = 1e-9   # a task is scored when mu_k > SCORED_FRACTION * N


@dataclass(frozen=True, eq=False)
class Evaluation:
    """One evaluated beta vector."""

    beta: tuple            # per-edge betas, 1/(s*robot), in the mission's edge order
    objective: float       # f(b): largest Var/mean over scored tasks, robots
    score: float           # f(b) + tie-break term
    mean: np.ndarray       # (M,) robots
    variance: np.ndarray   # (M,) robots^2
    relative_variance: np.ndarray  # (M,) Var/mu, 0 for unscored tasks
    switch_rate: float     # expected switches per second in the long run, 1/s
    method: str            # "exact" or "simulation"
    objective_stderr: float = 0.0  # simulation only: standard error of f (delta method, worst task)


def beta_matrix(n_tasks, edges, values):
    """Symmetric M x M beta matrix from per-edge values (edge order as given)."""
    B = np.zeros((n_tasks, n_tasks))
    for (i, j), b in zip(edges, values):
        B[i, j] = B[j, i] = float(b)
    return B


def edge_values(beta, edges):
    """Per-edge values of a symmetric beta matrix."""
    beta = np.asarray(beta, dtype=float)
    return tuple(float(beta[i, j]) for i, j in edges)


class _Objective:
    method = ""

    def __init__(self, K, edges, n_robots, initial):
        self.K = np.asarray(K, dtype=float)
        self.edges = tuple(tuple(e) for e in edges)
        self.n_tasks = self.K.shape[0]
        self.n_robots = int(n_robots)
        self.initial = np.asarray(initial, dtype=np.int64)
        self.mu = stationary_mean(self.K, self.n_robots)
        self.scored = self.mu > SCORED_FRACTION * self.n_robots
        self._cache = {}
        self.evaluations = 0
        self._ref_rate = None
        self._ref_rate = max(self(np.zeros(len(self.edges))).switch_rate, 1e-300)

    def rates(self, values):
        return EdgeRates(self.K, beta_matrix(self.n_tasks, self.edges, values), self.edges)

    def __call__(self, values):
        key = tuple(round(max(0.0, float(v)), 12) for v in values)
        hit = self._cache.get(key)
        if hit is None:
            self.evaluations += 1
            hit = self._evaluate(key)
            self._cache[key] = hit
        return hit

    def _finish(self, key, mean, var, rate, stderr=0.0):
        # Rounding of an (almost) point-mass law leaves ~1e-12 of variance and
        # switch rate at an absorbing target; below these floors they are 0.
        var = np.where(np.abs(var) < ROUNDING_FLOOR * max(1.0, self.n_robots), 0.0, var)
        if self._ref_rate is not None and rate < ROUNDING_FLOOR * self._ref_rate:
            rate = 0.0
        rv = np.where(self.scored, var / np.where(self.scored, self.mu, 1.0), 0.0)
        f = float(rv[self.scored].max()) if self.scored.any() else 0.0
        ref = self._ref_rate if self._ref_rate is not None else max(rate, 1e-300)
        return Evaluation(beta=key, objective=f, score=f + TIE_WEIGHT * rate / ref, mean=mean,
                          variance=var, relative_variance=rv, switch_rate=float(rate),
                          method=self.method, objective_stderr=float(stderr))


class ExactObjective(_Objective):
    """``f`` from the exact stationary law (:class:`MasterEquation`)."""

    method = "exact"

    def __init__(self, K, edges, n_robots, initial, limit=MAX_STATES):
        self.limit = limit
        super().__init__(K, edges, n_robots, initial)

    def solver(self, values):
        """The :class:`MasterEquation` for these per-edge betas."""
        return MasterEquation(self.rates(values), self.n_robots, limit=self.limit)

    def _evaluate(self, key):
        me = self.solver(key)
        pi = me.stationary(me.point_mass(self.initial))
        return self._finish(key, me.mean(pi), np.diag(me.covariance(pi)).copy(), me.switch_rate(pi))


class SimulatedObjective(_Objective):
    """``f`` estimated by exact SSA with common random numbers.

    Every evaluation runs the same ``runs`` replicas (same ``seed``) from the
    initial allocation; statistics are time averages over
    ``[after_s, after_s + window_s]``, with ``after_s`` the burn-in of
    :func:`.moments.burn_in_s` (at least five time constants of the mean) and
    ``window_s`` fifty time constants (``50 / convergence_rate(K)``). Each
    replica's time average is one independent sample. The variance is the
    pooled time-and-replica variance; the relative variance divides it by the
    exact stationary mean ``mu`` (beta-free), which removes the noise of the
    estimated mean from the ratio.
    """

    method = "simulation"

    def __init__(self, K, edges, n_robots, initial, runs=200, seed=0, after_s=None, window_s=None,
                 threads=None):
        rate = convergence_rate(K)
        self.after_s = float(after_s) if after_s is not None else burn_in_s(K, initial, runs)
        self.window_s = float(window_s) if window_s is not None else 50.0 / rate
        self.runs = int(runs)
        self.seed = int(seed)
        self.threads = threads
        super().__init__(K, edges, n_robots, initial)

    def _evaluate(self, key):
        from ..sim import simulate

        res = simulate(self.K, beta_matrix(self.n_tasks, self.edges, key), self.edges, self.initial,
                       self.after_s + self.window_s, self.runs, self.seed, points=2,
                       after_s=self.after_s, threads=self.threads)
        st = res.stationary()
        var = np.asarray(st.variance, dtype=float)
        worst = int(np.argmax(np.where(self.scored, var / np.where(self.scored, self.mu, 1.0), -np.inf)))
        se = float(st.variance_stderr[worst] / self.mu[worst]) if self.scored.any() else 0.0
        return self._finish(key, np.asarray(st.mean, float), var, res.switch_rate(), se)
