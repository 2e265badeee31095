"""The mean path ``E[X](t)`` of the ensemble: ``dE[X]/dt = K E[X]`` (paper eq. 7).

Beta never enters (MODEL.md): the net flux of every edge is independent of it.
Uses the model's ``mean_ode`` when the model package provides it, otherwise
``expm(K t) x0`` directly, which is the same solution.
"""

import numpy as np
from scipy.linalg import expm

try:  # the model helper's moment equations, when present
    from ..model.moments import mean_ode as _model_mean_ode
except ImportError:  # pragma: no cover - depends on which modules have landed
    _model_mean_ode = None


def mean_path(K, x0, times):
    """Expected counts (robots), shape ``(len(times), M)``, at ``times`` (s) from ``x0``."""
    K = np.asarray(K, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    times = np.asarray(times, dtype=float)
    if _model_mean_ode is not None:
        return np.asarray(_model_mean_ode(K, x0, times), dtype=float)
    return np.array([expm(K * t) @ x0 for t in times])
