"""From logged pulse widths to the propeller speeds the hull felt.

The pulses are replayed, each held until the next logged one (NaN: no
pulse), through the HIL's ESC model (:class:`hil_tests.esc.Esc`: dead band,
saturation, lost signal, arming) on a ``GRID_S`` grid; the propeller speed
then follows the ESC's command with a first-order lag of ``tau_s`` seconds,
integrated exactly over each grid step (as :class:`hil_tests.hull.Hulls`
does). The ESCs start armed unless told otherwise: a recording that starts
with the motors already running was made with armed ESCs; one that starts
at neutral arms them in 0.5 s either way.

Thrust regressors (per fit row, the same smoothing as the accelerations)::

    surge:  F+ = sum over both props of n|n| where n >= 0,  F- = the same where n < 0
    yaw:    Q+ = (n|n|)+ right - (n|n|)+ left,              Q- = the same for n < 0
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from hil_tests.esc import Esc

GRID_S = 0.005


def esc_commands(motor_t_s, pulse_us, t0_s, t1_s, start_armed=True, grid_s=GRID_S):
    """(grid_t (G,), ESC command (G, 2) in -1..1) from t0_s to t1_s."""
    grid = t0_s + grid_s * np.arange(int(np.ceil((t1_s - t0_s) / grid_s)) + 1)
    k = np.searchsorted(motor_t_s, grid, side="right") - 1
    held = np.where((k >= 0)[:, None], pulse_us[np.clip(k, 0, None)], np.nan)
    esc = Esc((2,))
    if start_armed:
        esc.armed[:] = True
        esc.last_valid_s[:] = t0_s
    cmd = np.empty((grid.size, 2))
    for i, t in enumerate(grid):
        cmd[i] = esc.command(held[i], t)
    return grid, cmd


def propeller(cmd, tau_s, grid_s=GRID_S):
    """Propeller speed on the grid: exact first-order lag of the held command, from rest."""
    d = np.exp(-grid_s / tau_s)
    return lfilter([0.0, 1.0 - d], [1.0, -d], cmd, axis=0)


def thrust_columns(grid_t, prop, motion, kernel):
    """(rows, 4) smoothed F+, F-, Q+, Q- at the fit rows of ``motion``."""
    f = prop * np.abs(prop)
    pos, neg = np.where(f > 0, f, 0.0), np.where(f < 0, f, 0.0)
    cols = []
    for seg_t in motion.frame_t_s:
        at = [np.interp(seg_t, grid_t, c) for c in (pos[:, 0], pos[:, 1], neg[:, 0], neg[:, 1])]
        raw = np.stack([at[0] + at[1], at[2] + at[3], at[1] - at[0], at[3] - at[2]], axis=1)
        sm = np.stack([np.convolve(raw[:, j], kernel, mode="valid") for j in range(4)], axis=1)
        # 'valid' output k is centred on frame k + (len(kernel) - 1) / 2 = k + half - 1
        cols.append(sm[1:-1])
    return np.concatenate(cols) if cols else np.zeros((0, 4))
