"""Output-error fit: the hull simulated over short windows of the run, fitted to the poses.

The equation-error fit (:mod:`.fit`) regresses accelerations on velocities.
It is exact for surge, but with the skeg the sway acceleration is a small
difference of large terms (the Coriolis ``-m11 u r`` and the skeg's
``Y_s x_s |u| r``, 0.44 and 0.37 of ``u r / m22`` on the nominal hull) and
sway speeds are a few mm/s: a fraction of a per cent error in any one
coefficient leaves nothing of the sway balance (R^2 0.05 without noise).
Here the model itself is integrated, as :class:`hil_tests.hull.Hulls` does,
from each window's start, driven by the replayed ESC commands, and every
parameter plus each window's initial state is chosen to match the measured
poses (``scipy.optimize.least_squares``). Only the poses carry noise, so
there is no errors-in-variables bias, and the sway/yaw coupling is used as
the motion shows it, not through differentiated velocities.

Units: forces in multiples of ``k_fwd`` (one propeller's thrust at full
command, the one scale poses cannot give, :mod:`.report`). Parameters are
fitted relative to the start, ``p = p0 q`` (scales them alike; not ``log |p|``,
which cannot come back from a weak damping driven towards zero early on),
each ``q`` changing by at most ``MAX_STEP`` per iteration.

Windows: ``WINDOW_S`` of evenly tracked frames (a lost body ends one); the
initial pose and velocity of each are free (6 per window), started from a
cubic fitted to the frames around the start; the propeller speeds start
from the replayed lag. Residuals at every ``EVERY``-th frame: x, y over the
mocap's position noise, yaw over its yaw noise (both estimated from the
third differences of the poses).

Uncertainty: the cluster-robust (sandwich) covariance with the windows as
clusters, so model error correlated over a window is not mistaken for
information.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil_tests import current as _current
from hil_tests.hull import Hulls
from hil_tests.hull_params import NOMINAL

from . import kinematics, propulsion

# fitted in this order; every force in units of k_fwd; the sign each has
PARAMS = ("m11", "m22", "m33", "x_u", "x_uu", "y_v", "y_vv", "n_r", "n_rr", "k_rev", "arm",
          "motor_tau_s", "y_s", "x_s")
SIGNS = np.array([1, 1, 1, -1, -1, -1, -1, -1, -1, 1, 1, 1, -1, -1], dtype=float)
_PM_COLUMN = (0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 11, 12, 13, 14)   # hil_tests.hull._COLUMNS; 9 = k_fwd
WINDOW_S = 4.0
MIN_WINDOW_S = 1.0
START_HALF_S = 0.2      # cubic for the initial state: frames within this of the start
EVERY = 3               # residual at every 3rd frame
STEP_S = propulsion.GRID_S
REL_STEP = 1e-5         # finite-difference steps: relative in p, then metres / radians, m/s / rad/s
STATE_STEP = 1e-6
REL_TOL = 1e-5         # converged: two iterations in a row each gain less than this of the cost
MAX_STEP = 0.5         # largest relative change of any p in one iteration (a trust region)


@dataclass
class Refined:
    values: np.ndarray      # (14,) p at the optimum, order PARAMS, forces per k_fwd
    cov: np.ndarray         # (14, 14) cluster-robust covariance of p
    free: np.ndarray        # (14,) bool: fitted (False: held, e.g. a measured arm)
    rms: tuple              # (position m, yaw rad) rms residual
    noise: tuple            # (position m, yaw rad) mocap noise estimated from the poses
    windows: int
    nfev: int


def _noise(sig):
    d3 = np.diff(sig, 3)
    d3 = d3[np.isfinite(d3)]
    return float(np.median(np.abs(d3)) / 0.6745 / math.sqrt(20.0)) if d3.size else 0.0


class Windows:
    """The run cut into windows with their measured poses and starting guesses."""

    def __init__(self, run, grid_t, cmd, t_min_s):
        t, ok = run.pose_t_s, run.valid
        segs, frame_dt = kinematics.segments(t, ok)
        h = max(4, int(round(START_HALF_S / frame_dt)))
        self.grid_t, self.cmd = grid_t, cmd
        g0s, starts, meas, kidx = [], [], [], []
        for a, b in segs:
            s = a + h
            while s + h < b and t[b - 1] - t[s] >= MIN_WINDOW_S:
                if t[s] < t_min_s:
                    s += 1
                    continue
                e = int(np.searchsorted(t, t[s] + WINDOW_S, side="right")) - 1
                e = min(e, b - 1)
                g0 = int(np.floor((t[s] - grid_t[0]) / STEP_S + 1e-9))
                tg = grid_t[0] + g0 * STEP_S
                sl = slice(s - h, s + h + 1)
                tt = t[sl] - tg
                st = []
                for sig in (run.x_m[sl], run.y_m[sl], np.unwrap(run.yaw_rad[sl])):
                    c = np.polynomial.polynomial.polyfit(tt, sig, 3)
                    st.append((c[0], c[1]))
                (x0, xd), (y0, yd), (p0, pd) = st
                cs, sn = math.cos(p0), math.sin(p0)
                starts.append((x0, y0, p0, cs * xd + sn * yd, -sn * xd + cs * yd, pd))
                fr = np.arange(s + 1, e + 1, EVERY)
                pos = (t[fr] - tg) / STEP_S
                kidx.append(pos)
                meas.append(np.stack([run.x_m[fr], run.y_m[fr], run.yaw_rad[fr]], axis=1))
                g0s.append(g0)
                s = e
        self.n = len(g0s)
        self.g0 = np.array(g0s, dtype=int)
        self.start = np.array(starts, dtype=float).reshape(-1, 6)
        self.owner = np.concatenate([np.full(len(k), w) for w, k in enumerate(kidx)]) if kidx else np.zeros(0, int)
        pos = np.concatenate(kidx) if kidx else np.zeros(0)
        self.k0 = np.floor(pos).astype(int)
        self.frac = pos - self.k0
        self.meas = np.concatenate(meas) if meas else np.zeros((0, 3))
        self.steps = int(self.k0.max()) + 2 if self.n else 0
        self.sigma = (max(_noise(run.x_m[ok]), _noise(run.y_m[ok]), 1e-6),
                      max(_noise(np.unwrap(run.yaw_rad[ok])), 1e-5))
        self.duration_s = float(sum(len(k) for k in kidx) * EVERY * frame_dt)

    def simulate(self, values, states):
        """Poses at the residual frames for S parameter sets: values (S, 14), states (S, n, 6) -> (S, rows, 3)."""
        sets, n = values.shape[0], self.n
        hull = Hulls(NOMINAL, sets * n)
        pm = hull._pm                      # the compiled step's parameter matrix (hil_tests.hull)
        pm[:, 9] = 1.0
        for j, col in enumerate(_PM_COLUMN):
            pm[:, col] = np.repeat(values[:, j], n)
        hull.eta[:] = states[..., :3].reshape(-1, 3)
        hull.nu[:] = states[..., 3:].reshape(-1, 3)
        taus = values[:, PARAMS.index("motor_tau_s")]
        for tau in np.unique(taus):
            prop = propulsion.propeller(self.cmd, tau)[self.g0]
            for s in np.flatnonzero(taus == tau):
                hull.prop[s * n:(s + 1) * n] = prop
        traj = np.empty((self.steps + 1, sets * n, 3))
        traj[0] = hull.eta
        ext, cp = np.zeros((sets * n, 3)), np.zeros(3)
        last = self.cmd.shape[0] - 1
        g0 = np.tile(self.g0, sets)
        for k in range(self.steps):
            c = np.ascontiguousarray(self.cmd[np.minimum(g0 + k, last)])
            hull.advance(STEP_S, c, ext, _current.NONE, cp)
            traj[k + 1] = hull.eta
        boat = (np.arange(sets)[:, None] * n + self.owner[None, :])
        a, b = traj[self.k0[None, :], boat], traj[self.k0[None, :] + 1, boat]
        f = self.frac[None, :, None]
        out = a + f * (b - a)
        dpsi = np.angle(np.exp(1j * (b[..., 2] - a[..., 2])))
        out[..., 2] = a[..., 2] + self.frac[None, :] * dpsi
        return out

    def residuals(self, poses):
        d = poses - self.meas[None]
        d[..., 2] = np.angle(np.exp(1j * d[..., 2]))
        d[..., :2] /= self.sigma[0]
        d[..., 2] /= self.sigma[1]
        return d.reshape(poses.shape[0], -1)


def _normal(win, Jg, Jl, e):
    """Normal equations of [Jg | block-diagonal Jl] (each row's 6 local columns are its window's)."""
    nf, n = Jg.shape[1], win.n
    rows_w = np.repeat(win.owner, 3)
    size = nf + 6 * n
    H, g = np.zeros((size, size)), np.zeros(size)
    H[:nf, :nf], g[:nf] = Jg.T @ Jg, Jg.T @ e
    scores = np.zeros((n, size))
    scores[:, :nf] = np.zeros((n, nf))
    np.add.at(scores[:, :nf], rows_w, Jg * e[:, None])
    for w in range(n):
        m = rows_w == w
        jl, jg = Jl[m], Jg[m]
        sl = slice(nf + 6 * w, nf + 6 * w + 6)
        H[sl, sl] = jl.T @ jl
        H[:nf, sl] = jg.T @ jl
        H[sl, :nf] = H[:nf, sl].T
        g[sl] = jl.T @ e[m]
        scores[w, sl] = g[sl]
    return H, g, scores


def refine(win, start_values, fixed=None, max_iter=40):
    """Levenberg-Marquardt over p / p0 (free entries) and each window's initial state."""
    fixed = fixed or {}
    free = np.array([name not in fixed for name in PARAMS])
    p0 = np.asarray(start_values, dtype=float).copy()
    for name, v in fixed.items():
        p0[PARAMS.index(name)] = float(v)
    base = np.ones(len(PARAMS))
    nf, n = int(free.sum()), win.n

    def unpack(z):
        lp = base.copy()
        lp[free] = z[:nf]
        return lp, z[nf:].reshape(n, 6)

    def fun(z):
        lp, st = unpack(z)
        return win.residuals(win.simulate((p0 * lp)[None], st[None]))[0]

    def jac(z):
        """Residuals, (rows, nf) global and (rows, 6) local Jacobians by forward differences."""
        lp, st = unpack(z)
        sets_p = [lp]
        for j in np.flatnonzero(free):
            q = lp.copy()
            q[j] += REL_STEP
            sets_p.append(q)
        sets_p += [lp] * 6
        states = np.repeat(st[None], len(sets_p), axis=0)
        for i in range(6):
            states[nf + 1 + i, :, i] += STATE_STEP
        r = win.residuals(win.simulate(p0 * np.array(sets_p), states))
        return r[0], ((r[1:nf + 1] - r[0]) / REL_STEP).T, ((r[nf + 1:] - r[0]) / STATE_STEP).T

    z = np.r_[base[free], win.start.ravel()]
    lam, it, small = 1e-3, 0, 0
    e, Jg, Jl = jac(z)
    cost = float(e @ e)
    while it < max_iter and small < 2:
        it += 1
        H, g, _ = _normal(win, Jg, Jl, e)
        dH = np.diag(H).copy()
        dH[dH <= 0] = 1.0
        while True:
            try:
                dz = -np.linalg.solve(H + lam * np.diag(dH), g)
            except np.linalg.LinAlgError:
                dz = None
            if dz is not None and np.abs(dz[:nf]).max() <= MAX_STEP:
                trial = fun(z + dz)
                c = float(trial @ trial)
                if math.isfinite(c) and c <= cost:
                    break
            lam *= 4.0
            if lam > 1e12:
                dz = None
                break
        if dz is None:
            break
        small = small + 1 if cost - c < REL_TOL * cost else 0
        z, lam = z + dz, max(lam / 3.0, 1e-9)
        e, Jg, Jl = jac(z)
        cost = float(e @ e)
    lp, _ = unpack(z)
    H, g, scores = _normal(win, Jg, Jl, e)
    bread = np.linalg.pinv(H)
    meat = scores.T @ scores * (n / max(n - 1, 1))
    cov_full = bread @ meat @ bread
    cov = np.zeros((len(PARAMS), len(PARAMS)))
    idx = np.flatnonzero(free)
    cov[np.ix_(idx, idx)] = cov_full[:nf, :nf] * np.outer(p0[idx], p0[idx])
    d = e.reshape(-1, 3)
    rms = (float(np.sqrt(np.mean(d[:, :2] ** 2))) * win.sigma[0],
           float(np.sqrt(np.mean(d[:, 2] ** 2))) * win.sigma[1])
    return Refined(p0 * lp, cov, free, rms, win.sigma, n, it)
