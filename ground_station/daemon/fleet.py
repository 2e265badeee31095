"""Fleet state from mocap poses, boat telemetry and the commands sent: the live X.

Pure and clock-driven: every call carries its time ``t_s`` (seconds on the
daemon's one clock, the HIL's simulated clock in lockstep); nothing here
reads a clock, a socket or a random source. ``docs/allocator.md`` has the
rules; in short, per boat:

* **lost**: no valid pose for more than ``lost_s`` (1 s) or no telemetry for
  more than ``silent_lost_s`` (5 s). Out of the team: not in X.
* **estopped**: its last telemetry says ESTOP. Out of the team: not in X.
* **held**: the operator holds or e-stopped it (:meth:`set_held`, until
  released). Out of the team: not in X, so never chosen to switch.
* **silent**: no telemetry for more than ``silent_s`` (3 s: three missed
  1 Hz statuses). In X where it counts, but not eligible to switch.
* **stale**: no valid pose for more than ``stale_s`` (100 ms). In X, not eligible.
* **at_task**: arrived (inside ``capture_radius_m`` of its commanded task,
  latched until the next command) or, never commanded, found inside the
  capture radius of a task.
* **transit**: commanded to a task it has not reached yet (or never
  commanded and not near any task: then it counts nowhere).

Where a boat counts (the policy): ``"commanded"`` (the paper's: at its
commanded task from the moment the command is sent) or ``"arrivals"`` (at
the last task it arrived at, until it arrives at the new one).

Eligible boats at a task are those counted there that are neither stale nor
silent; *settled* ones are eligible and not in transit (the transit-aware
allocator draws only from those). Counts and eligible sets are kept
incrementally: :meth:`tick` compares the derived state of every boat in a
few numpy operations and touches Python objects only for boats that changed.

:attr:`Fleet.journal` (None, or a callable) hears every change as it is made:
``journal(by, t_s, boats, where, eligible, settled, subject)`` with ``by`` what
made it (``"tick"``, ``"command"``, ``"decision"``: a command from the
allocator, ``"held"``), ``subject`` the boat index a command or hold was for
(None for a tick) and per boat that moved (indices, in the order they were
applied) its new task counted at, eligible at and settled at (-1: none). A
decision is journaled even when it moved nothing. The daemon
records it (``/daemon/fleet``) and :mod:`ground_station.replay` feeds it back
through :meth:`apply_changes`, which makes the same changes in the same order,
so the eligible sets (and the allocator's pick by position) come out the same.
"""

import math

import numpy as np

POLICIES = ("commanded", "arrivals")
STATES = ("at_task", "transit", "stale", "silent", "estopped", "lost", "held")
AT_TASK, TRANSIT, STALE, SILENT, ESTOPPED, LOST, HELD = range(len(STATES))
ESTOP_STATE = 4  # FLOTILLA_BOAT_STATE ESTOP (docs/protocol.md)


class _Members:
    """Boats of one task in a list with O(1) add, remove and pick by position."""

    __slots__ = ("items", "pos")

    def __init__(self):
        self.items = []
        self.pos = {}

    def add(self, boat):
        self.pos[boat] = len(self.items)
        self.items.append(boat)

    def remove(self, boat):
        k = self.pos.pop(boat)
        last = self.items.pop()
        if last != boat:
            self.items[k] = last
            self.pos[last] = k


class Fleet:
    """Per-boat state, counts per task (X) and eligible boats, driven by ``t_s`` arguments.

    ``boats``: names in index order (default: the mission's team, or
    ``boat1..boatN`` when the team is given as a number). Boats are passed to
    every method by index (int) or name (str).
    """

    def __init__(self, mission, capture_radius_m, stale_s=0.1, lost_s=1.0, silent_s=3.0,
                 silent_lost_s=5.0, policy="commanded", boats=None):
        if policy not in POLICIES:
            raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
        if not capture_radius_m > 0:
            raise ValueError(f"capture_radius_m must be > 0 m, got {capture_radius_m}")
        if not (0 < stale_s <= lost_s and 0 < silent_s <= silent_lost_s):
            raise ValueError("need 0 < stale_s <= lost_s and 0 < silent_s <= silent_lost_s (seconds)")
        if boats is None:
            boats = [b.name for b in mission.boats] or [f"boat{i + 1}" for i in range(mission.n_robots)]
        self.boats = tuple(boats)
        self.index = {name: i for i, name in enumerate(self.boats)}
        if len(self.index) != len(self.boats):
            raise ValueError("boat names must be unique")
        self.policy = policy
        self.capture_radius_m = float(capture_radius_m)
        self.stale_s, self.lost_s = float(stale_s), float(lost_s)
        self.silent_s, self.silent_lost_s = float(silent_s), float(silent_lost_s)
        self.task_xy_m = np.array([t.position_m for t in mission.tasks], dtype=float)  # (M, 2)
        self.n_tasks = m = len(self.task_xy_m)
        n = len(self.boats)
        # inputs
        self._pose_s = np.full(n, -np.inf)        # time of the last valid pose, s
        self._tel_s = np.full(n, -np.inf)         # time of the last telemetry, s
        self._xy_m = np.full((n, 2), np.nan)      # last valid position, m
        self._yaw_rad = np.full(n, np.nan)
        self._estop = np.zeros(n, dtype=bool)
        self._held = np.zeros(n, dtype=bool)           # held by the operator (set_held)
        self._cmd = np.full(n, -1, dtype=np.int64)     # commanded task, -1 none yet
        self._home = np.full(n, -1, dtype=np.int64)    # last task arrived at (or found at), -1 none
        self._arrived = np.zeros(n, dtype=bool)        # at its commanded task since the command
        # derived (what tick last applied)
        self._where = np.full(n, -1, dtype=np.int64)   # task counted at, -1 not in X
        self._elig = np.full(n, -1, dtype=np.int64)
        self._settled = np.full(n, -1, dtype=np.int64)
        self._code = np.full(n, LOST, dtype=np.int64)
        self._counts = [0] * m
        self._eligible = [_Members() for _ in range(m)]
        self._settled_sets = [_Members() for _ in range(m)]
        self.version = 0            # bumps whenever X or an eligible/settled set changes
        self.changed_s = -math.inf  # time of the latest such change, s
        self._dirty = set()         # tasks whose count or eligible sets changed since take_dirty()
        self._all = np.arange(n)
        self.journal = None         # callable(by, t_s, boats, where, eligible, settled, subject) or None

    # ---- inputs ---------------------------------------------------------
    def _ix(self, boat):
        return boat if isinstance(boat, (int, np.integer)) else self.index[boat]

    def update_pose(self, boat, x_m, y_m, yaw_rad, t_s, valid=True):
        """One mocap pose (tank frame, m and rad) at ``t_s``; invalid poses are ignored.

        Takes effect at the next :meth:`tick`.
        """
        if not valid:
            return
        i = self._ix(boat)
        self._xy_m[i, 0] = x_m
        self._xy_m[i, 1] = y_m
        self._yaw_rad[i] = yaw_rad
        self._pose_s[i] = t_s

    def update_poses(self, boats, x_m, y_m, t_s, valid=None):
        """A whole mocap frame at once: arrays of boat indices, x and y (m), optional validity."""
        boats = np.asarray(boats, dtype=np.int64)
        x_m, y_m = np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float)
        if valid is not None:
            keep = np.asarray(valid, dtype=bool)
            boats, x_m, y_m = boats[keep], x_m[keep], y_m[keep]
        self._xy_m[boats, 0] = x_m
        self._xy_m[boats, 1] = y_m
        self._pose_s[boats] = t_s

    def update_telemetry(self, boat, status, t_s):
        """A FLOTILLA_BOAT_STATUS (or HEARTBEAT) heard at ``t_s``; ``status['state']`` is
        FLOTILLA_BOAT_STATE (int, ESTOP = 4) or its name. Takes effect at the next :meth:`tick`."""
        i = self._ix(boat)
        self._tel_s[i] = t_s
        state = status.get("state")
        self._estop[i] = state == ESTOP_STATE or (isinstance(state, str) and state.upper() == "ESTOP")

    def command_sent(self, boat, task, t_s, by="command"):
        """A go command to ``task`` (0-based) was sent at ``t_s``. Takes effect at once
        (the allocator's next draw in the same frame must see it); idempotent. ``by``:
        who sent it, for the :attr:`journal` (``"decision"``: the allocator)."""
        i = self._ix(boat)
        task = int(task)
        if not 0 <= task < self.n_tasks:
            raise ValueError(f"task {task} is not one of the mission's {self.n_tasks} tasks")
        if self._cmd[i] == task:
            if by == "decision" and self.journal is not None:
                self.journal(by, t_s, [], [], [], [], int(i))
            return
        self._cmd[i] = task
        self._arrived[i] = False
        self._apply(np.array([i]), t_s, by, int(i))

    def set_held(self, boat, held, t_s):
        """The operator holds (or e-stops) ``boat``, or releases it, at ``t_s``: a held
        boat is out of X until released. Takes effect at once, like :meth:`command_sent`."""
        i = self._ix(boat)
        self._held[i] = bool(held)
        self._apply(np.array([i]), t_s, "held", int(i))

    def tick(self, t_s):
        """Arrivals, placements and timeouts at ``t_s``; updates X and the eligible sets.

        Returns True when X or an eligible set changed.
        """
        self._arrivals()
        return self._apply(slice(None), t_s, "tick")

    # ---- derivation -----------------------------------------------------
    def _arrivals(self):
        r2 = self.capture_radius_m ** 2
        seen = np.isfinite(self._pose_s)
        going = np.flatnonzero(seen & (self._cmd >= 0) & ~self._arrived)
        if going.size:
            d = self._xy_m[going] - self.task_xy_m[self._cmd[going]]
            hit = going[(d * d).sum(axis=1) <= r2]
            self._arrived[hit] = True
            self._home[hit] = self._cmd[hit]
        unplaced = np.flatnonzero(seen & (self._cmd < 0) & (self._home < 0))
        if unplaced.size:
            d = self._xy_m[unplaced, None, :] - self.task_xy_m[None, :, :]
            d2 = (d * d).sum(axis=2)
            near = d2.argmin(axis=1)
            ok = d2[np.arange(unplaced.size), near] <= r2
            self._home[unplaced[ok]] = near[ok]
            self._arrived[unplaced[ok]] = True

    def _derive(self, sel, t_s):
        """(where, eligible, settled, state code) of the boats ``sel`` at ``t_s``: the one rule."""
        age_pose = t_s - self._pose_s[sel]
        age_tel = t_s - self._tel_s[sel]
        stale = age_pose > self.stale_s
        silent = age_tel > self.silent_s
        lost = (age_pose > self.lost_s) | (age_tel > self.silent_lost_s)
        estop = self._estop[sel]
        held = self._held[sel]
        arrived = self._arrived[sel]
        where = self._home[sel]
        if self.policy == "commanded":
            cmd = self._cmd[sel]
            where = np.where(cmd >= 0, cmd, where)
        where = np.where(lost | estop | held, -1, where)
        unfit = stale | silent
        elig = np.where(unfit, -1, where)
        settled = np.where(arrived, elig, -1)
        # precedence, lowest first: transit < at_task < stale < silent < held < estopped < lost
        code = np.where(arrived, AT_TASK, TRANSIT)
        code = np.where(stale, STALE, code)
        code = np.where(silent, SILENT, code)
        code = np.where(held, HELD, code)
        code = np.where(estop, ESTOPPED, code)
        code = np.where(lost, LOST, code)
        return where, elig, settled, code

    def _apply(self, sel, t_s, by, subject=None):
        where, elig, settled, code = self._derive(sel, t_s)
        self._code[sel] = code
        idx = self._all if isinstance(sel, slice) else sel
        moved = np.flatnonzero((where != self._where[sel]) | (elig != self._elig[sel])
                               | (settled != self._settled[sel]))
        if moved.size == 0:
            if by == "decision" and self.journal is not None:
                self.journal(by, t_s, [], [], [], [], subject)
            return False
        change = (idx[moved].tolist(), where[moved].tolist(), elig[moved].tolist(),
                  settled[moved].tolist())
        self._commit(*change, t_s)
        if self.journal is not None:
            self.journal(by, t_s, *change, subject)
        return True

    def apply_changes(self, boats, where, eligible, settled, t_s):
        """Make recorded changes (a :attr:`journal` entry) at ``t_s``: per boat index its
        new task counted at, eligible at, settled at (-1 none). For replay: the states
        and positions (poses, telemetry) behind them are not needed."""
        self._commit([int(b) for b in boats], [int(w) for w in where],
                     [int(e) for e in eligible], [int(s) for s in settled], t_s)

    def _commit(self, boats, where, elig, settled, t_s):
        dirty = self._dirty
        for i, new_w, new_e, new_s in zip(boats, where, elig, settled):
            old = int(self._where[i])
            if old != new_w:
                if old >= 0:
                    self._counts[old] -= 1
                    dirty.add(old)
                if new_w >= 0:
                    self._counts[new_w] += 1
                    dirty.add(new_w)
                self._where[i] = new_w
            for table, sets, new in ((self._elig, self._eligible, new_e),
                                     (self._settled, self._settled_sets, new_s)):
                old = int(table[i])
                if old != new:
                    if old >= 0:
                        sets[old].remove(i)
                        dirty.add(old)
                    if new >= 0:
                        sets[new].add(i)
                        dirty.add(new)
                    table[i] = new
        self.version += 1
        self.changed_s = max(self.changed_s, t_s)

    # ---- queries --------------------------------------------------------
    def counts(self):
        """X: boats counted per task (np.ndarray of int, length M), as of the last tick or command."""
        return np.array(self._counts, dtype=np.int64)

    def count(self, task):
        return self._counts[task]

    def n_eligible(self, task, settled_only=False):
        """How many boats at ``task`` may be told to switch (settled only: not in transit)."""
        return len((self._settled_sets if settled_only else self._eligible)[task].items)

    def eligible(self, task, settled_only=False):
        """Names of the boats at ``task`` that may be told to switch (in no particular order)."""
        sets = self._settled_sets if settled_only else self._eligible
        return [self.boats[i] for i in sets[task].items]

    def pick(self, task, k, settled_only=False):
        """Index of the ``k``-th eligible boat at ``task`` (0 <= k < n_eligible)."""
        return (self._settled_sets if settled_only else self._eligible)[task].items[k]

    def take_dirty(self):
        """Tasks whose count or eligible sets changed since the last call (one consumer: the allocator)."""
        dirty, self._dirty = self._dirty, set()
        return dirty

    def state(self, boat):
        """One of STATES, as of the last tick or command."""
        return STATES[int(self._code[self._ix(boat)])]

    @property
    def states(self):
        """{boat name: state} for the whole fleet (O(N): for display, not per frame)."""
        return {name: STATES[int(c)] for name, c in zip(self.boats, self._code)}

    def commanded(self, boat):
        """Commanded task of ``boat`` (0-based), or None."""
        c = int(self._cmd[self._ix(boat)])
        return None if c < 0 else c

    def counted_at(self, boat):
        """Task ``boat`` counts at in X, or None when it is out of X."""
        w = int(self._where[self._ix(boat)])
        return None if w < 0 else w

    def arrived_counts(self):
        """Boats physically at each task now (arrived inside the capture radius, int[M]),
        whatever X counts them at: what the tank shows, for convergence figures."""
        homes = self._home[self._arrived & (self._home >= 0)]
        return np.bincount(homes, minlength=len(self.task_xy_m))

    @property
    def team_size(self):
        """N': boats in X now."""
        return sum(self._counts)
