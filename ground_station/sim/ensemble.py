"""Run many exact SSA replicas of the ensemble and collect what they show.

    result = simulate(K, beta, edges, x0, horizon_s=100.0, runs=1000, seed=1)
    result.counts            # (R, P, M) robots per task at result.times (s)
    result.switches          # (R,) task changes per run over [0, horizon]
    result.stationary()      # time-averaged mean/variance over [after, horizon]

``K`` is the gain matrix of docs/model.md (``K[i, j]``: rate constant, 1/s, of flow
j -> i), ``beta`` the symmetric per-edge matrix (1/(s*robot)), ``edges`` the
undirected task graph. Replica ``r`` of a seed is the same whatever ``runs``,
the chunk size or the thread count (see :mod:`.prng`).
"""

import os
import threading
import time
from dataclasses import dataclass

import numpy as np

from ..errors import UsageError
from ..model.rates import EdgeRates
from . import native
from .seeding import ZIG_FE, ZIG_KE, ZIG_WE, replica_states
from .stats import StationaryStats, stationary_stats


@dataclass(frozen=True, eq=False)
class SimResult:
    times: np.ndarray          # (P,) output grid, s
    counts: np.ndarray         # (R, P, M) int32 robots per task at each grid time
    switches: np.ndarray       # (R,) int64 events (= robot task changes) in [0, horizon]
    switches_after: np.ndarray  # (R,) int64 events in (after, horizon]
    time_mean: np.ndarray      # (R, M) per-run time average of X over [after, horizon], robots
    time_sq: np.ndarray        # (R, M) per-run time average of X**2 over [after, horizon]
    seed: int
    horizon_s: float
    after_s: float
    wall_s: float              # seconds spent in the compiled kernel
    threads: int               # threads used

    @property
    def runs(self):
        return self.counts.shape[0]

    @property
    def events(self):
        return int(self.switches.sum())

    @property
    def events_per_second(self):
        return self.events / self.wall_s if self.wall_s > 0 else float("inf")

    def stationary(self) -> StationaryStats:
        """Time-averaged mean, variance and relative variance per task, with standard errors."""
        return stationary_stats(self.time_mean, self.time_sq)

    def switch_rate(self):
        """Mean switches per second over (after, horizon] (1/s), all robots together."""
        return float(self.switches_after.mean() / (self.horizon_s - self.after_s))


MAX_MEMORY_BYTES = 4 * 1024 ** 3   # what one simulation may hold (the machine has more; a mistyped --runs must not take it)


def bytes_per_run(points, tasks):
    """Memory one replica holds here (bytes): its counts grid, sums, events, time, start and stream."""
    return 4 * points * tasks + 3 * 8 * tasks + 2 * 8 + 8 + 4 * 8


def _edge_arrays(K, beta, edges):
    er = EdgeRates(K, beta, edges)
    return (er.i.astype(np.int64), er.j.astype(np.int64), er.k_ji.astype(np.float64),
            er.k_ij.astype(np.float64), er.b.astype(np.float64), er.n_tasks)


def _check_inputs(x0, m, horizon_s, after_s, runs, times):
    x0 = np.asarray(x0)
    if x0.ndim == 1:
        x0 = np.broadcast_to(x0, (runs, x0.shape[0]))
    if x0.shape != (runs, m):
        raise ValueError(f"x0 must have {m} counts (or one row per run), got shape {x0.shape}")
    if np.any(x0 < 0) or np.any(x0 != np.round(x0)):
        raise ValueError("x0 must be whole non-negative robot counts")
    if not horizon_s > 0:
        raise ValueError(f"horizon must be > 0 s, got {horizon_s}")
    if not 0 <= after_s < horizon_s:
        raise ValueError(f"burn-in 'after' must be in [0, horizon), got {after_s} (horizon {horizon_s})")
    if runs < 1:
        raise ValueError(f"runs must be >= 1, got {runs}")
    if times.ndim != 1 or times.size < 1 or np.any(np.diff(times) < 0) or times[0] < 0 or times[-1] > horizon_s:
        raise ValueError("output times must be sorted and lie in [0, horizon]")
    return np.ascontiguousarray(x0, dtype=np.int64)


def simulate(K, beta, edges, x0, horizon_s, runs, seed, *, points=101, times=None, after_s=0.0,
             threads=None, chunk=None, progress=None, watch=None):
    """Exact SSA of ``runs`` replicas from ``x0`` over [0, ``horizon_s``] seconds.

    ``times``: output grid (s); default ``points`` equally spaced times from 0
    to the horizon inclusive. ``after_s``: burn-in (s) before the time averages.
    ``threads``: CPU threads (default: all). ``chunk``: replicas per kernel
    call (``progress(done)`` is called after each). ``watch(runs_done)`` is
    called about 10 times a second while the kernel runs, with the simulated
    time done so far in units of whole runs (a float: 2.5 is two and a half
    horizons). Ctrl-C (KeyboardInterrupt) stops every replica within a few
    thousand events and is raised from here. Returns :class:`SimResult`.
    """
    e_i, e_j, k_ji, k_ij, b, m = _edge_arrays(K, beta, edges)
    horizon_s = float(horizon_s)
    after_s = float(after_s)
    runs = int(runs)
    if times is None:
        if int(points) < 1:
            raise ValueError(f"points must be >= 1, got {points}")
        times = np.linspace(0.0, horizon_s, int(points))
    times = np.ascontiguousarray(times, dtype=np.float64)
    x0 = _check_inputs(x0, m, horizon_s, after_s, runs, times)
    need = runs * bytes_per_run(times.size, m)
    if need > MAX_MEMORY_BYTES:
        raise UsageError(f"{runs} runs x ({times.size} time points x {m} tasks) would hold "
                         f"{need / 1024 ** 3:.3g} GiB in memory (limit {MAX_MEMORY_BYTES / 1024 ** 3:g} GiB): "
                         "lower --runs (or --points)")

    counts = np.zeros((runs, times.size, m), dtype=np.int32)
    integ = np.zeros((runs, m))
    integ_sq = np.zeros((runs, m))
    events = np.zeros(runs, dtype=np.int64)
    events_after = np.zeros(runs, dtype=np.int64)
    states = np.empty((runs, 4), dtype=np.uint64)

    n_threads = max_threads() if threads is None else max(1, min(int(threads), max_threads()))
    chunk = runs if chunk is None else max(1, int(chunk))
    n_robots = int(x0.sum(axis=1).max())
    table = rate_table_size(len(e_i), n_robots)
    wall = 0.0
    reached = np.zeros(runs)
    stop = np.zeros(1, dtype=np.int64)
    fn = native.kernel()  # built or loaded once per process: not timed
    shared = (e_i, e_j, k_ji, k_ij, b, times, horizon_s, after_s, n_robots + 1)
    for lo in range(0, runs, chunk):
        hi = min(runs, lo + chunk)
        states[lo:hi] = replica_states(seed, lo, hi - lo)
        block = (x0[lo:hi], states[lo:hi], counts[lo:hi], integ[lo:hi], integ_sq[lo:hi], events[lo:hi],
                 events_after[lo:hi], reached[lo:hi])
        start = time.perf_counter()
        _in_workers(fn, shared, block, table, stop, min(n_threads, hi - lo),
                    None if watch is None else (lambda: watch(float(reached.sum()) / horizon_s)))
        wall += time.perf_counter() - start
        if progress is not None:
            progress(hi - lo)
    span = horizon_s - after_s
    return SimResult(times=times, counts=counts, switches=events, switches_after=events_after,
                     time_mean=integ / span, time_sq=integ_sq / span, seed=int(seed),
                     horizon_s=horizon_s, after_s=after_s, wall_s=wall, threads=n_threads)


WATCH_PERIOD_S = 0.1
PIECES_PER_THREAD = 8   # a block is cut into this many pieces per thread, taken in turn (load balance)
TABLE_MAX_BYTES = 512 * 1024  # rate tables up to this size (4 edges: N <= 127); larger teams compute rates


def rate_table_size(n_edges, n_robots):
    """Doubles of the kernel's rate table (:mod:`.kernel`) for a team of ``n_robots``; 0 if too large."""
    n = n_edges * 2 * (int(n_robots) + 1) ** 2
    return n if 8 * n <= TABLE_MAX_BYTES else 0


def max_threads():
    """CPU threads this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _ptr(a):
    return a.ctypes.data


def _in_workers(fn, shared, block, table, stop, n_threads, tick):
    """Run the native kernel over one block of replicas in ``n_threads`` threads; the main thread ticks.

    The block is cut into pieces that the threads take in turn; a replica's
    path depends only on its own stream, never on the piece or the thread.
    ctypes releases the GIL for the call, so the threads run at once and the
    main thread stays free to draw progress and take Ctrl-C. On
    KeyboardInterrupt the kernel's ``stop`` flag is raised, the main thread
    waits for every piece to end (the replicas notice within a few thousand
    events: it must not free the arrays the kernel still writes) and the
    interrupt goes on up. The wait is on an Event, not on ``Thread.join``: a
    join that a KeyboardInterrupt cut short returns at once the next time on
    CPython 3.11, thread still running (seen here).
    """
    e_i, e_j, k_ji, k_ij, b, times, horizon_s, after_s, stride = shared
    x0, states, counts, integ, integ_sq, events, events_after, reached = block
    rows, m = x0.shape
    n_e = e_i.shape[0]
    piece = max(1, -(-rows // (n_threads * PIECES_PER_THREAD)))
    starts = iter(range(0, rows, piece))
    take = threading.Lock()
    failure = []
    left = [n_threads]
    finished = threading.Event()
    fixed = tuple(_ptr(a) for a in (e_i, e_j, k_ji, k_ij, b))
    zig = tuple(_ptr(a) for a in (ZIG_KE, ZIG_WE, ZIG_FE))

    def work():
        try:
            tab = np.empty(table)
            x = np.empty(m, dtype=np.int64)
            scratch = np.empty(3 * n_e)
            while True:
                with take:
                    lo = next(starts, None)
                if lo is None:
                    return
                hi = min(rows, lo + piece)
                fn(hi - lo, m, n_e, times.shape[0], stride, table, _ptr(x0[lo:hi]), *fixed, _ptr(tab),
                   _ptr(times), after_s, horizon_s, _ptr(states[lo:hi]), *zig, _ptr(counts[lo:hi]),
                   _ptr(integ[lo:hi]), _ptr(integ_sq[lo:hi]), _ptr(events[lo:hi]), _ptr(events_after[lo:hi]),
                   _ptr(reached[lo:hi]), _ptr(stop), _ptr(x), _ptr(scratch))
        except BaseException as err:      # handed to the main thread below
            failure.append(err)
        finally:
            with take:
                left[0] -= 1
                if left[0] == 0:
                    finished.set()

    for k in range(n_threads):
        threading.Thread(target=work, name=f"ssa-kernel-{k}", daemon=True).start()
    try:
        while not finished.wait(WATCH_PERIOD_S):
            if tick is not None:
                tick()
    except KeyboardInterrupt:
        stop[0] = 1
        while not finished.wait(0.5):
            pass
        raise
    if failure:
        raise failure[0]
