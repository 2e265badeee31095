"""The garbage collector on the daemon's wall-clock loops: off inside a pass, run after it by
the collector's own thresholds (gc_pace.PassCollector)."""

import gc
import weakref

import pytest

from ground_station.daemon.gc_pace import PassCollector


class _Node:
    pass


def _cycles(n):
    """n unreachable reference cycles; a weak reference to the first."""
    first = None
    for _ in range(n):
        a, b = _Node(), _Node()
        a.other, b.other = b, a
        first = first or weakref.ref(a)
    return first


@pytest.fixture
def thresholds():
    old = gc.get_threshold()
    gc.collect()
    yield
    gc.set_threshold(*old)


def test_no_collection_inside_a_pass_and_the_same_ones_after_it(thresholds):
    seen = []

    def watch(phase, info):
        if phase == "start":
            seen.append(info["generation"])

    gc.set_threshold(100, 3, 3)
    gc.callbacks.append(watch)
    try:
        with PassCollector() as gcp:
            ref = _cycles(1000)                    # ten thresholds' worth, in one "pass"
            assert seen == [] and ref() is not None    # nothing collected inside it
            gens = [gcp.after_pass()]
            assert ref() is None                   # the cycles went at the pass's end
            for _ in range(6):
                _cycles(200)
                gens.append(gcp.after_pass())
        assert gc.isenabled() and gc.get_freeze_count() == 0
    finally:
        gc.callbacks.remove(watch)
    assert seen == [g for g in gens if g is not None]
    # the collector's rule: generation 1 once its count of generation-0 collections is over 3
    assert gens == [0, 0, 0, 0, 1, 0, 0], gens
    assert gcp.collections == [6, 1, 0]


def test_a_pass_under_the_threshold_collects_nothing(thresholds):
    gc.set_threshold(100000, 10, 10)
    with PassCollector() as gcp:
        _cycles(10)
        assert gcp.after_pass() is None
    assert gcp.collections == [0, 0, 0]
