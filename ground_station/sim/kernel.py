"""The exact SSA (Gillespie's direct method) as numba source, for many replicas at once.

Rates come from THE one rate function, :func:`ground_station.model.rates.edge_rate_pair`,
compiled here by numba from its own source (beta and Remark 1 reversal
included); nothing in this file restates the formula. Every event is exact:
no tau-leaping (on this model it inflated the stationary variance by 5-43%).

One event: all edge rates at the current state, waiting time ``Exp(1) /
total`` (ziggurat, :mod:`.prng`), then the transition picked with
probability proportional to its rate (first the edge from the running sums,
then the direction), then one robot moves. Each replica is independent and
owns its random stream, so replicas can be handed to any number of threads
without the results depending on how.

Rate table: a small team (``ensemble.rate_table_size``) has few count pairs per edge,
so :func:`run_replicas` first evaluates the rate function at every pair
``(x_i, x_j)`` with ``0 <= x_i, x_j <= N`` and each event then reads the
rates instead of recomputing them (about 20% faster). The values read are
the values the function returns, so the path is the same bit for bit.

The simulator does not call these functions through numba's dispatcher:
:mod:`.native` compiles :func:`run_replicas` once into a plain C function and
caches its object code, so a simulation loads it without importing numba.
The njit functions here serve the tests (one replica, event by event, against
a plain-Python reference) and that build.
"""

import math

import numba
import numpy as np

from ..model import rates
from ..model.rates import edge_rate_pair
from . import prng
from .jit_cache import njit_cached
from .prng import exponential, step, u01

_rate_pair = numba.njit(inline="always")(edge_rate_pair)

# The kernel's own modules; tests/test_sim_jit_cache.py and .native key their caches on these files.
SOURCES = ("model/rates.py", "sim/prng.py", "sim/kernel.py")

WATCH_EVERY = 4096   # events between writes of the replica's time and reads of the stop flag


@njit_cached(depends_on=(rates, prng))
def compiled_rate_pair(k_ji, k_ij, b, x_i, x_j):
    """The compiled rate function as the kernel sees it (for tests)."""
    return _rate_pair(k_ji, k_ij, b, x_i, x_j)


@numba.njit(error_model="numpy", boundscheck=False)
def fill_rate_table(k_ji, k_ij, b, stride, table):
    """``table[((e * stride + x_i) * stride + x_j) * 2 + (0, 1)]`` = (rate i -> j, rate i -> j + j -> i)."""
    for e in range(k_ji.shape[0]):
        for xi in range(stride):
            for xj in range(stride):
                r_ij, r_ji = _rate_pair(k_ji[e], k_ij[e], b[e], np.float64(xi), np.float64(xj))
                k = ((e * stride + xi) * stride + xj) * 2
                table[k] = r_ij
                table[k + 1] = r_ij + r_ji


def _make_path(use_table):
    """The path function, reading the rate table (``use_table``) or computing the rates.

    Two compiled copies rather than one test per edge and event: the test
    kept the compiler from specialising the loop (about 20% of the speed).
    Indexes are cast to unsigned where they cannot be negative, which drops
    numba's negative-index fix-ups from the hot loop.
    """
    @numba.njit(error_model="numpy", boundscheck=False)
    def ssa_path(x0, e_i, e_j, k_ji, k_ij, b, table, stride, times, after, horizon, state, zke, zwe, zfe,
                 grid, integ, integ_sq, reached, stop, x, fwd, pair, cum):
        """One exact SSA path from counts ``x0`` (int64[M]) over [0, horizon] seconds.

        ``e_i, e_j`` are the edge ends (i < j), ``k_ji = K[j, i]`` (1/s, i -> j),
        ``k_ij = K[i, j]``, ``b`` the edge betas. ``table`` is the rate table of
        :func:`fill_rate_table` for counts up to ``stride - 1`` (read only by
        :data:`ssa_path_table`). ``state`` (uint64[4]) is the replica's xoshiro256** state,
        advanced in place. Writes the counts at each ``times[g]`` into ``grid[g]``
        (the state after all events at or before that time) and *adds* the time
        integrals of ``X`` and ``X**2`` over [after, horizon] to ``integ`` /
        ``integ_sq`` (robot*s, robot**2*s). ``x`` (int64[M]), ``fwd``, ``pair``,
        ``cum`` (float64[E]) are scratch. Returns ``(events in [0, horizon],
        events in (after, horizon])``; each event is one robot changing task.

        Every :data:`WATCH_EVERY` events the path's time is written to
        ``reached[0]`` (seconds; ``horizon`` at the end) for a progress display,
        and the path stops early if ``stop[0]`` is nonzero (Ctrl-C): neither
        touches the random stream, so a watched path is the same path.
        """
        n_e = e_i.shape[0]
        m = x0.shape[0]
        n_t = times.shape[0]
        for i in range(m):
            x[i] = x0[i]
        s0, s1, s2, s3 = state[0], state[1], state[2], state[3]
        g = 0
        t = 0.0
        events = 0
        events_after = 0
        while True:
            total = 0.0
            for e in range(n_e):
                if use_table:
                    k = np.uint64(((e * stride + x[np.uint64(e_i[e])]) * stride + x[np.uint64(e_j[e])]) * 2)
                    fwd[e] = table[k]
                    pair[e] = table[k + np.uint64(1)]
                else:
                    r_ij, r_ji = _rate_pair(k_ji[e], k_ij[e], b[e], np.float64(x[np.uint64(e_i[e])]), np.float64(x[np.uint64(e_j[e])]))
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
                    xi = np.float64(x[i])
                    integ[i] += xi * w
                    integ_sq[i] += xi * xi * w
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
            ue = np.uint64(edge)
            f = fwd[ue]
            offset = target - (cum[ue] - pair[ue])
            go_fwd = np.int64((offset < f) | (pair[ue] - f <= 0.0)) & np.int64(f > 0.0)
            a = e_i[ue]
            c = e_j[ue]
            src = c + go_fwd * (a - c)
            x[np.uint64(src)] -= 1
            x[np.uint64(a + c - src)] += 1
            events += 1
            if t_next > after:
                events_after += 1
            t = t_next
            if (events & (WATCH_EVERY - 1)) == 0:
                reached[0] = t
                if stop[0] != 0:
                    break
        reached[0] = horizon if t_next > horizon else t
        state[0], state[1], state[2], state[3] = s0, s1, s2, s3
        return events, events_after

    return ssa_path


ssa_path_table = _make_path(True)
ssa_path_rates = _make_path(False)


@numba.njit(error_model="numpy", boundscheck=False)
def run_replicas(x0, e_i, e_j, k_ji, k_ij, b, table, stride, times, after, horizon, states, zke, zwe, zfe,
                 grid, integ, integ_sq, events, events_after, reached, stop, x, fwd, pair, cum):
    """Run ``states.shape[0]`` independent replicas one after the other, one row of every output each.

    ``x0`` ``(R, M) int64``; ``states`` ``(R, 4) uint64`` (advanced in place);
    ``grid`` ``(R, P, M) int32``; ``integ``/``integ_sq`` ``(R, M)`` float64
    (zeroed here); ``events``/``events_after`` ``(R,)`` int64; ``reached``
    ``(R,)`` float64, each replica's simulated time so far (s); ``stop``
    ``(1,) int64``, nonzero to end every replica early. ``table``: empty, or
    room for the rate table (filled here). The rest is scratch, as in
    :func:`_make_path`. Allocates nothing and raises nothing, so that it
    compiles to a plain C function (:mod:`.native`).
    """
    if table.shape[0] > 0:
        fill_rate_table(k_ji, k_ij, b, stride, table)
    for r in range(states.shape[0]):
        for i in range(x0.shape[1]):
            integ[r, i] = 0.0
            integ_sq[r, i] = 0.0
        if table.shape[0] > 0:
            ev, ev_after = ssa_path_table(x0[r], e_i, e_j, k_ji, k_ij, b, table, stride, times, after, horizon,
                                          states[r], zke, zwe, zfe, grid[r], integ[r], integ_sq[r],
                                          reached[r:r + 1], stop, x, fwd, pair, cum)
        else:
            ev, ev_after = ssa_path_rates(x0[r], e_i, e_j, k_ji, k_ij, b, table, stride, times, after, horizon,
                                          states[r], zke, zwe, zfe, grid[r], integ[r], integ_sq[r],
                                          reached[r:r + 1], stop, x, fwd, pair, cum)
        events[r] = ev
        events_after[r] = ev_after


def run_replica(x0, e_i, e_j, k_ji, k_ij, b, times, after, horizon, state, zke, zwe, zfe, grid, integ, integ_sq,
                table=False):
    """One replica through the njit kernel (for tests): ``(events, events after)``; adds to ``integ``.

    ``table=True`` reads the rates from the rate table, as a simulation of a small team does.
    """
    x0 = np.asarray(x0, dtype=np.int64)
    n_e, m = e_i.shape[0], x0.shape[0]
    stride = int(x0.sum()) + 1
    tab = np.empty(n_e * 2 * stride * stride if table else 0)
    if table:
        fill_rate_table(k_ji, k_ij, b, stride, tab)
    path = ssa_path_table if table else ssa_path_rates
    return path(x0, e_i, e_j, k_ji, k_ij, b, tab, stride, times, after, horizon, state, zke, zwe, zfe,
                    grid, integ, integ_sq, np.zeros(1), np.zeros(1, np.int64), np.empty(m, np.int64),
                    np.empty(n_e), np.empty(n_e), np.empty(n_e))
