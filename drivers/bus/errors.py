"""Errors raised by the Zenoh bus package (all are FlotillaError: one line, no traceback)."""

from drivers.errors import FlotillaError


class BusError(FlotillaError):
    """Any problem on the bus: a session that will not open, a peer that never shows up."""


class DecodeError(BusError):
    """Bytes that are not a valid bus message of a known version and type."""


class EncodeError(BusError):
    """A message whose fields cannot be put on the wire (out of range, not finite, bad name)."""


class BusConfigError(BusError):
    """A bad ``bus`` section: ``field: problem``."""

    exit_status = 2

    def __init__(self, field, problem):
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}")


class BusNameError(BusError, ValueError):
    """A site or boat name that is not a valid key-expression chunk."""


class BusTimeout(BusError):
    """Something the bus waited for did not happen in time."""
