"""Per-replica random streams for the compiled simulator: xoshiro256**.

numba's own ``np.random`` keeps one state per *thread*, so which numbers a
replica sees would depend on how ``prange`` hands replicas to threads. Instead
every replica carries its own 256-bit xoshiro256** state (Blackman and Vigna,
2018): a row of a ``(R, 4) uint64`` array, held in four registers while the
replica runs, touched by no other replica. Replica ``r`` of seed ``s`` is
seeded with ``numpy.random.SeedSequence(s, spawn_key=(r,)).generate_state(4,
uint64)`` (the same words as ``SeedSequence(s).spawn(R)[r]``), so

* a seed replays bit for bit whatever the thread count or chunking, and
* replica ``r`` is the same whether 10 or 10,000 replicas are run.

Draws:

* ``u01``: top 53 bits of a draw times 2**-53, uniform on [0, 1).
* ``exponential``: standard exponential (mean 1) by the ziggurat method of
  Marsaglia and Tsang (2000), 256 strips, laid out as numpy's
  ``random_standard_exponential`` (drop 3 low bits, 8 bits pick the strip,
  53 bits the abscissa). It is exact (rejection against the true density,
  exact tail), and about 99% of draws cost one 64-bit draw and no ``log``,
  which is most of the time of an SSA event otherwise.
"""

import math

import numba
import numpy as np

# The numpy-only half (tables, seeding), re-exported: importing it costs no numba.
from .seeding import (ZIG_FE, ZIG_KE, ZIG_R, ZIG_V, ZIG_WE, reference_draws, replica_states,  # noqa: F401
                      seed_sequence_states, ziggurat_tables)


@numba.njit(inline="always")
def _rotl(x, k):
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@numba.njit(inline="always")
def step(s0, s1, s2, s3):
    """One xoshiro256** step: ``(s0, s1, s2, s3, draw)`` with the new state and a 64-bit draw."""
    result = _rotl(s1 * np.uint64(5), 7) * np.uint64(9)
    t = s1 << np.uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    return s0, s1, s2, s3, result


@numba.njit(inline="always")
def u01(draw):
    """Uniform double on [0, 1) from the top 53 bits of a 64-bit draw."""
    return np.float64(draw >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@numba.njit
def exponential(s0, s1, s2, s3, ke, we, fe):
    """Standard exponential draw: ``(s0, s1, s2, s3, value)`` (ziggurat, exact)."""
    while True:
        s0, s1, s2, s3, r = step(s0, s1, s2, s3)
        r >>= np.uint64(3)
        idx = np.int64(r & np.uint64(255))
        r >>= np.uint64(8)
        x = np.float64(r) * we[idx]
        if r < ke[idx]:
            return s0, s1, s2, s3, x
        s0, s1, s2, s3, r2 = step(s0, s1, s2, s3)
        u = u01(r2)
        if idx == 0:  # tail beyond ZIG_R: memoryless, so ZIG_R + Exp(1)
            return s0, s1, s2, s3, ZIG_R - math.log(1.0 - u)
        if (fe[idx - 1] - fe[idx]) * u + fe[idx] < math.exp(-x):
            return s0, s1, s2, s3, x


@numba.njit(cache=True)
def draws_u64(state, n):
    """``n`` raw 64-bit draws from ``state`` (uint64[4], advanced in place); for tests."""
    s0, s1, s2, s3 = state[0], state[1], state[2], state[3]
    out = np.empty(n, dtype=np.uint64)
    for k in range(n):
        s0, s1, s2, s3, out[k] = step(s0, s1, s2, s3)
    state[0], state[1], state[2], state[3] = s0, s1, s2, s3
    return out


@numba.njit(cache=True)
def draws_exponential(state, n, ke, we, fe):
    """``n`` standard exponential draws from ``state`` (advanced in place); for tests."""
    s0, s1, s2, s3 = state[0], state[1], state[2], state[3]
    out = np.empty(n)
    for k in range(n):
        s0, s1, s2, s3, out[k] = exponential(s0, s1, s2, s3, ke, we, fe)
    state[0], state[1], state[2], state[3] = s0, s1, s2, s3
    return out
