"""The ``gains`` and ``beta`` sections, and whether the gains can hold the target.

Directed keys ``"src->dst"`` name the flow from ``src`` to ``dst``, stored as
``K[dst, src]`` (docs/model.md). Undirected keys ``"a-b"`` name an edge.

Per-task beta rule: an edge ``{i, j}`` gets ``(beta_i + beta_j) / 2`` and the
same value serves both directions, so the mean dynamics stay independent of
beta (docs/model.md, "The beta term, edge by edge").
"""

import re

import numpy as np

from ..model.gains import GainError, check_structure, closed_class, gain_matrix, stationary_mean
from . import fields as f
from .types import GainDesignSpec

BETA_RULES = {
    "scalar": "scalar",
    "per_task": "per-task (mean of endpoints)",
    "per_edge": "per-edge",
    "auto": "auto",
}

_DIRECTED = re.compile(r"\s*([^\s>-]+)\s*->\s*([^\s>-]+)\s*\Z")
_UNDIRECTED = re.compile(r"\s*([^\s>-]+)\s*-\s*([^\s>-]+)\s*\Z")


def _task_pair(node, key, names, pattern, form):
    """(i, j) task indices from a key like "t1->t2"; errors at the key's line."""
    m = pattern.match(key)
    if not m:
        raise node.error(f"key {key!r} must be written {form}", at_key=True)
    ij = []
    for name in m.groups():
        if name not in names:
            raise node.error(f"unknown task {name!r} in {key!r}{f.suggestion(name, names)}", at_key=True)
        ij.append(names.index(name))
    if ij[0] == ij[1]:
        raise node.error(f"{key!r} is a self-loop", at_key=True)
    return tuple(ij)


def _directed_rates(node, names, edge_set, lo_open=False):
    """``{(src, dst): rate}`` from a mapping of "src->dst" keys, all on edges."""
    items = f.keyed(node, 'a mapping of "src->dst": rate (1/s)')
    rates, first = {}, {}
    for key, child in items.items():
        src, dst = _task_pair(child, key, names, _DIRECTED, '"src->dst" (flow from src to dst)')
        label = f"{names[src]}->{names[dst]}"
        if (src, dst) in rates:
            raise child.error(f"{label} is given twice (first on line {first[(src, dst)]})", at_key=True)
        if tuple(sorted((src, dst))) not in edge_set:
            raise child.error(f"{names[src]}-{names[dst]} is not an edge of graph", at_key=True)
        rates[(src, dst)] = f.number(child, 0, lo_open=lo_open, unit="1/s")
        first[(src, dst)] = child.key_line
    return rates


def read_gains(node, names, edges, target):
    """(K, gain_source, gain_design) from the ``gains`` section."""
    m = f.mapping(node, ("explicit", "design"), what="a mapping with explicit or design")
    if ("explicit" in m) == ("design" in m):
        problem = "give exactly one of explicit or design" if m else "needs explicit or design"
        raise node.error(problem)
    edge_set = set(edges)
    if "explicit" in m:
        rates = _directed_rates(m["explicit"], names, edge_set)
        for i, j in edges:
            for src, dst in ((i, j), (j, i)):
                if (src, dst) not in rates:
                    raise m["explicit"].child_error(
                        f"{names[src]}->{names[dst]}",
                        "missing: every edge needs a rate in both directions (write 0 to forbid one)")
        return gain_matrix(len(names), rates), "explicit", None
    dnode = m["design"]
    d = f.mapping(dnode, ("min_outflow", "max_rate"), ("min_outflow",),
                  what="a mapping with min_outflow (and optional max_rate)")
    spec = GainDesignSpec(
        min_outflow=f.number(d["min_outflow"], 0, lo_open=True, unit="1/s"),
        max_rate=_directed_rates(d["max_rate"], names, edge_set) if "max_rate" in d else {},
    )
    from ..model.design import DesignError, design_gains

    try:
        result = design_gains(len(names), list(edges), np.asarray(target, dtype=float), spec, names=names)
    except (DesignError, GainError) as err:
        raise dnode.error(f"cannot design gains: {err}") from None
    return np.asarray(result.K, dtype=float), "designed", result


def check_target_held(K, edges, names, target, tolerance, target_node, gains_node):
    """Raise unless K's stationary mean holds ``target`` within ``tolerance`` robots per task."""
    try:
        check_structure(K, edges, names)
    except GainError as err:
        raise gains_node.error(str(err)) from None
    lead = "the gains cannot hold this target"
    try:
        held = closed_class(K)
    except GainError as err:
        raise target_node.error(f"{lead}: {err}") from None
    for i, want in enumerate(target):
        if want > 0 and i not in held:
            tasks = ", ".join(names[k] for k in held)
            raise target_node.error(
                f"{lead}: {names[i]} should hold {int(want)} robots but the gains drain it "
                f"(robots end up only at {tasks})")
    n = int(np.sum(target))
    mean = stationary_mean(K, n)
    dev = np.abs(mean - np.asarray(target, dtype=float))
    w = int(np.argmax(dev))
    if dev[w] > tolerance:
        shown = ", ".join(f"{x:.2f}" for x in mean)
        raise target_node.error(
            f"{lead}: their stationary mean is [{shown}] robots, {names[w]} is {dev[w]:.2f} from "
            f"its target {int(target[w])} (target_tolerance {tolerance:g} robots)")
    return mean


def read_beta(node, names, edges):
    """(beta matrix or None for auto, beta_rule) from the ``beta`` section."""
    m_tasks = len(names)
    beta = np.zeros((m_tasks, m_tasks))
    if node is None:
        return beta, BETA_RULES["scalar"]
    form = "a number (1/(s*robot)), auto, {per_task: {...}} or {per_edge: {...}}"
    if node.kind == "scalar" and isinstance(node.value, str):
        if node.value != "auto":
            raise node.error(f"must be {form}, got {node.value!r}{f.suggestion(node.value, ['auto'])}")
        return None, BETA_RULES["auto"]
    if node.kind == "scalar":
        b = f.number(node, 0, unit="1/(s*robot)")
        for i, j in edges:
            beta[i, j] = beta[j, i] = b
        return beta, BETA_RULES["scalar"]
    if node.kind != "map":
        raise node.error(f"must be {form}, got {f.describe(node)}")
    m = f.mapping(node, ("per_task", "per_edge"))
    if len(m) != 1:
        raise node.error("give exactly one of per_task or per_edge")
    if "per_task" in m:
        pnode = m["per_task"]
        items = f.keyed(pnode, "a mapping {task: beta}")
        per = {}
        for key, child in items.items():
            if key not in names:
                raise child.error(f"unknown task {key!r}{f.suggestion(key, names)}", at_key=True)
            per[names.index(key)] = f.number(child, 0, unit="1/(s*robot)")
        for i, name in enumerate(names):
            if i not in per:
                raise pnode.child_error(name, "missing: per_task needs a beta for every task")
        for i, j in edges:
            beta[i, j] = beta[j, i] = 0.5 * (per[i] + per[j])
        return beta, BETA_RULES["per_task"]
    enode = m["per_edge"]
    items = f.keyed(enode, 'a mapping {"a-b": beta}')
    edge_set, first = set(edges), {}
    for key, child in items.items():
        i, j = sorted(_task_pair(child, key, names, _UNDIRECTED, '"a-b" (an undirected edge)'))
        if (i, j) in first:
            raise child.error(f"edge {names[i]}-{names[j]} is given twice (first on line {first[(i, j)]})",
                              at_key=True)
        if (i, j) not in edge_set:
            raise child.error(f"{names[i]}-{names[j]} is not an edge of graph", at_key=True)
        beta[i, j] = beta[j, i] = f.number(child, 0, unit="1/(s*robot)")
        first[(i, j)] = child.key_line
    return beta, BETA_RULES["per_edge"]
