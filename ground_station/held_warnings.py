"""Python warnings (numpy's ``RuntimeWarning`` above all) held while a command runs.

A command that ends in an error says one line (``cli.main``); numpy's "overflow
encountered in multiply" printed before it, from deep inside a computation the bad
input broke, only buries that line. :class:`HeldWarnings` keeps the warnings a command
raises: dropped when it ends in a :class:`~ground_station.errors.FlotillaError`, shown
after its output otherwise, one line each, naming where (so a run that succeeded
with an overflow on the way still says so: no silent wrong answer). The number kept is
bounded; the rest are counted. Commands that run for hours (``run``, ``component``)
opt out with ``HOLD_WARNINGS = False`` in their module: theirs show as they come.
"""

from __future__ import annotations

import os
import sys
import warnings

MAX_HELD = 20              # warnings kept to show; the rest are counted
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class HeldWarnings:
    """``with HeldWarnings() as held: ...``; then ``held.show(command)`` or nothing."""

    def __init__(self, max_held=MAX_HELD):
        self.max_held = int(max_held)
        self.held = []             # (category name, message, where)
        self.more = 0
        self._cm = None

    def __enter__(self):
        self._cm = warnings.catch_warnings()
        self._cm.__enter__()
        # the filters stay as they are (-W error still raises); only the showing is held
        warnings.showwarning = self._keep
        return self

    def _keep(self, message, category, filename, lineno, file=None, line=None):
        if len(self.held) >= self.max_held:
            self.more += 1
            return
        path = os.path.abspath(filename)
        where = os.path.relpath(path, _ROOT) if path.startswith(_ROOT + os.sep) else os.path.basename(path)
        self.held.append((category.__name__, str(message), f"{where}:{lineno}"))

    def __exit__(self, *exc):
        self._cm.__exit__(*exc)
        return False

    def lines(self, command):
        out = [f"flotilla {command}: warning: {msg} ({cat}, {where})" for cat, msg, where in self.held]
        if self.more:
            out.append(f"flotilla {command}: warning: {self.more} more warning(s) not shown")
        return out

    def show(self, command, file=None):
        for line in self.lines(command):
            print(line, file=file or sys.stderr)


__all__ = ["HeldWarnings", "MAX_HELD"]
