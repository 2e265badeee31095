"""Fit of the hull: surge by equation error, then everything by output error.

1. Surge, equation error. Once u, v, r and their derivatives are estimated
   (:mod:`.kinematics`) and the propeller speeds replayed
   (:mod:`.propulsion`), the surge balance divided by m11 is linear::

       du/dt = a1 v r + a2 u + a3 |u|u + a4 F+ + a5 F-
               a = (m22/m11, X_u/m11, X_uu/m11, k_fwd/m11, k_rev/m11)

   solved by instrumental variables (regressors from one frame set,
   instruments from the other), the motor lag ``tau`` on a log grid
   (``TAU_GRID_S``, refined by a parabola) minimising the surge residual
   alone. This is exact to a fraction of a per cent (R^2 0.9999).

2. Sway and yaw do not work this way on the skegged hull: the sway
   acceleration is the small difference of the Coriolis ``-m11 u r`` and the
   skeg's ``Y_s x_s |u| r`` (0.44 and 0.37 of ``u r / m22`` nominally) and
   sway speeds are a few mm/s, so taking m22/m11 from surge (0.6 % off even
   without noise) leaves sway R^2 0.05, and the yaw balance and the lag
   inherit it. Instead :mod:`.refine` simulates the hull over 4 s windows
   from the surge fit and the nominal hull's ratios for the rest, and fits
   all 14 parameters (forces in units of k_fwd) and each window's initial
   state to the poses.

Standard errors: the output-error fit's cluster-robust covariance (windows
as clusters), pushed through :mod:`.report`'s formulas by ``replicas``
Gaussian draws of p (``boot``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil_tests.hull import Hulls
from hil_tests.hull_params import NOMINAL

from . import kinematics, propulsion, refine
from .runs import RunError

SURGE = ("m22/m11", "X_u/m11", "X_uu/m11", "k_fwd/m11", "k_rev/m11")
PARAMS = refine.PARAMS
TAU_GRID_S = np.geomspace(0.01, 1.5, 61)
MIN_DURATION_S = 20.0
MIN_FRACTION = 0.02     # of the rows that must show a kind of excitation
SAME_CORR = 0.999       # regressors this correlated cannot be told apart


@dataclass
class Fit:
    values: np.ndarray          # (14,) order refine.PARAMS, forces in units of k_fwd
    boot: np.ndarray            # (replicas, 14): draws from the covariance, same units
    surge: dict                 # the equation-error surge fit: groups, tau_s, r2
    refined: refine.Refined
    rows: int
    duration_s: float
    frame_dt_s: float
    window: int


def _solve(s):
    """Instrumental-variable least squares from [Z X ya yb]'[Z X ya yb] (..., 2p+2, 2p+2).

    Z: set B's regressors, X: set A's, ya, yb: the acceleration from set A, set B.
    theta = (Z'X)^-1 Z'ya. Returns theta, the residual sum of squares of
    ya - X theta, and the cross product (ya - X theta).(yb - Z theta), whose
    noise parts are independent: its mean is the model error alone, which is
    what the motor lag is chosen to minimise.
    """
    p = (s.shape[-1] - 2) // 2
    a, b = 2 * p, 2 * p + 1
    zx, zya, zyb = s[..., :p, p:a], s[..., :p, a], s[..., :p, b]
    xx, xya, xyb = s[..., p:a, p:a], s[..., p:a, a], s[..., p:a, b]
    theta = np.linalg.solve(zx, zya[..., None])[..., 0]
    quad = lambda m: np.einsum("...i,...ij,...j->...", theta, m, theta)  # noqa: E731
    rss = s[..., a, a] - 2 * np.sum(theta * xya, axis=-1) + quad(xx)
    cross = s[..., a, b] - np.sum(theta * (xyb + zya), axis=-1) + quad(zx)
    return theta, rss, cross


def _surge_regressors(b):
    return np.stack([b.v * b.r, b.u, np.abs(b.u) * b.u], axis=1)


def _excitation(path, body, surge, prop_rows):
    n = body.u.size
    frac = lambda mask: float(np.count_nonzero(mask)) / max(n, 1)  # noqa: E731
    nl, nr = prop_rows[:, 0], prop_rows[:, 1]
    checks = [
        (frac((nl > 0.2) | (nr > 0.2)), "thrust_fwd_n: the propellers never ran forward (n > 0.2)"),
        (frac((nl < -0.2) | (nr < -0.2)), "thrust_rev_n: the propellers never ran in reverse (n < -0.2); "
         "drive backwards in the run"),
        (frac(np.abs(nr - nl) > 0.2), "thruster_arm_m, n_r, n_rr: never any differential thrust; "
         "turn both ways in the run"),
        (frac((np.abs(body.u) > 0.05) & (np.abs(body.r) > 0.1)),
         "y_vdot_kg, y_v, y_vv, n_rdot_kgm2, skeg: never turning while moving (|u| > 0.05 m/s and "
         "|r| > 0.1 rad/s), so sway, the skeg and the Munk moment are not excited"),
    ]
    for f, why in checks:
        if f < MIN_FRACTION:
            raise RunError(f"{path}: too little excitation: {why} ({100 * f:.1f} % of the samples)")
    sd = np.sqrt(np.mean(surge * surge, axis=0))
    corr = (surge.T @ surge) / n / np.outer(sd, sd)
    if abs(corr[1, 2]) > SAME_CORR:
        raise RunError(f"{path}: too little excitation: x_u and x_uu cannot be told apart (the linear "
                       f"and quadratic surge drag correlate {corr[1, 2]:.4f}): run at several speeds")


class _Surge:
    """The surge balance at any motor lag."""

    def __init__(self, run, window_s, start_armed, time_offset_s):
        path = run.source
        m = kinematics.motion(run.pose_t_s, run.x_m, run.y_m, run.yaw_rad, run.valid, window_s)
        if m is None:
            raise RunError(f"{path}: no tracked poses of boat {run.boat}")
        motor_t = run.motor_t_s - time_offset_s
        if motor_t.size == 0:
            raise RunError(f"{path}: no motor commands for boat {run.boat}")
        self.t_min_s = float(motor_t[0]) + 0.5
        keep = (m.t_s >= self.t_min_s)
        dur = float(np.count_nonzero(keep)) * m.frame_dt_s
        if dur < MIN_DURATION_S:
            raise RunError(f"{path}: too short: {dur:.1f} s of tracked poses with thrust logged "
                           f"(need >= {MIN_DURATION_S:g} s, and segments longer than {2 * window_s:g} s)")
        span = np.hypot(np.ptp(run.x_m[run.valid]), np.ptp(run.y_m[run.valid]))
        if span < 0.05:
            raise RunError(f"{path}: too little excitation: the boat moved {1000 * span:.0f} mm in all")
        self.path, self.m, self.keep = path, m, keep
        self.kernel = kinematics.accel_kernel(m.kernels, m.frame_dt_s)
        t0 = min(float(motor_t[0]), float(m.frame_t_s[0][0]))
        t1 = float(max(ft[-1] for ft in m.frame_t_s))
        self.grid_t, self.cmd = propulsion.esc_commands(motor_t, run.pulse_us, t0, t1, start_armed)
        self.xa, self.xb = _surge_regressors(m.a)[keep], _surge_regressors(m.b)[keep]
        self.du, self.du_b = m.a.du[keep], m.b.du[keep]
        self.rows, self.duration_s = int(np.count_nonzero(keep)), dur
        t = m.t_s[keep]
        prop_rows = np.stack([np.interp(t, self.grid_t, c) for c in self.cmd.T], axis=1)
        _excitation(path, m.a, self.xa, prop_rows)

    def sums(self, tau):
        prop = propulsion.propeller(self.cmd, tau)
        f = propulsion.thrust_columns(self.grid_t, prop, self.m, self.kernel)[self.keep]
        z = np.column_stack([self.xb, f[:, :2], self.xa, f[:, :2], self.du, self.du_b])
        return z.T @ z

    def lag(self):
        """(tau_s, groups, R^2): the lag minimising the surge cross residual, parabola-refined."""
        sums = np.array([self.sums(tau) for tau in TAU_GRID_S])
        _, _, cross = _solve(sums)
        j = int(np.argmin(cross))
        lg = np.log(TAU_GRID_S)
        if j in (0, len(lg) - 1):
            raise RunError(f"{self.path}: motor_tau_s: the fit is best at the edge of "
                           f"{TAU_GRID_S[0]:g}..{TAU_GRID_S[-1]:g} s: no clear thrust steps in the run, "
                           "or the thrust log's clock is offset from the poses' (--time-offset)")
        y0, y1, y2 = cross[j - 1:j + 2]
        den = y0 - 2 * y1 + y2
        off = 0.5 * (y0 - y2) / den if den > 0 else 0.0
        tau = float(np.exp(lg[j] + float(np.clip(off, -1, 1)) * (lg[j + 1] - lg[j])))
        s = self.sums(tau)
        theta, rss, _ = _solve(s)
        return tau, theta, float(1 - rss / s[-2, -2])


def _start(theta, tau, base=NOMINAL):
    """Starting hull (forces in units of k_fwd): surge from its fit, the rest the base hull's ratios."""
    h = Hulls(base, 1)
    k = base.thrust_fwd_n
    nom = {"m11": h.m11[0] / k, "m22": h.m22[0] / k, "m33": h.m33[0] / k, "x_u": base.x_u / k,
           "x_uu": base.x_uu / k, "y_v": base.y_v / k, "y_vv": base.y_vv / k, "n_r": base.n_r / k,
           "n_rr": base.n_rr / k, "k_rev": base.thrust_rev_n / k, "arm": base.thruster_arm_m,
           "motor_tau_s": base.motor_tau_s, "y_s": base.skeg_lift_n_s2pm2 / k, "x_s": base.skeg_x_m}
    m11 = 1.0 / theta[3]
    out = {name: v * m11 / nom["m11"] for name, v in nom.items()}
    for name in ("arm", "x_s"):
        out[name] = nom[name]
    fitted = {"m11": m11, "x_u": theta[1] * m11, "x_uu": theta[2] * m11, "k_rev": theta[4] * m11,
              "motor_tau_s": tau}
    for name, v in fitted.items():
        if math.isfinite(v) and v * refine.SIGNS[PARAMS.index(name)] > 0:
            out[name] = v
    return np.array([out[name] for name in PARAMS])


def fit_run(run, rng, window_s=0.4, replicas=200, start_armed=True, time_offset_s=0.0, arm_m=None):
    """Fit the hull of one boat's run (a :class:`runs.Run`); ``arm_m`` (measured, m) is held, not fitted."""
    try:
        return _fit(run, rng, window_s, replicas, start_armed, time_offset_s, arm_m)
    except np.linalg.LinAlgError:
        raise RunError(f"{run.source}: too little excitation: the force balances are singular "
                       "(a regressor never varies); drive forward and back, turn both ways") from None


def _fit(run, rng, window_s, replicas, start_armed, time_offset_s, arm_m):
    su = _Surge(run, window_s, start_armed, time_offset_s)
    tau, theta, r2 = su.lag()
    start = _start(theta, tau)
    fixed = {} if arm_m is None else {"arm": float(arm_m)}
    win = refine.Windows(run, su.grid_t, su.cmd, su.t_min_s)
    if win.n < 3:
        raise RunError(f"{su.path}: too short: {win.n} windows of >= {refine.MIN_WINDOW_S:g} s of "
                       "evenly tracked poses for the output-error fit")
    res = refine.refine(win, start, fixed)
    if not np.all(np.isfinite(res.cov)):
        raise RunError(f"{su.path}: too little excitation: the output-error fit is singular")
    w, vec = np.linalg.eigh(0.5 * (res.cov + res.cov.T))
    root = vec * np.sqrt(np.clip(w, 0.0, None))
    draws = res.values + rng.standard_normal((replicas, len(PARAMS))) @ root.T
    surge = {"groups": dict(zip(SURGE, map(float, theta))), "tau_s": tau, "r2": r2}
    return Fit(res.values, draws, surge, res, su.rows, su.duration_s,
               su.m.frame_dt_s, 2 * su.m.half + 1)
