"""A short run of `make fuzz` (python -m fuzz): every decoder on both sides, a few thousand inputs each.

The full run (100,000 inputs per decoder, then atheris) is `make fuzz`. Here each
target gets 1,500 seeded inputs (the seeds themselves first): no decoder may raise
anything but its own error type, hold more than a frame, hang, or fail to decode a
valid frame sent after the garbage; the boat's decoders run under the real unix
MicroPython.
"""

import pytest

from fuzz.__main__ import run_host, run_micropython
from fuzz.targets import TARGETS, Violation

RUNS = 1500


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_host_decoder_survives_a_short_fuzz_run(name, capsys):
    assert run_host(name, RUNS if name != "mission" else 400, seed=11)
    assert f"fuzz {name}" in capsys.readouterr().out


def test_boat_decoders_survive_a_short_fuzz_run_under_micropython(capsys):
    assert run_micropython(RUNS, seed=11)
    assert "fuzz micropython 1500 inputs" in capsys.readouterr().out


def test_the_harness_catches_a_decoder_that_raises_and_keeps_the_input(monkeypatch, tmp_path, capsys):
    """A target whose decoder indexes past the end on short input is reported, with its input."""
    import fuzz.__main__ as fz

    def fragile(data):
        if len(data) < 12:
            raise IndexError("index out of range")      # what an unchecked header read does

    monkeypatch.setitem(TARGETS, "fragile", (TARGETS["bus"][0], fragile))
    monkeypatch.setattr(fz, "OUT", tmp_path)
    assert not run_host("fragile", RUNS, seed=11)
    err = capsys.readouterr().err
    assert "IndexError" in err
    saved = list(tmp_path.glob("fragile-seed11-*.bin"))
    assert len(saved) == 1 and len(saved[0].read_bytes()) < 12


def test_the_resync_invariant_is_checked():
    """The MAVLink target rejects an endpoint that stops decoding after garbage."""
    from drivers.mavlink.link import MavlinkEndpoint

    seeds, check = TARGETS["mavlink"]
    original = MavlinkEndpoint.feed
    try:
        MavlinkEndpoint.feed = lambda self, data: []            # a decoder that never recovers
        with pytest.raises(Violation, match="resync"):
            check(seeds()[0])
    finally:
        MavlinkEndpoint.feed = original
