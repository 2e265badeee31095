"""The compiled SSA kernel replays a plain-Python SSA event for event, and is reproducible."""

import numpy as np
import pytest

from ground_station.model.rates import EdgeRates, edge_rate_pair
from ground_station.sim import simulate
from ground_station.sim.kernel import compiled_rate_pair, run_replica
from ground_station.sim.prng import ZIG_FE, ZIG_KE, ZIG_WE, exponential, replica_states, step, u01

from paper_cases import EXAMPLE1_BETA, EXAMPLE1_K, RING, X0, per_edge_beta


def test_compiled_rates_are_the_python_rate_function():
    rng = np.random.default_rng(4)
    for _ in range(2000):
        k_ji, k_ij, b = rng.uniform(0, 2, 3)
        b *= rng.choice([0.0, 0.1, 1.0])
        xi, xj = map(float, rng.integers(0, 30, 2))
        assert compiled_rate_pair(k_ji, k_ij, b, xi, xj) == edge_rate_pair(k_ji, k_ij, b, xi, xj)


def reference_ssa(K, beta, edges, x0, times, after, horizon, state):
    """The direct method in plain Python on EdgeRates.rates, drawing exactly as the kernel does.

    Returns (grid, integ, integ_sq, events, path) where path lists every
    (time, counts) after an event.
    """
    er = EdgeRates(K, beta, edges)
    n_e = len(er.edges)
    s = [np.uint64(w) for w in state]
    x = np.array(x0, dtype=float)
    grid = np.zeros((len(times), len(x0)), dtype=np.int64)
    integ = np.zeros(len(x0))
    integ_sq = np.zeros(len(x0))
    path = []
    g, t = 0, 0.0
    while True:
        r = er.rates(x)
        fwd, pair = r[:n_e], r[:n_e] + r[n_e:]
        total, cum = 0.0, []
        for e in range(n_e):
            total += pair[e]
            cum.append(total)
        *s, wait = exponential(*s, ZIG_KE, ZIG_WE, ZIG_FE)
        s = [np.uint64(w) for w in s]  # numba hands back Python ints
        t_next = t + wait / total if total > 0 else np.inf
        while g < len(times) and times[g] < t_next:
            grid[g] = x
            g += 1
        lo, hi = max(t, after), min(t_next, horizon)
        if hi > lo:
            integ += x * (hi - lo)
            integ_sq += x * x * (hi - lo)
        if t_next > horizon:
            return grid, integ, integ_sq, len(path), path
        *s, draw = step(*s)
        s = [np.uint64(w) for w in s]
        target = u01(np.uint64(draw)) * total
        edge = next(e for e in range(n_e) if target < cum[e] or e == n_e - 1)
        while pair[edge] <= 0:
            edge -= 1
        offset = target - (cum[edge] - pair[edge])
        i, j = er.edges[edge]
        if (offset < fwd[edge] or pair[edge] - fwd[edge] <= 0) and fwd[edge] > 0:
            x[i] -= 1
            x[j] += 1
        else:
            x[j] -= 1
            x[i] += 1
        t = t_next
        path.append((t, x.copy()))


@pytest.mark.parametrize("beta_scale", [0.0, 1.0, 6.0])  # the paper's betas already reverse at X0; 6x often
def test_kernel_replays_the_reference_event_for_event(beta_scale):
    beta = per_edge_beta(scale=beta_scale)
    er = EdgeRates(EXAMPLE1_K, beta, RING)
    times = np.linspace(0.0, 2.0, 41)
    after, horizon = 0.5, 2.0
    reversed_seen = False
    for r, state in enumerate(replica_states(21, 0, 3)):
        grid = np.zeros((times.size, 4), dtype=np.int32)
        integ, integ_sq = np.zeros(4), np.zeros(4)
        events, events_after = run_replica(X0.astype(np.int64), er.i, er.j, er.k_ji, er.k_ij, er.b, times,
                                           after, horizon, state.copy(), ZIG_KE, ZIG_WE, ZIG_FE,
                                           grid, integ, integ_sq)
        ref_grid, ref_integ, ref_sq, ref_events, path = reference_ssa(
            EXAMPLE1_K, beta, RING, X0, times, after, horizon, state.copy())
        assert events > 20
        assert events == ref_events
        assert events_after == sum(1 for t, _ in path if t > after)
        assert np.array_equal(grid, ref_grid)
        assert np.allclose(integ, ref_integ, rtol=1e-12) and np.allclose(integ_sq, ref_sq, rtol=1e-12)
        # every event moves exactly one robot along an edge of the graph: one switch
        prev = X0
        for _, x in path:
            d = x - prev
            moved = tuple(sorted(np.flatnonzero(d)))
            assert sorted(d[list(moved)]) == [-1, 1] and moved in RING
            reversed_seen |= bool(er.reversed_anywhere(prev))
            prev = x
    if beta_scale == 0.0:
        assert not reversed_seen
    if beta_scale > 2:
        assert reversed_seen


def _run(**kw):
    args = dict(K=EXAMPLE1_K, beta=EXAMPLE1_BETA, edges=RING, x0=X0, horizon_s=5.0, runs=40, seed=9,
                points=26, after_s=1.0)
    args.update(kw)
    return simulate(**args)


def _same(a, b):
    return (np.array_equal(a.counts, b.counts) and np.array_equal(a.switches, b.switches)
            and np.array_equal(a.switches_after, b.switches_after)
            and np.array_equal(a.time_mean, b.time_mean) and np.array_equal(a.time_sq, b.time_sq))


def test_same_seed_same_output_whatever_threads_or_chunks():
    base = _run(threads=2)
    assert _same(base, _run(threads=1))
    assert _same(base, _run(threads=2, chunk=7))
    assert not _same(base, _run(seed=10))


def test_run_r_does_not_depend_on_how_many_runs():
    few, many = _run(runs=5), _run(runs=40)
    assert np.array_equal(few.counts, many.counts[:5])
    assert np.array_equal(few.switches, many.switches[:5])


def test_robots_are_conserved_and_counts_stay_non_negative():
    res = _run(beta=per_edge_beta(scale=6.0), runs=200)
    assert np.all(res.counts.sum(axis=2) == X0.sum())
    assert np.all(res.counts >= 0)
    assert np.array_equal(res.counts[:, 0], np.broadcast_to(X0, (200, 4)))
    assert np.allclose(res.time_mean.sum(axis=1), X0.sum())


def test_absorbing_state_is_held_to_the_horizon():
    # Both rates of every edge vanish at Xd when beta_ij = K[j, i] / Xd_j on a balanced K.
    K = np.array([[-1.0, 1.0], [1.0, -1.0]])
    beta = np.array([[0.0, 0.5], [0.5, 0.0]])
    res = simulate(K, beta, [(0, 1)], [2, 2], 10.0, 3, 1, points=11)
    assert np.all(res.switches == 0)
    assert np.all(res.counts == 2)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="after"):
        _run(after_s=5.0)
    with pytest.raises(ValueError, match="x0"):
        _run(x0=[1, 2, 3])
    with pytest.raises(ValueError, match="whole"):
        _run(x0=[5, 15, 5, -5])


@pytest.mark.parametrize("beta_scale", [0.0, 1.0, 6.0])
def test_the_rate_table_gives_the_same_path_as_computing_the_rates(beta_scale):
    er = EdgeRates(EXAMPLE1_K, per_edge_beta(scale=beta_scale), RING)
    times = np.linspace(0.0, 3.0, 31)
    for state in replica_states(5, 0, 4):
        out = []
        for table in (False, True):
            grid, integ, integ_sq = np.zeros((times.size, 4), dtype=np.int32), np.zeros(4), np.zeros(4)
            ev = run_replica(X0, er.i, er.j, er.k_ji, er.k_ij, er.b, times, 0.5, 3.0, state.copy(),
                             ZIG_KE, ZIG_WE, ZIG_FE, grid, integ, integ_sq, table=table)
            out.append((ev, grid, integ, integ_sq))
        (ev_a, *a), (ev_b, *b) = out
        assert ev_a == ev_b and ev_a[0] > 20
        assert all(np.array_equal(p, q) for p, q in zip(a, b))


@pytest.mark.parametrize("x0, beta_scale", [(X0, 1.0), (X0, 6.0), (X0 * 10, 0.1)])  # 300 robots: no table
def test_the_native_kernel_is_the_njit_kernel_replica_by_replica(x0, beta_scale):
    # simulate() runs the cached object code (sim/native.py) in threads; each replica
    # must be the one path the reference-checked njit kernel gives its stream.
    from ground_station.sim.ensemble import rate_table_size

    beta = per_edge_beta(scale=beta_scale)
    er = EdgeRates(EXAMPLE1_K, beta, RING)
    assert (rate_table_size(4, x0.sum()) > 0) == (x0.sum() == 30)
    runs, horizon, after = 24, 4.0, 1.0
    res = simulate(EXAMPLE1_K, beta, RING, x0, horizon, runs, 17, points=21, after_s=after, threads=2)
    for r, state in enumerate(replica_states(17, 0, runs)):
        grid, integ, integ_sq = np.zeros((21, 4), dtype=np.int32), np.zeros(4), np.zeros(4)
        ev, ev_after = run_replica(x0, er.i, er.j, er.k_ji, er.k_ij, er.b, res.times, after, horizon,
                                   state.copy(), ZIG_KE, ZIG_WE, ZIG_FE, grid, integ, integ_sq)
        assert (ev, ev_after) == (res.switches[r], res.switches_after[r])
        assert np.array_equal(grid, res.counts[r])
        assert np.array_equal(integ / (horizon - after), res.time_mean[r])
        assert np.array_equal(integ_sq / (horizon - after), res.time_sq[r])
