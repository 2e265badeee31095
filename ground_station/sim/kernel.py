"""The compiled exact SSA (Gillespie's direct method) for many replicas at once.

Rates come from THE one rate function, :func:`ground_station.model.rates.edge_rate_pair`,
compiled here by numba from its own source (beta and Remark 1 reversal
included); nothing in this file restates the formula. Every event is exact:
no tau-leaping (on this model it inflated the stationary variance by 5-43%).

One event: all edge rates at the current state, waiting time ``Exp(1) /
total`` (ziggurat, :mod:`.prng`), then the transition picked with
probability proportional to its rate (first the edge from the running sums,
then the direction), then one robot moves. Each replica is independent and
owns its random stream, so ``prange`` over replicas uses every core without
making results depend on the thread count.

The compiled kernel is cached on disk by numba, keyed on the source of this
file *and* of ``model/rates.py`` and ``sim/prng.py`` whose functions it
compiles in (:mod:`.jit_cache`), so editing either recompiles it.
"""

import math

import numba
import numpy as np

from ..model import rates
from ..model.rates import edge_rate_pair
from . import prng
from .jit_cache import njit_cached
from .prng import exponential, step, u01

_DEPENDS_ON = (rates, prng)  # modules compiled into the kernels below

_rate_pair = numba.njit(inline="always")(edge_rate_pair)


@njit_cached(depends_on=_DEPENDS_ON)
def compiled_rate_pair(k_ji, k_ij, b, x_i, x_j):
    """The compiled rate function as the kernel sees it (for tests)."""
    return _rate_pair(k_ji, k_ij, b, x_i, x_j)


WATCH_EVERY = 4096   # events between writes of the replica's time and reads of the stop flag


@njit_cached(depends_on=_DEPENDS_ON)
def run_replica(x0, e_i, e_j, k_ji, k_ij, b, times, after, horizon, state, zke, zwe, zfe,
                grid, integ, integ_sq):
    """:func:`run_watched_replica` with no one watching."""
    return run_watched_replica(x0, e_i, e_j, k_ji, k_ij, b, times, after, horizon, state, zke, zwe, zfe,
                               grid, integ, integ_sq, np.zeros(1), np.zeros(1, np.int64))


@njit_cached(depends_on=_DEPENDS_ON)
def run_watched_replica(x0, e_i, e_j, k_ji, k_ij, b, times, after, horizon, state, zke, zwe, zfe,
                        grid, integ, integ_sq, reached, stop):
    """One exact SSA path from counts ``x0`` (int64[M]) over [0, horizon] seconds.

    ``e_i, e_j`` are the edge ends (i < j), ``k_ji = K[j, i]`` (1/s, i -> j),
    ``k_ij = K[i, j]``, ``b`` the edge betas. ``state`` (uint64[4]) is the
    replica's xoshiro256** state, advanced in place. Writes the counts at each
    ``times[g]`` into ``grid[g]`` (the state after all events at or before
    that time) and *adds* the time integrals of ``X`` and ``X**2`` over
    [after, horizon] to ``integ`` / ``integ_sq`` (robot*s, robot**2*s).
    Returns ``(events in [0, horizon], events in (after, horizon])``; each
    event is one robot changing task, i.e. one switch.

    Every :data:`WATCH_EVERY` events the path's time is written to
    ``reached[0]`` (seconds; ``horizon`` at the end) for a progress display,
    and the path stops early if ``stop[0]`` is nonzero (Ctrl-C): neither
    touches the random stream, so a watched path is the same path.
    """
    n_e = e_i.shape[0]
    m = x0.shape[0]
    n_t = times.shape[0]
    x = np.empty(m)
    for i in range(m):
        x[i] = x0[i]
    fwd = np.empty(n_e)    # rate i -> j of each edge, 1/s
    pair = np.empty(n_e)   # rate i -> j plus j -> i
    cum = np.empty(n_e)    # running sum of pair: the breakpoints of the selection
    s0, s1, s2, s3 = state[0], state[1], state[2], state[3]
    g = 0
    t = 0.0
    events = 0
    events_after = 0
    while True:
        total = 0.0
        for e in range(n_e):
            r_ij, r_ji = _rate_pair(k_ji[e], k_ij[e], b[e], x[e_i[e]], x[e_j[e]])
            fwd[e] = r_ij
            pair[e] = r_ij + r_ji
            total += pair[e]
            cum[e] = total
        s0, s1, s2, s3, wait = exponential(s0, s1, s2, s3, zke, zwe, zfe)
        if total > 0.0:
            t_next = t + wait / total
        else:
            t_next = math.inf  # absorbing state: nothing ever fires again
        while g < n_t and times[g] < t_next:
            for i in range(m):
                grid[g, i] = x[i]
            g += 1
        lo = max(t, after)
        hi = min(t_next, horizon)
        if hi > lo:
            w = hi - lo
            for i in range(m):
                integ[i] += x[i] * w
                integ_sq[i] += x[i] * x[i] * w
        if t_next > horizon:
            break
        s0, s1, s2, s3, draw = step(s0, s1, s2, s3)
        target = u01(draw) * total
        # First edge whose running sum exceeds target (branch-free count).
        edge = 0
        for e in range(n_e - 1):
            edge += cum[e] <= target
        while pair[edge] <= 0.0:  # only when u * total rounded up to total
            edge -= 1
        # Direction, branch-free (a data-dependent branch here mispredicts half the time):
        # i -> j when the offset falls below the i -> j rate, or when j -> i is dead.
        f = fwd[edge]
        offset = target - (cum[edge] - pair[edge])
        go_fwd = np.int64((offset < f) | (pair[edge] - f <= 0.0)) & np.int64(f > 0.0)
        a = e_i[edge]
        c = e_j[edge]
        src = c + go_fwd * (a - c)
        x[src] -= 1.0
        x[a + c - src] += 1.0
        events += 1
        if t_next > after:
            events_after += 1
        t = t_next
        if events % WATCH_EVERY == 0:
            reached[0] = t
            if stop[0] != 0:
                break
    reached[0] = horizon if t_next > horizon else t
    state[0], state[1], state[2], state[3] = s0, s1, s2, s3
    return events, events_after


# nogil: the caller runs this in a worker thread, so that the main thread can draw
# progress and take Ctrl-C (a signal handler runs only in the main thread, and only
# between bytecodes: never while the main thread itself is inside compiled code).
@njit_cached(depends_on=_DEPENDS_ON, parallel=True, nogil=True)
def run_replicas(x0, e_i, e_j, k_ji, k_ij, b, times, after, horizon, states, zke, zwe, zfe,
                 grid, integ, integ_sq, events, events_after, reached, stop):
    """Run ``states.shape[0]`` independent replicas in parallel, one row of every output each.

    ``x0`` ``(R, M) int64``; ``states`` ``(R, 4) uint64`` (advanced in place);
    ``grid`` ``(R, P, M)``; ``integ``/``integ_sq`` ``(R, M)`` float64 (zeroed
    here); ``events``/``events_after`` ``(R,)`` int64; ``reached`` ``(R,)``
    float64, each replica's simulated time so far (s); ``stop`` ``(1,) int64``,
    nonzero to end every replica early.
    """
    for r in numba.prange(states.shape[0]):
        integ[r, :] = 0.0
        integ_sq[r, :] = 0.0
        ev, ev_after = run_watched_replica(x0[r], e_i, e_j, k_ji, k_ij, b, times, after, horizon, states[r],
                                           zke, zwe, zfe, grid[r], integ[r], integ_sq[r],
                                           reached[r:r + 1], stop)
        events[r] = ev
        events_after[r] = ev_after
