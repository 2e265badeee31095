"""Initial and target allocations: counts per task, or fractions of N.

Fractions are turned into whole robots by **largest-remainder (Hamilton)
rounding**: task i gets ``floor(f_i N)`` robots, and the robots still missing
go one each to the tasks with the largest remainders ``f_i N - floor(f_i N)``;
equal remainders go to the lower task index first. The arithmetic is exact
(decimal fractions as written in the file), so ties are real ties.
Example: ``[0.25, 0.25, 0, 0.5]`` at N = 26 has quotas 6.5, 6.5, 0, 13 and
becomes ``[7, 6, 0, 13]``.
"""

from fractions import Fraction

import numpy as np

from . import fields as f

FRACTION_SUM_TOL = 1e-6


def _exact(value):
    # repr gives the shortest decimal that round-trips: 0.1 -> Fraction(1, 10).
    return Fraction(repr(value)) if isinstance(value, float) else Fraction(value)


def largest_remainder(fractions, n_robots):
    """Whole counts summing to ``n_robots`` from non-negative ``fractions``.

    ``fractions`` are normalised by their sum first (which the loader has
    checked is 1 within 1e-6). Ties in the remainder go to the lower index.
    """
    fr = [_exact(x) for x in fractions]
    total = sum(fr)
    if total <= 0 or any(x < 0 for x in fr):
        raise ValueError("fractions must be non-negative with a positive sum")
    quotas = [x * n_robots / total for x in fr]
    counts = [q.numerator // q.denominator for q in quotas]
    missing = n_robots - sum(counts)
    order = sorted(range(len(fr)), key=lambda i: (-(quotas[i] - counts[i]), i))
    for i in order[:missing]:
        counts[i] += 1
    return counts


def _per_task(node, names, read_value):
    """Values from a list in task order or a ``{task: value}`` mapping (missing = 0)."""
    if node.kind == "seq":
        items = f.sequence(node, length=len(names), what="a list with one entry per task")
        return [read_value(item) for item in items]
    values = [0] * len(names)
    for key, child in node.value.items():
        if key not in names:
            raise child.error(f"unknown task {key!r}{f.suggestion(key, names)}", at_key=True)
        values[names.index(key)] = read_value(child)
    return values


def read_allocation(node, names, n_robots):
    """Counts per task (np.ndarray of int) for ``initial`` or ``target``.

    Forms: ``[4, 0, 0, 0]``, ``{t1: 4}`` (tasks not named hold 0) or
    ``{fractions: [0.25, 0.25, 0, 0.5]}`` (or ``{fractions: {t1: 0.5, ...}}``).
    """
    form = "a list of counts, a {task: count} mapping or {fractions: [...]}"
    if node.kind not in ("seq", "map"):
        raise node.error(f"must be {form}, got {f.describe(node)}")
    if node.kind == "map" and "fractions" in node.value:
        fnode = node.value["fractions"]
        others = [k for k in node.value if k != "fractions"]
        if others:
            raise node.value[others[0]].error(
                f"cannot mix fractions with other keys ({others[0]!r})", at_key=True)
        if fnode.kind not in ("seq", "map"):
            raise fnode.error(f"must be a list of fractions in task order or a {{task: fraction}} "
                              f"mapping, got {f.describe(fnode)}")
        fracs = _per_task(fnode, names, lambda n: f.number(n, 0, 1))
        total = sum(fracs)
        if abs(total - 1.0) > FRACTION_SUM_TOL:
            raise fnode.error(f"fractions sum to {total:.9g}, not 1")
        return np.array(largest_remainder(fracs, n_robots), dtype=int)
    counts = _per_task(node, names, lambda n: f.integer(n, 0, what="a whole number of robots (>= 0)"))
    total = sum(counts)
    if total != n_robots:
        raise node.error(f"counts sum to {total}, but N is {n_robots}")
    return np.array(counts, dtype=int)
