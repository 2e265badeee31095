"""What a recorded run shows (``flotilla report``) and whether it replays (``flotilla replay``).

:mod:`.run` reads a run's MCAP (finished or cut short) into topics;
:mod:`.figures` gives its figures (switches, occupancy and its time averages,
travel, link health, failsafes and operator actions); :mod:`.model_side` the
exact model's predictions for the same mission, window and start;
:mod:`.plots` the matplotlib figures; :mod:`.trials` the trial tables of
several runs; :mod:`.text` the printed report; :mod:`.replay` re-runs the
allocator on what it consumed and compares its decisions.
"""
