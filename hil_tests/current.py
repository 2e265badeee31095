"""Water current fields of the simulated tank (tank frame, metres, m/s).

A field is a callable ``field(x_m, y_m) -> (n, 2)`` m/s, as
:meth:`hil_tests.hull.Hulls.step` expects, and it also carries ``kind`` and
``params`` so that the hull's compiled RK4 step evaluates the same formula
itself at every stage (:func:`velocity_at` is that one formula).

* :class:`UniformCurrent`: the same velocity everywhere.
* :class:`FlowTankCurrent`: a flow tank's test section: flow along +x,
  uniform in the core, slowed in a turbulent boundary layer near the side
  walls ``y = 0`` and ``y = width``, by the 1/7-power law
  ``u(d) = U (d / delta)^(1/7)`` for wall distance ``d < delta``
  (Schlichting, *Boundary-Layer Theory*, the classic fit to a turbulent
  wall layer); zero outside the tank.
"""

from __future__ import annotations

import math

import numba
import numpy as np

NONE, UNIFORM, FLOW_TANK = 0, 1, 2


@numba.njit(cache=True, inline="always")
def velocity_at(kind, cp, x, y):
    """(vx, vy) m/s of field ``kind`` with parameters ``cp`` at (x, y) metres."""
    if kind == UNIFORM:
        return cp[0], cp[1]
    if kind == FLOW_TANK:
        speed, delta, width = cp[0], cp[1], cp[2]
        d = min(y, width - y)
        if d <= 0.0:
            return 0.0, 0.0
        if d >= delta:
            return speed, 0.0
        return speed * (d / delta) ** (1.0 / 7.0), 0.0
    return 0.0, 0.0


@numba.njit(cache=True)
def _field(kind, cp, x, y, out):
    for i in range(x.shape[0]):
        vx, vy = velocity_at(kind, cp, x[i], y[i])
        out[i, 0] = vx
        out[i, 1] = vy


class _Field:
    kind = NONE

    def __call__(self, x_m, y_m):
        x = np.ascontiguousarray(x_m, dtype=float).ravel()
        y = np.ascontiguousarray(y_m, dtype=float).ravel()
        if x.shape != y.shape:
            raise ValueError(f"current field: x has {x.size} entries, y {y.size}")
        out = np.empty((x.size, 2))
        _field(self.kind, self.params, x, y, out)
        return out


class UniformCurrent(_Field):
    """The same water velocity ``(vx_mps, vy_mps)`` everywhere."""

    kind = UNIFORM

    def __init__(self, vx_mps, vy_mps=0.0):
        v = (float(vx_mps), float(vy_mps))
        if not all(math.isfinite(c) for c in v):
            raise ValueError(f"UniformCurrent: velocity {v} m/s is not finite")
        self.params = np.array(v)

    def __repr__(self):
        return f"UniformCurrent({self.params[0]} m/s, {self.params[1]} m/s)"


class FlowTankCurrent(_Field):
    """Flow along +x at ``speed_mps`` in the core, 1/7-power boundary layers
    ``boundary_layer_m`` thick on the side walls of a tank ``width_m`` wide
    (y from 0 to width_m)."""

    kind = FLOW_TANK

    def __init__(self, speed_mps, width_m, boundary_layer_m=0.3):
        speed, width, delta = float(speed_mps), float(width_m), float(boundary_layer_m)
        if not math.isfinite(speed):
            raise ValueError(f"FlowTankCurrent: speed {speed} m/s is not finite")
        if not (math.isfinite(width) and width > 0):
            raise ValueError(f"FlowTankCurrent: width {width} m must be > 0")
        if not (math.isfinite(delta) and 0 < delta <= width / 2):
            raise ValueError(f"FlowTankCurrent: boundary layer {delta} m must be in (0, {width / 2}]")
        self.params = np.array([speed, delta, width])

    def __repr__(self):
        s, d, w = self.params
        return f"FlowTankCurrent({s} m/s, width {w} m, boundary layer {d} m)"


def no_current_params():
    """(kind, params) the compiled step takes for still water."""
    return NONE, np.zeros(3)
