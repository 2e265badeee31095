"""Exact values, simulation estimates and single-run spreads for each scenario.

* **exact**: the master equation (:class:`~ground_station.model.master.MasterEquation`):
  the stationary mean, variance and RV (variance / mean) per task from the
  mission's X0, or the expected number of switches over [0, duration] from X0.
* **simulation**: exact SSA (:func:`ground_station.sim.simulate`), ``runs``
  independent replicas. Stationary figures are time averages over
  [T0, T0 + 30 / rate] (``rate``: slowest decay of the mean, 1/s) after the
  burn-in T0 of :func:`~ground_station.model.moments.burn_in_s` (at least
  5 / rate, longer until the mean's leftover transient is negligible for
  ``runs`` replicas); each replica's time average is one independent sample, and the
  95% interval is estimate +- 1.96 standard errors across replicas (delta
  method for the variance and the RV). Switch counts (10 x ``runs``
  replicas, each tiny): mean of the per-run counts +- 1.96 sample standard
  deviations / sqrt(replicas).
* **single-run spread**: what the paper's own kind of figure would show
  under the model. The paper reports statistics of samples of *one* run over
  t > 2 s (the end is not given; 10 s assumed), or the mean of five real
  trials. The same statistic is computed on each replica over that window
  (or on disjoint groups of five replicas) and its central 95% range is given.
"""

import math
from pathlib import Path

import numpy as np

from ..mission.loader import load_mission
from ..model.gains import convergence_rate
from ..model.master import MasterEquation
from ..model.moments import burn_in_s
from ..model.rates import EdgeRates
from .scenarios import PAPER_WINDOW_S

Z95 = 1.959963984540054
WINDOW_TIME_CONSTANTS = 30.0
TRIALS_PER_PAPER_MEAN = 5
SWITCH_RUNS_FACTOR = 10        # switch-count scenarios (N = 4) run 10 x the replicas: each is tiny


def missions_dir():
    """config/missions of this checkout."""
    return Path(__file__).resolve().parents[2] / "config" / "missions"


def scenario_beta(mission, mode):
    """(beta matrix, design or None) for a scenario's beta mode."""
    if mode == "zero":
        return np.zeros((mission.n_tasks, mission.n_tasks)), None
    if mode == "designed":
        from ..model.beta_design import design_beta

        d = design_beta(mission)
        return d.beta, d
    if mission.beta_auto:
        raise ValueError(f"{mission.source}: scenario wants the mission's betas but it says beta: auto")
    return np.asarray(mission.beta, dtype=float), None


def exact_stationary(mission, beta):
    """Exact stationary mean, variance, RV per task (RV None where the mean is 0)."""
    me = MasterEquation(EdgeRates(mission.K, beta, mission.edges), mission.n_robots)
    pi = me.stationary(me.point_mass(mission.initial))
    mean = me.mean(pi)
    var = np.diag(me.covariance(pi))
    var = np.where(np.abs(var) < 1e-9 * mission.n_robots, 0.0, var)
    rv = [float(v / m) if m > 1e-9 else None for v, m in zip(var, mean)]
    return {"mean": [float(v) for v in mean], "variance": [float(v) for v in var], "relative_variance": rv,
            "switch_rate": me.switch_rate(pi)}


def exact_switches(mission, beta):
    """Expected switches over [0, duration_s] from X0."""
    me = MasterEquation(EdgeRates(mission.K, beta, mission.edges), mission.n_robots)
    return me.expected_switches(me.point_mass(mission.initial), mission.duration_s)


def stationary_estimates(time_mean, time_sq):
    """Per task [estimate, lo, hi] (95%) of mean, variance and RV from per-run time averages.

    RV is None where the estimated mean is 0. Standard errors: :func:`ground_station.sim.stationary_stats`;
    the lower ends are clipped at 0 (counts, variances and their ratio cannot be negative).
    """
    from ..sim import stationary_stats

    st = stationary_stats(time_mean, time_sq)

    def ci(est, se):  # all three are >= 0, so the interval is clipped at 0
        return [float(est), max(float(est - Z95 * se), 0.0), float(est + Z95 * se)]

    rv = st.relative_variance
    return {"mean": [ci(v, se) for v, se in zip(st.mean, st.mean_stderr)],
            "variance": [ci(v, se) for v, se in zip(st.variance, st.variance_stderr)],
            "relative_variance": [ci(v, se) if mean > 0 else None
                                  for v, se, mean in zip(rv, st.relative_variance_stderr, st.mean)]}


def single_run_ranges(time_mean, time_sq):
    """Central 95% range across runs of one run's own mean, variance and RV over a window."""
    m = np.asarray(time_mean, dtype=float)
    v = np.maximum(np.asarray(time_sq, dtype=float) - m * m, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        rv = np.where(m > 0, v / np.where(m > 0, m, 1.0), 0.0)
    out = {}
    for name, a in (("mean", m), ("variance", v), ("relative_variance", rv)):
        lo, hi = np.percentile(a, [2.5, 97.5], axis=0)
        out[name] = [[float(x), float(y)] for x, y in zip(lo, hi)]
    return out


def run_stationary(mission, beta, runs, seed):
    from ..sim import simulate

    rate = convergence_rate(mission.K)
    after = burn_in_s(mission.K, mission.initial, runs)
    horizon = after + WINDOW_TIME_CONSTANTS / rate
    long = simulate(mission.K, beta, mission.edges, mission.initial, horizon, runs, seed, points=2,
                    after_s=after, threads=None)
    lo, hi = PAPER_WINDOW_S
    short = simulate(mission.K, beta, mission.edges, mission.initial, hi, runs, seed + 1, points=2,
                     after_s=lo, threads=None)
    return {"estimates": stationary_estimates(long.time_mean, long.time_sq),
            "single_run": single_run_ranges(short.time_mean, short.time_sq),
            "window_s": [after, horizon], "paper_window_s": [lo, hi],
            "events": long.events + short.events}


def run_switches(mission, beta, runs, seed):
    from ..sim import simulate

    res = simulate(mission.K, beta, mission.edges, mission.initial, mission.duration_s, runs, seed, points=2)
    sw = res.switches.astype(float)
    mean = float(sw.mean())
    half = Z95 * float(sw.std(ddof=1)) / math.sqrt(runs) if runs > 1 else math.nan
    groups = sw[: (runs // TRIALS_PER_PAPER_MEAN) * TRIALS_PER_PAPER_MEAN].reshape(-1, TRIALS_PER_PAPER_MEAN)
    five = np.percentile(groups.mean(axis=1), [2.5, 97.5]).tolist() if groups.size else [math.nan] * 2
    return {"estimate": [mean, mean - half, mean + half],
            "single_run": np.percentile(sw, [2.5, 97.5]).tolist(),
            "five_trial_mean": five, "per_run": sw, "events": res.events}


def compute_scenario(scenario, runs, seed, directory=None):
    """Everything about one scenario: exact values, simulation, and the design if any."""
    path = Path(directory or missions_dir()) / scenario.mission
    mission = load_mission(path)
    beta, design = scenario_beta(mission, scenario.beta)
    out = {"scenario": scenario, "mission": mission, "beta": beta, "design": design}
    if scenario.kind == "stationary":
        out["exact"] = exact_stationary(mission, beta)
        out["sim"] = run_stationary(mission, beta, runs, seed)
    else:
        out["exact"] = {"expected_switches": exact_switches(mission, beta)}
        out["sim"] = run_switches(mission, beta, SWITCH_RUNS_FACTOR * runs, seed)
    return out
