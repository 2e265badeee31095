"""A short run of the soak benchmark (bench/daemon_soak.py; the full one is 1,000 boats for an hour).

200 simulated boats on a ring of 10 tasks for 6 simulated minutes through the real
allocation component, the lockstep bus and a streamed MCAP: the switches are within
the exact Poisson interval (rate 2 k N whatever the counts), every switch is in the
file read back (streamed, and through the summary's indexes: one chunk index per
50 ms chunk), and the resident memory does not grow by more than a few MiB.
"""

import importlib.util
from pathlib import Path

spec = importlib.util.spec_from_file_location(
    "daemon_soak", Path(__file__).resolve().parents[1] / "bench" / "daemon_soak.py")
soak_bench = importlib.util.module_from_spec(spec)
spec.loader.exec_module(soak_bench)


def test_a_short_soak_keeps_rate_records_and_memory():
    r = soak_bench.soak(200, 10, 0.1, seed=3, say=lambda s: None)
    assert r["in_interval"], r
    assert r["switches"] > 1000
    assert r["switches_in_file"] == r["switches"]
    assert r["counts_in_file"] > 0
    assert r["chunk_indexes"] == r["chunks"] > 2000      # one per pass that recorded something
    assert r["switches_indexed"] == r["switches"]
    assert r["rss_end_mib"] - r["rss_start_mib"] < 8.0, r
