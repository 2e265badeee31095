"""The dashboard's data: the running station as plain, JSON-ready dicts.

Two kinds, both built on the daemon's stepping thread (they read the
station) and handed to the server as finished values that nothing changes
afterwards:

* :func:`mission_info`, once: the tank (metres), the tasks and their capture
  circles, the boats' names, the targets and the model's predicted band
  (the same band as the terminal status, :func:`~ground_station.daemon.status.predict`);
* :meth:`Snapshotter.snapshot`, at up to 20 a second: the station's clock and
  phase, every boat's pose (x, y in metres, yaw in radians), fleet state,
  telemetry state, task, pose age and link health, the counts X, the switch
  log and the link rows of :func:`~ground_station.daemon.status.build_status`.

The content comes from :func:`~ground_station.daemon.status.build_status`,
so the page and the terminal show the same numbers.
"""

from __future__ import annotations

import math
import threading
from collections import deque

from ..daemon import status as S

LINK_PERIOD_S = 1.0        # station seconds between link samples (the meter needs >= 0.5 s)
SWITCH_LOG = 40            # switches sent with each snapshot (newest last)
HISTORY_MAX = 20_000       # count changes kept for a page that connects late
BOAT_STATES = ("IDLE", "GO", "CIRCLE", "FAILSAFE", "ESTOP")   # FLOTILLA_BOAT_STATE (telemetry)


def _r(v, nd=3):
    return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else round(float(v), nd)


class LatePrediction:
    """The model's prediction for the station's allocator, computed on a thread of its own
    (the master equation of a large team takes a while; the daemon's loop must not wait).
    :meth:`get` returns None until it is ready (and before the allocator exists: the
    mission's start)."""

    def __init__(self):
        self._thread = None
        self._value = None

    def get(self, station):
        if self._thread is None and station.allocator is not None:
            m, rates = station.mission, station.allocator.edge_rates

            def work():
                self._value = S.predict(rates, m.n_robots, m.initial, m.target, m.task_names)
            self._thread = threading.Thread(target=work, name="flotilla-prediction", daemon=True)
            self._thread.start()
        return self._value

    @property
    def done(self):
        return self._thread is not None and not self._thread.is_alive()


def site_size_m(mission):
    """(length x, width y) of the tank in metres: the simulation section's (the site's
    known size), else the tasks' bounding box with 1 m around it."""
    size = (getattr(mission, "simulation", None) or {}).get("site_size_m")
    if size:
        return float(size[0]), float(size[1])
    xs = [t.position_m[0] for t in mission.tasks]
    ys = [t.position_m[1] for t in mission.tasks]
    return max(xs) + 1.0, max(ys) + 1.0


def mission_info(station, prediction=None):
    """The page's static part (dict) for a running station."""
    return mission_info_of(station.mission, list(station.boats), station.fleet.capture_radius_m,
                           station.duration_s, prediction)


def mission_info_of(m, boats, capture_radius_m, duration_s, prediction=None):
    """The page's static part (dict) of mission ``m`` with the fleet ``boats`` (names, in the
    fleet's order), the capture radius (metres) and the run's duration (seconds)."""
    names = m.task_names
    bands = [None if prediction is None else [round(v, 3) for v in prediction.band(i)]
             for i in range(len(names))]
    return {
        "type": "mission",
        "name": m.name,
        "site": getattr(m, "site", None),
        "site_size_m": list(site_size_m(m)),
        "circle_radius_m": float(m.circle_radius_m),
        "capture_radius_m": float(capture_radius_m),
        "tasks": [{"name": n, "x_m": float(t.position_m[0]), "y_m": float(t.position_m[1]),
                   "target": int(m.target[i]), "band": bands[i],
                   "predicted_mean": None if prediction is None else round(prediction.mean[i], 3)}
                  for i, (n, t) in enumerate(zip(names, m.tasks))],
        "boats": list(boats),
        "n_robots": int(m.n_robots),
        "duration_s": float(duration_s),
        "prediction_method": None if prediction is None else prediction.method,
        "band_sigmas": S.BAND_SIGMAS,
        "boat_states": list(BOAT_STATES),
    }


class Snapshotter:
    """Snapshots of one station; keeps the switch log and the history of X between them."""

    def __init__(self, station, prediction=None):
        self.station = station
        self.prediction = prediction
        self.seq = 0
        self._meter = S.LinkMeter(station)
        self._sample = None
        self._next_link_s = 0.0
        self._switches = dict(station.switches)
        self._cmd = {name: station.fleet.commanded(name) for name in station.boats}
        self.switch_log = deque(maxlen=SWITCH_LOG)
        self.history = deque(maxlen=HISTORY_MAX)     # (t_s, [X]) at each change
        self._task_index = {n: i for i, n in enumerate(station.mission.task_names)}

    def _switch_log(self, now):
        """Switches since the last snapshot, from each boat's switch counter and the task it
        was commanded to before (a boat switching twice within one snapshot logs once)."""
        st = self.station
        fleet = st.fleet
        for name, n in st.switches.items():
            cmd = fleet.commanded(name)
            if n != self._switches.get(name, 0):
                self.switch_log.append([_r(now), name, self._cmd.get(name), cmd])
                self._switches[name] = n
            self._cmd[name] = cmd

    def snapshot(self):
        st = self.station
        now = st.clock.monotonic()
        if self._sample is None or now >= self._next_link_s:
            sample = self._meter.sample(now)      # rates over the window since the last full one
            if sample.mocap_hz is not None or self._sample is None:
                self._sample = sample
                self._next_link_s = now + LINK_PERIOD_S
        status = S.build_status(st, self._sample, self.prediction)
        self._switch_log(now)
        counts = [r.count for r in status.tasks]
        if not self.history or self.history[-1][1] != counts:
            self.history.append((_r(now), counts))
        idx = self._task_index
        xs, ys, yaws, states, tel, task, cmd = [], [], [], [], [], [], []
        pose_age, heard_age, switches, pending, unresp, stopped = [], [], [], [], [], []
        stopped_by = st.operator.stopped
        for b, (name, link) in zip(status.boats, st.boats.items()):
            pose = st.poses.get(link.system_id)
            xs.append(None if pose is None else _r(pose[0]))
            ys.append(None if pose is None else _r(pose[1]))
            yaws.append(None if pose is None else _r(pose[2]))
            states.append(b.state)
            s = link.last_status.get("state") if link.last_status else None
            tel.append(None if s is None else int(s))
            task.append(idx.get(b.task))
            cmd.append(idx.get(b.commanded))
            pose_age.append(_r(b.pose_age_s))
            heard_age.append(_r(b.heard_age_s))
            switches.append(b.switches)
            pending.append(b.pending)
            unresp.append(bool(b.unresponsive))
            stopped.append(stopped_by.get(name))
        self.seq += 1
        return {
            "type": "state", "seq": self.seq, "t_s": _r(now), "phase": status.phase,
            "elapsed_s": _r(status.elapsed_s), "duration_s": status.duration_s,
            "paused": st.operator.paused, "switches": status.switches, "team": status.team_size,
            "counts": counts,
            "time_mean": [_r(r.time_mean) for r in status.tasks],
            "outside": [r.outside for r in status.tasks],
            "boats": {"x_m": xs, "y_m": ys, "yaw_rad": yaws, "state": states, "telemetry": tel,
                      "task": task, "commanded": cmd, "pose_age_s": pose_age,
                      "heard_age_s": heard_age, "switches": switches, "pending": pending,
                      "unresponsive": unresp, "stopped": stopped},
            "switch_log": list(self.switch_log),
            "links": [[r.name, r.value, r.warning] for r in status.links],
        }
