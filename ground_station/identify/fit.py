"""Least squares for the hull's force balances, motor lag by profile, block bootstrap.

Once u, v, r and their derivatives are estimated (:mod:`.kinematics`) and the
propeller speeds replayed (:mod:`.propulsion`), each of the three equations
of :mod:`hil_tests.hull`, divided by its mass, is linear in its groups::

    du/dt = a1 v r + a2 u + a3 |u|u + a4 F+ + a5 F-
            a = (m22/m11, X_u/m11, X_uu/m11, k_fwd/m11, k_rev/m11)
    dv/dt + u r / a1 = b1 v + b2 |v|v + b3 |u|v + b4 |u|r
            b = (Y_v/m22, Y_vv/m22, Y_s/m22, Y_s x_s/m22)
    dr/dt = c1 zeta + c2 r + c3 |r|r + c4 Q+ + c5 Q-
            zeta = (1/a1 - 1) u v + b4 |u|v + (b4^2/b3) |u|r
            c = (m22/m33, N_r/m33, N_rr/m33, arm k_fwd/m33, arm k_rev/m33)

with the skeg's lift ``Y_s |u| (v + x_s r)`` in sway and ``x_s`` times it in
yaw. The sway equation takes its Coriolis term -m11 u r / m22 from the
surge's a1, and the yaw equation its Munk and skeg moments, all proportional
to m22/m33, from a1 and b: while the boat moves forward, ``u r`` and
``|u| r`` (and ``u v`` and ``|u| v``) are the same signal, so a free
coefficient each could not be told apart. The fit is sequential, surge,
then sway, then yaw, on the same rows and blocks.

These 14 groups are what poses and thrust commands determine: every force
in the model can be multiplied by one constant without changing the motion.
The motor lag ``tau`` enters F and Q; it is chosen on a log grid
(``TAU_GRID_S``, refined by a parabola) to minimise the surge and yaw
residuals (each divided by its acceleration's mean square), with the groups
solved in closed form at each ``tau``.

Uncertainty: the rows are correlated over the filter window and, through the
dynamics, over seconds, so the formula covariance of ordinary least squares
is too optimistic. Rows are cut into ``BLOCK_S`` blocks in time and the
whole fit (``tau`` included) is redone on ``replicas`` block-bootstrap
resamples; every standard error is the spread of those refits. The normal
equations of each block are summed once per grid ``tau``, so a refit costs a
weighted sum and a few 5x5 solves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kinematics, propulsion
from .runs import RunError

SURGE = ("m22/m11", "X_u/m11", "X_uu/m11", "k_fwd/m11", "k_rev/m11")
SWAY = ("Y_v/m22", "Y_vv/m22", "Y_s/m22", "Y_s*x_s/m22")
YAW = ("m22/m33", "N_r/m33", "N_rr/m33", "arm*k_fwd/m33", "arm*k_rev/m33")
GROUPS = SURGE + SWAY + YAW
TAU_GRID_S = np.geomspace(0.01, 1.5, 61)
BLOCK_S = 2.0
MIN_DURATION_S = 20.0
MIN_FRACTION = 0.02     # of the rows that must show a kind of excitation
SAME_CORR = 0.999       # regressors this correlated cannot be told apart


@dataclass
class Fit:
    groups: np.ndarray          # (14,) point estimate, order GROUPS
    tau_s: float
    boot: np.ndarray            # (replicas, 15): groups and tau of each refit
    r2: dict                    # fraction of each acceleration's mean square explained
    rows: int
    duration_s: float
    frame_dt_s: float
    window: int
    blocks: int


def _regressors(b):
    """Velocity regressors of the three balances from one frame set (kinematics.Body)."""
    surge = np.stack([b.v * b.r, b.u, np.abs(b.u) * b.u], axis=1)
    au = np.abs(b.u)
    sway = np.stack([b.u * b.r, b.v, np.abs(b.v) * b.v, au * b.v, au * b.r], axis=1)
    yaw = np.stack([b.u * b.v, au * b.v, au * b.r, b.r, np.abs(b.r) * b.r], axis=1)
    return surge, sway, yaw


def _block_sums(z, starts):
    """(K, c, c): z'z of each block of rows (blocks start at ``starts``)."""
    ends = np.r_[starts[1:], z.shape[0]]
    return np.array([z[a:b].T @ z[a:b] for a, b in zip(starts, ends)])


def _solve(s):
    """Instrumental-variable least squares from summed [Z X ya yb]'[Z X ya yb] (..., 2p+2, 2p+2).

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


def _sway_transform(a1):
    """(..., 12, 10): moves -u r / a1 of the sway balance to the known side."""
    beta = -1.0 / np.asarray(a1, dtype=float)
    t = np.zeros(beta.shape + (12, 10))
    for i in range(4):
        t[..., 1 + i, i] = 1.0
        t[..., 6 + i, 4 + i] = 1.0
    t[..., 10, 8], t[..., 5, 8] = 1.0, 0.0
    t[..., 11, 9], t[..., 0, 9] = 1.0, -beta
    return t


def _yaw_transform(a1, b):
    """(..., 16, 12): the Munk and skeg moments folded into one regressor zeta."""
    w = np.stack([1.0 / a1 - 1.0, b[..., 3], b[..., 3] ** 2 / b[..., 2]], axis=-1)
    t = np.zeros(np.shape(a1) + (16, 12))
    for full, red in ((0, 0), (7, 5)):
        t[..., full:full + 3, red] = w
        for i in range(4):
            t[..., full + 3 + i, red + 1 + i] = 1.0
    t[..., 14, 10] = t[..., 15, 11] = 1.0
    return t


def _reduce(s, t):
    return np.einsum("...ia,...ij,...jb->...ab", t, s, t)


def _chain(ss, sw, sy):
    """Surge, then sway, then yaw from summed normal equations (any leading batch shape).

    Returns (14 groups, surge cross residual, yaw cross residual, R^2 parts)."""
    th_s, rss_s, cr_s = _solve(ss)
    a1 = th_s[..., 0]
    sw_r = _reduce(np.broadcast_to(sw, a1.shape + sw.shape[-2:]), _sway_transform(a1))
    th_w, rss_w, _ = _solve(sw_r)
    sy_r = _reduce(sy, _yaw_transform(a1, th_w))
    th_y, rss_y, cr_y = _solve(sy_r)
    r2 = (1 - rss_s / ss[..., -2, -2], 1 - rss_w / sw_r[..., -2, -2], 1 - rss_y / sy_r[..., -2, -2])
    return np.concatenate([th_s, th_w, th_y], axis=-1), cr_s, cr_y, r2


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
         "y_vdot_kg, y_v, y_vv, n_rdot_kgm2: never turning while moving (|u| > 0.05 m/s and "
         "|r| > 0.1 rad/s), so sway and the Munk moment are not excited"),
    ]
    for f, why in checks:
        if f < MIN_FRACTION:
            raise RunError(f"{path}: too little excitation: {why} ({100 * f:.1f} % of the samples)")
    sd = np.sqrt(np.mean(surge * surge, axis=0))
    corr = (surge.T @ surge) / n / np.outer(sd, sd)
    if abs(corr[1, 2]) > SAME_CORR:
        raise RunError(f"{path}: too little excitation: x_u and x_uu cannot be told apart (the linear "
                       f"and quadratic surge drag correlate {corr[1, 2]:.4f}): run at several speeds")


class _Problem:
    """Everything the fit needs at any ``tau`` and any block weights."""

    def __init__(self, run, window_s, start_armed, time_offset_s):
        path = run.source
        m = kinematics.motion(run.pose_t_s, run.x_m, run.y_m, run.yaw_rad, run.valid, window_s)
        if m is None:
            raise RunError(f"{path}: no tracked poses of boat {run.boat}")
        motor_t = run.motor_t_s - time_offset_s
        if motor_t.size == 0:
            raise RunError(f"{path}: no motor commands for boat {run.boat}")
        keep = (m.t_s >= motor_t[0] + 0.5)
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
        xa = [x[keep] for x in _regressors(m.a)]
        xb = [x[keep] for x in _regressors(m.b)]
        self.surge, self.yaw = (xb[0], xa[0]), (xb[2], xa[2])   # (instruments, regressors)
        self.du, self.dr = m.a.du[keep], m.a.dr[keep]
        self.du_b, self.dr_b = m.b.du[keep], m.b.dr[keep]
        sway = np.column_stack([xb[1], xa[1], m.a.dv[keep], m.b.dv[keep]])
        t = m.t_s[keep]
        block = np.floor((t - t[0]) / BLOCK_S).astype(int)
        self.starts = np.flatnonzero(np.r_[True, np.diff(block) != 0])
        self.rows, self.duration_s = t.size, dur
        self.sway_s = _block_sums(sway, self.starts)
        self.norm_u, self.norm_r = float(np.mean(self.du ** 2)), float(np.mean(self.dr ** 2))
        prop_rows = np.stack([np.interp(t, self.grid_t, c) for c in self.cmd.T], axis=1)
        _excitation(path, m.a, xa[0], prop_rows)
        self.surge_s, self.yaw_s = [], []
        for tau in TAU_GRID_S:
            zs, zy = self._z(tau)
            self.surge_s.append(_block_sums(zs, self.starts))
            self.yaw_s.append(_block_sums(zy, self.starts))
        self.surge_s, self.yaw_s = np.array(self.surge_s), np.array(self.yaw_s)   # (J, K, 6, 6)

    def _z(self, tau):
        prop = propulsion.propeller(self.cmd, tau)
        f = propulsion.thrust_columns(self.grid_t, prop, self.m, self.kernel)[self.keep]
        zs = np.column_stack([self.surge[0], f[:, :2], self.surge[1], f[:, :2], self.du, self.du_b])
        zy = np.column_stack([self.yaw[0], f[:, 2:], self.yaw[1], f[:, 2:], self.dr, self.dr_b])
        return zs, zy

    def estimate(self, w):
        """(14 groups, tau, grid index) for block weights ``w`` (K,)."""
        ss = np.einsum("k,jkab->jab", w, self.surge_s)
        sy = np.einsum("k,jkab->jab", w, self.yaw_s)
        sw = np.einsum("k,kab->ab", w, self.sway_s)
        n = float(w @ np.diff(np.r_[self.starts, self.rows]))
        _, rs, ry, _ = _chain(ss, sw, sy)
        obj = (rs / self.norm_u + ry / self.norm_r) / n
        j = int(np.argmin(obj))
        lg = np.log(TAU_GRID_S)
        if 0 < j < len(lg) - 1:
            y0, y1, y2 = obj[j - 1:j + 2]
            den = y0 - 2 * y1 + y2
            off = 0.5 * (y0 - y2) / den if den > 0 else 0.0
            x = lg[j] + float(np.clip(off, -1, 1)) * (lg[j + 1] - lg[j])
        else:
            x = lg[j]
        k = int(np.clip(np.searchsorted(lg, x) - 1, 0, len(lg) - 2))
        f = (x - lg[k]) / (lg[k + 1] - lg[k])
        groups = _chain((1 - f) * ss[k] + f * ss[k + 1], sw, (1 - f) * sy[k] + f * sy[k + 1])[0]
        return groups, float(np.exp(x)), j

    def exact(self, tau):
        zs, zy = self._z(tau)
        groups, _, _, r2 = _chain(zs.T @ zs, self.sway_s.sum(axis=0), zy.T @ zy)
        return groups, {k: float(v) for k, v in zip(("surge", "sway", "yaw"), r2)}


def fit_run(run, rng, window_s=0.4, replicas=200, start_armed=True, time_offset_s=0.0):
    """Fit the 14 groups and the motor lag of one boat's run (a :class:`runs.Run`)."""
    try:
        return _fit(run, rng, window_s, replicas, start_armed, time_offset_s)
    except np.linalg.LinAlgError:
        raise RunError(f"{run.source}: too little excitation: the force balances are singular "
                       "(a regressor never varies); drive forward and back, turn both ways") from None


def _fit(run, rng, window_s, replicas, start_armed, time_offset_s):
    pb = _Problem(run, window_s, start_armed, time_offset_s)
    k = pb.starts.size
    _, tau, j = pb.estimate(np.ones(k))
    if j in (0, len(TAU_GRID_S) - 1):
        raise RunError(f"{pb.path}: motor_tau_s: the fit is best at the edge of "
                       f"{TAU_GRID_S[0]:g}..{TAU_GRID_S[-1]:g} s: no clear thrust steps in the run, "
                       "or the thrust log's clock is offset from the poses' (--time-offset)")
    groups, r2 = pb.exact(tau)
    boot = np.empty((replicas, len(GROUPS) + 1))
    for b in range(replicas):
        w = np.bincount(rng.integers(0, k, size=k), minlength=k).astype(float)
        g, t, _ = pb.estimate(w)
        boot[b, :-1], boot[b, -1] = g, t
    return Fit(groups, tau, boot, r2, pb.rows, pb.duration_s, pb.m.frame_dt_s, 2 * pb.m.half + 1, k)
