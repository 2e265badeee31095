"""Stochastic switching decisions from the live X: an exact event-driven scheduler.

The rates are the model's one rate function (:func:`ground_station.model.rates.edge_rate_pair`,
``K[j, i]`` the flow from i to j, one symmetric beta per edge) on the fleet's
live counts X. Every term of the rate of ``i -> j`` carries a factor ``X_i``,
so it is ``X_i`` boats each switching at ``rate / X_i`` (docs/model.md,
"Per-robot switching"); only the boats eligible at ``i`` carry that hazard,
so the rate the scheduler uses is ``rate(i -> j) * E_i / X_i`` with ``E_i``
the eligible (or, transit-aware, settled) boats at ``i``. With every boat
eligible this is the model's rate exactly.

Rates change only when X or eligibility changes. Then (and after every
decision) the one exponential clock of the total rate is redrawn from that
instant; exponential clocks are memoryless, so this is the exact
(Gillespie direct-method) law. A decision picks the transition with
probability proportional to its rate and the boat uniformly among those
eligible at the source, and is recorded in the fleet at once
(:meth:`Fleet.command_sent`), so a second decision in the same frame sees it.

Only the edges at tasks whose counts or eligible sets changed are
recomputed; a frame with nothing due and nothing changed costs two
comparisons. Randomness comes only from the ``numpy.random.Generator``
passed in, in a fixed order (clock, transition, boat): same seed and same
inputs give the same decisions.

Call order per frame at ``t``: :meth:`advance` ``(t)`` first (events due up
to ``t`` under the rates that held until ``t``), send its decisions, then
feed the frame's poses and telemetry to the fleet and ``fleet.tick(t)``;
the allocator picks the change up (at ``fleet.changed_s``) on the next call.

What it consumes, for replay (:mod:`ground_station.replay`): the fleet's
changes (``Fleet.journal``), the times it was asked to look at them
(:meth:`on_change`, heard by :attr:`Allocator.journal` as ``journal(t_s,
advanced_s)``, with the horizon of the last :meth:`advance` before it) and the
horizon of its last :meth:`advance`. Those, the generator's state at the start
and the same beta give the same decisions.
"""

import math
from dataclasses import dataclass

import numpy as np

from ..model.rates import EdgeRates, edge_rate_pair


@dataclass(frozen=True)
class Decision:
    """Tell ``boat`` (name; ``boat_index`` in the fleet) to switch from task ``src`` to ``dst`` (0-based) at ``t_s``."""

    boat: str
    boat_index: int
    src: int
    dst: int
    t_s: float


class Allocator:
    """Exact stochastic switching on a :class:`~ground_station.daemon.fleet.Fleet`.

    ``beta``: symmetric M x M (1/(s*robot)); default the mission's (designed when it says ``beta: auto``).
    ``transit_aware``: a boat in transit is not eligible until it arrives.
    ``start_s``: the time (s) the clock starts from.
    """

    def __init__(self, mission, fleet, rng, transit_aware=False, beta=None, start_s=0.0):
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a seeded numpy.random.Generator")
        if beta is None:
            if mission.beta_auto:
                from ..model.beta_design import design_beta

                beta = design_beta(mission).beta
            else:
                beta = mission.beta
        self.edge_rates = er = EdgeRates(mission.K, beta, mission.edges)
        self.fleet = fleet
        self.rng = rng
        self.transit_aware = bool(transit_aware)
        self.n_edges = n_e = len(er.edges)
        self._i, self._j = er.i.tolist(), er.j.tolist()
        self._k_ji, self._k_ij, self._b = er.k_ji.tolist(), er.k_ij.tolist(), er.b.tolist()
        self.src, self.dst = er.src.tolist(), er.dst.tolist()
        self._incident = [[] for _ in range(er.n_tasks)]
        for e, (i, j) in enumerate(er.edges):
            self._incident[i].append(e)
            self._incident[j].append(e)
        self._rates = np.zeros(2 * n_e)   # per directed transition, 1/s (the scheduler's, eligibility applied)
        self._cum = np.zeros(2 * n_e)
        self.total_rate = 0.0             # 1/s
        self._next_s = math.inf           # time of the next switch under the current rates, s
        self._t_s = float(start_s)        # time of the last redraw, s
        self._seen = None
        self.advanced_s = -math.inf       # the horizon of the last advance(), s
        self.journal = None               # callable(t_s, advanced_s) on every on_change, or None
        fleet.take_dirty()
        self._sync(range(n_e), self._t_s)

    # ---- rates ----------------------------------------------------------
    def _edge(self, e):
        fleet, settled = self.fleet, self.transit_aware
        i, j = self._i[e], self._j[e]
        x_i, x_j = fleet.count(i), fleet.count(j)
        r_ij, r_ji = edge_rate_pair(self._k_ji[e], self._k_ij[e], self._b[e], float(x_i), float(x_j))
        self._rates[e] = r_ij * fleet.n_eligible(i, settled) / x_i if x_i else 0.0
        self._rates[e + self.n_edges] = r_ji * fleet.n_eligible(j, settled) / x_j if x_j else 0.0

    def _sync(self, edges, t_s):
        for e in edges:
            self._edge(e)
        self._seen = self.fleet.version
        np.cumsum(self._rates, out=self._cum)
        self.total_rate = float(self._cum[-1])
        self._t_s = t_s
        if self.total_rate > 0:
            self._next_s = t_s + self.rng.standard_exponential() / self.total_rate
        else:
            self._next_s = math.inf

    def on_change(self, t_s):
        """X or eligibility changed at ``t_s``: recompute the affected edges and redraw the clock."""
        if self.journal is not None:
            self.journal(t_s, self.advanced_s)
        self._redraw(t_s)

    def _redraw(self, t_s):
        edges = {e for task in self.fleet.take_dirty() for e in self._incident[task]}
        self._sync(sorted(edges), max(float(t_s), self._t_s))

    def _catch_up(self):
        if self.fleet.version != self._seen:
            self.on_change(self.fleet.changed_s)

    @property
    def next_event_s(self):
        """Time (s) of the next switch given the current rates (a pending fleet change is taken first)."""
        self._catch_up()
        return self._next_s

    @property
    def rates(self):
        """Rates (1/s) of the directed transitions ``src[t] -> dst[t]`` as the scheduler uses them."""
        self._catch_up()
        return self._rates.copy()

    # ---- decisions ------------------------------------------------------
    def advance(self, t_s):
        """Decisions due by ``t_s`` (seconds), in time order; each is already recorded in the fleet."""
        out = []
        while True:
            self._catch_up()
            if self._next_s > t_s:
                self.advanced_s = max(self.advanced_s, float(t_s))
                return out
            out.append(self._fire(self._next_s))

    def _fire(self, t_s):
        u = self.rng.random() * self.total_rate
        tr = int(np.searchsorted(self._cum, u, side="right"))
        if tr == len(self._cum):  # u rounded up to the total: the last transition with a rate
            tr = int(np.flatnonzero(self._rates)[-1])
        src, dst = self.src[tr], self.dst[tr]
        k = int(self.rng.integers(self.fleet.n_eligible(src, self.transit_aware)))
        boat = self.fleet.pick(src, k, self.transit_aware)
        self.fleet.command_sent(boat, dst, t_s, by="decision")
        self._redraw(t_s)  # the decision changed X or eligibility; at least renew the clock
        return Decision(self.fleet.boats[boat], int(boat), int(src), int(dst), float(t_s))
