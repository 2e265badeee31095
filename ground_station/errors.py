"""The ground station's errors: the drivers' one-line error types (:mod:`drivers.errors`)
and the model's own."""

from drivers.errors import FlotillaError, MissionError, UsageError

__all__ = ["FlotillaError", "MissionError", "ModelError", "UsageError"]


class ModelError(FlotillaError):
    """A request the exact model cannot answer (too many states, reversal)."""

    exit_status = 3
