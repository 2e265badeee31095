"""Gain design (paper eq. 9): constraints, balance, fallback, infeasibility."""

import numpy as np
import pytest

from ground_station.mission.types import GainDesignSpec
from ground_station.model.design import DesignError, design_gains
from ground_station.model.gains import check_structure, closed_class, stationary_mean

RING = [(0, 1), (1, 2), (2, 3), (0, 3)]


def assert_constraints(d, edges, target, spec):
    K = d.K
    m = K.shape[0]
    check_structure(K, edges)                                   # structure, K >= 0 off-diagonal
    np.testing.assert_allclose(K.sum(axis=0), 0.0, atol=1e-12)  # 1'K = 0
    assert np.all(np.diag(K) <= -spec.min_outflow + 1e-7)       # diag(K) <= -min_outflow
    for (src, dst), ub in spec.max_rate.items():
        assert K[dst, src] <= ub + 1e-7
    target = np.asarray(target, float)
    zero = np.flatnonzero(target == 0)
    positive = [i for i in range(m) if target[i] > 0]
    for z in zero:  # no inflow into a zero-target task from a task that should hold robots
        assert np.all(K[z, positive] == 0)
    assert closed_class(K) == positive
    assert d.residual == pytest.approx(np.linalg.norm(K @ target), abs=1e-12)
    assert d.convergence_rate > 0


def test_example1_target_is_balanced_per_edge_with_zero_residual():
    xd = [13, 9, 6, 2]
    spec = GainDesignSpec(min_outflow=1.5)
    d = design_gains(4, RING, xd, spec, names=["t1", "t2", "t3", "t4"])
    assert_constraints(d, RING, xd, spec)
    assert d.balanced and "balanced" in d.method
    for i, j in RING:
        assert d.K[j, i] * xd[i] == pytest.approx(d.K[i, j] * xd[j], rel=1e-9)
    assert d.residual < 1e-9
    np.testing.assert_allclose(stationary_mean(d.K, 30), xd, atol=1e-8)


def test_design_is_reproducible_and_least_effort_among_balanced_designs():
    xd = np.array([13.0, 9.0, 6.0, 2.0])
    spec = GainDesignSpec(min_outflow=1.5)
    d1 = design_gains(4, RING, xd, spec)
    d2 = design_gains(4, RING, xd, spec)
    np.testing.assert_array_equal(d1.K, d2.K)
    # Any other feasible balanced design (random edge fluxes, scaled up until
    # every outflow meets the floor) has a larger sum of squared gains.
    rng = np.random.default_rng(7)
    for _ in range(200):
        f = rng.uniform(0.1, 30.0, size=len(RING))
        out = np.zeros(4)
        for (i, j), fe in zip(RING, f):
            out[i] += fe / xd[i]
            out[j] += fe / xd[j]
        f *= max(1.0, np.max(1.5 / out))
        cost = sum(fe ** 2 * (1 / xd[i] ** 2 + 1 / xd[j] ** 2) for (i, j), fe in zip(RING, f))
        assert cost >= d1.objective - 1e-9


@pytest.mark.parametrize("n", [16, 26, 52])
def test_table1_targets_drain_the_zero_tasks(n):
    xd = [n // 2, n // 2, 0, 0]
    spec = GainDesignSpec(min_outflow=1.5)
    d = design_gains(4, RING, xd, spec)
    assert_constraints(d, RING, xd, spec)
    assert d.balanced and d.residual == 0.0
    # t3 and t4 send at least min_outflow toward the tasks that hold robots
    assert d.K[1, 2] >= 1.5 - 1e-9 and d.K[0, 3] >= 1.5 - 1e-9


def test_zero_tasks_two_hops_away_drain_through_each_other():
    path = [(0, 1), (1, 2), (2, 3)]
    xd = [5, 5, 0, 0]
    spec = GainDesignSpec(min_outflow=2.0)
    d = design_gains(4, path, xd, spec)
    assert_constraints(d, path, xd, spec)
    assert d.K[1, 2] >= 2 - 1e-9 and d.K[2, 3] >= 2 - 1e-9
    assert d.K[3, 2] == 0  # never away from the robots
    # a lone positive task whose neighbours all must stay empty cannot have outflow
    with pytest.raises(DesignError, match="task0 has no allowed outgoing edge"):
        design_gains(4, path, [5, 0, 0, 0], spec)


def test_upper_bounds_are_honoured_and_kept_balanced_when_possible():
    xd = [13, 9, 6, 2]
    spec = GainDesignSpec(min_outflow=1.5, max_rate={(0, 1): 0.5, (1, 0): 3.0})
    d = design_gains(4, RING, xd, spec)
    assert_constraints(d, RING, xd, spec)
    assert d.balanced and d.residual < 1e-9


def test_bounds_that_forbid_balance_fall_back_to_least_residual_and_say_so():
    xd = [13, 9, 6, 2]
    # Task t1 needs 19.5 robots/s of outflow at the target, but at most
    # 0.01 * 9 + 5 * 2 = 10.09 robots/s can come back: no balance.
    spec = GainDesignSpec(min_outflow=1.5, max_rate={(1, 0): 0.01, (3, 0): 5.0})
    d = design_gains(4, RING, xd, spec)
    assert_constraints(d, RING, xd, spec)
    assert not d.balanced and "least-residual" in d.method
    # 1'K Xd = 0, so ||K Xd||_1 >= 2 * deficit at t1; the LP reaches that bound
    deficit = 1.5 * 13 - (0.01 * 9 + 5.0 * 2)
    assert np.abs(d.K @ xd).sum() == pytest.approx(2 * deficit, rel=1e-6)


def test_infeasible_constraint_sets_raise_one_line_design_errors():
    names = ["t1", "t2", "t3", "t4"]
    with pytest.raises(DesignError, match="t1: max_rate on its allowed outgoing edges sums to 1 1/s < min_outflow"):
        design_gains(4, RING, [13, 9, 6, 2],
                     GainDesignSpec(1.5, {(0, 1): 0.5, (0, 3): 0.5}), names=names)
    with pytest.raises(DesignError, match="min_outflow must be a positive"):
        design_gains(4, RING, [13, 9, 6, 2], GainDesignSpec(0.0), names=names)
    with pytest.raises(DesignError, match="not an edge"):
        design_gains(4, RING, [13, 9, 6, 2], GainDesignSpec(1.5, {(0, 2): 1.0}), names=names)
    # nothing may flow back into t1: it cannot hold robots
    with pytest.raises(DesignError) as err:
        design_gains(4, RING, [13, 9, 6, 2], GainDesignSpec(1.5, {(1, 0): 0.0, (3, 0): 0.0}), names=names)
    assert "\n" not in str(err.value)
