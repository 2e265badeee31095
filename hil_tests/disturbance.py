"""Random disturbances on each boat: body-frame force and moment as Ornstein-Uhlenbeck processes.

Per boat and per component (surge force X N, sway force Y N, yaw moment
N N m), independent, zero mean, stationary standard deviation ``sigma`` and
correlation time ``tau_s`` (autocorrelation ``exp(-|lag| / tau_s)``): gusts
on the hull above water, waves from the other boats, a cable tugging. The
process is stepped exactly (no discretisation error at any ``dt_s``)::

    a = exp(-dt / tau);  w_{k+1} = a w_k + sigma sqrt(1 - a^2) xi,  xi ~ N(0, 1)

and starts from its stationary distribution. Randomness comes only from the
seeded numpy Generator passed in, drawn in blocks of ``BLOCK`` steps (the
same seed gives the same sequence; the per-step cost stays small).
"""

from __future__ import annotations

import math

import numba
import numpy as np

BLOCK = 1024

# A suggested scale for the nominal hull (one thruster gives 8.1 mN, 0.49 mN m
# about the centre): about 1/8 of one thruster, changing over a couple of seconds.
SUGGESTED_SIGMA = (1.0e-3, 1.0e-3, 0.06e-3)   # N, N, N m
SUGGESTED_TAU_S = 2.0


@numba.njit(cache=True)
def _ou(value, a, b, xi):
    for i in range(value.shape[0]):
        for j in range(3):
            value[i, j] = a * value[i, j] + b[i, j] * xi[i, j]


class Disturbance:
    """OU force/moment for ``n`` boats; ``sigma`` a 3-sequence (N, N, N m) or (n, 3)."""

    def __init__(self, n, sigma, tau_s, rng):
        if not isinstance(rng, np.random.Generator):
            raise TypeError("Disturbance: rng must be a seeded numpy Generator (np.random.default_rng(seed))")
        sig = np.broadcast_to(np.asarray(sigma, dtype=float), (int(n), 3)).copy()
        if not (np.isfinite(sig).all() and (sig >= 0).all()):
            raise ValueError(f"Disturbance: sigma {sigma} must be finite and >= 0 (N, N, N m)")
        tau_s = float(tau_s)
        if not (math.isfinite(tau_s) and tau_s > 0):
            raise ValueError(f"Disturbance: tau_s = {tau_s} s must be > 0")
        self.n, self.sigma, self.tau_s, self.rng = int(n), sig, tau_s, rng
        self.value = sig * rng.standard_normal((self.n, 3))
        self._block = np.empty((0, self.n, 3))
        self._k = 0
        self._dt = None

    def step(self, dt_s):
        """Advance by ``dt_s`` s; returns the (n, 3) force/moment (a view, do not keep it)."""
        if dt_s != self._dt:
            a = math.exp(-dt_s / self.tau_s)
            self._a, self._b, self._dt = a, self.sigma * math.sqrt(1.0 - a * a), dt_s
        if self._k == self._block.shape[0]:
            self._block = self.rng.standard_normal((BLOCK, self.n, 3))
            self._k = 0
        xi = self._block[self._k]
        self._k += 1
        _ou(self.value, self._a, self._b, xi)
        return self.value
