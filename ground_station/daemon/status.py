"""The daemon's live status: a plain model of the running station, and its renderings.

Three layers, so that the part that decides what is shown (and what warns)
is tested without a terminal:

* :class:`LinkMeter` turns the station's cumulative link counters (mocap
  frames and counter gaps, serial bytes, TX status failures, ACK latencies)
  into a :class:`LinkSample`: rates over the window since its last sample,
  on the station's clock (simulated seconds in ``--sim``, so the mocap rate
  is compared with the mission's nominal rate in the clock it runs on);
* :func:`build_status` is a pure function from the station, a link sample
  and the model's prediction to a :class:`Status` (plain data: task rows
  with the count, the target and the predicted band, boat rows with state
  and pose age, link rows each with its warning or None);
* :func:`render` draws a Status as rich tables, :func:`plain_line` as one
  line without escape codes; :class:`StatusReporter` calls either at most
  every ``period_s`` of *wall* time (a sim run goes ~30x faster than real
  time: refreshing by simulated time would flood the terminal).

Warnings (each threshold a constant here, and nowhere else):

* mocap rate outside ``MOCAP_RATE_BAND`` (80 % .. 120 %) of the mission's
  ``mocap.rate_hz`` (80 % and 120 % themselves do not warn);
* radio load: bytes per second in either direction of the station's UART
  above ``LOAD_LIMIT`` (70 %, the link budget's ceiling,
  ``drivers/mavlink/budget.py``) of its capacity, baud / 10 (8N1);
* ACK latency (a command's first frame sent to its COMMAND_ACK; retries
  included) above ``ACK_LATENCY_WARN_S`` (200 ms: a boat answers in
  70-110 ms in the HIL, a retry is due after 300 ms) for the slowest ACK of
  the window;
* lost frames: any mocap frame skipped by the frame counter, or any TX
  status of a unicast saying it was not delivered, in the window.

The predicted band is the exact model's stationary law of the count at each
task for the rates the allocator uses (the mission's K, beta, N): mean +-
2 standard deviations, clipped to [0, N]. It comes from the master equation
when the team fits its state limit, else from the closed second moments
(``flotilla design`` does the same), else there is no band.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, replace

from drivers.mavlink.budget import LOAD_LIMIT, UART_BITS_PER_BYTE

MOCAP_RATE_BAND = (0.80, 1.20)    # fraction of the nominal mocap rate that does not warn
ACK_LATENCY_WARN_S = 0.200        # slowest ACK of a window above this warns, s
BAND_SIGMAS = 2.0                 # predicted band: mean +- this many standard deviations
MIN_WINDOW_S = 0.5                # station-clock seconds before a window gives rates
LIVE_PERIOD_S = 1.0               # terminal refresh, wall seconds
PLAIN_PERIOD_S = 10.0             # one plain line this often when stderr is not a terminal
MAX_BOAT_ROWS = 12                # boats listed in the live table (those needing attention first)


# --- the model's prediction ------------------------------------------------------
@dataclass(frozen=True)
class Prediction:
    """Stationary mean and variance (robots, robots^2) per task; ``method``: exact | moments."""

    method: str
    mean: tuple
    variance: tuple
    n_robots: int

    def band(self, task):
        """(low, high) robots: mean +- BAND_SIGMAS sd, clipped to [0, N]."""
        m, sd = self.mean[task], math.sqrt(max(self.variance[task], 0.0))
        return max(0.0, m - BAND_SIGMAS * sd), min(float(self.n_robots), m + BAND_SIGMAS * sd)


def predict(edge_rates, n_robots, initial, target=None, names=None):
    """The stationary law for ``edge_rates`` (an :class:`~ground_station.model.rates.EdgeRates`)
    and ``n_robots``; None when neither the exact solver nor the moments can answer."""
    import numpy as np

    from ..errors import ModelError
    from ..model.master import MAX_STATES, MasterEquation, n_states
    from ..model.moments import stationary_moments

    n = int(n_robots)
    try:
        if n_states(n, edge_rates.n_tasks) <= MAX_STATES:
            me = MasterEquation(edge_rates, n)
            pi = me.stationary(me.point_mass(initial))
            mean, var, method = me.mean(pi), np.diag(me.covariance(pi)), "exact"
        else:
            mean, cov = stationary_moments(edge_rates, n, target=target, names=names)
            var, method = np.diag(cov), "moments"
    except ModelError:
        return None
    return Prediction(method, tuple(float(v) for v in mean), tuple(float(v) for v in var), n)


def station_prediction(station):
    """The prediction for the rates the station's allocator uses (None before the start)."""
    if station.allocator is None:
        return None
    m = station.mission
    return predict(station.allocator.edge_rates, m.n_robots, m.initial, m.target, m.task_names)


# --- link statistics -----------------------------------------------------------------
@dataclass(frozen=True)
class LinkSample:
    """Link health over ``window_s`` seconds of the station's clock; rates None when
    the window is shorter than MIN_WINDOW_S."""

    window_s: float
    mocap_hz: float | None
    mocap_nominal_hz: float
    mocap_lost: int               # frames skipped by the mocap frame counter in the window
    mocap_lost_total: int
    out_bytes_per_s: float | None  # the station's UART, both directions
    in_bytes_per_s: float | None
    capacity_bytes_per_s: float
    tx_failed: int                # TX status failures in the window
    tx_failed_total: int
    acks: int                     # ACKs in the window, and their latency (s)
    ack_latency_mean_s: float | None
    ack_latency_max_s: float | None
    radio: int = 0                # which radio the UART, TX status and ACK figures are of
    label: str = ""               # its name in a station of several radios ("radio 1, ch 15")
    others: tuple = ()            # several radios: the LinkSamples of radios 1, 2, ...


def _bridges(station):
    """The station's radio bridges, radio 0 first (one for a station of one radio)."""
    radios = getattr(station, "radios", None)
    return list(radios) if radios else [station]


def _counters(bridge):
    s = bridge.stats
    return (s.mocap_frames, s.mocap_frames_lost, s.bytes_out, s.bytes_in, s.tx_status_failed)


class LinkMeter:
    """Windows of the station's link counters: each :meth:`sample` covers the time since
    the previous one (the first: since the station's clock read 0). With several radios
    the sample is radio 0's, and ``others`` holds the rest, each over the same window."""

    def __init__(self, station):
        self.station = station
        self._t = 0.0
        self._c = [(0, 0, 0, 0, 0) for _ in _bridges(station)]

    def sample(self, now_s=None):
        st = self.station
        now = st.clock.monotonic() if now_s is None else float(now_s)
        bridges = _bridges(st)
        several = len(bridges) > 1
        window = now - self._t
        ok = window >= MIN_WINDOW_S
        samples, counters = [], []
        for k, bridge in enumerate(bridges):
            c = _counters(bridge)
            d = [b - a for a, b in zip(self._c[k], c)]
            cmds = bridge.cmds if several else st.cmds
            lat = [x for t, x in cmds.stats.recent_acks if self._t < t <= now]
            radio = getattr(bridge, "radio", None)
            radio = radio if isinstance(radio, dict) else st.mission.radio
            counters.append(c)
            samples.append(LinkSample(
                window_s=window,
                mocap_hz=d[0] / window if ok else None,
                mocap_nominal_hz=float(st.mission.mocap["rate_hz"]),
                mocap_lost=d[1], mocap_lost_total=c[1],
                out_bytes_per_s=d[2] / window if ok else None,
                in_bytes_per_s=d[3] / window if ok else None,
                capacity_bytes_per_s=radio["baud"] / UART_BITS_PER_BYTE,
                tx_failed=d[4], tx_failed_total=c[4],
                acks=len(lat),
                ack_latency_mean_s=sum(lat) / len(lat) if lat else None,
                ack_latency_max_s=max(lat) if lat else None,
                radio=k, label=f"radio {k}, ch {radio.get('channel', '-')}" if several else ""))
        if ok:
            self._t, self._c = now, counters
        if not several:
            return samples[0]
        return replace(samples[0], others=tuple(samples[1:]))


# --- the status model ------------------------------------------------------------------
@dataclass(frozen=True)
class TaskRow:
    name: str
    count: int
    target: int
    band: tuple | None            # (low, high) robots, or None without a prediction
    predicted_mean: float | None
    time_mean: float | None       # time average of the count since the start
    outside: bool                 # count outside the band


@dataclass(frozen=True)
class BoatRow:
    name: str
    state: str                    # the fleet's: at_task, transit, stale, silent, estopped, lost
    task: str | None              # where it counts in X
    commanded: str | None
    pose_age_s: float | None      # since its last valid mocap pose (None: never seen)
    heard_age_s: float | None     # since its last telemetry
    switches: int
    pending: int                  # commands not acknowledged yet
    unresponsive: bool


@dataclass(frozen=True)
class LinkRow:
    name: str
    value: str
    warning: str | None


@dataclass(frozen=True)
class Status:
    t_s: float                    # the station's clock
    phase: str                    # waiting, running, holding, done
    elapsed_s: float              # of allocation
    duration_s: float
    switches: int
    team_size: int
    n_robots: int
    prediction_method: str | None
    tasks: tuple
    boats: tuple
    links: tuple

    @property
    def warnings(self):
        return [r.warning for r in self.links if r.warning]


def _phase(st):
    if st.started_s is None:
        return "waiting"
    if st.finished_s is None:
        return "running"
    return "done" if st.done else "holding"


def _load_warning(link):
    cap = link.capacity_bytes_per_s
    fo, fi = link.out_bytes_per_s / cap, link.in_bytes_per_s / cap
    if max(fo, fi) <= LOAD_LIMIT:
        return None
    which = "out" if fo >= fi else "in"
    where = f"{link.label}: " if link.label else ""
    return (f"{where}radio load {which} {100 * max(fo, fi):.0f}% of {cap:.0f} B/s "
            f"(above {100 * LOAD_LIMIT:.0f}%)")


def _radio_row(link):
    """One row for one radio of several: its load both ways, its ACKs, its TX status failures."""
    cap = link.capacity_bytes_per_s
    warn = []
    if link.out_bytes_per_s is None:
        value = f"- of {cap:.0f} B/s"
    else:
        fo, fi = link.out_bytes_per_s / cap, link.in_bytes_per_s / cap
        value = (f"out {link.out_bytes_per_s:.0f} B/s ({100 * fo:.0f}%), in "
                 f"{link.in_bytes_per_s:.0f} B/s ({100 * fi:.0f}%) of {cap:.0f} B/s")
        if _load_warning(link):
            warn.append(_load_warning(link))
    if link.acks:
        mx = link.ack_latency_max_s
        value += (f"; ACK mean {1e3 * link.ack_latency_mean_s:.0f} ms, max {1e3 * mx:.0f} ms "
                  f"({link.acks})")
        if mx > ACK_LATENCY_WARN_S:
            warn.append(f"{link.label}: ACK latency {1e3 * mx:.0f} ms (above "
                        f"{1e3 * ACK_LATENCY_WARN_S:.0f} ms)")
    else:
        value += "; no ACKs"
    value += f"; TX status failures {link.tx_failed} ({link.tx_failed_total} in all)"
    if link.tx_failed:
        warn.append(f"{link.label}: {link.tx_failed} TX status failures")
    return LinkRow(link.label, value, ", ".join(warn) or None)


def _link_rows(link):
    if link.others:
        return _several_rows(link)
    rows = []
    lo, hi = MOCAP_RATE_BAND
    nominal = link.mocap_nominal_hz
    if link.mocap_hz is None:
        rows.append(LinkRow("mocap rate", f"- of {nominal:g} Hz", None))
    else:
        ratio = link.mocap_hz / nominal
        warn = None
        if ratio < lo or ratio > hi:
            warn = (f"mocap rate {link.mocap_hz:.1f} Hz is {100 * ratio:.0f}% of the nominal "
                    f"{nominal:g} Hz (outside {100 * lo:.0f}-{100 * hi:.0f}%)")
        rows.append(LinkRow("mocap rate", f"{link.mocap_hz:.1f} of {nominal:g} Hz ({100 * ratio:.0f}%)",
                            warn))
    cap = link.capacity_bytes_per_s
    if link.out_bytes_per_s is None:
        rows.append(LinkRow("radio load", f"- of {cap:.0f} B/s", None))
    else:
        fo, fi = link.out_bytes_per_s / cap, link.in_bytes_per_s / cap
        warn = _load_warning(link)
        rows.append(LinkRow("radio load", f"out {link.out_bytes_per_s:.0f} B/s ({100 * fo:.0f}%), "
                            f"in {link.in_bytes_per_s:.0f} B/s ({100 * fi:.0f}%) of {cap:.0f} B/s",
                            warn))
    if link.acks == 0:
        rows.append(LinkRow("ACK latency", "no ACKs in the window", None))
    else:
        mx = link.ack_latency_max_s
        warn = None
        if mx > ACK_LATENCY_WARN_S:
            warn = f"ACK latency {1e3 * mx:.0f} ms (above {1e3 * ACK_LATENCY_WARN_S:.0f} ms)"
        rows.append(LinkRow("ACK latency", f"mean {1e3 * link.ack_latency_mean_s:.0f} ms, max "
                            f"{1e3 * mx:.0f} ms ({link.acks} ACKs)", warn))
    warn = []
    if link.mocap_lost:
        warn.append(f"{link.mocap_lost} mocap frames lost")
    if link.tx_failed:
        warn.append(f"{link.tx_failed} TX status failures")
    rows.append(LinkRow("lost frames", f"mocap {link.mocap_lost} ({link.mocap_lost_total} in all), "
                        f"TX status {link.tx_failed} ({link.tx_failed_total} in all)",
                        ", ".join(warn) or None))
    return tuple(rows)


def _mocap_row(link):
    lo, hi = MOCAP_RATE_BAND
    nominal = link.mocap_nominal_hz
    if link.mocap_hz is None:
        return LinkRow("mocap rate", f"- of {nominal:g} Hz", None)
    ratio = link.mocap_hz / nominal
    warn = None
    if ratio < lo or ratio > hi:
        warn = (f"mocap rate {link.mocap_hz:.1f} Hz is {100 * ratio:.0f}% of the nominal "
                f"{nominal:g} Hz (outside {100 * lo:.0f}-{100 * hi:.0f}%)")
    return LinkRow("mocap rate", f"{link.mocap_hz:.1f} of {nominal:g} Hz ({100 * ratio:.0f}%)", warn)


def _several_rows(link):
    """Several radios: the mocap rate, the mocap frames lost, then one row per radio."""
    lost = LinkRow("lost frames", f"mocap {link.mocap_lost} ({link.mocap_lost_total} in all)",
                   f"{link.mocap_lost} mocap frames lost" if link.mocap_lost else None)
    return (_mocap_row(link), lost) + tuple(_radio_row(r) for r in (link, *link.others))


def build_status(station, link, prediction=None):
    """The :class:`Status` of ``station`` now (its clock), with the link health ``link``
    (a :class:`LinkSample`) and the model's ``prediction`` (or None)."""
    m = station.mission
    now = station.clock.monotonic()
    names = m.task_names
    counts = station.fleet.counts()
    time_avg = station.summary()["time_average"] if station.started_s is not None else None
    tasks = []
    for i, name in enumerate(names):
        band = prediction.band(i) if prediction is not None else None
        tm = time_avg[name]["mean"] if time_avg else None
        tasks.append(TaskRow(name, int(counts[i]), int(m.target[i]), band,
                             prediction.mean[i] if prediction is not None else None,
                             None if tm is None or math.isnan(tm) else tm,
                             band is not None and not band[0] <= counts[i] <= band[1]))
    fleet, cmds = station.fleet, station.cmds
    states = fleet.states
    boats = []
    for name, link_ in station.boats.items():
        pose = station.poses.get(link_.system_id)
        where, cmd = fleet.counted_at(name), fleet.commanded(name)
        boats.append(BoatRow(
            name, states[name], None if where is None else names[where],
            None if cmd is None else names[cmd],
            None if pose is None else now - pose[3],
            None if link_.heard_at_s is None else now - link_.heard_at_s,
            station.switches[name], len(cmds.pending(link_.system_id)),
            link_.system_id in cmds.unresponsive))
    elapsed = 0.0 if station.started_s is None else min(now - station.started_s, station.duration_s)
    return Status(now, _phase(station), elapsed, station.duration_s,
                  int(sum(station.switches.values())), int(fleet.team_size), int(m.n_robots),
                  prediction.method if prediction is not None else None,
                  tuple(tasks), tuple(boats), _link_rows(link))


def _radio_summary(station, k, link):
    """One radio's figures over the whole run, for ``--json``'s ``link.radios``."""
    bridge = _bridges(station)[k]
    s = bridge.stats
    c = (bridge.cmds if len(_bridges(station)) > 1 else station.cmds).stats
    radio = getattr(bridge, "radio", None)
    radio = radio if isinstance(radio, dict) else station.mission.radio
    cap = link.capacity_bytes_per_s
    warn = []
    if link.out_bytes_per_s is not None and _load_warning(link):
        warn.append(_load_warning(replace(link, label="")))
    if c.acked and c.ack_latency_max_s > ACK_LATENCY_WARN_S:
        warn.append(f"slowest ACK {1e3 * c.ack_latency_max_s:.0f} ms (above "
                    f"{1e3 * ACK_LATENCY_WARN_S:.0f} ms)")
    return {
        "radio": k, "port": radio.get("port"), "channel": radio.get("channel"),
        "baud": radio.get("baud"), "boats": list(bridge.boats),
        "bytes_out": s.bytes_out, "bytes_in": s.bytes_in, "capacity_bytes_per_s": cap,
        "load_out": None if link.out_bytes_per_s is None else link.out_bytes_per_s / cap,
        "load_in": None if link.in_bytes_per_s is None else link.in_bytes_per_s / cap,
        "relays_sent": s.relays_sent, "heartbeats_sent": s.heartbeats_sent,
        "tx_status_failed": s.tx_status_failed,
        "commands": {"sent": c.sent, "retries": c.retries, "acked": c.acked, "failed": c.failed},
        "ack_latency_s": {"n": c.acked, "mean": c.ack_latency_total_s / c.acked if c.acked else None,
                          "max": c.ack_latency_max_s if c.acked else None},
        "warnings": warn,
    }


def link_summary(station):
    """Link statistics of the whole run (station clock 0 .. now), for ``--json``: the mocap,
    the radio link (with several radios: bytes and TX failures summed, the load of the
    busiest radio), and ``radios``, one entry per radio."""
    link = LinkMeter(station).sample()
    s, c = station.stats, station.cmds.stats
    samples = (link, *link.others)
    per_radio = [_radio_summary(station, k, r) for k, r in enumerate(samples)]
    if not link.others:
        rows = _link_rows(link) if link.mocap_hz is not None else ()
        warnings = [r.warning for r in rows if r.warning and r.name != "ACK latency"] + (
            [f"slowest ACK {1e3 * c.ack_latency_max_s:.0f} ms (above "
             f"{1e3 * ACK_LATENCY_WARN_S:.0f} ms)"]
            if c.acked and c.ack_latency_max_s > ACK_LATENCY_WARN_S else [])
    else:
        mocap = _mocap_row(link).warning if link.mocap_hz is not None else None
        warnings = ([mocap] if mocap else []) + (
            [f"{link.mocap_lost} mocap frames lost"] if link.mocap_lost else []) + [
            f"radio {p['radio']}: {w}" for p in per_radio for w in p["warnings"]]
        failed = sum(p["tx_status_failed"] for p in per_radio)
        warnings += [f"radio {p['radio']}: {p['tx_status_failed']} TX status failures"
                     for p in per_radio if p["tx_status_failed"]] if failed else []

    def busiest(key):
        vals = [p[key] for p in per_radio if p[key] is not None]
        return max(vals) if vals else None

    return {
        "window_s": link.window_s,
        "mocap_rate_hz": link.mocap_hz,
        "mocap_nominal_hz": link.mocap_nominal_hz,
        "mocap_frames": s.mocap_frames,
        "mocap_frames_lost": s.mocap_frames_lost,
        "bytes_out": sum(p["bytes_out"] for p in per_radio),
        "bytes_in": sum(p["bytes_in"] for p in per_radio),
        "capacity_bytes_per_s": link.capacity_bytes_per_s,
        "load_out": busiest("load_out"),
        "load_in": busiest("load_in"),
        "tx_status_failed": sum(p["tx_status_failed"] for p in per_radio),
        "ack_latency_s": {"n": c.acked, "mean": c.ack_latency_total_s / c.acked if c.acked else None,
                          "max": c.ack_latency_max_s if c.acked else None,
                          "warn_above": ACK_LATENCY_WARN_S},
        "warnings": warnings,
        "radios": per_radio,
    }


# --- renderings ------------------------------------------------------------------------
def _age(s):
    if s is None:
        return "-"
    return f"{1e3 * s:.0f} ms" if s < 10 else f"{s:.0f} s"


def _headline(st):
    if st.phase == "waiting":
        what = "waiting for the fleet"
    else:
        what = f"{st.phase} {st.elapsed_s:.1f} of {st.duration_s:g} s"
    return (f"t = {st.t_s:.1f} s: {what}, {st.switches} switches, team {st.team_size} of "
            f"{st.n_robots}")


def _table(title, columns, right=()):
    from rich import box
    from rich.table import Table

    t = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, show_edge=False)
    for col in columns:
        t.add_column(col, justify="right" if col in right else "left")
    return t


def _boat_rows(boats):
    """At most MAX_BOAT_ROWS rows, the boats needing attention first, and how many are left out."""
    if len(boats) <= MAX_BOAT_ROWS:
        return list(boats), 0
    odd = [b for b in boats if b.state not in ("at_task", "transit") or b.unresponsive or b.pending]
    rest = [b for b in boats if b not in odd]
    shown = (odd + rest)[:MAX_BOAT_ROWS]
    return shown, len(boats) - len(shown)


def render(st):
    """A rich renderable of the Status ``st``: the headline, then tables of the counts,
    the link and the boats (the last, as it is the longest: a short terminal cuts it)."""
    from rich.console import Group
    from rich.text import Text

    how = f"{st.prediction_method}: mean +-{BAND_SIGMAS:g} sd" if st.prediction_method else "none"
    tasks = _table(f"counts (predicted band {how})", ("task", "X", "target", "band", "mean",
                                                     "time avg"), right=("X", "target", "mean", "time avg"))
    for r in st.tasks:
        band = "-" if r.band is None else f"{r.band[0]:.1f}-{r.band[1]:.1f}"
        tasks.add_row(r.name, Text(str(r.count), style="bold yellow" if r.outside else ""),
                      str(r.target), band, "-" if r.predicted_mean is None else f"{r.predicted_mean:.2f}",
                      "-" if r.time_mean is None else f"{r.time_mean:.2f}")
    links = _table("link", ("", "value", "warning"))
    for r in st.links:
        links.add_row(r.name, r.value, Text(f"! {r.warning}" if r.warning else "ok",
                                            style="bold red" if r.warning else "green"))
    cols = ("boat", "state", "task", "commanded", "pose age", "heard", "switches", "pending")
    boats = _table("boats", cols, right=cols[4:])
    shown, left_out = _boat_rows(st.boats)
    for b in shown:
        state = b.state + (" (no ACKs)" if b.unresponsive else "")
        style = "" if b.state in ("at_task", "transit") and not b.unresponsive else "bold red"
        boats.add_row(b.name, Text(state, style=style), b.task or "-", b.commanded or "-",
                      _age(b.pose_age_s), _age(b.heard_age_s), str(b.switches), str(b.pending))
    if left_out:
        boats.add_row(f"+{left_out} more", "at_task/transit", "", "", "", "", "", "")
    n = len(st.warnings)
    head = Text(_headline(st), style="bold")
    if n:
        head.append(f"  {n} warning{'s' if n > 1 else ''}", style="bold red")
    return Group(head, tasks, links, boats)


def plain_line(st):
    """One line, no escape codes: the headline, X, and the link values or warnings."""
    x = " ".join(f"{r.name}={r.count}" for r in st.tasks)
    warn = st.warnings
    return f"run: {_headline(st)}; X {x}; " + ("WARNING " + "; ".join(warn) if warn else "link ok")


class StatusReporter:
    """The ``progress(t_s, station)`` callback of a run: a status to ``show(status)`` at the
    first call (unless ``at_first_call`` is False), when the mission starts or finishes,
    and otherwise at most every ``period_s`` of ``wall`` time; :meth:`final` shows the
    last one."""

    def __init__(self, show, period_s, wall=time.monotonic, at_first_call=True):
        self.show = show
        self.period_s = float(period_s)
        self.wall = wall
        self.at_first_call = bool(at_first_call)
        self._next = None
        self._phase = None
        self._meter = None
        self._prediction = None

    def __call__(self, t_s, station):
        now = self.wall()
        phase = (station.started_s is None, station.finished_s is None)
        if self._next is None and not self.at_first_call:
            self._next, self._phase = now + self.period_s, phase
            return
        if self._next is not None and now < self._next and phase == self._phase:
            return
        self._next = now + self.period_s
        self._phase = phase
        self.show(self.status(station))

    def status(self, station):
        if self._meter is None:
            self._meter = LinkMeter(station)
        if self._prediction is None:
            self._prediction = station_prediction(station)
        return build_status(station, self._meter.sample(), self._prediction)

    def final(self, station):
        self.show(self.status(station))


class LiveStatus:
    """rich.live.Live on ``console`` (stderr). :meth:`show` only hands the (immutable)
    Status over; a thread of its own lays it out and draws it (about 45 ms a frame,
    measured under load), so the daemon's loop is not held up while the terminal is
    drawn. No thread ever reads the station."""

    def __init__(self, console):
        from rich.live import Live

        self.live = Live(console=console, auto_refresh=False, redirect_stdout=False,
                         redirect_stderr=True, transient=False)
        self._cv = threading.Condition()
        self._latest = None
        self._stop = False
        self._thread = threading.Thread(target=self._draw, name="flotilla-status", daemon=True)

    def __enter__(self):
        self.live.start()
        self._thread.start()
        return self

    def __exit__(self, *exc):
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout=5.0)
        self.live.stop()

    def show(self, status):
        with self._cv:
            self._latest = status          # a newer status replaces one not drawn yet
            self._cv.notify()

    def _draw(self):
        while True:
            with self._cv:
                while self._latest is None and not self._stop:
                    self._cv.wait()
                status, self._latest = self._latest, None
            if status is None:
                return                     # stopped, and the last status is drawn
            self.live.update(render(status), refresh=True)


class PlainStatus:
    """One :func:`plain_line` per status to ``file``."""

    def __init__(self, file):
        self.file = file

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        pass

    def show(self, status):
        print(plain_line(status), file=self.file, flush=True)
