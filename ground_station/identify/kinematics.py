"""Body-frame velocities and accelerations from sampled poses, twice over.

The poses are split into segments of uniformly spaced tracked frames (a lost
body, a dropped frame or a jump in the frame interval starts a new one); yaw
is unwrapped within a segment. Around every frame ``k`` a cubic is fitted by
least squares (Savitzky-Golay) over ``window_s`` seconds, twice, to disjoint
frames: set A uses the frames of the same parity (k, k+-2, k+-4, ...) and
set B the others (k+-1, k+-3, ...). Both give (x', y', psi', x'', y'',
psi'') at the time of frame k, from independent mocap noise. In the body
frame (no current assumed)::

    u = c x' + s y',   v = -s x' + c y',   r = psi'
    du/dt = c x'' + s y'' + r v,   dv/dt = -s x'' + c y'' - r u,   dr/dt = psi''

(c, s of the fitted heading, not the raw one). The fit's regressors and
accelerations come from set A; set B's are the instruments
(:mod:`.fit`): noise in a velocity regressor biases ordinary least squares
towards zero (errors in variables), and set B's noise is independent of
set A's. The first and last ``half`` frames of a segment are dropped.

Set A's second derivative is, exactly, a smoothing kernel ``g`` (unit sum)
applied to the sampled true second derivative: :func:`accel_kernel` returns
it, and the fit applies it to the thrust regressors so that both sides of
each force balance see the same smoothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.signal import deconvolve

POLYORDER = 3
GAP_FACTOR = 1.5      # a frame interval this many times the median starts a new segment


@dataclass
class Body:
    """Body-frame velocities and accelerations of the fit rows, (k,) arrays."""

    u: np.ndarray
    v: np.ndarray
    r: np.ndarray
    du: np.ndarray
    dv: np.ndarray
    dr: np.ndarray


@dataclass
class Motion:
    """Rows usable in the fit (segment edges dropped)."""

    t_s: np.ndarray
    a: Body                 # from the same-parity frames: regressors and accelerations
    b: Body                 # from the other frames: instruments
    segment: np.ndarray     # segment index of each row
    frame_t_s: list         # per segment, the times of all its frames (edges included)
    frame_dt_s: float
    half: int               # frames dropped at each segment edge
    kernels: dict           # (set, deriv) -> kernel over offsets -half..half


def fit_kernels(half, frame_dt_s):
    """Least-squares cubic kernels, value/slope/curvature at offset 0, for both frame sets."""
    offsets = np.arange(-half, half + 1)
    out = {}
    for name, use in (("a", offsets % 2 == 0), ("b", offsets % 2 == 1)):
        off = offsets[use].astype(float)
        pinv = np.linalg.pinv(np.vander(off, POLYORDER + 1, increasing=True))
        for d in range(3):
            k = np.zeros(offsets.size)
            k[use] = pinv[d] * float(np.prod(range(1, d + 1))) / frame_dt_s ** d
            out[name, d] = k
    return out


def half_frames(window_s, frame_dt_s):
    """Half window in frames, even, at least 2 * (POLYORDER + 1) so each set has enough points."""
    h = int(round(window_s / (2.0 * frame_dt_s)))
    return max(h + h % 2, 2 * (POLYORDER + 1))


def accel_kernel(kernels, frame_dt_s):
    """Kernel g with set A's x'' == convolve(sampled x'', g) ('valid' alignment)."""
    g, _rem = deconvolve(kernels["a", 2][::-1] * frame_dt_s ** 2, [1.0, -2.0, 1.0])
    return g


def segments(t_s, valid):
    """([(start, stop)] index ranges of uniformly spaced valid frames, median frame interval)."""
    ok = np.flatnonzero(valid)
    if ok.size < 2:
        return [], float("nan")
    dt = np.diff(t_s[ok])
    frame_dt = float(np.median(dt[dt > 0])) if np.any(dt > 0) else float("nan")
    out, start = [], ok[0]
    for k in range(1, ok.size):
        i, j = ok[k - 1], ok[k]
        step = t_s[j] - t_s[i]
        if j != i + 1 or not (0.5 * frame_dt < step < GAP_FACTOR * frame_dt):
            out.append((start, i + 1))
            start = j
    out.append((start, ok[-1] + 1))
    return out, frame_dt


def _body(win_x, win_y, win_p, kernels, name):
    x1, y1, p1 = (w @ kernels[name, 1] for w in (win_x, win_y, win_p))
    x2, y2, p2 = (w @ kernels[name, 2] for w in (win_x, win_y, win_p))
    psi = win_p @ kernels[name, 0]
    c, s = np.cos(psi), np.sin(psi)
    u, v, r = c * x1 + s * y1, -s * x1 + c * y1, p1
    return u, v, r, c * x2 + s * y2 + r * v, -s * x2 + c * y2 - r * u, p2


def motion(t_s, x_m, y_m, yaw_rad, valid, window_s):
    """Body-frame velocities and accelerations of every usable frame, or None."""
    segs, frame_dt = segments(t_s, valid)
    if not segs:
        return None
    half = half_frames(window_s, frame_dt)
    kernels = fit_kernels(half, frame_dt)
    t_rows, seg_rows, frames, sets = [], [], [], {"a": [], "b": []}
    for a, b in segs:
        if b - a < 4 * half:
            continue
        n = len(frames)
        frames.append(np.asarray(t_s[a:b], dtype=float))
        wins = [sliding_window_view(np.asarray(sig, dtype=float), 2 * half + 1)
                for sig in (x_m[a:b], y_m[a:b], np.unwrap(yaw_rad[a:b]))]
        for name in sets:
            sets[name].append(_body(*wins, kernels, name))
        t_rows.append(frames[-1][half:b - a - half])
        seg_rows.append(np.full(b - a - 2 * half, n))
    cat = lambda parts: Body(*(np.concatenate(c) if parts else np.zeros(0)  # noqa: E731
                               for c in (zip(*parts) if parts else [()] * 6)))
    return Motion(np.concatenate(t_rows) if t_rows else np.zeros(0), cat(sets["a"]), cat(sets["b"]),
                  np.concatenate(seg_rows) if seg_rows else np.zeros(0, int), frames, frame_dt,
                  half, kernels)
