"""A recorded run as the dashboard shows a live one (``flotilla replay RUN.mcap --dashboard``).

:class:`ReplayView` walks the run's record in order up to a time it is told
(:meth:`advance_to`, microseconds of the run's clock) and answers the
dashboard as a live station's :class:`~ground_station.dashboard.snapshot.Snapshotter`
does: :meth:`mission_info` (the static part) and :meth:`snapshot` (the same
fields, so the page is the live page). What it shows comes from two places:

* the **replay** (:class:`~ground_station.report.replay.Replayer`), run
  over the whole record when the view is built (it re-makes a decision only
  when the record shows the allocator's next look, seconds later at times, so
  it cannot be stepped with the page): the allocator re-built from the
  record re-makes every decision, checked against the run's; the switch log
  and the switch counts are the decisions the replay made, each shown from
  its own instant, and the first difference is shown from the instant of the
  decision that differs, as the phase ``replay differs: ...``;
* the **record** as the station saw it, walked with the page: the counts X
  of ``/daemon/counts`` (so the time averages are the run's summary's), the
  fleet's changes of ``/daemon/fleet`` (each boat's task, eligibility and
  arrival, made at their recorded instants on a fleet of the run's mission),
  the poses of ``/mocap/frame`` (metres, radians), the boats' own telemetry
  on ``/station/rx`` (last heard, their state machine's state), the phases,
  the operator's actions (``/daemon/operator``), the command outcomes
  (``/daemon/command``) and the link statistics (``/daemon/link_stats``).

A boat's state is the fleet's rule (``ground_station/daemon/fleet.py``) read
back from what the fleet holds: counted nowhere is ``estopped``
(its telemetry says ESTOP), ``held`` (the operator stopped it) or ``lost``;
counted but not eligible is ``stale`` (no pose for more than the fleet's
100 ms) or else ``silent``; eligible but not arrived is ``transit``;
otherwise ``at_task``. The column "pending" is 0 (the record holds each
command's outcome, not its sending), "unresponsive" a boat whose last
command failed for want of an ACK.
"""

from __future__ import annotations

import math

from ..daemon import status as S
from ..daemon.fleet import Fleet
from ..report.replay import Mismatch, Replayer
from .snapshot import BOAT_STATES, HISTORY_MAX, SWITCH_LOG, mission_info_of

ESTOP = BOAT_STATES.index("ESTOP")         # FLOTILLA_BOAT_STATE in FLOTILLA_BOAT_STATUS
STALE_S = 0.1                               # the fleet's default stale_s (seconds)
PHASES = {"started": "running", "resumed": "running", "paused": "running",
          "stalled": "running", "finished": "done"}


def _r(v, nd=3):
    return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else round(float(v), nd)


class ReplayView:
    """See the module docstring. ``run``: a :class:`~ground_station.report.run.Run`."""

    def __init__(self, run, speed=1.0):
        self.run = run
        replayer = Replayer(run)               # NotReplayable: one line, before anything is served
        self.mission = replayer.mission
        self.steps, self.mismatch = [], None   # every decision re-made; the first difference
        try:
            for tp, t_us, m in run.entries:
                self.steps += replayer.feed(tp, t_us, m)
                if replayer.ended:
                    break
            self.steps += replayer.finish()
        except Mismatch as err:
            self.mismatch = err
            self.steps += replayer.fleet.made   # matched in the same advance, before it
        self.allocator = replayer.allocator    # LatePrediction reads the rates from it
        # the instant the difference is shown from: the decision that differs (µs)
        bad = None if self.mismatch is None else (self.mismatch.step.expected or self.mismatch.step.got)
        self.mismatch_us = None if self.mismatch is None else \
            (bad[0] if bad is not None else run.last_us)
        cfg = run.config
        self.fleet = Fleet(self.mission, cfg["capture_radius_m"], policy=cfg["policy"],
                           boats=cfg["boats"])
        self.counts = [0] * self.mission.n_tasks
        self.team = 0
        self.boats = list(cfg["boats"])
        self.duration_s = float(cfg["duration_s"])
        self.capture_radius_m = float(cfg["capture_radius_m"])
        self.readonly = f"{run.path.name} is a recorded run (flotilla replay): nothing to command"
        self.speed = float(speed)
        self.prediction = None                 # set by the dashboard once solved
        by_name = {b.name: b for b in self.mission.boats}
        self._ix = {by_name[n].system_id: i for i, n in enumerate(self.boats)}
        n = len(self.boats)
        self.x_m, self.y_m, self.yaw_rad = [None] * n, [None] * n, [None] * n
        self.pose_us, self.heard_us, self.telemetry = [None] * n, [None] * n, [None] * n
        self.commanded, self.switches = [None] * n, [0] * n
        self.stopped, self.failed = [None] * n, [False] * n
        self.entries = run.entries
        self.cursor = 0
        self.t_us = run.entries[0][1] if run.entries else 0
        self.end_us = max(run.last_us, self.t_us)
        self.phase, self.paused = "waiting", False
        self.started_s = None
        self.paused_since_s, self.paused_total_s = None, 0.0
        self.integral, self._last_x, self._last_x_s = None, None, None   # of X over the mission
        self.link = None
        self.decisions = 0                     # decisions shown so far
        self.finished = False                  # the whole record walked
        self.switch_log, self.history, self.seq = [], [], 0

    # --- the walk -------------------------------------------------------------------------
    def advance_to(self, t_us):
        """Take every record entry up to ``t_us`` (µs of the run's clock); True at the end."""
        entries, n = self.entries, len(self.entries)
        while self.cursor < n and entries[self.cursor][1] <= t_us:
            tp, t, m = entries[self.cursor]
            self.cursor += 1
            self._take(tp, t, m)
        self.t_us = max(self.t_us, min(t_us, self.end_us))
        if self.cursor >= n:
            self.finished = True
            self.t_us = self.end_us
        steps = self.steps
        while self.decisions < len(steps) and steps[self.decisions].got[0] <= self.t_us:
            _t, boat, src, dst = steps[self.decisions].got
            self.decisions += 1
            i = self.boats.index(boat)
            self.switches[i] += 1
            self.commanded[i] = dst
            self.switch_log.append([_r(_t / 1e6), boat, src, dst])
        del self.switch_log[:-SWITCH_LOG]
        return self.finished

    @property
    def differs(self):
        """The replay's difference (a :class:`Mismatch`), once the page has reached it."""
        if self.mismatch is not None and (self.finished or self.t_us >= self.mismatch_us):
            return self.mismatch
        return None

    def _take(self, tp, t_us, m):
        if tp == "/mocap/frame":
            for sid, x, y, yaw, ok in zip(m["boat"], m["x_m"], m["y_m"], m["yaw_rad"], m["valid"]):
                i = self._ix.get(sid)
                if i is not None and ok:
                    self.x_m[i], self.y_m[i], self.yaw_rad[i], self.pose_us[i] = x, y, yaw, t_us
        elif tp == "/station/rx":
            i = self._ix.get(m.get("boat"))
            if i is not None:
                self.heard_us[i] = t_us
                if m.get("message") == "FLOTILLA_BOAT_STATUS":
                    self.telemetry[i] = int(m["state"])
        elif tp == "/daemon/fleet":
            self.fleet.apply_changes(m["boats"], m["where"], m["eligible"], m["settled"], m["time_s"])
            s = m["subject"]
            if m["by"] == "command" and s is not None and s in m["boats"]:
                w = m["where"][m["boats"].index(s)]
                if w >= 0:
                    self.commanded[s] = w
        elif tp == "/daemon/counts":
            self._count(m["time_s"], m["x"])
            self.team = int(m["team"])
        elif tp == "/daemon/phase":
            self._count(t_us / 1e6, self.counts)   # X integrated up to the phase's instant first
            self._phase(m, t_us / 1e6)
        elif tp == "/daemon/operator":
            self._operator(m)
        elif tp == "/daemon/command":
            i = self._ix.get(m.get("boat"))
            if i is not None:
                self.failed[i] = m.get("event") == "failed"
        elif tp == "/daemon/link_stats" and m.get("radio", 0) == 0:
            self.link = m

    def _phase(self, m, t_s):
        ph = m["phase"]
        if ph == "started":
            self.started_s = t_s
        elif ph == "paused":
            self.paused, self.paused_since_s = True, t_s
        elif ph == "resumed" and self.paused_since_s is not None:
            self.paused_total_s += t_s - self.paused_since_s
            self.paused, self.paused_since_s = False, None
        self.phase = PHASES.get(ph, self.phase)

    def _operator(self, m):
        action = m.get("action")
        for boat, outcome, _after in m.get("boats") or []:
            if boat not in self.boats:
                continue
            i = self.boats.index(boat)
            if action in ("hold", "estop") and outcome not in ("refused", "failed"):
                self.stopped[i] = action
            elif action in ("release", "continue"):
                self.stopped[i] = None

    def _count(self, t_s, x):
        """X is ``x`` from ``t_s`` on; the time integral of X over the mission (robots x
        seconds, the paused time left out) taken up to ``t_s``."""
        x = [int(v) for v in x]
        self.counts = x
        if self.started_s is not None and self.phase == "running":
            if self.integral is None:
                self.integral = [0.0] * len(x)
            elif not self.paused:
                dt = t_s - self._last_x_s
                self.integral = [a + b * dt for a, b in zip(self.integral, self._last_x)]
        self._last_x, self._last_x_s = x, t_s
        t = _r(t_s)
        if not self.history or self.history[-1][1] != x:
            self.history.append((t, x))
            del self.history[:-HISTORY_MAX]

    # --- what the dashboard reads ---------------------------------------------------------
    def mission_info(self, prediction):
        info = mission_info_of(self.mission, self.boats, self.capture_radius_m, self.duration_s,
                               prediction)
        info["replay"] = {"file": self.run.path.name, "speed": self.speed}
        return info

    def _elapsed_s(self, now_s):
        if self.started_s is None:
            return 0.0
        paused = self.paused_total_s + (now_s - self.paused_since_s if self.paused else 0.0)
        return max(0.0, min(now_s, self.started_s + self.duration_s + paused) - self.started_s - paused)

    def _state(self, i, now_us):
        f = self.fleet
        where, elig, settled = int(f._where[i]), int(f._elig[i]), int(f._settled[i])
        if where < 0:
            if self.telemetry[i] == ESTOP:
                return "estopped"
            return "held" if self.stopped[i] else "lost"
        if elig < 0:
            pose = self.pose_us[i]
            return "stale" if pose is None or now_us - pose > STALE_S * 1e6 else "silent"
        return "transit" if settled < 0 else "at_task"

    def _links(self):
        m = self.link
        if m is None:
            return [["link", "no statistics recorded yet", None]]
        nominal = float(self.mission.mocap["rate_hz"])
        cap = float(self.mission.radio_list[0]["baud"]) / S.UART_BITS_PER_BYTE
        hz = m.get("mocap_hz")
        lo, hi = S.MOCAP_RATE_BAND
        warn = None if hz is None or lo <= hz / nominal <= hi else \
            f"mocap rate {hz:.1f} Hz is {100 * hz / nominal:.0f}% of the nominal {nominal:g} Hz"
        out, inn = m.get("bytes_out_per_s") or 0.0, m.get("bytes_in_per_s") or 0.0
        lost = m.get("mocap_frames_lost", 0)
        return [["mocap rate", "-" if hz is None else f"{hz:.1f} of {nominal:g} Hz", warn],
                ["radio load", f"out {out:.0f} B/s ({100 * out / cap:.0f}%), in {inn:.0f} B/s "
                               f"({100 * inn / cap:.0f}%) of {cap:.0f} B/s", None],
                ["lost frames", f"mocap {lost}, TX status {m.get('tx_failures', 0)}",
                 f"{lost} mocap frames lost" if lost else None],
                ["replay", f"{self.decisions} decision(s) re-made, all the same" if self.differs
                 is None else "differs", None if self.differs is None else self.differs.why]]

    def snapshot(self):
        now_us = self.t_us
        now = now_us / 1e6
        f = self.fleet
        counts = list(self.counts)
        elapsed = self._elapsed_s(now)
        if self.integral is not None and elapsed > 0:
            end = min(now, self.started_s + self.paused_total_s + self.duration_s)
            tail = 0.0 if self.paused or self.phase != "running" or self._last_x_s is None \
                else max(0.0, end - self._last_x_s)
            time_mean = [_r((a + b * tail) / elapsed) for a, b in zip(self.integral, self._last_x)]
        else:
            time_mean = [None] * len(counts)
        pred = self.prediction
        outside = [False] * len(counts) if pred is None else \
            [not (pred.band(i)[0] <= c <= pred.band(i)[1]) for i, c in enumerate(counts)]
        ages = lambda ts: [None if t is None else _r((now_us - t) / 1e6) for t in ts]  # noqa: E731
        n = len(self.boats)
        task = [None if int(f._where[i]) < 0 else int(f._where[i]) for i in range(n)]
        differs = self.differs
        phase = self.phase if differs is None else f"replay differs: {differs.why}"
        self.seq += 1
        return {
            "type": "state", "seq": self.seq, "t_s": _r(now), "phase": phase,
            "elapsed_s": _r(elapsed), "duration_s": self.duration_s, "paused": self.paused,
            "switches": self.decisions, "team": self.team, "counts": counts,
            "time_mean": time_mean, "outside": outside,
            "boats": {"x_m": [_r(v) for v in self.x_m], "y_m": [_r(v) for v in self.y_m],
                      "yaw_rad": [_r(v) for v in self.yaw_rad],
                      "state": [self._state(i, now_us) for i in range(n)],
                      "telemetry": list(self.telemetry), "task": task,
                      "commanded": list(self.commanded), "pose_age_s": ages(self.pose_us),
                      "heard_age_s": ages(self.heard_us), "switches": list(self.switches),
                      "pending": [0] * n, "unresponsive": list(self.failed),
                      "stopped": list(self.stopped)},
            "switch_log": [list(e) for e in self.switch_log],
            "links": self._links(),
            "replay": {"file": self.run.path.name, "speed": self.speed, "decisions": self.decisions,
                       "finished": self.finished,
                       "mismatch": None if differs is None else differs.why},
        }

    def verdict(self):
        """The replay's one line (as ``flotilla replay`` prints it)."""
        if self.mismatch is not None:
            return (f"first difference after {self.mismatch.step.n - 1} matching decision(s): "
                    f"{self.mismatch.why}")
        return f"{len(self.steps)} decision(s) replayed, all the same"


__all__ = ["ReplayView"]
