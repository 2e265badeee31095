"""The simulated tank's physics in one object: ESCs -> hulls -> walls and contacts, at a fixed step.

Per step of ``dt_s`` seconds (10 ms by default) at simulated time ``t_s``:

1. each boat's two pulse widths (microseconds, NaN = no pulse on the pin)
   go through its ESCs (:mod:`hil_tests.esc`) to propeller commands;
2. the disturbance process (:mod:`hil_tests.disturbance`), if any, gives
   a body-frame force and moment per boat;
3. the hulls (:mod:`hil_tests.hull`) advance by one RK4 step in the current
   field (:mod:`hil_tests.current`), if any;
4. the tank (:mod:`hil_tests.tank`) resolves walls and boat-boat contacts
   and counts them.

Nothing here reads the wall clock; the caller owns the clock.
:func:`from_simulation` builds one from a mission's ``site`` and its
``simulation:`` section (keys in docs/hil_physics.md).
"""

from __future__ import annotations

import math

import numpy as np

from . import current as _current
from .disturbance import Disturbance
from .esc import Esc, EscParams
from .hull import Hulls
from .hull_params import FIELDS, NOMINAL, HullParams, sample
from .tank import Tank

DT_S = 0.01


class Physics:
    """``hulls`` (a :class:`Hulls`) in ``tank`` with an optional current field and disturbance."""

    def __init__(self, hulls, tank, current=None, disturbance=None, esc=EscParams(), dt_s=DT_S):
        if not isinstance(hulls, Hulls):
            raise TypeError("Physics: hulls must be a hil_tests.hull.Hulls")
        if tank.n != hulls.n:
            raise ValueError(f"Physics: tank counts {tank.n} boats, hulls {hulls.n}")
        if current is not None and not isinstance(current, _current._Field):
            raise TypeError("Physics: current must be a field from hil_tests.current (compiled), "
                            "not an arbitrary callable")
        if disturbance is not None and disturbance.n != hulls.n:
            raise ValueError(f"Physics: disturbance for {disturbance.n} boats, hulls {hulls.n}")
        self.hulls, self.tank, self.current, self.disturbance = hulls, tank, current, disturbance
        self.n = hulls.n
        self.dt_s = float(dt_s)
        self.esc = Esc((self.n, 2), esc)
        self.prop_cmd = np.zeros((self.n, 2))     # the ESCs' output of the last step
        self._kind, self._cp = (_current.NONE, np.zeros(3)) if current is None else (
            current.kind, current.params)
        self._zero = np.zeros((self.n, 3))

    # --- state ---------------------------------------------------------------
    def place(self, i, x_m, y_m, yaw_rad):
        """Boat ``i`` at rest at a pose inside the tank."""
        r = self.hulls.radius[i]
        if not self.tank.inside(x_m, y_m, r):
            raise ValueError(f"boat {i} at ({x_m}, {y_m}) m is not inside the "
                             f"{self.tank.length_m} m x {self.tank.width_m} m tank "
                             f"(hull radius {r} m)")
        self.hulls.place(i, x_m, y_m, yaw_rad)

    def poses(self):
        """(n, 3) copy: x m, y m, yaw rad, tank frame."""
        return self.hulls.eta.copy()

    @property
    def x(self):
        return self.hulls.eta[:, 0]

    @property
    def y(self):
        return self.hulls.eta[:, 1]

    @property
    def yaw(self):
        return self.hulls.eta[:, 2]

    @property
    def wall_contacts(self):
        return self.tank.wall_contacts

    @property
    def boat_contacts(self):
        """Boat-boat touches in all (a pair touching once counts 1)."""
        return self.tank.boat_contact_pairs

    @property
    def boat_contacts_per_boat(self):
        """(n,) touches each boat had with any other boat."""
        return self.tank.boat_contacts

    def velocity_over_ground(self):
        """(n, 2) m/s, tank frame."""
        return self.hulls.world_velocity(self.current)

    # --- dynamics --------------------------------------------------------------
    def step(self, dt_s, t_s, pulse_us):
        """Advance ``dt_s`` s from ``t_s`` s with the pulses (n, 2) us on the pins; poses after."""
        if not dt_s > 0:
            raise ValueError(f"Physics.step: dt_s = {dt_s} s must be > 0")
        cmd = self.esc.command(pulse_us, t_s)
        ext = self._zero if self.disturbance is None else self.disturbance.step(dt_s)
        h = self.hulls
        h.advance(dt_s, cmd, ext, self._kind, self._cp)
        self.tank.resolve_arrays(h.eta, h.nu, h.radius, h.mass, self._kind, self._cp)
        self.prop_cmd = cmd
        return h.eta.copy()


_KEYS = ("site_size_m", "walls", "restitution", "current", "disturbance", "hull", "hull_spread")


def _num(key, v, lo=None):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"simulation.{key}: {v!r} is not a finite number")
    if lo is not None and v < lo:
        raise ValueError(f"simulation.{key}: {v} must be >= {lo}")
    return float(v)


def _current_from(cfg, width_m):
    if cfg is None or cfg == "none":
        return None
    if not isinstance(cfg, dict) or len(cfg) != 1:
        raise ValueError("simulation.current: one of none, {uniform: [vx, vy]}, "
                         "{flow_tank: {speed_mps: U, boundary_layer_m: d}}")
    (kind, val), = cfg.items()
    if kind == "uniform":
        if not isinstance(val, (list, tuple)) or len(val) != 2:
            raise ValueError(f"simulation.current.uniform: {val!r} must be [vx_mps, vy_mps]")
        return _current.UniformCurrent(_num("current.uniform", val[0]), _num("current.uniform", val[1]))
    if kind == "flow_tank":
        if not isinstance(val, dict) or "speed_mps" not in val or set(val) - {"speed_mps", "boundary_layer_m"}:
            raise ValueError("simulation.current.flow_tank: needs speed_mps, optional boundary_layer_m")
        return _current.FlowTankCurrent(_num("current.flow_tank.speed_mps", val["speed_mps"]), width_m,
                                        _num("current.flow_tank.boundary_layer_m",
                                             val.get("boundary_layer_m", 0.3), 0))
    raise ValueError(f"simulation.current: unknown kind {kind!r} (uniform, flow_tank)")


def _hulls_from(cfg, spread, n, rng):
    over = cfg or {}
    if not isinstance(over, dict):
        raise ValueError("simulation.hull: a mapping of hull parameter -> value")
    for k in over:
        if k not in FIELDS:
            raise ValueError(f"simulation.hull.{k}: not a hull parameter (known: {', '.join(FIELDS)})")
    base = NOMINAL.with_(**{k: _num(f"hull.{k}", v) for k, v in over.items()})
    try:
        base.validate()
    except ValueError as e:
        raise ValueError(f"simulation.hull: {e}") from None
    if spread:
        return [sample(rng, base) for _ in range(n)]
    return [base] * n


def from_simulation(site, n, simulation, rng, dt_s=DT_S):
    """Physics for ``n`` boats from a mission's ``site`` and ``simulation:`` mapping (or None).

    ``rng`` (a seeded numpy Generator) draws the disturbances and, with
    ``hull_spread: true``, each boat's hull from the ranges.
    """
    sim = simulation or {}
    if not isinstance(sim, dict):
        raise ValueError("simulation: must be a mapping")
    for k in sim:
        if k not in _KEYS:
            raise ValueError(f"simulation.{k}: unknown key (known: {', '.join(_KEYS)})")
    size = sim.get("site_size_m")
    if size is not None and (not isinstance(size, (list, tuple)) or len(size) != 2):
        raise ValueError(f"simulation.site_size_m: {size!r} must be [length_m, width_m]")
    if size is not None:
        size = (_num("site_size_m", size[0], 0), _num("site_size_m", size[1], 0))
    walls = sim.get("walls", "stop")
    restitution = _num("restitution", sim.get("restitution", 0.5), 0)
    tank = Tank.for_site(site, n, size, walls=walls, restitution=restitution)
    cur = _current_from(sim.get("current"), tank.width_m)
    hulls = Hulls(_hulls_from(sim.get("hull"), bool(sim.get("hull_spread", False)), n, rng))
    dist = None
    if sim.get("disturbance") is not None:
        d = sim["disturbance"]
        if not isinstance(d, dict) or set(d) != {"sigma", "tau_s"}:
            raise ValueError("simulation.disturbance: needs sigma: [X_N, Y_N, N_Nm] and tau_s")
        if not isinstance(d["sigma"], (list, tuple)) or len(d["sigma"]) != 3:
            raise ValueError("simulation.disturbance.sigma: [X_N, Y_N, N_Nm]")
        sigma = [_num("disturbance.sigma", s, 0) for s in d["sigma"]]
        dist = Disturbance(n, sigma, _num("disturbance.tau_s", d["tau_s"]), rng)
    return Physics(hulls, tank, cur, dist, dt_s=dt_s)


__all__ = ["Physics", "from_simulation", "DT_S", "HullParams"]
