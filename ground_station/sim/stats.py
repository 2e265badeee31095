"""Time-averaged statistics after a burn-in, with honest standard errors.

Each replica's time average over [after, horizon] is one independent sample
(batch means over independent replicas), so the standard errors below
account for the time correlation inside a run.

For per-run averages ``m_r = avg_t X`` and ``s_r = avg_t X**2``:

* mean      ``mu  = mean_r m_r``
* variance  ``var = mean_r s_r - mu**2`` (pooled over time and runs; this is
  the stationary variance when the burn-in has passed, not the within-run
  variance, which is biased low by the spread of the run means)
* standard errors from the sample covariance of ``(m_r, s_r)`` over runs,
  the variance's by the delta method: ``grad = (-2 mu, 1)``.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StationaryStats:
    mean: np.ndarray               # (M,) robots
    variance: np.ndarray           # (M,) robots**2
    mean_stderr: np.ndarray        # (M,) standard error of mean
    variance_stderr: np.ndarray    # (M,) standard error of variance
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
    var = s.mean(axis=0) - mu**2
    if runs > 1:
        var_m = m.var(axis=0, ddof=1)
        var_s = s.var(axis=0, ddof=1)
        cov_ms = ((m - mu) * (s - s.mean(axis=0))).sum(axis=0) / (runs - 1)
        se_mu = np.sqrt(var_m / runs)
        se_var = np.sqrt(np.maximum(4 * mu**2 * var_m - 4 * mu * cov_ms + var_s, 0.0) / runs)
    else:
        se_mu = np.full_like(mu, np.nan)
        se_var = np.full_like(mu, np.nan)
    return StationaryStats(mean=mu, variance=np.maximum(var, 0.0), mean_stderr=se_mu,
                           variance_stderr=se_var, runs=runs)
