"""Fuzzing every decoder on both sides of the radio (``make fuzz``; a short run in ``make test``)."""
