"""Onboard switching: the boat draws its own switches from the counts X the station broadcasts.

Under a mission's ``switching: onboard`` (docs/protocol.md, "Onboard
switching") the station sends the configuration (FLOTILLA_SWITCH_TASKS: task
centres, circle radius, seed; FLOTILLA_SWITCH_EDGES: per edge {i, j} the
gains K[j,i], K[i,j] (1/s) and beta (1/(s*robot))) and the live counts X
(FLOTILLA_COUNTS, with an epoch that changes with X).  A boat at task i
leaves for a neighbour j at the per-robot rate of docs/model.md::

    a_ij = K[j,i] X_i - beta X_i X_j        a_ji = K[i,j] X_j - beta X_i X_j
    rate(i -> j) = max(a_ij, 0) + max(-a_ji, 0),  per robot: rate / X_i

(the reversed negative rate of j -> i is a rate for the boats at i).  The
boat keeps one exponential clock of its total rate of leaving i, redrawn
whenever its inputs change (a new epoch, its own switch, a new task, a new
configuration, becoming eligible); exponential clocks are memoryless, so
this is exact.  When it fires, the destination is drawn in proportion to
the rates.  The boat then applies its own switch to its copy of X until
the station's next epoch, and reports it (FLOTILLA_SWITCH).

Randomness: xorshift32 (13, 17, 5), seeded from the configuration's seed
and the boat's system id through murmur3's finaliser; integer arithmetic
masked to 32 bits, the same on every MicroPython port and in the firmware.
A uniform is 24 bits, ``((s >> 8) + 1) / 2**24`` in (0, 1], exact in a
float32.  Times are ``ticks_ms`` values (ticks_diff only); a delay longer
than MAX_DELAY_MS only schedules a redraw then.
"""

from math import log

from micropython import const

import mavlink_table as D

_MASK = const(0xFFFFFFFF)
MAX_DELAY_MS = const(1 << 28)        # a clock further out than this (3.1 days) is redrawn then
_UNIT = 1.0 / 16777216.0             # 2**-24


def mix32(h):
    """murmur3's 32-bit finaliser."""
    h ^= h >> 16
    h = (h * 0x85EBCA6B) & _MASK
    h ^= h >> 13
    h = (h * 0xC2B2AE35) & _MASK
    h ^= h >> 16
    return h


def seed_state(seed, sysid):
    """The generator's first state for this boat (never 0)."""
    s = mix32((seed ^ ((sysid * 0x9E3779B9) & _MASK)) & _MASK)
    return s if s else 0x6D2B79F5


def xorshift32(s):
    s ^= (s << 13) & _MASK
    s ^= s >> 17
    s ^= (s << 5) & _MASK
    return s


def leave_rates(table, x, i):
    """``[(j, rate per robot in 1/s), ...]`` of leaving task ``i`` for each neighbour.

    ``table``: ``[(a, b, K[b,a], K[a,b], beta), ...]`` per edge {a, b};
    ``x``: counts per task.  The boat is at ``i``, so X_i counts at least 1.
    """
    xi = x[i] if x[i] > 0 else 1
    out = []
    for a, b, kf, kr, beta in table:
        if a == i:
            j, k_out, k_in = b, kf, kr
        elif b == i:
            j, k_out, k_in = a, kr, kf
        else:
            continue
        xj = x[j]
        both = beta * xi * xj
        a_out = k_out * xi - both      # raw rate of i -> j
        a_in = k_in * xj - both        # raw rate of j -> i: reversed when negative
        r = 0.0
        if a_out > 0.0:
            r += a_out
        if a_in < 0.0:
            r -= a_in
        out.append((j, r / xi))
    return out


def delay_ms(state, total):
    """Milliseconds (float) of an exponential draw at ``total`` 1/s from the state ``state``."""
    return -log(((state >> 8) + 1) * _UNIT) / total * 1000.0


def pick(state, rates, total):
    """The destination drawn in proportion to ``rates`` with the uniform of ``state``."""
    u = (state >> 8) * _UNIT * total
    cum = 0.0
    last = -1
    for j, r in rates:
        if r > 0.0:
            cum += r
            last = j
            if u < cum:
                return j
    return last      # u rounded up to the total: the last destination with a rate


class Switcher:
    """One boat's switching state; the boat feeds it messages and polls it each pass."""

    def __init__(self, sysid):
        self.sysid = sysid
        self.config = 0           # configuration id held, 0: none
        self.n_tasks = 0
        self.pos = []             # task centres (m, m)
        self.radius = 0.0         # m, MAVLink sign rule (positive clockwise)
        self.table = []           # per edge (a, b, K[b,a], K[a,b], beta); None until received
        self._missing = 0         # edges not received yet
        self.rng = 0
        self.x = []
        self.epoch = -1
        self.flags = 0
        self.have_counts = False
        self.counts_at = 0
        self.due = None           # ticks of the next clock event, None: no event
        self.due_switch = False   # the event is a switch (else a redraw at MAX_DELAY_MS)
        self.armed = False        # the clock is valid for the current inputs
        self.drawn_task = -1
        self.switches = 0         # switches since boot
        self.report = None        # the last switch: (time_boot_ms, switches, epoch, src, dst)
        self.repeats = 0          # telemetry cycles that still repeat the report

    # --- messages from the station -------------------------------------------
    def on_tasks(self, m):
        cfg = m["config"]
        if cfg == self.config or not 1 <= cfg <= 255:
            return
        n = m["n_tasks"]
        e = m["n_edges"]
        if not (1 <= n <= D.SWITCH_MAX_TASKS and 1 <= e <= D.SWITCH_MAX_EDGES):
            return
        self.config = cfg
        self.n_tasks = n
        self.pos = [(m["x"][k] / 1000.0, m["y"][k] / 1000.0) for k in range(n)]
        self.radius = m["radius"]
        self.table = [None] * e
        self._missing = e
        self.rng = seed_state(m["seed"], self.sysid)
        self.have_counts = False
        self.epoch = -1
        self.armed = False

    def on_edges(self, m):
        if m["config"] != self.config or m["n_edges"] != len(self.table):
            return
        base = m["edge_base"]
        n = self.n_tasks
        for s in range(D.SWITCH_EDGES_PER_MESSAGE):
            k = base + s
            if k >= len(self.table):
                break
            a, b = m["i"][s], m["j"][s]
            if a >= n or b >= n or a == b:
                continue
            if self.table[k] is None:
                self._missing -= 1
            self.table[k] = (a, b, m["k_fwd"][s], m["k_rev"][s], m["beta"][s])
        self.armed = False

    def on_counts(self, m, now):
        if m["config"] != self.config or self._missing:
            return
        self.counts_at = now
        if m["flags"] != self.flags:
            self.flags = m["flags"]
            self.armed = False
        if not self.have_counts or m["epoch"] != self.epoch:
            self.x = m["x"][:self.n_tasks]
            self.epoch = m["epoch"]
            self.have_counts = True
            self.armed = False

    # --- the clock ---------------------------------------------------------------
    def _eligible(self, now, task, state, diff):
        if not self.have_counts:
            return False
        if diff(now, self.counts_at) > D.SWITCH_COUNTS_TIMEOUT_MS:
            self.have_counts = False     # stale: wait for fresh counts (no wrap-around later)
            return False
        if not self.flags & D.FLOTILLA_COUNTS_FLAGS_ENABLED or task >= self.n_tasks:
            return False
        if state == D.FLOTILLA_BOAT_STATE_CIRCLE:
            return True
        return state == D.FLOTILLA_BOAT_STATE_GO and not self.flags & D.FLOTILLA_COUNTS_FLAGS_SETTLED_ONLY

    def _next(self):
        self.rng = xorshift32(self.rng)
        return self.rng

    def _draw(self, now, task, add):
        self.armed = True
        self.drawn_task = task
        total = 0.0
        for _j, r in leave_rates(self.table, self.x, task):
            total += r
        if not total > 0.0:
            self.due = None
            return
        ms = delay_ms(self._next(), total)
        if ms >= MAX_DELAY_MS:
            self.due = add(now, MAX_DELAY_MS)
            self.due_switch = False
        else:
            self.due = add(now, int(ms))
            self.due_switch = True

    def poll(self, now, task, state, clock, uptime_ms):
        """The task to switch to now (the switch is applied and reported here), or -1."""
        if not self._eligible(now, task, state, clock.ticks_diff):
            self.armed = False
            self.due = None
            return -1
        if not self.armed or task != self.drawn_task:
            self._draw(now, task, clock.ticks_add)
        if self.due is None or clock.ticks_diff(now, self.due) < 0:
            return -1
        if not self.due_switch:
            self._draw(now, task, clock.ticks_add)
            return -1
        rates = leave_rates(self.table, self.x, task)
        total = 0.0
        for _j, r in rates:
            total += r
        dst = pick(self._next(), rates, total)
        if self.x[task] > 0:
            self.x[task] -= 1
        self.x[dst] += 1
        self.switches = (self.switches + 1) & 0xFFFF
        self.report = (uptime_ms & 0xFFFFFFFF, self.switches, self.epoch & 0xFFFF, task, dst)
        self.repeats = D.SWITCH_REPORT_REPEATS
        self.armed = False
        return dst

    def report_values(self):
        t, n, epoch, src, dst = self.report
        return {"time_boot_ms": t, "switches": n, "epoch": epoch, "src": src, "dst": dst}
