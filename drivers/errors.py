"""Errors that reach the user as one line and an exit status.

Every command catches :class:`FlotillaError` at the top (``ground_station.cli.main``),
prints ``str(err)`` on stderr as a single line and exits with ``err.exit_status``.
Nothing below the CLI prints errors itself. These live in ``drivers`` (the lower
floor) so that the drivers raise them without importing the ground station;
``ground_station.errors`` re-exports them.
"""


class FlotillaError(Exception):
    """A problem the user can fix; printed as one line, no traceback."""

    exit_status = 1

    def render(self, command):
        """The one line printed on stderr."""
        return f"flotilla {command}: {self}"


class UsageError(FlotillaError):
    """Bad command-line input (exit 2, like argparse)."""

    exit_status = 2


class MissionError(FlotillaError):
    """A malformed or inconsistent mission file.

    Rendered as ``FILE:LINE: field: problem``. ``line`` is 1-based; 0 when the
    problem has no single line (the line of the top-level mapping is used then).
    """

    exit_status = 2

    def __init__(self, path, line, field, problem):
        self.path = str(path)
        self.line = int(line)
        self.field = field
        self.problem = problem
        super().__init__(f"{self.path}:{self.line}: {field}: {problem}")

    def render(self, command):
        return str(self)
