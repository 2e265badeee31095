"""The exact model's side of one recorded run: what its figures should have been.

For the rates the allocator used (the mission's K, the beta recorded at the
start), the team at the start and the run's own window (its time of switching
``T``, from its X0):

* ``band``: the stationary law per task, mean +- 2 sd clipped to [0, N]
  (the live status's band, :func:`ground_station.daemon.status.predict`);
* ``exact``: from the master equation (when the team fits its state limit),
  the expected switches over [0, T], the expected time average of X over
  [0, T] and the time average of E[X^2] minus the square of the former (the
  within-run variance's reference, which it lies below in expectation);
* ``ssa``: ``replicas`` exact SSA runs (:func:`ground_station.sim.simulate`,
  seeded) over the same window from the same X0: the expectation and the
  central 95 % range of one run's switches and of one run's own time-averaged
  mean, variance and RV per task (the statistic the report computes from the
  record, :func:`ground_station.reproduce.compute.single_run_ranges`).
"""

from __future__ import annotations

import numpy as np

from ..daemon.status import predict
from ..model.rates import EdgeRates

REPLICAS = 4000      # SSA runs behind the 95 % ranges (about a second for the tank)
GRID = 241           # master-equation times over the window


def recorded_beta(run, mission):
    """The beta matrix the allocator used (``/daemon/alloc`` start), else the mission's
    (designed when it says ``beta: auto``)."""
    for _t, m in run.topic("/daemon/alloc"):
        if m.get("call") == "start":
            beta = np.zeros((mission.n_tasks, mission.n_tasks))
            for (i, j), v in zip(m["edges"], m["beta"]):
                beta[i, j] = beta[j, i] = v
            return beta, "recorded"
    from ..reproduce.compute import scenario_beta

    beta, _ = scenario_beta(mission, "designed" if mission.beta_auto else "mission")
    return beta, "mission"


def prediction(run, mission, x0, duration_s, replicas=REPLICAS, seed=0):
    """The model's side (module docstring) as plain data; ``x0``: the counts at the start."""
    from ..model.master import MAX_STATES, MasterEquation, n_states
    from ..reproduce.compute import single_run_ranges
    from ..sim import simulate

    beta, beta_from = recorded_beta(run, mission)
    er = EdgeRates(mission.K, beta, mission.edges)
    n = int(sum(x0))
    names = mission.task_names
    out = {"beta_from": beta_from, "beta": {f"{names[i]}-{names[j]}": float(beta[i, j])
                                            for i, j in mission.edges},
           "n_robots": n, "x0": list(x0), "window_s": float(duration_s), "replicas": int(replicas)}
    p = predict(er, n, x0, mission.target, names)
    out["band"] = None if p is None else {
        "method": p.method,
        "tasks": {nm: {"mean": p.mean[i], "variance": p.variance[i], "band": list(p.band(i))}
                  for i, nm in enumerate(names)}}
    T = float(duration_s)
    out["exact"] = None
    if n > 0 and T > 0 and n_states(n, mission.n_tasks) <= MAX_STATES:
        me = MasterEquation(er, n)
        p0 = me.point_mass(x0)
        grid = me.transient_grid(p0, T, GRID)
        m1 = grid @ me.states
        m2 = grid @ (me.states.astype(float) ** 2)
        tm = np.trapezoid(m1, dx=T / (GRID - 1), axis=0) / T
        t2 = np.trapezoid(m2, dx=T / (GRID - 1), axis=0) / T
        out["exact"] = {"switches": me.expected_switches(p0, T),
                        "time_average_mean": dict(zip(names, tm.tolist())),
                        "variance_reference": dict(zip(names, (t2 - tm * tm).tolist()))}
    out["ssa"] = None
    if n > 0 and T > 0 and replicas > 1:
        res = simulate(mission.K, beta, mission.edges, list(x0), T, int(replicas), int(seed), points=2)
        rng = single_run_ranges(res.time_mean, res.time_sq)
        m = res.time_mean
        v = np.maximum(res.time_sq - m * m, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            rv = np.where(m > 0, v / np.where(m > 0, m, 1.0), 0.0)
        sw = res.switches.astype(float)
        out["ssa"] = {
            "switches": {"mean": float(sw.mean()), "range": np.percentile(sw, [2.5, 97.5]).tolist()},
            "tasks": {nm: {"mean": float(m[:, i].mean()), "mean_range": rng["mean"][i],
                           "variance": float(v[:, i].mean()), "variance_range": rng["variance"][i],
                           "relative_variance": float(rv[:, i].mean()),
                           "relative_variance_range": rng["relative_variance"][i]}
                      for i, nm in enumerate(names)},
            "per_run_switches": sw}
    return out
