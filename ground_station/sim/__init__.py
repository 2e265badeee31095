"""Exact stochastic simulation (Gillespie direct method) of the robot ensemble.

Entry point: :func:`simulate` (see :mod:`.ensemble`). Compiled with numba,
one xoshiro256** stream per replica (:mod:`.prng`), rates from the one rate
function :func:`ground_station.model.rates.edge_rate_pair`.
"""

from .ensemble import SimResult, simulate
from .stats import StationaryStats, stationary_stats

__all__ = ["SimResult", "StationaryStats", "simulate", "stationary_stats"]
