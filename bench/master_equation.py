"""Timing of the exact master equation (printed figures, not a test).

Target (issue 2): the N = 52, M = 4 stationary solve in under 0.5 s.
For each N it prints the generator build time, the stationary solve
(Jacobi-preconditioned BiCGSTAB, the method `MasterEquation.stationary`
uses) and, as the peer measured in the same run, a sparse direct solve of
the same system with SuperLU, plus the largest difference between the two
answers. Case: Example 1 printed gains on the ring, the paper's per-task
betas (edge = mean of endpoints), which reverse rates in part of the
state space. Wall time is load-dependent on a shared machine; the CPU time
of this process is printed beside it, with the load average.
"""

import os
import time

import numpy as np
from scipy.sparse.linalg import spsolve

from ground_station.model.gains import gain_matrix, stationary_mean
from ground_station.model.master import MasterEquation
from ground_station.model.rates import EdgeRates

RING = [(0, 1), (1, 2), (2, 3), (0, 3)]
K = gain_matrix(4, {(1, 0): 2.1, (3, 0): 1.4, (0, 1): 1.5, (2, 1): 1.3,
                    (1, 2): 0.9, (3, 2): 1.2, (0, 3): 0.1, (2, 3): 0.6})
BETA_TASK = [0.05, 0.20, 0.11, 0.052]


def timed(fn, repeat=3):
    best_wall, best_cpu, out = np.inf, np.inf, None
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        best_wall = min(best_wall, time.perf_counter() - w)
        best_cpu = min(best_cpu, time.process_time() - c)
    return out, best_wall, best_cpu


def superlu_stationary(me):
    """Peer: the same reduced system solved by SuperLU (one reference state fixed)."""
    mu = stationary_mean(K, me.n_robots)
    r = int(np.argmin(np.abs(me.states - mu).sum(axis=1)))
    G = me.generator.tocsc()
    keep = np.r_[0:r, r + 1:me.n_states]
    p = np.empty(me.n_states)
    p[r] = 1.0
    p[keep] = spsolve(G[keep][:, keep].tocsc(), -G[keep, r].toarray().ravel(), permc_spec="MMD_AT_PLUS_A")
    return p / p.sum()


def main():
    beta = np.zeros((4, 4))
    for i, j in RING:
        beta[i, j] = beta[j, i] = (BETA_TASK[i] + BETA_TASK[j]) / 2
    rates = EdgeRates(K, beta, RING)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'N':>4} {'states':>7} {'build s':>8} {'stationary s (cpu)':>19} "
          f"{'SuperLU s (cpu)':>16} {'ratio':>6} {'max |diff|':>10}")
    for n in (30, 52):
        me, t_build, _ = timed(lambda: MasterEquation(rates, n), repeat=1)
        pi, t_w, t_c = timed(me.stationary)
        ref, s_w, s_c = timed(lambda: superlu_stationary(me), repeat=1)
        print(f"{n:4d} {me.n_states:7d} {t_build:8.3f} {t_w:10.3f} ({t_c:5.3f}) "
              f"{s_w:9.3f} ({s_c:5.3f}) {s_w / t_w:6.1f} {np.abs(pi - ref).max():10.2e}")
        assert np.allclose(me.mean(pi), stationary_mean(K, n), atol=1e-8)
    print("target: N = 52 stationary solve < 0.5 s")


if __name__ == "__main__":
    main()
