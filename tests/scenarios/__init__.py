"""Behaviour scenarios of a boat, as data (``*.json`` here), and the harness
that plays them against an implementation through a small runner interface.

``runtimes.ProcessRunner`` runs the MicroPython onboard code (CPython, unix
MicroPython, WebAssembly MicroPython); the Arduino firmware under simavr can
plug in with any object that has the same ``start`` / ``step`` / ``close``
(see ``runtimes.Runner``).  ``harness.run_scenario`` plays one scenario and
returns a trace; ``harness.check`` evaluates the scenario's expectations.
"""
