"""Time-averaged statistics after a burn-in, with honest standard errors.

Each replica's time average over [after, horizon] is one independent sample
(batch means over independent replicas), so the standard errors below
account for the time correlation inside a run.

For per-run averages ``m_r = avg_t X`` and ``s_r = avg_t X**2``:

* mean      ``mu  = mean_r m_r``
* variance  ``var = mean_r s_r - mu**2`` (pooled over time and runs; this is
  the stationary variance when the burn-in has passed, not the within-run
  variance, which is biased low by the spread of the run means)
* relative variance ``rv = var / mu`` (robots)
* standard errors from the sample covariance of ``(m_r, s_r)`` over runs,
  by the delta method for the variance (``grad = (-2 mu, 1)``) and the
  relative variance (``grad = (-(s + mu**2) / mu**2, 1 / mu)``, ``s = mean_r s_r``).
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StationaryStats:
    mean: np.ndarray               # (M,) robots
    variance: np.ndarray           # (M,) robots**2
    mean_stderr: np.ndarray        # (M,) standard error of mean
    variance_stderr: np.ndarray    # (M,) standard error of variance
    relative_variance_stderr: np.ndarray  # (M,) standard error of variance / mean (NaN where the mean is 0)
    runs: int

    @property
    def relative_variance(self):
        """Variance / mean per task (NaN where the mean is 0), in robots."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.mean > 0, self.variance / np.where(self.mean > 0, self.mean, 1.0), np.nan)


def stationary_stats(time_mean, time_sq):
    """:class:`StationaryStats` from per-run time averages ``(R, M)`` of X and X**2."""
    m = np.asarray(time_mean, dtype=float)
    s = np.asarray(time_sq, dtype=float)
    runs = m.shape[0]
    mu = m.mean(axis=0)
    sq = s.mean(axis=0)
    var = sq - mu**2
    if runs > 1:
        var_m = m.var(axis=0, ddof=1)
        var_s = s.var(axis=0, ddof=1)
        cov_ms = ((m - mu) * (s - sq)).sum(axis=0) / (runs - 1)
    else:
        var_m = var_s = cov_ms = np.full_like(mu, np.nan)

    def stderr(grad_m, grad_s):  # delta method over the runs' (m_r, s_r)
        v = grad_m**2 * var_m + 2 * grad_m * grad_s * cov_ms + grad_s**2 * var_s
        return np.sqrt(np.maximum(v, 0.0) / runs)

    with np.errstate(divide="ignore", invalid="ignore"):
        pos = mu > 0
        safe = np.where(pos, mu, 1.0)
        se_rv = np.where(pos, stderr(-(sq + mu**2) / safe**2, 1.0 / safe), np.nan)
    return StationaryStats(mean=mu, variance=np.maximum(var, 0.0), mean_stderr=stderr(1.0, 0.0),
                           variance_stderr=stderr(-2 * mu, 1.0), relative_variance_stderr=se_rv, runs=runs)
