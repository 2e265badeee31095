"""The tank: rectangular walls from the mission's site, wall and boat-boat contact, counted.

Tank frame: origin at a corner, x along the length, y along the width, z up
(as the mocap's tank frame). Each boat is a circle of ``hull_radius_m``.

Walls, mode ``stop``: a boat that reaches a wall is put back touching it and
loses the part of its velocity over ground that points into the wall (it
can still slide along it); mode ``bounce``: that part is reversed and scaled
by the restitution ``e``. Boat-boat: a pair closer than the sum of their
radii is separated (each moved half the overlap along the line of centres)
and their closing velocity is removed (``stop``) or reversed times ``e``
(``bounce``) by an impulse that conserves momentum (rigid-body masses).
Boats are resolved first, then walls, so no boat ends outside.

A contact counts once per touch: it starts when a boat first overlaps, and
ends only when the boat is more than ``HYSTERESIS_M`` clear again, so a
boat pressed against a wall, or sliding along it, counts one touch.
Everything is one compiled loop over boats (pairs for boat-boat).
"""

from __future__ import annotations

import math

import numpy as np

from ground_station.mission.simulation import SITES_M
from ground_station.sim.jit_cache import njit_cached

from . import current as _current

HYSTERESIS_M = 0.001

# site identifier (the mission's ``site``) -> (length_m along x, width_m along y): the
# mission loader's table, so a mission's simulation section and the tank agree
SITES = SITES_M

_njit = njit_cached(depends_on=(_current,), cache=True)


@_njit
def _resolve(eta, nu, radius, mass, length, width, e, kind, cp,
             wall_touch, pair_touch, wall_count, boat_count, gx, gy, changed):
    """Walls and pairs in place; returns the number of new boat-boat touches.
    ``gx``, ``gy``, ``changed``: scratch arrays of n."""
    n = eta.shape[0]
    for i in range(n):
        changed[i] = False
        c, s = math.cos(eta[i, 2]), math.sin(eta[i, 2])
        vx, vy = _current.velocity_at(kind, cp, eta[i, 0], eta[i, 1])
        gx[i] = nu[i, 0] * c - nu[i, 1] * s + vx
        gy[i] = nu[i, 0] * s + nu[i, 1] * c + vy
    new_pairs = 0
    for i in range(n):
        for j in range(i + 1, n):
            dx = eta[j, 0] - eta[i, 0]
            dy = eta[j, 1] - eta[i, 1]
            rsum = radius[i] + radius[j]
            d2 = dx * dx + dy * dy
            if d2 >= (rsum + HYSTERESIS_M) ** 2:
                pair_touch[i, j] = False
                continue
            d = math.sqrt(d2)
            if d >= rsum:
                continue
            if not pair_touch[i, j]:
                pair_touch[i, j] = True
                new_pairs += 1
                boat_count[i] += 1
                boat_count[j] += 1
            if d > 0.0:
                nx, ny = dx / d, dy / d
            else:
                nx, ny = 1.0, 0.0
            half = 0.5 * (rsum - d)
            eta[i, 0] -= half * nx
            eta[i, 1] -= half * ny
            eta[j, 0] += half * nx
            eta[j, 1] += half * ny
            closing = (gx[j] - gx[i]) * nx + (gy[j] - gy[i]) * ny
            if closing < 0.0:
                jn = -(1.0 + e) * closing / (1.0 / mass[i] + 1.0 / mass[j])
                gx[i] -= jn / mass[i] * nx
                gy[i] -= jn / mass[i] * ny
                gx[j] += jn / mass[j] * nx
                gy[j] += jn / mass[j] * ny
            changed[i] = True
            changed[j] = True
    for i in range(n):
        r = radius[i]
        near = False
        hit = False
        for w in range(4):
            if w == 0:
                dist, nx, ny = eta[i, 0], 1.0, 0.0
            elif w == 1:
                dist, nx, ny = length - eta[i, 0], -1.0, 0.0
            elif w == 2:
                dist, nx, ny = eta[i, 1], 0.0, 1.0
            else:
                dist, nx, ny = width - eta[i, 1], 0.0, -1.0
            if dist < r + HYSTERESIS_M:
                near = True
            if dist < r:
                hit = True
                eta[i, 0] += (r - dist) * nx
                eta[i, 1] += (r - dist) * ny
                vn = gx[i] * nx + gy[i] * ny
                if vn < 0.0:
                    gx[i] -= (1.0 + e) * vn * nx
                    gy[i] -= (1.0 + e) * vn * ny
                changed[i] = True
        if hit and not wall_touch[i]:
            wall_touch[i] = True
            wall_count[i] += 1
        elif not near:
            wall_touch[i] = False
    for i in range(n):
        if changed[i]:
            c, s = math.cos(eta[i, 2]), math.sin(eta[i, 2])
            vx, vy = _current.velocity_at(kind, cp, eta[i, 0], eta[i, 1])
            wx, wy = gx[i] - vx, gy[i] - vy
            nu[i, 0] = c * wx + s * wy
            nu[i, 1] = -s * wx + c * wy
    return new_pairs


class Tank:
    """Walls ``length_m`` (x) by ``width_m`` (y) and the contact counters of ``n`` boats."""

    def __init__(self, length_m, width_m, n, walls="stop", restitution=0.5):
        length_m, width_m = float(length_m), float(width_m)
        if not (math.isfinite(length_m) and math.isfinite(width_m) and length_m > 0 and width_m > 0):
            raise ValueError(f"Tank: size {length_m} m x {width_m} m must be > 0")
        if walls not in ("stop", "bounce"):
            raise ValueError(f"Tank: walls {walls!r} must be 'stop' or 'bounce'")
        restitution = float(restitution)
        if walls == "bounce" and not 0.0 < restitution <= 1.0:
            raise ValueError(f"Tank: restitution {restitution} must be in (0, 1] to bounce")
        self.length_m, self.width_m, self.n = length_m, width_m, int(n)
        self.walls = walls
        self.restitution = restitution if walls == "bounce" else 0.0
        self.wall_contacts = np.zeros(self.n, dtype=np.int64)     # touches per boat
        self.boat_contacts = np.zeros(self.n, dtype=np.int64)     # touches per boat (either side)
        self.boat_contact_pairs = 0                               # pair touches in all
        self._wall_touch = np.zeros(self.n, dtype=np.bool_)
        self._pair_touch = np.zeros((self.n, self.n), dtype=np.bool_)
        self._gx, self._gy = np.empty(self.n), np.empty(self.n)
        self._changed = np.zeros(self.n, dtype=np.bool_)

    @classmethod
    def for_site(cls, site, n, size_m=None, walls="stop", restitution=0.5):
        """The tank of a mission's ``site``; ``size_m`` (length, width) overrides or
        gives a site the table does not know (a larger simulated arena)."""
        if size_m is None:
            if site not in SITES:
                raise ValueError(f"site {site!r} has no known tank size (known: {', '.join(sorted(SITES))});"
                                 " give simulation.site_size_m: [length, width]")
            size_m = SITES[site]
        if len(size_m) != 2:
            raise ValueError(f"site size {size_m!r} must be [length_m, width_m]")
        return cls(size_m[0], size_m[1], n, walls=walls, restitution=restitution)

    def inside(self, x_m, y_m, radius_m):
        return radius_m <= x_m <= self.length_m - radius_m and radius_m <= y_m <= self.width_m - radius_m

    def resolve(self, hulls, current=None):
        """Walls and boat-boat contacts of ``hulls`` (in place) after a step."""
        kind, cp = (_current.NONE, np.zeros(3)) if current is None else (current.kind, current.params)
        self.resolve_arrays(hulls.eta, hulls.nu, hulls.radius, hulls.mass, kind, cp)

    def resolve_arrays(self, eta, nu, radius, mass, kind, cp):
        self.boat_contact_pairs += _resolve(
            eta, nu, radius, mass, self.length_m, self.width_m, self.restitution, kind, cp,
            self._wall_touch, self._pair_touch, self.wall_contacts, self.boat_contacts,
            self._gx, self._gy, self._changed)

    def touching_wall(self):
        """(n,) bool: boats in contact with a wall now."""
        return self._wall_touch.copy()
