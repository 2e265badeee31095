"""``flotilla design MISSION``: gains, betas and the predicted stationary law."""

import json
import sys

import numpy as np

from ..errors import ModelError, UsageError
from ..model.gains import convergence_rate, residual
from ..model.master import MAX_STATES, MasterEquation, n_states
from ..model.moments import mean_ode, moment_ode, moment_switch_rate, stationary_moments
from ..model.rates import EdgeRates
from ..plotting import check_plot_path, pyplot, save_figure
from ..step_notice import slow_step

# Largest transient solve (multiply-adds, see MasterEquation.transient_cost)
# the command does on its own: about a second on one core.
TRANSIENT_BUDGET = 3e8

NAME = "design"
HELP = "design or check the gains of a mission and predict its stationary allocation"
DESCRIPTION = f"""\
Print the gain matrix (1/s), the per-edge betas and the rule that produced
them, the residual ||K Xd|| (robots/s), the convergence rate of the mean
(1/s), and the predicted stationary mean, variance and relative variance
(RV = variance / mean, 0 where the mean is 0) per task.

The stationary law comes from the exact master equation when the team fits
in {MAX_STATES:,} states (C(N+M-1, M-1)); otherwise from the closed second-moment
equations if no rate reverses near the stationary law; otherwise the command
says that only `flotilla simulate` can answer.

With --beta auto (or `beta: auto` in the mission) the per-edge betas are
designed to minimise the largest stationary Var/mean over the tasks (the
mean cannot change); the report compares them with beta = 0 and the
mission's own betas, and --plot-beta draws Var/mean against each edge's beta.
A mission's betas that reverse rates or raise the variance get a warning.

--json prints one object: tasks, K (K[i][j] = rate from task j to task i,
1/s), beta (symmetric, zero off the graph), target, residual,
convergence_rate, stationary {{method: exact | moments | null, mean,
variance, covariance, relative_variance, expected_switch_rate, ...}}, and
beta_design / beta_warnings when betas are designed or questionable.

examples:
  flotilla design config/missions/tank_experiment.yaml
  flotilla design config/missions/paper_table1_n52.yaml --json
  flotilla design config/missions/paper_example1.yaml --plot example1.png
  flotilla design config/missions/paper_table1_n52.yaml --beta auto --plot-beta beta52.png
"""


def add_arguments(parser):
    parser.add_argument("mission", metavar="MISSION", help="mission YAML file")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.add_argument("--plot", metavar="FILE.png",
                        help="draw the mean ODE from X0 with a +-2 sigma band into FILE.png")
    parser.add_argument("--beta", choices=["auto"],
                        help="'auto': design the betas (minimum stationary Var/mean) instead of using the mission's")
    parser.add_argument("--plot-beta", metavar="FILE.png",
                        help="with --beta auto (or beta: auto): draw Var/mean against each edge's beta")


def _design_beta(mission):
    """(betas, rule text, BetaDesign) from the beta designer (``model.beta_design``)."""
    from ..model.beta_design import design_beta

    if sys.stderr.isatty():
        print("design: designing the betas, a few seconds ...", file=sys.stderr, flush=True)

    result = design_beta(mission)
    return result.beta, f"auto ({result.method})", result


def _count(n):
    """A whole number for people: ``123,456`` or, past 10^12, ``about 1.83e+302``."""
    if n < 10 ** 12:
        return f"{n:,}"
    e = len(str(n)) - 1
    return f"about {n // 10 ** (e - 2) / 100:.2f}e+{e}"


def _stationary(rates, mission):
    """Dict with the predicted stationary law and the method that produced it."""
    n, m = mission.n_robots, mission.n_tasks
    s = n_states(n, m)
    out = {"method": None, "mean": None, "variance": None, "covariance": None,
           "relative_variance": None, "n_states": s, "expected_switch_rate": None,
           "expected_switches": None, "note": None}
    if s <= MAX_STATES:
        me = MasterEquation(rates, n)
        p0 = me.point_mass(mission.initial)
        pi = me.stationary(p0)
        mean, cov = me.mean(pi), me.covariance(pi)
        out.update(method="exact", expected_switch_rate=me.switch_rate(pi))
        if me.transient_cost(mission.duration_s) <= TRANSIENT_BUDGET:
            out["expected_switches"] = {"duration_s": mission.duration_s,
                                        "value": me.expected_switches(p0, mission.duration_s)}
            out["_solver"] = me
        else:
            out["note"] = ("expected switches over the mission skipped: the exact transient would "
                           "take too long (large exit rates); use `flotilla simulate`")
    else:
        try:
            mean, cov = stationary_moments(rates, n, target=mission.target, names=mission.task_names)
        except ModelError as err:
            out["note"] = (f"{_count(s)} states exceed the exact limit of {MAX_STATES:,} and {err}")
            return out
        out["method"] = "moments"
        out["note"] = f"{_count(s)} states exceed the exact limit of {MAX_STATES:,}"
        out["expected_switch_rate"] = moment_switch_rate(rates, mean, cov)
    var = np.diag(cov)
    rv = np.where(mean > 1e-12, var / np.where(mean > 1e-12, mean, 1.0), 0.0)
    out.update(mean=mean.tolist(), variance=var.tolist(), covariance=cov.tolist(),
               relative_variance=rv.tolist())
    return out


def _balanced_at(K, mission):
    """True when every edge carries equal flux both ways at the target."""
    xd = np.asarray(mission.target, dtype=float)
    tol = 1e-9 * max(1.0, float(np.abs(K).max()) * float(xd.max()))
    return all(abs(K[j, i] * xd[i] - K[i, j] * xd[j]) <= tol for i, j in mission.edges)


def _report(mission, K, beta, beta_rule, stat, args, extra=None):
    names = mission.task_names
    res = residual(K, mission.target)
    conv = convergence_rate(K)
    gd = mission.gain_design
    obj = {
        "mission": mission.name,
        "source": mission.source,
        "tasks": names,
        "n_robots": mission.n_robots,
        "edges": [[names[i], names[j]] for i, j in mission.edges],
        "K": K.tolist(),
        "gain_source": mission.gain_source,
        "gain_method": gd.method if gd is not None else "explicit (as given)",
        "balanced": _balanced_at(K, mission),
        "beta": beta.tolist(),
        "beta_rule": beta_rule,
        "initial": [int(x) for x in mission.initial],
        "target": [int(x) for x in mission.target],
        "residual": res,
        "convergence_rate": conv,
        "stationary": {k: v for k, v in stat.items() if not k.startswith("_")},
    }
    obj.update(extra or {})
    if args.json:
        print(json.dumps(obj, indent=2))
        return
    print(f"mission {mission.name} ({mission.source}): {mission.n_robots} robots, {len(names)} tasks")
    print(f"gains (1/s), {obj['gain_method']}:")
    for i, j in mission.edges:
        print(f"  {names[i]:>8} -> {names[j]:<8} {K[j, i]:9.4f}    {names[j]:>8} -> {names[i]:<8} {K[i, j]:9.4f}")
    print(f"beta per edge (1/(s*robot)), rule: {beta_rule}:")
    for i, j in mission.edges:
        print(f"  {names[i]:>8} - {names[j]:<8} {beta[i, j]:9.4g}")
    print(f"residual ||K Xd|| = {res:.3g} robots/s ({'' if obj['balanced'] else 'not '}balanced per edge "
          f"at the target); convergence rate {conv:.4g} 1/s")
    if stat["method"] is None:
        print(f"stationary law: not predicted: {stat['note']}")
        return
    how = (f"exact master equation, {stat['n_states']:,} states" if stat["method"] == "exact"
           else f"closed second moments ({stat['note']})")
    print(f"stationary law ({how}):")
    print(f"  {'task':>8} {'target':>7} {'mean':>9} {'variance':>9} {'RV':>7}")
    for k, name in enumerate(names):
        print(f"  {name:>8} {int(mission.target[k]):7d} {stat['mean'][k]:9.3f} "
              f"{stat['variance'][k]:9.3f} {stat['relative_variance'][k]:7.3f}")
    if stat["expected_switch_rate"] is not None:
        es = stat["expected_switches"]
        line = f"expected switches: {stat['expected_switch_rate']:.4g} per second at the stationary law"
        if es is not None:
            line += f"; {es['value']:.2f} over {es['duration_s']:g} s from X0"
        print(line)
        if stat["note"]:
            print(f"  ({stat['note']})")


def _plot(path, mission, rates, K, stat):
    plt = pyplot()

    horizon = float(mission.duration_s)
    times = np.linspace(0.0, horizon, 121)
    mean = mean_ode(K, mission.initial, times)
    sigma, source = None, ""
    me = stat.get("_solver")
    if me is None and stat["method"] == "exact":
        candidate = MasterEquation(rates, mission.n_robots)
        if candidate.transient_cost(horizon) <= 10 * TRANSIENT_BUDGET:  # asked for: allow ~10 s
            me = candidate
    if me is not None:
        P = me.transient_grid(me.point_mass(mission.initial), horizon, times.size)
        sigma = np.sqrt(np.maximum(np.einsum("ts,sk->tk", P, me.states ** 2) - (P @ me.states) ** 2, 0))
        source = "exact transient"
    if sigma is None:
        try:
            _, covs = moment_ode(rates, mission.initial, times, names=mission.task_names)
            sigma = np.sqrt(np.maximum(np.diagonal(covs, axis1=1, axis2=2), 0))
            source = "moment ODE"
        except ModelError as err:
            why = "the moment closure is invalid" if "reverses" in str(err) else "the moment ODE is too large"
            source = (f"no band: the exact transient is too costly and {why} "
                      f"({'rates reverse' if 'reverses' in str(err) else err})")
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for k, name in enumerate(mission.task_names):
        line, = ax.plot(times, mean[:, k], label=f"{name} (target {int(mission.target[k])})")
        if sigma is not None:
            ax.fill_between(times, mean[:, k] - 2 * sigma[:, k], mean[:, k] + 2 * sigma[:, k],
                            color=line.get_color(), alpha=0.2)
        ax.axhline(mission.target[k], color=line.get_color(), ls=":", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("robots")
    ax.set_title(f"{mission.name}: mean ODE from X0, +-2 sigma\n({source})", fontsize=9)
    ax.legend(fontsize=8, loc="best", framealpha=0.6)
    fig.tight_layout()
    save_figure(fig, path, "--plot")


def run(args):
    from threadpoolctl import threadpool_limits

    # The matrices here are at most a few hundred on a side: a threaded BLAS on
    # them spins more than it computes (3-4x the CPU time on a loaded machine).
    with threadpool_limits(1, "blas"):
        return _run(args)


def _run(args):
    from ..mission.loader import load_mission

    for option, path in (("--plot", args.plot), ("--plot-beta", args.plot_beta)):
        if path:
            check_plot_path(path, option)
    with slow_step(NAME, "reading the mission and designing its gains"):
        mission = load_mission(args.mission)
    K = np.asarray(mission.K, dtype=float)
    designed = None
    if args.beta == "auto" or mission.beta_auto:
        beta, beta_rule, designed = _design_beta(mission)
    elif args.plot_beta:
        raise UsageError("--plot-beta needs designed betas: add --beta auto")
    else:
        beta, beta_rule = np.asarray(mission.beta, dtype=float), mission.beta_rule
    rates = EdgeRates(K, beta, mission.edges)
    with slow_step(NAME, f"predicting the stationary law ({mission.n_robots} robots, {mission.n_tasks} tasks)"):
        stat = _stationary(rates, mission)
    if args.plot:
        with slow_step(NAME, f"drawing {args.plot}"):
            _plot(args.plot, mission, rates, K, stat)
    from ..model.beta_sweep import command_extras

    with slow_step(NAME, "checking the betas"):
        extra, beta_lines = command_extras(mission, designed, args.plot_beta)
    _report(mission, K, beta, beta_rule, stat, args, extra)
    if beta_lines and not args.json:
        print("\n".join(beta_lines))
    if args.plot and not args.json:
        print(f"plot written to {args.plot}")
    return 0

