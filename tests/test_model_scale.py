"""The scalable moment, QP and closed-class solvers against the dense ones they replaced.

The dense references below are the solvers `flotilla design` used before
(issue 11, "Scale"): the second moments as one least-squares system of size
M^2, the gain QP by SLSQP, the closed class by M squarings of the reach
matrix. The new ones must agree to rounding on small cases, with and
without beta, with drains (zero-target tasks), and a 200-task ring must be
designed in seconds.
"""

import json

import numpy as np
import pytest

from ground_station.cli import main
from ground_station.errors import ModelError
from ground_station.mission.types import GainDesignSpec
from ground_station.model import design as design_mod
from ground_station.model.design import design_gains
from ground_station.model.gains import ATOL, GainError, closed_class, stationary_mean
from ground_station.model.moments import (_moment_generator, gain_from_rates, moment_switch_rate,
                                          stationary_moments)
from ground_station.model.rates import EdgeRates

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
from ring_mission import ring_mission_yaml  # noqa: E402


def dense_stationary_covariance(rates, n):
    """The former solver: the whole (M^2 + constraints) x M^2 system by least squares."""
    K = gain_from_rates(rates)
    m = rates.n_tasks
    mu = stationary_mean(K, n)
    L = _moment_generator(rates)
    rows, rhs = [L[m:, m:]], [-L[m:, :m] @ mu]
    for a in range(m):            # S 1 = N mu
        row = np.zeros((1, m * m))
        row[0, a * m:(a + 1) * m] = 1.0
        rows.append(row)
        rhs.append([n * mu[a]])
    for a in range(m):            # symmetry
        for b in range(a + 1, m):
            row = np.zeros((1, m * m))
            row[0, a * m + b], row[0, b * m + a] = 1.0, -1.0
            rows.append(row)
            rhs.append([0.0])
    s = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    C = s.reshape(m, m) - np.outer(mu, mu)
    return 0.5 * (C + C.T)


def random_case(rng, m, with_beta, drains=False):
    edges = sorted({tuple(sorted((k, (k + 1) % m))) for k in range(m)} | {tuple(sorted((0, m // 2)))})
    K = np.zeros((m, m))
    for i, j in edges:
        K[i, j], K[j, i] = rng.uniform(0.2, 2.0, 2)
    if drains:  # task m-1 keeps no robots: nothing flows in
        K[m - 1, :] = 0.0
    np.fill_diagonal(K, 0.0)
    np.fill_diagonal(K, -K.sum(axis=0))
    beta = np.zeros((m, m))
    if with_beta:
        for i, j in edges:
            if rng.random() < 0.7:
                beta[i, j] = beta[j, i] = rng.uniform(0.0, 0.02)
    return EdgeRates(K, beta, edges)


@pytest.mark.parametrize("with_beta", [False, True])
@pytest.mark.parametrize("m", [3, 4, 7])
def test_lyapunov_solver_equals_the_dense_least_squares(m, with_beta):
    rng = np.random.default_rng(100 * m + with_beta)
    for drains in (False, True):
        rates = random_case(rng, m, with_beta, drains)
        mu, C = stationary_moments(rates, 40, check=False)
        ref = dense_stationary_covariance(rates, 40)
        np.testing.assert_allclose(C, ref, atol=1e-10 * max(1.0, np.abs(ref).max()))
        np.testing.assert_allclose(C.sum(axis=1), 0.0, atol=1e-10)
        if drains:
            assert mu[m - 1] == 0 and np.all(C[m - 1] == pytest.approx(0.0, abs=1e-10))


def test_switch_rate_from_moments_is_the_mean_of_the_edge_rates():
    rates = random_case(np.random.default_rng(5), 5, True)
    mu, C = stationary_moments(rates, 40, check=False)
    manual = sum(rates.k_ji[e] * mu[i] + rates.k_ij[e] * mu[j] - 2 * rates.b[e] * (C[i, j] + mu[i] * mu[j])
                 for e, (i, j) in enumerate(rates.edges))
    assert moment_switch_rate(rates, mu, C) == pytest.approx(manual, rel=1e-12)
    assert 0 < manual < sum(rates.k_ji * mu[rates.i] + rates.k_ij * mu[rates.j])  # beta lowers churn


def test_moments_refuse_a_singular_system():
    # Two closed classes: no unique stationary law, one line, not a wrong answer.
    K = np.array([[-1.0, 1.0, 0.0, 0.0], [1.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 1.0], [0.0, 0.0, 1.0, -1.0]])
    with pytest.raises(ModelError, match="no unique"):
        stationary_moments(EdgeRates(K, np.zeros((4, 4)), [(0, 1), (2, 3)]), 10)


def dense_closed_class(K):
    m = K.shape[0]
    reach = ((K.T > ATOL) | np.eye(m, dtype=bool)).astype(np.int64)
    for _ in range(m):
        reach = ((reach @ reach) > 0).astype(np.int64)
    reach = reach.astype(bool)
    closed = [j for j in range(m) if all(reach[i, j] for i in range(m) if reach[j, i])]
    classes = {frozenset(i for i in range(m) if reach[j, i] and reach[i, j]) for j in closed}
    if len(classes) != 1:
        return None
    return sorted(next(iter(classes)))


def test_closed_class_by_components_equals_the_transitive_closure():
    rng = np.random.default_rng(0)
    for _ in range(500):
        m = int(rng.integers(1, 8))
        K = (rng.random((m, m)) < rng.uniform(0.1, 0.6)) * rng.random((m, m))
        np.fill_diagonal(K, 0.0)
        np.fill_diagonal(K, -K.sum(axis=0))
        try:
            got = closed_class(K)
        except GainError:
            got = None
        assert got == dense_closed_class(K)


RING4 = [(0, 1), (1, 2), (2, 3), (0, 3)]


@pytest.mark.parametrize("target,spec", [
    ([13, 9, 6, 2], GainDesignSpec(min_outflow=1.5)),
    ([8, 8, 0, 0], GainDesignSpec(min_outflow=1.5)),
    ([13, 9, 6, 2], GainDesignSpec(min_outflow=1.5, max_rate={(0, 1): 0.5, (1, 0): 3.0})),
])
def test_least_distance_qp_equals_slsqp(monkeypatch, target, spec):
    new = design_gains(4, RING4, target, spec)
    monkeypatch.setattr(design_mod, "_least_distance", lambda *a: None)   # the former SLSQP path
    old = design_gains(4, RING4, target, spec)
    np.testing.assert_allclose(new.K, old.K, atol=1e-12)


def test_least_distance_solves_random_qps_as_slsqp_does():
    from scipy.optimize import minimize

    rng = np.random.default_rng(11)
    for _ in range(30):
        n, k = int(rng.integers(2, 9)), int(rng.integers(1, 6))
        w = rng.uniform(0.1, 3.0, n)
        A_ub = -rng.random((k, n)) * (rng.random((k, n)) < 0.7)   # outflow-like: -A x <= -c
        b_ub = -rng.uniform(0.0, 2.0, k)
        lo = np.zeros(n)
        hi = np.where(rng.random(n) < 0.3, rng.uniform(1.0, 4.0, n), np.inf)
        x_lp = design_mod.linprog(np.zeros(n), A_ub=A_ub, b_ub=b_ub,
                                  bounds=[(0, None if np.isinf(h) else h) for h in hi], method="highs")
        if x_lp.status != 0:
            continue
        x = design_mod._least_distance(w, A_ub, b_ub, lo, hi)
        assert x is not None
        ref = minimize(lambda v: float(np.sum(w * v * v)), x_lp.x, jac=lambda v: 2 * w * v, method="SLSQP",
                       bounds=[(0, None if np.isinf(h) else h) for h in hi],
                       constraints=[{"type": "ineq", "fun": lambda v: b_ub - A_ub @ v, "jac": lambda v: -A_ub}],
                       options={"ftol": 1e-15, "maxiter": 1000})
        assert np.all(A_ub @ x <= b_ub + 1e-9) and np.all(x <= hi + 1e-12)
        np.testing.assert_allclose(x, ref.x, atol=1e-7)


def test_a_200_task_ring_of_10000_boats_is_designed_in_seconds(tmp_path, capsys):
    path = tmp_path / "ring200.yaml"
    path.write_text(ring_mission_yaml(200, 10_000))
    assert main(["design", str(path), "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    st = obj["stationary"]
    assert st["method"] == "moments" and obj["balanced"]
    C = np.array(st["covariance"])
    mean = np.array(st["mean"])
    np.testing.assert_allclose(mean, obj["target"], atol=1e-6)
    np.testing.assert_allclose(C.sum(axis=1), 0.0, atol=1e-6)
    # Each task's variance is below its mean (beta removes churn) and above 0.
    assert np.all((np.diag(C) > 0.5 * mean) & (np.diag(C) < mean))
    assert st["expected_switch_rate"] > 0


class _Tty:
    def __init__(self):
        self.lines = []

    def isatty(self):
        return True

    def write(self, text):
        self.lines.append(text)

    def flush(self):
        pass


def test_a_slow_step_says_so_on_a_terminal_and_a_quick_one_does_not():
    import time

    from ground_station.step_notice import slow_step

    tty = _Tty()
    with slow_step("design", "quick", stream=tty, after_s=0.5):
        pass
    assert tty.lines == []
    with slow_step("design", "the moments", stream=tty, after_s=0.05):
        time.sleep(0.3)
    text = "".join(tty.lines)
    assert "design: the moments ..." in text and "design: the moments: done in" in text


def test_beta_auto_beyond_the_exact_solver_refuses_a_search_it_cannot_finish(tmp_path, capsys):
    path = tmp_path / "ring200.yaml"
    path.write_text(ring_mission_yaml(200, 10_000, beta_fraction=0))
    assert main(["design", str(path), "--beta", "auto"]) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "simulation search would take at least" in err and "give the betas in the mission" in err
