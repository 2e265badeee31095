"""3-DOF surface-vessel dynamics (surge, sway, yaw) for a fleet, vectorised over boats.

Fossen's model in the body frame, relative to the water (``nu_r`` = surge
``u`` m/s, sway ``v`` m/s, yaw rate ``r`` rad/s), with rigid-body plus added
mass on the diagonal and the matching Coriolis/centripetal terms::

    m11 du/dt = m22 v r + X_u u + X_uu |u| u + tau_X
    m22 dv/dt = -m11 u r + Y_v v + Y_vv |v| v + tau_Y
    m33 dr/dt = -(m22 - m11) u v + N_r r + N_rr |r| r + x_s F_s + tau_N

with the skeg's lift ``F_s = Y_s |u| (v + x_s r)`` (added to the sway
equation too): a small fin under the stern at ``x_s`` (< 0, aft) whose side
force follows the flow's side slip there. Without it the Munk moment
``-(m22 - m11) u v`` makes the hull directionally unstable (see
:mod:`hil_tests.hull_params`).

    m11 = m - X_udot, m22 = m - Y_vdot, m33 = I_z - N_rdot

Kinematics in the tank frame (x, y metres, yaw rad counter-clockwise from +x,
z up) add the water's velocity (a current field, world frame, m/s)::

    dx/dt = u cos(psi) - v sin(psi) + Vc_x(x, y)
    dy/dt = u sin(psi) + v cos(psi) + Vc_y(x, y)
    dpsi/dt = r

Two thrusters, left and right of the centre line at ``+-thruster_arm_m``:
each propeller's normalised speed ``n`` in -1..1 follows its ESC command with
a first-order lag (``motor_tau_s``); thrust is ``k n|n|`` newtons with a
different ``k`` forward and in reverse. ``tau_X = T_L + T_R``, ``tau_N =
arm (T_R - T_L)``, ``tau_Y = 0`` (plus whatever external force is passed in).

The parameter values and where each comes from are in
:mod:`hil_tests.hull_params`; the ESC (pulse width -> ``n`` command, dead
band, saturation, lost signal) is :mod:`hil_tests.esc`; current fields are
:mod:`hil_tests.current`.

Integration: classical RK4 at ``dt_s`` (10 ms by default), which is exact
enough for time constants of 0.1 s and up; the motor lag is integrated in
closed form within the step (the ESC command is held over it) and the thrust
is evaluated at each RK4 stage's time, so the scheme stays fourth order. The step is compiled (numba) and loops over boats; a
current field from :mod:`hil_tests.current` is evaluated inside it at every
RK4 stage, any other callable is evaluated from Python at every stage (same
equations, slower).
"""

from __future__ import annotations

import math

import numpy as np

from ground_station.sim.jit_cache import njit_cached

from . import current as _current
from .hull_params import HullParams

# columns of the (n, 15) parameter matrix the compiled step reads
_COLUMNS = ("m11", "m22", "m33", "xu", "xuu", "yv", "yvv", "nr", "nrr",
            "k_fwd", "k_rev", "arm", "motor_tau", "skeg_y", "skeg_x")
_njit = njit_cached(depends_on=(_current,), cache=True)
_njit_inline = njit_cached(depends_on=(_current,), cache=True, inline="always")


@_njit_inline
def _thrust(pm, i, pl, pr):
    """(tau_X N, tau_N N m) of boat ``i`` at propeller speeds ``pl``, ``pr``."""
    tl = (pm[i, 9] if pl >= 0.0 else pm[i, 10]) * pl * abs(pl)
    tr = (pm[i, 9] if pr >= 0.0 else pm[i, 10]) * pr * abs(pr)
    return tl + tr, pm[i, 11] * (tr - tl)


@_njit_inline
def _forces(pm, i, p0l, p0r, cl, cr, dt):
    """Motor lag over ``dt`` s in closed form and the thrust at the RK4 stage times.

    Returns (tau_X, tau_N) at the start, the middle and the end of the step,
    then the propeller speeds at the end.
    """
    cl = min(max(cl, -1.0), 1.0)
    cr = min(max(cr, -1.0), 1.0)
    half = math.exp(-0.5 * dt / pm[i, 12])
    phl, phr = cl + (p0l - cl) * half, cr + (p0r - cr) * half
    p1l, p1r = cl + (p0l - cl) * half * half, cr + (p0r - cr) * half * half
    x0, n0 = _thrust(pm, i, p0l, p0r)
    xh, nh = _thrust(pm, i, phl, phr)
    x1, n1 = _thrust(pm, i, p1l, p1r)
    return x0, n0, xh, nh, x1, n1, p1l, p1r


@_njit_inline
def _rates(pm, i, psi, u, v, r, tx, ty, tn, vcx, vcy):
    """d/dt of (x, y, psi, u, v, r) for boat ``i``; (vcx, vcy) the water's velocity m/s."""
    m11, m22, m33 = pm[i, 0], pm[i, 1], pm[i, 2]
    # skeg lift: lateral force at x_s from the flow's side slip there, v + x_s r
    fy = pm[i, 13] * abs(u) * (v + pm[i, 14] * r)
    du = (m22 * v * r + pm[i, 3] * u + pm[i, 4] * abs(u) * u + tx) / m11
    dv = (-m11 * u * r + pm[i, 5] * v + pm[i, 6] * abs(v) * v + fy + ty) / m22
    dr = (-(m22 - m11) * u * v + pm[i, 7] * r + pm[i, 8] * abs(r) * r + pm[i, 14] * fy + tn) / m33
    c, s = math.cos(psi), math.sin(psi)
    return u * c - v * s + vcx, u * s + v * c + vcy, r, du, dv, dr


@_njit_inline
def _wrap(psi):
    return (psi + math.pi) % (2.0 * math.pi) - math.pi


@_njit
def _step_compiled(eta, nu, prop, pm, cmd, ext, dt, kind, cp):
    """One RK4 step of every boat in place, current field ``kind``/``cp`` evaluated per stage."""
    h = 0.5 * dt
    for i in range(eta.shape[0]):
        x0t, n0t, xht, nht, x1t, n1t, p1l, p1r = _forces(pm, i, prop[i, 0], prop[i, 1],
                                                         cmd[i, 0], cmd[i, 1], dt)
        ex, ey, en = ext[i, 0], ext[i, 1], ext[i, 2]
        x0, y0, q0 = eta[i, 0], eta[i, 1], eta[i, 2]
        u0, v0, r0 = nu[i, 0], nu[i, 1], nu[i, 2]
        cx, cy = _current.velocity_at(kind, cp, x0, y0)
        a1, b1, c1, d1, e1, f1 = _rates(pm, i, q0, u0, v0, r0, x0t + ex, ey, n0t + en, cx, cy)
        cx, cy = _current.velocity_at(kind, cp, x0 + h * a1, y0 + h * b1)
        a2, b2, c2, d2, e2, f2 = _rates(pm, i, q0 + h * c1, u0 + h * d1, v0 + h * e1,
                                        r0 + h * f1, xht + ex, ey, nht + en, cx, cy)
        cx, cy = _current.velocity_at(kind, cp, x0 + h * a2, y0 + h * b2)
        a3, b3, c3, d3, e3, f3 = _rates(pm, i, q0 + h * c2, u0 + h * d2, v0 + h * e2,
                                        r0 + h * f2, xht + ex, ey, nht + en, cx, cy)
        cx, cy = _current.velocity_at(kind, cp, x0 + dt * a3, y0 + dt * b3)
        a4, b4, c4, d4, e4, f4 = _rates(pm, i, q0 + dt * c3, u0 + dt * d3, v0 + dt * e3,
                                        r0 + dt * f3, x1t + ex, ey, n1t + en, cx, cy)
        w = dt / 6.0
        eta[i, 0] = x0 + w * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        eta[i, 1] = y0 + w * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        eta[i, 2] = _wrap(q0 + w * (c1 + 2.0 * c2 + 2.0 * c3 + c4))
        nu[i, 0] = u0 + w * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
        nu[i, 1] = v0 + w * (e1 + 2.0 * e2 + 2.0 * e3 + e4)
        nu[i, 2] = r0 + w * (f1 + 2.0 * f2 + 2.0 * f3 + f4)
        prop[i, 0] = p1l
        prop[i, 1] = p1r


@_njit
def _forces_all(pm, prop, cmd, ext, dt, tau, prop_out):
    """tau (3, n, 3): body forces at the start, middle and end of the step."""
    for i in range(prop.shape[0]):
        x0, n0, xh, nh, x1, n1, p1l, p1r = _forces(pm, i, prop[i, 0], prop[i, 1],
                                                   cmd[i, 0], cmd[i, 1], dt)
        tau[0, i, 0], tau[1, i, 0], tau[2, i, 0] = x0 + ext[i, 0], xh + ext[i, 0], x1 + ext[i, 0]
        tau[0, i, 1], tau[1, i, 1], tau[2, i, 1] = ext[i, 1], ext[i, 1], ext[i, 1]
        tau[0, i, 2], tau[1, i, 2], tau[2, i, 2] = n0 + ext[i, 2], nh + ext[i, 2], n1 + ext[i, 2]
        prop_out[i, 0] = p1l
        prop_out[i, 1] = p1r


@_njit
def _rates_all(pm, eta, nu, tau, vc, deta, dnu):
    for i in range(eta.shape[0]):
        a, b, c, d, e, f = _rates(pm, i, eta[i, 2], nu[i, 0], nu[i, 1], nu[i, 2],
                                  tau[i, 0], tau[i, 1], tau[i, 2], vc[i, 0], vc[i, 1])
        deta[i, 0], deta[i, 1], deta[i, 2] = a, b, c
        dnu[i, 0], dnu[i, 1], dnu[i, 2] = d, e, f


class Hulls:
    """State and parameters of ``n`` boats; every array has one entry per boat.

    State: ``eta`` (n, 3) = x m, y m, yaw rad; ``nu`` (n, 3) = u, v m/s
    (relative to the water), r rad/s; ``prop`` (n, 2) = left, right
    normalised propeller speed. The arrays are updated in place.
    """

    def __init__(self, params, n=None):
        if isinstance(params, HullParams):
            if n is None:
                raise ValueError("Hulls(params, n): n boats needed with one HullParams")
            params = [params] * int(n)
        params = list(params)
        if not params:
            raise ValueError("Hulls: at least one boat")
        for p in params:
            p.validate()
        self.params = params
        self.n = len(params)
        a = lambda name: np.array([getattr(p, name) for p in params], dtype=float)  # noqa: E731
        m, iz = a("mass_kg"), a("inertia_z_kgm2")
        cols = {
            "m11": m - a("x_udot_kg"), "m22": m - a("y_vdot_kg"), "m33": iz - a("n_rdot_kgm2"),
            "xu": a("x_u"), "xuu": a("x_uu"), "yv": a("y_v"), "yvv": a("y_vv"),
            "nr": a("n_r"), "nrr": a("n_rr"), "k_fwd": a("thrust_fwd_n"),
            "k_rev": a("thrust_rev_n"), "arm": a("thruster_arm_m"), "motor_tau": a("motor_tau_s"),
            "skeg_y": a("skeg_lift_n_s2pm2"), "skeg_x": a("skeg_x_m"),
        }
        self._pm = np.ascontiguousarray(np.stack([cols[c] for c in _COLUMNS], axis=1))
        for j, c in enumerate(_COLUMNS):
            setattr(self, c, self._pm[:, j])        # read-only views by convention
        self.mass = m
        self.radius = a("hull_radius_m")
        self.eta = np.zeros((self.n, 3))
        self.nu = np.zeros((self.n, 3))
        self.prop = np.zeros((self.n, 2))
        self._no_external = np.zeros((self.n, 3))

    # --- state ---------------------------------------------------------------
    def place(self, i, x_m, y_m, yaw_rad):
        """Put boat ``i`` at rest at a pose."""
        self.eta[i] = (x_m, y_m, yaw_rad)
        self.nu[i] = 0.0
        self.prop[i] = 0.0

    def thrust_n(self, prop=None):
        """(n, 2) thrust in newtons of each propeller at normalised speed ``prop``."""
        p = self.prop if prop is None else prop
        k = np.where(p >= 0.0, self.k_fwd[:, None], self.k_rev[:, None])
        return k * p * np.abs(p)

    def world_velocity(self, current=None):
        """(n, 2) velocity over ground, m/s, tank frame."""
        c, s = np.cos(self.eta[:, 2]), np.sin(self.eta[:, 2])
        u, v = self.nu[:, 0], self.nu[:, 1]
        vel = np.stack([u * c - v * s, u * s + v * c], axis=1)
        if current is not None:
            vel = vel + current(self.eta[:, 0], self.eta[:, 1])
        return vel

    # --- dynamics --------------------------------------------------------------
    def _checked(self, name, value, cols):
        a = np.ascontiguousarray(value, dtype=float)
        if a.shape != (self.n, cols):
            raise ValueError(f"Hulls.step: {name} has shape {a.shape}, expected ({self.n}, {cols})")
        if not np.isfinite(a).all():
            raise ValueError(f"Hulls.step: {name} has a NaN or infinite entry")
        return a

    def step(self, dt_s, prop_cmd, external=None, current=None):
        """Advance every boat by ``dt_s`` seconds.

        ``prop_cmd`` (n, 2): the ESCs' normalised propeller commands (-1..1,
        clipped), held over the step. ``external`` (n, 3): extra body-frame
        force X N, Y N and moment N m (disturbances, contact), held over the
        step. ``current(x, y) -> (n, 2)`` m/s: the water's velocity, tank frame.
        """
        dt_s = float(dt_s)
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"Hulls.step: dt_s = {dt_s} s must be > 0")
        cmd = self._checked("prop_cmd", prop_cmd, 2)
        ext = self._no_external if external is None else self._checked("external", external, 3)
        if current is None:
            _step_compiled(self.eta, self.nu, self.prop, self._pm, cmd, ext, dt_s,
                           _current.NONE, np.zeros(3))
        elif isinstance(current, _current._Field):
            _step_compiled(self.eta, self.nu, self.prop, self._pm, cmd, ext, dt_s,
                           current.kind, current.params)
        else:
            self._step_callable(dt_s, cmd, ext, current)

    def advance(self, dt_s, cmd, ext, kind, cp):
        """The compiled step without argument checks (for :mod:`hil_tests.physics`)."""
        _step_compiled(self.eta, self.nu, self.prop, self._pm, cmd, ext, dt_s, kind, cp)

    def _step_callable(self, dt_s, cmd, ext, current):
        tau = np.empty((3, self.n, 3))
        p1 = np.empty((self.n, 2))
        _forces_all(self._pm, self.prop, cmd, ext, dt_s, tau, p1)

        def rates(eta, nu, stage):
            vc = np.ascontiguousarray(current(eta[:, 0], eta[:, 1]), dtype=float).reshape(self.n, 2)
            de, dn = np.empty((self.n, 3)), np.empty((self.n, 3))
            _rates_all(self._pm, eta, nu, tau[stage], vc, de, dn)
            return de, dn

        eta, nu = self.eta.copy(), self.nu.copy()
        k1e, k1n = rates(eta, nu, 0)
        k2e, k2n = rates(eta + 0.5 * dt_s * k1e, nu + 0.5 * dt_s * k1n, 1)
        k3e, k3n = rates(eta + 0.5 * dt_s * k2e, nu + 0.5 * dt_s * k2n, 1)
        k4e, k4n = rates(eta + dt_s * k3e, nu + dt_s * k3n, 2)
        self.eta[:] = eta + dt_s / 6.0 * (k1e + 2 * k2e + 2 * k3e + k4e)
        self.nu[:] = nu + dt_s / 6.0 * (k1n + 2 * k2n + 2 * k3n + k4n)
        self.eta[:, 2] = (self.eta[:, 2] + np.pi) % (2 * np.pi) - np.pi
        self.prop[:] = p1
