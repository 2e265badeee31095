"""The daemon's live status: the status model, its warnings, the rich rendering, the terminal."""

import fcntl
import json
import os
import pty
import re
import struct
import sys
import termios
import time
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from drivers.mocap.mock import MockSource
from drivers.xbee import frames as XF
from drivers.xbee.link import tx_status_frame_data
from ground_station.cli import main
from ground_station.daemon import status as S
from ground_station.daemon.commands import CommandManager
from ground_station.daemon.radio_bridge import StationStats
from ground_station.daemon.station import DaemonStation
from ground_station.mission.loader import load_mission
from ground_station.model.rates import EdgeRates
from ground_station.recorder import Record
from tests.fake_station import FakeClock as Clock

ROOT = Path(__file__).resolve().parents[1]
TANK = "config/missions/tank_experiment.yaml"
NOBETA = "config/missions/tank_experiment_nobeta.yaml"


class Port:
    """A serial-like port: what is written is kept, ``inbox`` is what the module sends."""

    def __init__(self):
        self.written = bytearray()
        self.inbox = bytearray()

    def write(self, data):
        self.written += data

    @property
    def in_waiting(self):
        return len(self.inbox)

    def read(self, n):
        out, self.inbox = bytes(self.inbox[:n]), self.inbox[n:]
        return out


@pytest.fixture
def station():
    """A DaemonStation at t = 10 s on a fake port and clock: boats 1-3 seen at their
    tasks t1, t2, t1 (poses 50 ms old), boat4 never seen."""
    mission = load_mission(TANK)
    clock = Clock()
    src = MockSource(max_frames=0)
    src.connect()
    st = DaemonStation(mission, Port(), src, clock, Record(), rng=np.random.default_rng(1))
    clock.t = 10.0
    for name, task in (("boat1", 0), ("boat2", 1), ("boat3", 0)):
        link = st.boats[name]
        x, y = mission.tasks[task].position_m
        st.fleet.update_pose(name, x, y, 0.0, 9.95)
        st.fleet.update_telemetry(name, {"state": 1}, 9.9)
        st.poses[link.system_id] = (x, y, 0.0, 9.95)
        link.heard_at_s = 9.9
    st.fleet.tick(10.0)
    return st


def sample(st, window_s=10.0, mocap_frames=1200, bytes_out=19_000, bytes_in=5_000, acks=()):
    """The link sample of a crafted window from t = 0 to ``window_s``."""
    st.stats.mocap_frames = mocap_frames
    st.stats.bytes_out, st.stats.bytes_in = bytes_out, bytes_in
    st.cmds.stats.recent_acks.extend(acks)
    st.clock.t = window_s
    return S.LinkMeter(st).sample()


def row(status, name):
    return next(r for r in status.links if r.name == name)


@pytest.mark.parametrize("ratio, warns", [(0.79, True), (0.80, False), (1.00, False),
                                          (1.20, False), (1.21, True), (0.0, True)])
def test_mocap_rate_warns_outside_80_to_120_percent_of_nominal(station, ratio, warns):
    link = sample(station, mocap_frames=round(ratio * 120 * 10))
    assert link.mocap_hz == pytest.approx(ratio * 120)
    r = row(S.build_status(station, link), "mocap rate")
    assert (r.warning is not None) == warns, r
    if warns:
        assert f"{100 * ratio:.0f}% of the nominal 120 Hz" in r.warning


@pytest.mark.parametrize("latency_s, warns", [(0.150, False), (0.200, False), (0.201, True),
                                              (0.450, True)])
def test_ack_latency_over_the_threshold_warns(station, latency_s, warns):
    link = sample(station, acks=[(2.0, 0.08), (5.0, latency_s), (7.0, 0.09)])
    assert link.acks == 3 and link.ack_latency_max_s == pytest.approx(latency_s)
    r = row(S.build_status(station, link), "ACK latency")
    assert (r.warning is not None) == warns, r
    assert f"max {1e3 * latency_s:.0f} ms (3 ACKs)" in r.value


def test_acks_outside_the_window_do_not_count(station):
    meter = S.LinkMeter(station)
    station.cmds.stats.recent_acks.extend([(0.5, 0.9), (4.0, 0.1)])
    assert meter.sample(1.0).ack_latency_max_s == pytest.approx(0.9)     # window 0 .. 1 s
    link = meter.sample(10.0)                                             # window 1 .. 10 s
    assert link.acks == 1 and link.ack_latency_max_s == pytest.approx(0.1)
    assert meter.sample(12.0).acks == 0


def test_radio_load_warns_above_the_link_budget_ceiling(station):
    cap = 57600 / 10                                      # 8N1 bytes per second
    ok = row(S.build_status(station, sample(station, bytes_out=int(0.70 * cap * 10))), "radio load")
    assert ok.warning is None and "(70%)" in ok.value
    hot = row(S.build_status(station, sample(station, bytes_out=int(0.71 * cap * 10) + 1)), "radio load")
    assert hot.warning.startswith("radio load out 71% of 5760 B/s")
    back = row(S.build_status(station, sample(station, bytes_in=int(0.75 * cap * 10))), "radio load")
    assert back.warning.startswith("radio load in 75%")


def test_lost_frames_warn_in_the_window_they_happen(station):
    meter = S.LinkMeter(station)
    station.stats.mocap_frames_lost = 3
    station.stats.tx_status_failed = 1
    station.clock.t = 11.0
    r = row(S.build_status(station, meter.sample()), "lost frames")
    assert r.warning == "3 mocap frames lost, 1 TX status failures"
    station.clock.t = 12.0
    r = row(S.build_status(station, meter.sample()), "lost frames")
    assert r.warning is None and r.value == "mocap 0 (3 in all), TX status 0 (1 in all)"


def test_a_window_too_short_gives_no_rates_and_no_warnings(station):
    link = sample(station, window_s=0.1, mocap_frames=1)  # 10 Hz over 0.1 s: no verdict yet
    assert link.mocap_hz is None and link.out_bytes_per_s is None
    assert S.build_status(station, link).warnings == []


def test_counts_boats_and_band_of_the_crafted_state(station):
    pred = S.Prediction("exact", (1.0, 1.0, 1.0, 1.0), (0.75, 0.75, 0.75, 0.75), 4)
    status = S.build_status(station, sample(station), pred)
    assert status.phase == "waiting" and status.t_s == 10.0
    lo, hi = 1 - 2 * 0.75 ** 0.5, 1 + 2 * 0.75 ** 0.5
    assert [(t.name, t.count, t.target) for t in status.tasks] == \
        [("t1", 2, 1), ("t2", 1, 1), ("t3", 0, 1), ("t4", 0, 1)]
    assert status.tasks[0].band == (0.0, pytest.approx(hi)) and lo < 0
    assert [t.outside for t in status.tasks] == [False, False, False, False]
    b = {r.name: r for r in status.boats}
    assert b["boat1"].state == "at_task" and b["boat1"].task == "t1"
    assert b["boat1"].pose_age_s == pytest.approx(0.05) and b["boat1"].heard_age_s == pytest.approx(0.1)
    assert b["boat4"].state == "lost" and b["boat4"].pose_age_s is None and b["boat4"].task is None
    assert status.team_size == 3 and status.n_robots == 4
    # a count above the band is marked
    narrow = S.Prediction("exact", (1.0, 1.0, 1.0, 1.0), (0.1, 0.1, 0.1, 0.1), 4)
    assert [t.outside for t in S.build_status(station, sample(station), narrow).tasks] == \
        [True, False, True, True]


def test_the_rich_rendering_has_the_rows(station):
    pred = S.Prediction("exact", (1.0, 1.0, 1.0, 1.0), (0.75, 0.75, 0.75, 0.75), 4)
    status = S.build_status(station, sample(station, mocap_frames=948,
                                            acks=[(3.0, 0.35)]), pred)
    console = Console(record=True, width=160)
    console.print(S.render(status))
    text = console.export_text()
    lines = [re.sub(r"\s+", " ", ln).strip() for ln in text.splitlines()]
    assert lines[0] == "t = 10.0 s: waiting for the fleet, 0 switches, team 3 of 4 2 warnings"
    assert "t1 2 1 0.0-2.7 1.00 -" in lines
    assert "t3 0 1 0.0-2.7 1.00 -" in lines
    assert "boat1 at_task t1 - 50 ms 100 ms 0 0" in lines
    assert "boat4 lost - - - - 0 0" in lines
    assert ("mocap rate 94.8 of 120 Hz (79%) ! mocap rate 94.8 Hz is 79% of the nominal 120 Hz "
            "(outside 80-120%)") in lines
    assert "ACK latency mean 350 ms, max 350 ms (1 ACKs) ! ACK latency 350 ms (above 200 ms)" in lines
    assert "lost frames mocap 0 (0 in all), TX status 0 (0 in all) ok" in lines
    assert "counts (predicted band exact: mean +-2 sd)" in lines
    plain = S.plain_line(status)
    assert "\x1b" not in plain and "WARNING mocap rate 94.8 Hz" in plain


def test_a_large_fleet_lists_the_boats_needing_attention_first(station):
    status = S.build_status(station, sample(station))
    many = tuple(status.boats[i % 3] for i in range(20)) + (status.boats[3],)
    shown, left_out = S._boat_rows(many)
    assert len(shown) == S.MAX_BOAT_ROWS and left_out == len(many) - S.MAX_BOAT_ROWS
    assert shown[0].name == "boat4"                       # lost: first


def test_the_reporter_refreshes_by_wall_time_and_at_the_start_and_end():
    wall = iter([0.0, 0.5, 0.99, 1.0, 1.7, 2.1, 2.2, 2.3, 2.4])
    shown = []

    class Fake(S.StatusReporter):
        def status(self, station):
            return station.k

    class Station:
        def __init__(self, k, started_s=None, finished_s=None):
            self.k, self.started_s, self.finished_s = k, started_s, finished_s

    rep = Fake(shown.append, 1.0, wall=lambda: next(wall))
    for k in range(6):
        rep(k * 30.0, Station(k))                        # simulated time runs far ahead
    assert shown == [0, 3, 5]
    rep(200.0, Station(6, started_s=199.0))              # the mission starts: at once
    rep(210.0, Station(7, started_s=199.0))
    rep(450.0, Station(8, started_s=199.0, finished_s=449.0))   # and ends: at once
    assert shown == [0, 3, 5, 6, 8]
    # plain lines: none at the first call, only after a period (or a phase change)
    wall = iter([0.0, 0.5, 1.0])
    shown.clear()
    rep = Fake(shown.append, 1.0, wall=lambda: next(wall), at_first_call=False)
    for k in range(3):
        rep(k, Station(k))
    assert shown == [2]


def test_the_predicted_band_is_the_exact_stationary_law():
    m = load_mission(NOBETA)
    # no beta: each boat hops on the ring at 0.01/s each way, independently, so the
    # count at a task is Binomial(4, 1/4): mean 1, variance 0.75
    p = S.predict(EdgeRates(m.K, m.beta, m.edges), m.n_robots, m.initial)
    assert p.method == "exact"
    assert p.mean == pytest.approx((1.0,) * 4) and p.variance == pytest.approx((0.75,) * 4)
    assert p.band(0) == (0.0, pytest.approx(1 + 2 * 0.75 ** 0.5))


def test_ack_latency_is_measured_from_the_first_attempt():
    t = [0.0]
    sent = []
    cm = CommandManager(lambda boat, msg: sent.append(msg), lambda: t[0], retry_s=0.3)
    cid = cm.go(1, 2, 1.0, 1.0, 0.25)
    t[0] = 0.35
    cm.poll()                                             # the retry at 0.3 s went out
    assert cm.stats.retries == 1
    t[0] = 0.4
    assert cm.on_ack(1, sent[0].command, 0, cid)
    assert list(cm.stats.recent_acks) == [(0.4, pytest.approx(0.4))]
    assert cm.stats.ack_latency_max_s == pytest.approx(0.4)


def test_the_bridge_counts_bytes_tx_failures_and_mocap_gaps(station):
    frame = XF.encode_frame(tx_status_frame_data("xbee-802.15.4", 7, False, False), True)
    station.ser.inbox += frame
    before = station.stats.bytes_out
    station.clock.t = 1.0                                 # before the readiness timeout
    station.step()
    assert station.stats.bytes_in == len(frame) and station.stats.tx_status_failed == 1
    assert station.stats.bytes_out > before == 0 and station.stats.bytes_out == len(station.ser.written)
    s = StationStats()
    for n in (10, 11, 14, 15, 3):                         # 12, 13 lost; 3: the counter restarted
        s.mocap_frame(n)
    assert (s.mocap_frames, s.mocap_frames_lost) == (5, 2)


def test_json_has_the_summary_and_link_keys_and_plain_lines_without_a_terminal(capsys, tmp_path):
    log = tmp_path / "r.mcap"
    assert main(["run", TANK, "--sim", "--duration", "20", "--log", str(log), "--json"]) == 0
    cap = capsys.readouterr()
    s = json.loads(cap.out)
    assert {"switches", "switches_per_boat", "final_counts", "time_average", "duration_s",
            "wall_s", "log", "link", "predicted"} <= set(s)
    assert set(s["time_average"]["t1"]) == {"mean", "variance"}
    assert s["log"] == str(log) and s["wall_s"] > 0
    lk = s["link"]
    assert lk["mocap_rate_hz"] == pytest.approx(120.0, rel=0.01) and lk["mocap_frames_lost"] == 0
    assert 0.2 < lk["load_out"] < 0.5 and 0 < lk["load_in"] < lk["load_out"]
    assert lk["ack_latency_s"]["n"] == s["commands"]["acked"] > 0
    assert 0.02 < lk["ack_latency_s"]["mean"] <= lk["ack_latency_s"]["max"] < S.ACK_LATENCY_WARN_S
    assert lk["warnings"] == [] and lk["tx_status_failed"] == 0
    assert s["predicted"]["method"] == "exact"
    assert s["predicted"]["tasks"]["t1"]["mean"] == pytest.approx(1.0)
    # stderr is no terminal here: plain lines, no escape codes
    assert cap.err.startswith("run: t = ") and "\x1b" not in cap.err
    assert "done 20.0 of 20 s" in cap.err.splitlines()[-1]


def test_quiet_prints_no_status(capsys, tmp_path):
    assert main(["run", TANK, "--sim", "--duration", "2", "--log", str(tmp_path / "q.mcap"),
                 "--quiet"]) == 0
    cap = capsys.readouterr()
    assert cap.err == "" and "switches" in cap.out


def test_flotilla_run_sim_in_a_terminal_shows_live_frames(tmp_path):
    """Under a pseudo-terminal (pty.fork): rich draws the status while the run goes (a
    frame whose headline says running, before the last), then the summary."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), TERM="xterm-256color")
    for k in ("COLUMNS", "LINES", "NO_COLOR", "TERM_PROGRAM"):
        env.pop(k, None)
    argv = [sys.executable, "-m", "ground_station.cli", "run", TANK, "--sim", "--duration", "5",
            "--log", str(tmp_path / "t.mcap")]
    pid, fd = pty.fork()
    if pid == 0:                                          # the child, on the pty
        fcntl.ioctl(1, termios.TIOCSWINSZ, struct.pack("HHHH", 50, 120, 0, 0))
        os.chdir(ROOT)
        os.execve(argv[0], argv, env)
    out = bytearray()
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            chunk = os.read(fd, 65536)
        except OSError:                                   # EIO: the child closed the pty
            break
        if not chunk:
            break
        out += chunk
    _, status = os.waitpid(pid, 0)
    os.close(fd)
    text = out.decode("utf-8", "replace")
    assert os.waitstatus_to_exitcode(status) == 0, text[-2000:]
    assert "\x1b[" in text                                # a live display, redrawn in place
    heads = re.findall(r"t = [\d.]+ s: (waiting for the fleet|running [\d.]+ of 5 s|done)", text)
    assert heads[0] == "waiting for the fleet" and heads[-1] == "done"
    assert any(h.startswith("running") for h in heads), heads
    for shown in ("mocap rate", "radio load", "ACK latency", "lost frames", "boat4", "pose age"):
        assert shown in text
    assert "tank_experiment: 5.0 s of allocation" in text
