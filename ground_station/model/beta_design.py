"""Beta design: per-edge betas that minimise the stationary relative variance.

The paper tunes beta by hand and leaves "a formal methodology to design
beta" open. Here (see docs/beta_design.md):

**Objective** (:mod:`.beta_objective`): ``f(b)`` = the largest stationary
``Var(X_k) / mu_k`` over tasks with a positive stationary mean ``mu_k``, for
the mission's N; ties go to the lower expected switch rate. The mean
``mu`` cannot change with beta (docs/model.md: the net flux of an edge does not
depend on it), so only the spread is designed.

**Structure first.** If K balances every edge at the whole-number target
(``K[j,i] Xd_i = K[i,j] Xd_j``), ``b_ij = K[j,i] / Xd_j`` (edges with both
ends positive; 0 where an end has target 0, since both raw rates vanish there
for any b and beta only adds reversal churn elsewhere) makes both rates of
every edge vanish at ``Xd``: the target is absorbing. Once there, nothing
moves: variance 0, switch rate 0. This is checked (all rates at ``Xd`` are
zero) and, when the state space allows, the target is checked to be the only
closed class, so the chain reaches it from anywhere.

**Search otherwise** (rings with circulation, targets K does not balance):
edges whose beta cannot reach the long-run law (an end with ``mu = 0``) or
can only add churn (a zero gain between two occupied ends) are fixed at 0.
The others are searched on the exact objective by coordinate descent
(bounded Brent per edge on ``[0, 3 x reversal onset at mu]``, widened when
the optimum sits at the bound) from beta = 0, from the reversal-onset betas
and from the mission's own betas, then a bounded Nelder-Mead polish from
the best; all deterministic. Beyond the exact solver's state limit the same
coordinate descent runs on a grid of multiples of the onset with the
objective estimated by simulation under common random numbers (coarse).
"""

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize, minimize_scalar

from ..errors import ModelError
from .beta_objective import ExactObjective, SimulatedObjective, beta_matrix, edge_values
from .master import MAX_STATES, n_states
from .rates import edge_rate_pair, reversal_beta

OBJECTIVE_TEXT = ("max over tasks with positive stationary mean of Var(X_k)/mean_k "
                  "(stationary, {how}); ties: lower expected switch rate")
SEARCH_SPAN = 3.0            # search each edge on [0, SEARCH_SPAN x reversal onset at the mean]
SIM_GRID = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0)  # multiples of the onset (simulation search)
# The simulation search refuses up front when it would need more SSA events
# than this (about 15 minutes at the kernel's ~30 M events/s per core).
SIM_BUDGET_EVENTS = 3e10
SIM_SWEEPS = 2
BALANCE_RTOL = 1e-9


@dataclass(frozen=True, eq=False)
class BetaDesign:
    beta: np.ndarray            # symmetric M x M betas, 1/(s*robot): what the rest of the stack uses
    values: tuple               # per-edge betas in the mission's edge order
    method: str                 # how they were found
    evaluation: object          # beta_objective.Evaluation at the designed betas
    zero: object                # ... at beta = 0
    given: object               # ... at the mission's own betas (None for beta: auto)
    absorbing: bool             # the designed betas make the target absorbing
    onset_target: tuple         # per edge: smallest beta reversing a rate at the target (inf: never)
    onset_mean: tuple           # per edge: the same at the stationary mean mu
    bounds: tuple               # per edge: searched interval upper end (0 where fixed)
    fixed: dict                 # {edge index: why it is fixed at 0}
    evaluations: int            # objective evaluations spent
    objective_text: str = OBJECTIVE_TEXT.format(how="exact master equation")
    notes: tuple = ()           # plain-language remarks for the report
    absorption: dict = field(default_factory=dict)  # absorbing target: time to reach it etc.
    objective_fn: object = field(default=None, repr=False)  # the evaluator (for sweeps)

    @property
    def objective(self):
        return self.evaluation.objective


def reversal_onset(K, edges, point):
    """Per edge, the smallest beta at which a raw rate is negative at counts ``point``.

    With ``a_ij = X_i (K[j,i] - b X_j)`` (docs/model.md), ``a_ij < 0`` iff
    ``X_i > 0`` and ``b > K[j,i] / X_j``. Infinite when an end is empty (no
    beta reverses anything there). Per-robot units: 1/(s*robot).
    """
    K = np.asarray(K, dtype=float)
    x = np.asarray(point, dtype=float)
    return tuple(reversal_beta(K[j, i], K[i, j], x[i], x[j]) for i, j in edges)


def absorbing_betas(K, edges, target, names=None):
    """Per-edge betas making ``target`` absorbing, or ``(None, reason)``.

    Needs a whole-number target and ``K[j,i] Xd_i = K[i,j] Xd_j`` on every edge.
    """
    K = np.asarray(K, dtype=float)
    xd = np.asarray(target, dtype=float)
    if np.any(xd != np.round(xd)) or np.any(xd < 0):
        return None, "the target is not a whole number of robots per task"
    scale = max(1e-300, float(np.abs(K).max() * max(xd.max(), 1.0)))
    values = []
    for i, j in edges:
        f_ij, f_ji = K[j, i] * xd[i], K[i, j] * xd[j]
        if abs(f_ij - f_ji) > BALANCE_RTOL * scale:
            label = f"{names[i]}-{names[j]}" if names is not None else f"{i}-{j}"
            return None, (f"K does not balance edge {label} at the target "
                          f"(flux {f_ij:.4g} vs {f_ji:.4g} robots/s)")
        values.append(_exact_zero(K[j, i], K[i, j], xd[i], xd[j]) if xd[i] > 0 and xd[j] > 0 else 0.0)
    return tuple(float(v) for v in values), ""


def _exact_zero(k_ji, k_ij, x_i, x_j):
    """``K[j,i] / Xd_j``, nudged by a few ulps when that makes both rates exactly 0 at the target.

    In floating point ``K[j,i] Xd_i - b Xd_i Xd_j`` can be 1e-17 instead of 0,
    which would leave the target leaking at a rate of 1e-17 1/s; the leak is
    harmless physically but hides the absorbing state from a class analysis.
    """
    b0 = k_ji / x_j
    for k in (0, 1, -1, 2, -2, 3, -3, 4, -4):
        b = b0 * (1.0 + k * np.finfo(float).eps)
        if edge_rate_pair(k_ji, k_ij, b, float(x_i), float(x_j)) == (0.0, 0.0):
            return float(b)
    return float(b0)


def _fixed_edges(obj, onset_mean):
    """Edges whose beta is fixed at 0, and why."""
    fixed = {}
    for e, (i, j) in enumerate(obj.edges):
        if not (obj.scored[i] and obj.scored[j]):
            fixed[e] = ("an end is empty in the long run: beta cannot change the stationary law, "
                        "and off it beta only adds reversal churn")
        elif onset_mean[e] <= 0:
            fixed[e] = "a gain of the edge is 0: any beta reverses at once and only adds churn"
    return fixed


def _coordinate_descent(obj, start, bounds, active, sweeps=3, rtol=1e-6):
    x = np.array(start, dtype=float)
    best = obj(x)
    for _ in range(sweeps):
        before = best.score
        for e in active:
            hi = bounds[e]
            for _widen in range(4):
                def f(b, e=e):
                    y = x.copy()
                    y[e] = b
                    return obj(y).score
                res = minimize_scalar(f, bounds=(0.0, hi), method="bounded",
                                      options={"xatol": 1e-3 * hi})
                cands = [(res.fun, res.x), (f(0.0), 0.0), (best.score, x[e])]
                fun, b = min(cands, key=lambda c: c[0])
                if b < 0.95 * hi:
                    break
                hi *= 2.0
            bounds[e] = max(bounds[e], hi)
            x[e] = b
            best = obj(x)
        if before - best.score <= rtol * max(abs(before), 1e-12):
            break
    return x, best


def _polish(obj, x, bounds, active):
    if len(active) < 2:
        return x, obj(x)
    act = list(active)

    def f(v):
        y = x.copy()
        y[act] = np.clip(v, 0.0, None)
        return obj(y).score

    res = minimize(f, x[act], method="Nelder-Mead", bounds=[(0.0, bounds[e]) for e in act],
                   options={"xatol": 1e-5 * max(bounds[e] for e in act), "fatol": 1e-10,
                            "maxfev": 30 * len(act)})
    y = x.copy()
    y[act] = np.clip(res.x, 0.0, None)
    return (y, obj(y)) if obj(y).score < obj(x).score else (x, obj(x))


def _search_exact(obj, starts, bounds, active):
    """Coordinate descent from the best of ``starts``, then a Nelder-Mead polish."""
    start = min(starts, key=lambda s: obj(s).score)
    x, _ = _coordinate_descent(obj, start, bounds, active)
    return _polish(obj, x, bounds, active)


def _search_simulated(obj, onset_mean, active, sweeps=SIM_SWEEPS):
    x = np.zeros(len(obj.edges))
    best = obj(x)
    for _ in range(sweeps):
        before = best.score
        for e in active:
            for mult in SIM_GRID:
                y = x.copy()
                y[e] = mult * onset_mean[e]
                ev = obj(y)
                if ev.score < best.score:
                    x, best = y, ev
        if best.score >= before:
            break
    return x, best


def _absorption(obj, values, target):
    """Exact facts about an absorbing target: is it the only closed class, and
    the expected time (s) and number of switches to reach it from X0 (after
    which nothing moves)."""
    import scipy.sparse.linalg as spla

    me = obj.solver(values)
    target_idx = int(me.index(np.asarray(target, dtype=np.int64)))
    classes = me.closed_classes()
    unique = len(classes) == 1 and classes[0].size == 1 and int(classes[0][0]) == target_idx
    if not unique and len(classes) == 1 and target_idx in set(classes[0].tolist()):
        # Rates at the target are zero only to rounding (~1e-17 1/s): one class, all of
        # its long-run mass at the target.
        unique = bool(me.stationary()[target_idx] >= 1.0 - 1e-9)
    out = {"unique_closed_class": bool(unique), "n_closed_classes": len(classes)}
    if unique:
        p0 = me.point_mass(obj.initial)
        keep = np.r_[0:target_idx, target_idx + 1:me.n_states]
        tau = np.zeros(0)
        if keep.size:
            G = me.generator[keep][:, keep].tocsc()
            tau = spla.spsolve(G, -p0[keep], permc_spec="MMD_AT_PLUS_A")  # s spent in each state
        out["expected_time_to_target_s"] = float(np.sum(tau))
        out["expected_switches_to_target"] = float(tau @ me.exit_rate[keep]) if keep.size else 0.0
    return out


def _check_simulation_budget(K, edges, n_robots, runs, searched=True):
    """Refuse (:class:`ModelError`) a simulation search that could not finish in minutes.

    Estimate: ``runs`` replicas over the statistics window alone (50 time
    constants of the mean) at the beta = 0 stationary switch rate
    ``sum_e K[j,i] mu_i + K[i,j] mu_j``, times the most evaluations the
    search can make (three when the target can be made absorbing and no search
    runs). A lower bound on the real work (the burn-in is left out).
    """
    from .gains import GainError, convergence_rate, stationary_mean

    try:
        mu = stationary_mean(K, n_robots)
    except GainError:
        return  # the objective itself says why
    rate = convergence_rate(K)
    if not rate > 0:
        return
    churn = sum(K[j, i] * mu[i] + K[i, j] * mu[j] for i, j in edges)   # switches/s at beta = 0
    evaluations = 3 + (SIM_SWEEPS * len(edges) * len(SIM_GRID) if searched else 0)
    events = runs * (50.0 / rate) * churn * evaluations
    if events > SIM_BUDGET_EVENTS:
        raise ModelError(
            f"beta: auto for N={n_robots} robots on {K.shape[0]} tasks is beyond the exact solver and its "
            f"simulation search would take at least {events:.2g} SSA events (about "
            f"{events / 3e7 / 3600:.2g} h at 30 M events/s); give the betas in the mission instead")


def design_beta_for(K, edges, n_robots, initial, target, names=None, given=None, limit=MAX_STATES, sim_runs=200, seed=0, threads=None):
    """Design per-edge betas for gains ``K`` (1/s) on ``edges`` with ``n_robots``.

    ``given``: the mission's own M x M betas (a search start and a comparison),
    or None. ``limit``: state limit of the exact solver; above it the coarse
    simulation search is used (``sim_runs`` replicas, ``seed``).
    """
    K = np.asarray(K, dtype=float)
    edges = tuple(tuple(int(v) for v in e) for e in edges)
    m = K.shape[0]
    names = list(names) if names is not None else [f"task{i}" for i in range(m)]
    exact = n_states(int(n_robots), m) <= limit
    if exact:
        obj = ExactObjective(K, edges, n_robots, initial, limit=limit)
    else:
        absorbing_possible = absorbing_betas(K, edges, target, names)[0] is not None
        _check_simulation_budget(K, edges, n_robots, sim_runs, searched=not absorbing_possible)
        obj = SimulatedObjective(K, edges, n_robots, initial, runs=sim_runs, seed=seed, threads=threads)
    onset_t = reversal_onset(K, edges, target)
    onset_m = reversal_onset(K, edges, obj.mu)
    fixed = _fixed_edges(obj, onset_m)
    active = [e for e in range(len(edges)) if e not in fixed]
    bounds = [0.0 if e in fixed else SEARCH_SPAN * onset_m[e] for e in range(len(edges))]
    given_v = edge_values(given, edges) if given is not None else None
    notes = []
    absorbing, absorption = False, {}

    values, why = absorbing_betas(K, edges, target, names)
    best = None
    if values is not None:
        at_target = obj.rates(values).rates(np.asarray(target, dtype=float))
        if np.abs(at_target).max() > 1e-9 * max(1.0, float(np.abs(K).max()) * n_robots):
            raise ModelError("internal: balanced-edge betas leave a nonzero rate at the target")
        ev = obj(values)
        if exact:
            absorption = _absorption(obj, values, target)
        if ev.objective <= 1e-9 and (not exact or absorption["unique_closed_class"]):
            absorbing, best, x = True, ev, np.array(values)
            method = ("absorbing target: K balances every edge at the whole-number target, "
                      "b_ij = K[j,i]/Xd_j")
            if not exact:
                method += f" (objective estimated by simulation, {sim_runs} runs)"
        else:
            notes.append("the balanced-edge betas make the target absorbing, but it is not the "
                         "only closed class of states; searching instead")
    else:
        notes.append(f"no absorbing target: {why}")
    if best is None:
        if exact:
            starts = [np.zeros(len(edges)),
                      np.array([0.0 if e in fixed else onset_m[e] for e in range(len(edges))])]
            if given_v is not None:
                starts.append(np.array([0.0 if e in fixed else given_v[e] for e in range(len(edges))]))
            x, best = _search_exact(obj, starts, bounds, active)
            method = ("search on the exact objective: coordinate descent (bounded Brent per edge) "
                      "from beta = 0, the reversal-onset betas" + (" and the mission's betas" if given_v else "")
                      + ", then bounded Nelder-Mead")
        else:
            x, best = _search_simulated(obj, onset_m, active)
            method = (f"coarse simulation search: {n_states(int(n_robots), m):,} states exceed the exact "
                      f"limit of {limit:,}; coordinate descent over beta = {list(SIM_GRID)} x onset, "
                      f"{sim_runs} SSA runs per point, common random numbers (seed {seed})")
        if values is not None and best.score > obj(values).score:
            x, best = np.array(values), obj(values)
    zero = obj(np.zeros(len(edges)))
    if best.score > zero.score:      # never worse than no beta at all
        x, best = np.zeros(len(edges)), zero
        notes.append("no beta improved on beta = 0")
    given_ev = obj(given_v) if given_v is not None else None
    values_out = tuple(float(v) for v in np.asarray(x, dtype=float))
    how = ("exact master equation" if exact else
           f"estimated from time averages of {sim_runs} SSA runs after a burn-in")
    return BetaDesign(beta=beta_matrix(m, edges, values_out), values=values_out, method=method,
                      objective_text=OBJECTIVE_TEXT.format(how=how),
                      evaluation=best, zero=zero, given=given_ev, absorbing=absorbing,
                      onset_target=onset_t, onset_mean=onset_m, bounds=tuple(bounds), fixed=fixed,
                      evaluations=obj.evaluations, notes=tuple(notes), absorption=absorption,
                      objective_fn=obj)


def design_beta(mission, *, limit=MAX_STATES, sim_runs=200, seed=0, threads=None):
    """Design betas for a loaded mission (its K, graph, N, X0 and target)."""
    try:
        return design_beta_for(mission.K, mission.edges, mission.n_robots, mission.initial,
                               mission.target, names=mission.task_names,
                               given=None if mission.beta_auto else mission.beta,
                               limit=limit, sim_runs=sim_runs,
                               seed=seed, threads=threads)
    except ModelError as err:
        raise ModelError(f"{mission.source}: beta design: {err}") from None
