"""The per-replica random streams of the simulator (ground_station.sim.prng)."""

import math

import numpy as np
import pytest
from scipy import stats

from ground_station.sim.prng import (ZIG_FE, ZIG_KE, ZIG_R, ZIG_WE, draws_exponential, draws_u64,
                                     reference_draws, replica_states)


def test_compiled_xoshiro_matches_reference_algorithm():
    state = replica_states(11, 0, 1)[0]
    got = draws_u64(state.copy(), 1000)
    assert [int(v) for v in got] == reference_draws(state, 1000)


def test_xoshiro_known_answer_from_a_simple_state():
    # xoshiro256** from state (1, 2, 3, 4): first output rotl(2 * 5, 7) * 9 = 11520.
    out = draws_u64(np.array([1, 2, 3, 4], dtype=np.uint64), 3)
    assert int(out[0]) == 11520
    assert [int(v) for v in out] == reference_draws([1, 2, 3, 4], 3)


def test_replica_streams_come_from_spawned_seed_sequences_and_do_not_depend_on_count():
    many = replica_states(5, 0, 12)
    children = np.random.SeedSequence(5).spawn(12)
    for r in range(12):
        assert np.array_equal(many[r], children[r].generate_state(4, np.uint64))
    assert np.array_equal(replica_states(5, 7, 3), many[7:10])
    assert len({tuple(row) for row in many}) == 12
    assert not np.array_equal(replica_states(6, 0, 1), many[:1])


def test_ziggurat_exponential_has_the_exponential_law_including_the_tail():
    x = draws_exponential(replica_states(3, 0, 1)[0], 1_000_000, ZIG_KE, ZIG_WE, ZIG_FE)
    assert np.all(x >= 0)
    assert stats.kstest(x[:200_000], "expon").pvalue > 1e-3
    n = x.size
    # mean 1 and variance 1, within 4 standard errors (var of X: 1, of X**2 about 20)
    assert abs(x.mean() - 1.0) < 4 / math.sqrt(n)
    assert abs(x.var() - 1.0) < 4 * math.sqrt(8.0 / n)
    # tail strip (beyond R, drawn by the exact fallback) and the strip boundaries
    for cut in (0.5, 3.0, ZIG_R, 10.0):
        p = math.exp(-cut)
        frac = (x > cut).mean()
        assert abs(frac - p) < 4.5 * math.sqrt(p * (1 - p) / n) + 1e-6, cut


def test_negative_seed_is_refused():
    try:
        replica_states(-1, 0, 1)
    except ValueError as err:
        assert "seed" in str(err)
    else:
        raise AssertionError("negative seed accepted")


@pytest.mark.parametrize("seed", [0, 1, 2024, 2**32 - 1, 2**32, 2**64 + 5, 3**90])
def test_vectorised_seeding_is_numpys_seed_sequence_word_for_word(seed):
    from ground_station.sim.prng import seed_sequence_states

    for first in (0, 7, 123_456, 2**32 - 20):
        keys = np.arange(first, first + 20, dtype=np.uint64)
        want = np.array([np.random.SeedSequence(seed, spawn_key=(int(k),)).generate_state(4, np.uint64)
                         for k in keys])
        np.testing.assert_array_equal(seed_sequence_states(seed, keys), want)
