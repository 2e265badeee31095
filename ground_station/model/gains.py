"""The gain matrix K of docs/model.md and its checks.

``K[i, j] >= 0`` (i != j) is the rate constant (1/s) of flow from task j to
task i, nonzero only on edges of the task graph; ``K[j, j] = -sum_i K[i, j]``
so every column sums to zero (``1'K = 0``). Mean dynamics: ``dE[X]/dt = K E[X]``.
"""

import numpy as np

ATOL = 1e-9


class GainError(ValueError):
    """K violates the structure of docs/model.md; the message names the entry."""


def gain_matrix(n_tasks, directed_rates):
    """Build K from ``{(src, dst): k}`` with k in 1/s; the diagonal is filled in."""
    K = np.zeros((n_tasks, n_tasks))
    for (src, dst), k in directed_rates.items():
        if src == dst:
            raise GainError(f"rate {src}->{dst} is a self-loop")
        K[dst, src] = float(k)
    np.fill_diagonal(K, 0.0)
    np.fill_diagonal(K, -K.sum(axis=0))
    return K


def check_structure(K, edges, names=None):
    """Raise :class:`GainError` unless K has the structure of docs/model.md on ``edges``."""
    K = np.asarray(K, dtype=float)
    m = K.shape[0]
    names = list(names) if names is not None else [str(i) for i in range(m)]
    allowed = np.zeros((m, m), dtype=bool)
    for i, j in edges:
        allowed[i, j] = allowed[j, i] = True
    for i in range(m):
        for j in range(m):
            if i == j:
                continue
            if K[i, j] < -ATOL:
                raise GainError(f"rate {names[j]}->{names[i]} is negative ({K[i, j]:g} 1/s)")
            if K[i, j] > ATOL and not allowed[i, j]:
                raise GainError(f"rate {names[j]}->{names[i]} is nonzero but {names[j]}-{names[i]} is not an edge")
    col = K.sum(axis=0)
    if np.max(np.abs(col)) > 1e-7 * max(1.0, np.max(np.abs(K))):
        j = int(np.argmax(np.abs(col)))
        raise GainError(f"column {names[j]} of K sums to {col[j]:g}, not 0 (1'K = 0)")


def stationary_mean(K, n_robots):
    """Null vector of K scaled to ``n_robots`` (the stationary mean of eq. 7).

    Raises :class:`GainError` when the null space is not one-dimensional
    (K reducible into several closed classes), since the mean then depends
    on the initial allocation.
    """
    K = np.asarray(K, dtype=float)
    m = K.shape[0]
    # Solve K x = 0 with sum(x) = n: replace the dependent last row of K.
    A = np.vstack([K, np.ones((1, m))])
    rhs = np.zeros(m + 1)
    rhs[-1] = n_robots
    x, _, rank, _ = np.linalg.lstsq(A, rhs, rcond=None)
    if rank < m or np.linalg.norm(K @ x) > 1e-7 * max(1.0, n_robots) * max(1.0, np.abs(K).max()):
        raise GainError("K has more than one closed class of tasks: the stationary mean is not unique")
    x[np.abs(x) < 1e-12 * max(1.0, n_robots)] = 0.0
    return x


def closed_class(K):
    """Indices of the tasks that hold robots in the long run (the one closed class).

    Tasks outside it drain; raises :class:`GainError` if there is not exactly
    one closed communicating class.
    """
    K = np.asarray(K, dtype=float)
    m = K.shape[0]
    reach = ((K.T > ATOL) | np.eye(m, dtype=bool)).astype(float)  # reach[j, i]: one step j -> i
    # Transitive closure by repeated squaring: ceil(log2 m) products, not m.
    # Float products (BLAS) of 0/1 matrices are exact: entries stay below m.
    for _ in range(max(1, int(np.ceil(np.log2(max(m, 2)))))):
        reach = ((reach @ reach) > 0).astype(float)
    reach = reach > 0
    mutual = reach & reach.T
    closed = np.all(~reach | reach.T, axis=1)   # j reaches only tasks that reach j back
    classes = {frozenset(np.flatnonzero(mutual[j]).tolist()) for j in np.flatnonzero(closed)}
    if len(classes) != 1:
        raise GainError(f"K has {len(classes)} closed classes of tasks; it must have exactly one")
    return sorted(next(iter(classes)))


def convergence_rate(K):
    """Smallest nonzero ``-Re(eigenvalue)`` of K in 1/s: how fast the mean settles."""
    ev = np.linalg.eigvals(np.asarray(K, dtype=float))
    decay = np.sort(-ev.real)
    scale = max(1.0, float(np.max(np.abs(ev))))
    nonzero = decay[decay > 1e-9 * scale]
    return float(nonzero[0]) if nonzero.size else 0.0


def residual(K, target):
    """``||K Xd||_2`` in robots per second: how far the target is from balance."""
    return float(np.linalg.norm(np.asarray(K, dtype=float) @ np.asarray(target, dtype=float)))
