"""Gain design, paper eq. 9, read as in docs/model.md.

Find ``K`` with the structure of docs/model.md (``K[i, j] >= 0`` only on edges,
``1'K = 0``) with ``diag(K) <= -min_outflow`` and optional upper bounds on
single directed rates, making the target ``Xd`` stationary: ``min ||K Xd||``.

Many ``K`` reach ``K Xd = 0``. We pick one by two rules, in order:

1. **Per-edge balanced** when possible: every edge carries equal flux both
   ways at the target, ``K[j, i] Xd_i = K[i, j] Xd_j = f_e``. The design is
   then parametrised by the edge fluxes ``f_e`` (robots/s) and the residual
   is zero by construction. Among all feasible fluxes we take the one that
   minimises the **sum of squared gains** ``sum over directed edges of
   K[dst, src]**2``: a strictly convex QP in ``f``, so the answer is unique
   and reproducible, and it is the least switching effort that meets the
   outflow floor. Balance also makes the chain reversible, which keeps the
   exact solver well conditioned.
2. Otherwise (upper bounds forbid balance) the **general program**: first
   ``r* = min ||K Xd||_1`` over all feasible ``K`` (an LP, solved exactly by
   HiGHS), then, among ``K`` with ``||K Xd||_1 <= r*`` (relative slack
   1e-9), the least sum of squared gains. The reported residual is the
   2-norm ``||K Xd||_2``.

Zero-target tasks (``Xd_z = 0``): nothing flows in from a task that should
hold robots; a zero-target task sends its robots only to neighbours strictly
closer (in graph hops) to the tasks with positive targets, at least
``min_outflow`` in total, so it drains. Those rates do not touch ``K Xd``.

The result must have exactly one closed class, equal to the positive-target
tasks (irreducible there, reachable from every task); otherwise
:class:`DesignError`.
"""

from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linprog, minimize

from .gains import GainError, closed_class, convergence_rate, residual


class DesignError(ValueError):
    """The constraint set of eq. 9 cannot be met; one-line message."""


@dataclass(frozen=True, eq=False)
class GainDesign:
    K: np.ndarray               # designed gain matrix, 1/s (K[i, j]: rate j -> i)
    method: str                 # what was solved
    balanced: bool              # True when every edge balances at the target
    residual: float             # ||K Xd||_2, robots/s
    convergence_rate: float     # slowest nonzero decay of the mean, 1/s
    objective: float            # sum of squared gains, 1/s^2
    target: np.ndarray = field(repr=False)
    names: tuple = ()


def _names(n_tasks, names):
    return list(names) if names is not None else [f"task{i}" for i in range(n_tasks)]


def _hop_distance(n_tasks, edges, sources):
    """Graph hops from each task to the nearest task in ``sources`` (inf if none)."""
    adj = [[] for _ in range(n_tasks)]
    for i, j in edges:
        adj[i].append(j)
        adj[j].append(i)
    dist = [np.inf] * n_tasks
    queue = deque()
    for s in sources:
        dist[s] = 0
        queue.append(s)
    while queue:
        u = queue.popleft()
        for v in adj[u]:
            if dist[v] == np.inf:
                dist[v] = dist[u] + 1
                queue.append(v)
    return dist


def _directed_edges(n_tasks, edges, target):
    """Allowed directed rates (src, dst) under the zero-target rule, and hop distances."""
    positive = [i for i in range(n_tasks) if target[i] > 0]
    dist = _hop_distance(n_tasks, edges, positive)
    allowed = []
    for i, j in edges:
        for src, dst in ((i, j), (j, i)):
            # Anything may flow into a positive-target task; a zero-target task
            # only receives from zero-target tasks farther from the positive set.
            if target[dst] > 0 or (target[src] == 0 and dist[dst] < dist[src]):
                allowed.append((src, dst))
    return allowed, dist


def _check_inputs(n_tasks, edges, target, spec, names):
    if n_tasks < 1:
        raise DesignError("there are no tasks")
    if target.shape != (n_tasks,):
        raise DesignError(f"target has {target.size} entries for {n_tasks} tasks")
    if np.any(target < 0):
        raise DesignError("target counts must be non-negative")
    if not np.any(target > 0):
        raise DesignError("target puts no robot anywhere")
    c = float(spec.min_outflow)
    if not np.isfinite(c) or c <= 0:
        raise DesignError(f"min_outflow must be a positive rate (1/s), got {spec.min_outflow!r}")
    edge_set = {tuple(sorted(e)) for e in edges}
    for (src, dst), ub in dict(spec.max_rate or {}).items():
        if tuple(sorted((src, dst))) not in edge_set:
            raise DesignError(f"max_rate {names[src]}->{names[dst]}: {names[src]}-{names[dst]} is not an edge")
        if not (ub >= 0):
            raise DesignError(f"max_rate {names[src]}->{names[dst]} must be >= 0 1/s, got {ub!r}")


def _upper(spec, src, dst):
    return float(dict(spec.max_rate or {}).get((src, dst), np.inf))


def _solve_qp(weights, A_ub, b_ub, lo, hi):
    """min sum w x^2 s.t. A_ub x <= b_ub, lo <= x <= hi; None when infeasible.

    A feasibility LP (HiGHS) gives a certain answer to "is it feasible" and
    a feasible start; SLSQP (then trust-constr if SLSQP stalls) finds the
    optimum, unique where ``w > 0``. Raises :class:`DesignError` if neither
    optimiser converges to a feasible point (never a silent fallback).
    """
    n = len(weights)
    bounds = [(lo[k], None if np.isinf(hi[k]) else hi[k]) for k in range(n)]
    lp = linprog(np.zeros(n), A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")
    if lp.status == 2:
        return None
    if lp.status != 0:
        raise DesignError(f"feasibility LP failed: {lp.message}")
    w = np.asarray(weights, float)
    tol = 1e-7 * (1 + np.abs(b_ub))

    def feasible(x):
        return np.all(A_ub @ x - b_ub <= tol) and np.all(x >= lo - 1e-9) and np.all(x <= hi + 1e-9)

    if np.all(w > 0):
        x = _least_distance(w, A_ub, b_ub, lo, hi)
        if x is not None and feasible(x):
            return x
    cons = [{"type": "ineq", "fun": lambda x: b_ub - A_ub @ x, "jac": lambda x: -A_ub}]
    res = minimize(lambda x: float(np.sum(w * x * x)), lp.x, jac=lambda x: 2 * w * x,
                   bounds=bounds, constraints=cons, method="SLSQP",
                   options={"ftol": 1e-14, "maxiter": 1000})
    if res.success and feasible(np.clip(res.x, lo, hi)):
        return np.clip(res.x, lo, hi)
    from scipy.optimize import Bounds, LinearConstraint
    res = minimize(lambda x: float(np.sum(w * x * x)), lp.x, jac=lambda x: 2 * w * x,
                   hess=lambda x: np.diag(2 * w), method="trust-constr",
                   bounds=Bounds(lo, hi), constraints=[LinearConstraint(A_ub, -np.inf, b_ub)],
                   options={"gtol": 1e-12, "xtol": 1e-14, "maxiter": 5000})
    x = np.clip(res.x, lo, hi)
    if not feasible(x):
        raise DesignError(f"the gain-design QP did not converge: {res.message}")
    return x


def _least_distance(w, A_ub, b_ub, lo, hi):
    """Exact minimiser of ``sum w x^2`` (all ``w > 0``) under ``A_ub x <= b_ub``, ``lo <= x <= hi``.

    With ``y = sqrt(w) x`` this is a least-distance program ``min ||y||`` s.t.
    ``G y >= h``, solved as Lawson and Hanson do (the same reduction SLSQP
    uses for its subproblems): ``u = argmin_{u >= 0} ||[G'; h'] u - e||`` by
    the active-set NNLS, then ``y = -r[:n] / r[n]`` for the residual ``r``.
    Finite active-set steps, so the answer is exact to rounding at any size
    (SLSQP's outer iterations cost O(n^3) each and did not scale past a few
    dozen tasks). None when NNLS reports infeasibility.
    """
    from scipy.optimize import nnls

    n = w.size
    root = np.sqrt(w)
    finite = np.isfinite(hi)
    G = np.vstack([-A_ub, np.eye(n), -np.eye(n)[finite]]) / root
    h = np.concatenate([-b_ub, lo, -hi[finite]])
    E = np.vstack([G.T, h[None, :]])
    f = np.zeros(n + 1)
    f[n] = 1.0
    try:
        u, _ = nnls(E, f, maxiter=50 * E.shape[1])
    except RuntimeError:   # iteration limit
        return None
    r = E @ u - f
    if not abs(r[n]) > 1e-12:
        return None
    return np.clip(-r[:n] / r[n] / root, lo, hi)


def _connected(nodes, edges):
    if not nodes:
        return True
    parent = {u: u for u in nodes}

    def root(u):
        while parent[u] != u:
            u = parent[u]
        return u

    for i, j in edges:
        parent[root(i)] = root(j)
    return len({root(u) for u in nodes}) == 1


def _balanced(n_tasks, edges, target, spec, allowed):
    """Per-edge balanced design; None when bounds make it infeasible."""
    c = float(spec.min_outflow)
    pos_edges = [(i, j) for i, j in edges if target[i] > 0 and target[j] > 0]
    drains = [(s, d) for s, d in allowed if target[s] == 0]
    n_f, n_r = len(pos_edges), len(drains)
    n = n_f + n_r
    w = np.zeros(n)
    lo = np.zeros(n)
    hi = np.full(n, np.inf)
    for e, (i, j) in enumerate(pos_edges):
        w[e] = 1 / target[i] ** 2 + 1 / target[j] ** 2
        hi[e] = min(_upper(spec, i, j) * target[i], _upper(spec, j, i) * target[j])
    for r, (s, d) in enumerate(drains):
        w[n_f + r] = 1.0
        hi[n_f + r] = _upper(spec, s, d)
    rows, rhs = [], []
    for t in range(n_tasks):  # outflow of t >= c  <=>  -outflow <= -c
        row = np.zeros(n)
        for e, (i, j) in enumerate(pos_edges):
            if t in (i, j):
                row[e] = 1 / target[t]
        for r, (s, _d) in enumerate(drains):
            if s == t:
                row[n_f + r] = 1.0
        rows.append(-row)
        rhs.append(-c)
    A_ub = np.array(rows)
    b_ub = np.array(rhs)
    x = _solve_qp(w, A_ub, b_ub, lo, hi)
    if x is None:
        return None
    if not _connected([t for t in range(n_tasks) if target[t] > 0],
                      [pos_edges[e] for e in range(n_f) if x[e] > 1e-12]):
        # The least-effort fluxes left the positive tasks split; keep a small
        # floor of flux on every positive edge (1% of the outflow floor of
        # the smaller end) so the chain is irreducible there.
        for e, (i, j) in enumerate(pos_edges):
            lo[e] = min(hi[e], 0.01 * c * min(target[i], target[j]))
        x = _solve_qp(w, A_ub, b_ub, lo, hi)
        if x is None:
            return None
    rates = {}
    for e, (i, j) in enumerate(pos_edges):
        rates[(i, j)] = x[e] / target[i]
        rates[(j, i)] = x[e] / target[j]
    for r, (s, d) in enumerate(drains):
        rates[(s, d)] = x[n_f + r]
    return rates


def _general(n_tasks, allowed, target, spec):
    """Least-residual design over all allowed directed rates; None if infeasible.

    Stage 1 (LP, exact): ``r1 = min ||K Xd||_1``. Stage 2 (QP): least sum of
    squared gains among designs with ``||K Xd||_1 <= r1`` (relative slack 1e-9).
    """
    c = float(spec.min_outflow)
    n, m = len(allowed), n_tasks
    hi_x = np.array([_upper(spec, s, d) for s, d in allowed])
    out = np.zeros((m, n))
    B = np.zeros((m, n))  # K Xd = B x
    for k, (s, d) in enumerate(allowed):
        out[s, k] = 1.0
        B[d, k] += target[s]
        B[s, k] -= target[s]
    # Variables z = (x, u): |B x| <= u elementwise, outflow >= c.
    I = np.eye(m)
    A = np.block([[B, -I], [-B, -I], [-out, np.zeros((m, m))]])
    b = np.concatenate([np.zeros(2 * m), np.full(m, -c)])
    lo = np.zeros(n + m)
    hi = np.concatenate([hi_x, np.full(m, np.inf)])
    bounds = [(lo[k], None if np.isinf(hi[k]) else hi[k]) for k in range(n + m)]
    lp = linprog(np.concatenate([np.zeros(n), np.ones(m)]), A_ub=A, b_ub=b, bounds=bounds, method="highs")
    if lp.status == 2:
        return None
    if lp.status != 0:
        raise DesignError(f"least-residual LP failed: {lp.message}")
    r1 = float(lp.fun)
    A2 = np.vstack([A, np.concatenate([np.zeros(n), np.ones(m)])])
    b2 = np.concatenate([b, [r1 * (1 + 1e-9) + 1e-12]])
    w = np.concatenate([np.ones(n), np.zeros(m)])
    z = _solve_qp(w, A2, b2, lo, hi)
    if z is None:
        z = lp.x
    return {allowed[k]: z[k] for k in range(n)}


def _outflow_bound_check(n_tasks, allowed, spec, names):
    c = float(spec.min_outflow)
    for t in range(n_tasks):
        outs = [(s, d) for s, d in allowed if s == t]
        if not outs:
            raise DesignError(f"task {names[t]} has no allowed outgoing edge (its neighbours may not "
                              f"receive robots), so diag(K) <= -min_outflow cannot hold")
        cap = sum(_upper(spec, s, d) for s, d in outs)
        if cap < c:
            raise DesignError(f"task {names[t]}: max_rate on its allowed outgoing edges sums to "
                              f"{cap:g} 1/s < min_outflow {c:g} 1/s")


def _to_matrix(n_tasks, rates):
    K = np.zeros((n_tasks, n_tasks))
    for (s, d), k in rates.items():
        K[d, s] = max(0.0, float(k))
    K[np.abs(K) < 1e-13] = 0.0
    np.fill_diagonal(K, -K.sum(axis=0))
    return K


def design_gains(n_tasks, edges, target, spec, names=None):
    """Design K for ``target`` (counts per task) under ``spec`` (a GainDesignSpec).

    ``edges`` are undirected (i, j) task-index pairs. Returns a
    :class:`GainDesign`; raises :class:`DesignError` when infeasible.
    """
    names = _names(n_tasks, names)
    edges = [tuple(sorted(map(int, e))) for e in edges]
    target = np.asarray(target, dtype=float)
    _check_inputs(n_tasks, edges, target, spec, names)
    allowed, dist = _directed_edges(n_tasks, edges, target)
    for t in range(n_tasks):
        if dist[t] == np.inf:
            raise DesignError(f"task {names[t]} is not connected to any task with a positive target")
    _outflow_bound_check(n_tasks, allowed, spec, names)
    rates = _balanced(n_tasks, edges, target, spec, allowed)
    balanced = rates is not None
    if balanced:
        method = "per-edge balanced QP (min sum of squared gains)"
    else:
        rates = _general(n_tasks, allowed, target, spec)
        if rates is None:
            raise DesignError("no gain matrix meets min_outflow and the max_rate bounds")
        method = "least-residual program (LP min ||K Xd||_1, then QP min sum of squared gains)"
    K = _to_matrix(n_tasks, rates)
    positive = [i for i in range(n_tasks) if target[i] > 0]
    try:
        cls = closed_class(K)
    except GainError as err:
        raise DesignError(f"designed gains are reducible: {err}") from None
    if cls != positive:
        raise DesignError("designed gains do not make the positive-target tasks one closed class "
                          f"(closed class: {', '.join(names[i] for i in cls)})")
    off = K - np.diag(np.diag(K))
    return GainDesign(K=K, method=method, balanced=balanced, residual=residual(K, target),
                      convergence_rate=convergence_rate(K), objective=float(np.sum(off ** 2)),
                      target=target.copy(), names=tuple(names))
