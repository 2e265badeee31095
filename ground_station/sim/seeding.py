"""Seeds and tables of the simulator's random streams, in numpy alone (no numba).

What :mod:`.prng` documents (xoshiro256** per replica, seeded by
``numpy.random.SeedSequence(seed, spawn_key=(r,))``; the exponential ziggurat),
minus the compiled draws: the parts a simulation needs before it calls the
native kernel, which must not cost numba's import (see :mod:`.native`).
"""

import functools
import math

import numpy as np

_MASK = (1 << 64) - 1

ZIG_R = 7.69711747013104972      # start of the tail strip
ZIG_V = 3.949659822581572e-3     # area of each of the 256 strips
_ZIG_SCALE = 2.0**53


def ziggurat_tables():
    """(ke uint64[256], we float64[256], fe float64[256]) of the exponential ziggurat."""
    ke = np.zeros(256, dtype=np.uint64)
    we = np.zeros(256)
    fe = np.zeros(256)
    de = te = ZIG_R
    q = ZIG_V / math.exp(-de)
    ke[0] = int((de / q) * _ZIG_SCALE)
    ke[1] = 0
    we[0] = q / _ZIG_SCALE
    we[255] = de / _ZIG_SCALE
    fe[0] = 1.0
    fe[255] = math.exp(-de)
    for i in range(254, 0, -1):
        de = -math.log(ZIG_V / de + math.exp(-de))
        ke[i + 1] = int((de / te) * _ZIG_SCALE)
        te = de
        fe[i] = math.exp(-de)
        we[i] = de / _ZIG_SCALE
    return ke, we, fe


ZIG_KE, ZIG_WE, ZIG_FE = ziggurat_tables()


def replica_states(seed, first, count):
    """Initial xoshiro256** states (``(count, 4) uint64``) of replicas ``first .. first+count-1``.

    A fresh writable array each call (the kernel advances it in place); the
    seeding itself (about 20 us per replica) is cached, since callers such as
    the beta designer rerun the same seed many times (common random numbers).
    """
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    return _states(seed, int(first), int(count)).copy()


@functools.lru_cache(maxsize=16)
def _states(seed, first, count):
    if first + count <= _WORD:
        out = seed_sequence_states(seed, np.arange(first, first + count, dtype=np.uint64))
    else:  # a spawn key past 2**32 has two words; never met in practice
        out = np.empty((count, 4), dtype=np.uint64)
        for k in range(count):
            out[k] = np.random.SeedSequence(seed, spawn_key=(first + k,)).generate_state(4, np.uint64)
    zero = ~out.any(axis=1)
    out[zero, 0] = 1  # the one forbidden xoshiro state; never seen in practice
    out.flags.writeable = False
    return out


# numpy's SeedSequence (O'Neill's seed_seq hash with a pool of 4 words), for a
# whole range of spawn keys at once: 10,000 replicas cost about 5 ms instead of
# 0.2 s one SeedSequence at a time. tests/test_sim_prng.py checks it word for
# word against numpy.random.SeedSequence.
_WORD = 1 << 32
_M32 = _WORD - 1
_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875
_INIT_B, _MULT_B = 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R = 0xCA01F9DD, 0x4973F715
_POOL = 4


def _words(value):
    """Little-endian 32-bit words of a non-negative int (0 is one word)."""
    out = [value & _M32]
    value >>= 32
    while value:
        out.append(value & _M32)
        value >>= 32
    return out


def seed_sequence_states(seed, keys):
    """``SeedSequence(seed, spawn_key=(k,)).generate_state(4, uint64)`` for every ``k`` in ``keys``.

    ``keys``: uint64 array of spawn keys below 2**32. Returns ``(len(keys), 4) uint64``.
    """
    run = _words(int(seed))
    run += [0] * (_POOL - len(run))            # padded to the pool when a spawn key follows
    n = keys.shape[0]
    entropy = [np.full(n, w, dtype=np.uint32) for w in run] + [keys.astype(np.uint32)]
    hc = _INIT_A

    def hashmix(value):
        nonlocal hc
        value = value ^ np.uint32(hc)
        hc = (hc * _MULT_A) & _M32
        value = value * np.uint32(hc)
        return value ^ (value >> np.uint32(16))

    def mix(x, y):
        r = np.uint32(_MIX_L) * x - np.uint32(_MIX_R) * y
        return r ^ (r >> np.uint32(16))

    pool = [hashmix(entropy[i]) for i in range(_POOL)]
    for src in range(_POOL):
        for dst in range(_POOL):
            if src != dst:
                pool[dst] = mix(pool[dst], hashmix(pool[src]))
    for src in range(_POOL, len(entropy)):
        for dst in range(_POOL):
            pool[dst] = mix(pool[dst], hashmix(entropy[src]))
    state = np.empty((n, 8), dtype=np.uint32)
    hb = _INIT_B
    for i in range(8):
        v = pool[i % _POOL] ^ np.uint32(hb)
        hb = (hb * _MULT_B) & _M32
        v = v * np.uint32(hb)
        state[:, i] = v ^ (v >> np.uint32(16))
    lo = state[:, 0::2].astype(np.uint64)
    hi = state[:, 1::2].astype(np.uint64)
    return lo | (hi << np.uint64(32))


def reference_draws(state, n):
    """Pure-Python xoshiro256** (for tests): ``n`` 64-bit draws from ``state`` (4 ints)."""
    s = [int(w) & _MASK for w in state]

    def rotl(x, k):
        return ((x << k) | (x >> (64 - k))) & _MASK

    out = []
    for _ in range(n):
        out.append((rotl((s[1] * 5) & _MASK, 7) * 9) & _MASK)
        t = (s[1] << 17) & _MASK
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = rotl(s[3], 45)
    return out
