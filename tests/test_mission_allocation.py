"""Largest-remainder (Hamilton) rounding of fractions of N, ties to the lower task."""

import math
from fractions import Fraction

from hypothesis import given, strategies as st

from ground_station.mission.allocation import largest_remainder


def test_documented_example():
    assert largest_remainder([0.25, 0.25, 0, 0.5], 26) == [7, 6, 0, 13]
    assert largest_remainder([0.25, 0.25, 0, 0.5], 16) == [4, 4, 0, 8]
    assert largest_remainder([0.25, 0.25, 0, 0.5], 52) == [13, 13, 0, 26]


def test_ties_go_to_lower_index_exactly():
    # 1/3 each of 4: quotas 1.333.. (equal remainders); decimal input 0.1 is exact 1/10
    assert largest_remainder([0.5, 0.5], 3) == [2, 1]
    assert largest_remainder([0.1, 0.1, 0.8], 5) == [1, 0, 4]   # 0.5, 0.5, 4.0 -> t1 gets the robot
    assert largest_remainder([0.2, 0.4, 0.4], 3) == [1, 1, 1]   # 0.6, 1.2, 1.2: largest remainder t1


@given(st.lists(st.integers(0, 1000), min_size=1, max_size=8).filter(lambda w: sum(w) > 0),
       st.integers(0, 200))
def test_counts_sum_to_n_and_stay_within_one_of_quota(weights, n):
    total = sum(weights)
    fracs = [w / total for w in weights]
    counts = largest_remainder(fracs, n)
    assert sum(counts) == n
    quotas = [Fraction(repr(f)) * n / sum(Fraction(repr(x)) for x in fracs) for f in fracs]
    for c, q in zip(counts, quotas):
        assert math.floor(q) <= c <= math.floor(q) + 1
        if q == int(q):
            assert c == q
    # Hamilton: any task rounded up has a remainder >= any task rounded down,
    # and on equal remainders the lower index is rounded up first.
    up = [i for i, (c, q) in enumerate(zip(counts, quotas)) if c > math.floor(q)]
    down = [i for i, (c, q) in enumerate(zip(counts, quotas)) if c == math.floor(q) and q != int(q)]
    for i in up:
        for j in down:
            ri, rj = quotas[i] - math.floor(quotas[i]), quotas[j] - math.floor(quotas[j])
            assert ri > rj or (ri == rj and i < j)
