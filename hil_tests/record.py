"""The run record lives with the daemon (:mod:`ground_station.recorder`): the HIL and a
tank run are recorded by the same code. This name stays for the harness and its tests."""

from ground_station.recorder import Record, StreamingRecord, read_mcap  # noqa: F401
