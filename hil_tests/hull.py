"""3-DOF surface-vessel dynamics (surge, sway, yaw) for a fleet, vectorised over boats.

Fossen's model in the body frame, relative to the water (``nu_r`` = surge
``u`` m/s, sway ``v`` m/s, yaw rate ``r`` rad/s), with rigid-body plus added
mass on the diagonal and the matching Coriolis/centripetal terms::

    m11 du/dt = m22 v r + X_u u + X_uu |u| u + tau_X
    m22 dv/dt = -m11 u r + Y_v v + Y_vv |v| v + tau_Y
    m33 dr/dt = -(m22 - m11) u v + N_r r + N_rr |r| r + tau_N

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
band, saturation, lost signal) is :mod:`hil_tests.esc`.

Integration: classical RK4 at ``dt_s`` (10 ms by default), which is exact
enough for time constants of 0.1 s and up; the motor lag is integrated in
closed form within the step.
"""

from __future__ import annotations

import numpy as np

from .hull_params import HullParams


class Hulls:
    """State and parameters of ``n`` boats; every array has one entry per boat.

    State: ``eta`` (n, 3) = x m, y m, yaw rad; ``nu`` (n, 3) = u, v m/s
    (relative to the water), r rad/s; ``prop`` (n, 2) = left, right
    normalised propeller speed.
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
        self.m11 = m - a("x_udot_kg")
        self.m22 = m - a("y_vdot_kg")
        self.m33 = iz - a("n_rdot_kgm2")
        self.xu, self.xuu = a("x_u"), a("x_uu")
        self.yv, self.yvv = a("y_v"), a("y_vv")
        self.nr, self.nrr = a("n_r"), a("n_rr")
        self.k_fwd, self.k_rev = a("thrust_fwd_n"), a("thrust_rev_n")
        self.arm = a("thruster_arm_m")
        self.motor_tau = a("motor_tau_s")
        self.radius = a("hull_radius_m")
        self.eta = np.zeros((self.n, 3))
        self.nu = np.zeros((self.n, 3))
        self.prop = np.zeros((self.n, 2))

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
    def _deriv(self, eta, nu, tau, current):
        u, v, r = nu[:, 0], nu[:, 1], nu[:, 2]
        du = (self.m22 * v * r + self.xu * u + self.xuu * np.abs(u) * u + tau[:, 0]) / self.m11
        dv = (-self.m11 * u * r + self.yv * v + self.yvv * np.abs(v) * v + tau[:, 1]) / self.m22
        dr = (-(self.m22 - self.m11) * u * v + self.nr * r + self.nrr * np.abs(r) * r
              + tau[:, 2]) / self.m33
        c, s = np.cos(eta[:, 2]), np.sin(eta[:, 2])
        dx = u * c - v * s
        dy = u * s + v * c
        if current is not None:
            vc = current(eta[:, 0], eta[:, 1])
            dx = dx + vc[:, 0]
            dy = dy + vc[:, 1]
        return np.stack([dx, dy, r], axis=1), np.stack([du, dv, dr], axis=1)

    def step(self, dt_s, prop_cmd, external=None, current=None):
        """Advance every boat by ``dt_s`` seconds.

        ``prop_cmd`` (n, 2): the ESCs' normalised propeller commands (-1..1),
        held over the step. ``external`` (n, 3): extra body-frame force X N,
        Y N and moment N m (disturbances, contact), held over the step.
        ``current(x, y) -> (n, 2)`` m/s: the water's velocity, tank frame.
        """
        prop_cmd = np.clip(np.asarray(prop_cmd, dtype=float).reshape(self.n, 2), -1.0, 1.0)
        # first-order motor lag, exact over the step; thrust from the step's mean speed
        decay = np.exp(-dt_s / self.motor_tau)[:, None]
        p0 = self.prop
        p1 = prop_cmd + (p0 - prop_cmd) * decay
        thrust = self.thrust_n(0.5 * (p0 + p1))
        tau = np.zeros((self.n, 3))
        tau[:, 0] = thrust[:, 0] + thrust[:, 1]
        tau[:, 2] = self.arm * (thrust[:, 1] - thrust[:, 0])
        if external is not None:
            tau = tau + external
        eta, nu = self.eta, self.nu
        k1e, k1n = self._deriv(eta, nu, tau, current)
        k2e, k2n = self._deriv(eta + 0.5 * dt_s * k1e, nu + 0.5 * dt_s * k1n, tau, current)
        k3e, k3n = self._deriv(eta + 0.5 * dt_s * k2e, nu + 0.5 * dt_s * k2n, tau, current)
        k4e, k4n = self._deriv(eta + dt_s * k3e, nu + dt_s * k3n, tau, current)
        self.eta = eta + dt_s / 6.0 * (k1e + 2 * k2e + 2 * k3e + k4e)
        self.nu = nu + dt_s / 6.0 * (k1n + 2 * k2n + 2 * k3n + k4n)
        self.eta[:, 2] = (self.eta[:, 2] + np.pi) % (2 * np.pi) - np.pi
        self.prop = p1
