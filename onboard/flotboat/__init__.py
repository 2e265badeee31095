"""Flotilla onboard code for one boat (pure MicroPython; runs under CPython too).

Deployed to the board as the package ``flotboat`` plus ``main.py``.  Only
``hw_machine`` touches hardware (``machine``); tests use ``hw_host``.
"""
