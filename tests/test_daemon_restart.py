"""The ground station killed with SIGKILL mid-mission and started again with --resume.

The deployed topology: `flotilla run` (the hardware path) is a child process;
the wall-clock HIL (simulated tank, NatNet on loopback, virtual XBees on ptys,
the boats' real code as host agents) runs in this test's process, so killing
the daemon leaves the tank and the boats running. Each boat is tapped: every
station frame it accepts (its signing timestamp) and every command id it takes.
"""

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from ground_station.cli import main
from ground_station.daemon.resume import ID_BLOCK, id_distance
from ground_station.mission.loader import load_mission
from ground_station.recorder import read_mcap
from ground_station.report.replay import replay
from ground_station.report.run import load_run
from hil_tests.wallclock import WallClockWorld

ROOT = Path(__file__).resolve().parents[1]
TANK = ROOT / "config" / "missions" / "tank_experiment.yaml"
IDLE, GO, CIRCLE, FAILSAFE = 0, 1, 2, 3
POSE_LOST, GCS_LOST = 1, 2
COMMAND_INT = 75
STATION = (255, 190, 0)         # the station's signing stream: system, component, link id
DROP_SIGNATURE = 5
DURATION_S = 6.0
GONE_S = 3.5                    # longer than the boats' 3 s heartbeat timeout
CLOCK_BACK_S = 3600.0           # the restarted station's wall clock: an hour behind


class _Tap:
    """Every station frame a boat accepts: (monotonic s, signing timestamp, its command id
    after the frame, whether the frame was a COMMAND_INT); and since when it has its task."""

    def __init__(self, boat):
        self.boat, self.seen = boat, []
        self.task, self.task_s = boat.task, time.monotonic()    # its task, since when
        orig = boat._on_message

        def on_message(msgid, sysid, compid, seq, payload):
            orig(msgid, sysid, compid, seq, payload)
            if sysid == STATION[0]:
                self.seen.append((time.monotonic(), boat.parser.last_ts.get(STATION),
                                  boat.cmd_id, msgid == COMMAND_INT))
                if boat.task != self.task:
                    self.task, self.task_s = boat.task, time.monotonic()
        boat._on_message = on_message

    def after(self, t):
        return [s for s in self.seen if s[0] > t]

    def before(self, t):
        return [s for s in self.seen if s[0] <= t]


@pytest.fixture
def tank(tmp_path):
    mission = load_mission(TANK)
    world = WallClockWorld(mission, seed=5, free_ports=True, external_station=True,
                           transport="unicast")
    done = threading.Event()
    th = threading.Thread(target=lambda: world.run(90.0, stop=done.is_set), daemon=True)
    th.start()
    text = TANK.read_text().replace("port: /dev/ttyUSB0", f"port: {world.station_module.port}")
    text = text.replace("transport: multicast", "transport: unicast")
    text = text.replace("command_port: 1510", f"command_port: {world.publisher.command_port}")
    text = re.sub(r'("t\d->t\d"): [0-9.]+', r"\1: 0.25", text)   # from [4, 0, 0, 0]: 2 switches/s
    text = text.replace("beta: 0.005", "beta: 0")
    from drivers.bus import free_loopback_endpoint

    path = tmp_path / "tank_here.yaml"
    path.write_text(text + f"\nbus:\n  listen: [\"{free_loopback_endpoint()}\"]\n")
    key = tmp_path / "fleet.key"
    key.write_bytes(world.key)
    key.chmod(0o600)
    try:
        yield world, path, key
    finally:
        done.set()
        th.join(timeout=10)
        world.shutdown()


def _daemon(tmp_path, mission, key, log, *extra, clock_back_s=0.0):
    """`flotilla run` in a child process; ``clock_back_s``: its wall clock (time.time, the
    signing clock's source) set back by that much, as after a wrong NTP step."""
    code = ("import sys, time\n"
            f"_t = time.time\ntime.time = lambda: _t() - {clock_back_s!r}\n"
            "from ground_station.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-c", code, "run", str(mission), "--key", str(key),
                             "--seed", "1", "--log", str(log), "--json", "--quiet", *extra],
                            env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _wait(cond, timeout_s, what, proc=None):
    end = time.monotonic() + timeout_s
    while not cond():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what}: the daemon exited: {proc.stderr.read()}")
        assert time.monotonic() < end, what
        time.sleep(0.005)


def _states(world, sid, lo_us, hi_us):
    return [(t, m["state"], m["failsafe"]) for t, m in world.record.topic("/boat/state")
            if m["boat"] == sid and lo_us < t <= hi_us]


def test_station_killed_mid_mission_and_resumed_from_its_record(tank, tmp_path):
    world, mission, key = tank
    boats = [a.boat for a in world.agents]
    taps = [_Tap(b) for b in boats]
    names = [b.name for b in world.boats]
    log1, log2 = tmp_path / "killed.mcap", tmp_path / "resumed.mcap"
    p1 = _daemon(tmp_path, mission, key, log1, "--duration", str(DURATION_S))
    try:
        # the mission started: every boat took a go; then wait for a switch, and kill the
        # station once the boat has had it for 150 ms (in transit, its go surely on disk)
        _wait(lambda: all(b.cmd_id for b in boats), 30, "the mission never started", p1)
        start_task = [b.task for b in boats]
        _wait(lambda: any(b.task != t and tp.task_s < time.monotonic() - 0.15
                          for b, t, tp in zip(boats, start_task, taps)), 15, "no switch", p1)
        kill_unix, kill_mono, kill_us = time.time(), time.monotonic(), world._k * world.step_us
        p1.send_signal(signal.SIGKILL)
        p1.wait(timeout=10)
    finally:
        if p1.poll() is None:
            p1.kill()
    task_at_kill = [b.task for b in boats]
    xy_at_kill = world.physics.hulls.eta[:, :2].copy()
    # the boats whose go is old enough to be on disk (the record lags by < 100 ms)
    settled = [i for i, tp in enumerate(taps) if tp.task_s < kill_mono - 0.1]
    moved = [i for i in settled if task_at_kill[i] != start_task[i]]
    assert moved
    tasks = load_mission(TANK).tasks
    for i in moved:                         # in transit: far from the task it was sent to
        d = xy_at_kill[i] - tasks[task_at_kill[i]].position_m
        assert (d @ d) ** 0.5 > 1.0, (names[i], xy_at_kill[i])
    cmd_at_kill = [b.cmd_id for b in boats]
    ts_at_kill = [b.parser.last_ts[STATION] for b in boats]

    # the cut record: read to within 100 ms of the kill
    entries = read_mcap(log1)
    clock_us, clock = next((us, m) for tp, us, m in entries if tp == "/daemon/clock")
    kill_rec_us = clock_us + (kill_unix - clock["unix_s"]) * 1e6
    last_us = max(us for _, us, _ in entries)
    # what the station did last before the kill: its last frame a boat took (a station that
    # the loaded machine did not run for a while did nothing to record in that time)
    last_act_mono = max(s[0] for tp in taps for s in tp.before(kill_mono))
    act_rec_us = kill_rec_us - (kill_mono - last_act_mono) * 1e6
    gap_ms = (act_rec_us - last_us) / 1e3
    print(f"record ends {(kill_rec_us - last_us) / 1e3:.1f} ms before the kill, "
          f"{gap_ms:.1f} ms before the station's last frame")
    assert gap_ms < 100, gap_ms
    killed_assign = {}
    for tp, _, m in entries:
        if tp == "/daemon/assign":
            killed_assign[m["boat"]] = m["task"]
    for i in settled:         # the record has where each boat was going (moved ones in transit)
        assert killed_assign[names[i]] == task_at_kill[i], (names[i], task_at_kill, killed_assign)

    # while the station is gone every boat fails safe and stops
    time.sleep(GONE_S)
    back_us = world._k * world.step_us
    to_failsafe = []
    for i, b in enumerate(world.boats):
        st = _states(world, b.system_id, kill_us, back_us)
        fs = [t for t, s, f in st if s == FAILSAFE]
        assert fs, (b.name, st)
        assert any(s == FAILSAFE and f & GCS_LOST for _, s, f in st), (b.name, st)  # heartbeat
        to_failsafe.append((fs[0] - kill_us) / 1e6)
        motors = [m for t, m in world.record.topic("/boat/motors")
                  if m["boat"] == b.system_id and fs[0] < t <= back_us]
        assert all(m["left_permille"] == 0 and m["right_permille"] == 0 for m in motors), motors
        assert _states(world, b.system_id, fs[0], back_us)[-1][1] == FAILSAFE
    assert max(to_failsafe) < 1.2                     # the pose relay stopped: 1 s, then stopped
    drops_before = [b.parser.drops[DROP_SIGNATURE] for b in boats]

    # the station again, from its record, with its wall clock an hour behind
    t_restart = time.monotonic()
    p2 = _daemon(tmp_path, mission, key, log2, "--resume", str(log1), clock_back_s=CLOCK_BACK_S)
    try:
        _wait(lambda: all(any(c for *_, c in tp.after(t_restart)) for tp in taps), 30,
              "the boats took no command from the restarted station", p2)
        resume_s = time.monotonic() - t_restart
        out, err = p2.communicate(timeout=60)
    finally:
        if p2.poll() is None:
            p2.kill()
    assert p2.returncode == 0, err
    summary = json.loads(out)
    run2 = load_run(log2)
    resume = run2.config["resume"]

    for i, tp in enumerate(taps):
        new = tp.after(t_restart)
        old_ids = {cid for _, _, cid, _ in tp.before(kill_mono)} - {0}
        new_ids = [cid for _, _, cid, is_cmd in new if is_cmd]
        # every station frame after the restart accepted: none dropped as old (signing)
        assert boats[i].parser.drops[DROP_SIGNATURE] == drops_before[i], names[i]
        assert min(ts for _, ts, _, _ in new) > ts_at_kill[i]
        # command ids continue just above the killed run's: none reused, none behind
        assert not old_ids & set(new_ids), names[i]
        assert all(0 < id_distance(cmd_at_kill[i], c) <= 2 * ID_BLOCK for c in new_ids), \
            (names[i], cmd_at_kill[i], new_ids)
    # the assignment restored: each boat's first go is where the killed run had sent it
    first = {}
    for tp, _, m in run2.entries:
        if tp == "/daemon/assign":
            first.setdefault(m["boat"], m["task"])
    assert first == killed_assign
    assert resume["assignment"] == killed_assign
    # the boats obey the new station: every command acknowledged, each boat back at its task
    acked = [m for _, m in run2.topic("/daemon/command") if m["event"] == "acked"]
    assert {m["boat"] for m in acked} == {b.system_id for b in world.boats}
    assert summary["commands"]["failed"] == 0 and all(m["result"] == 0 for m in acked)
    for b in world.boats:
        st = [s for _, s, _ in _states(world, b.system_id, back_us, world._k * world.step_us)]
        assert GO in st or CIRCLE in st, (b.name, st)
    # the rest of the mission's time, and the resumed record replays on its own
    assert resume["elapsed_s"] + resume["remaining_s"] == pytest.approx(DURATION_S)
    assert summary["duration_s"] == pytest.approx(resume["remaining_s"], abs=0.1)
    result = replay(run2)
    assert result.ok and result.complete, result
    print(f"\nkill to failsafe {min(to_failsafe):.2f}-{max(to_failsafe):.2f} s; record gap before "
          f"the kill {gap_ms:.0f} ms; restart to the boats' first new command {resume_s:.2f} s; "
          f"{summary['switches']} switches after it, {result.decisions} replayed; "
          f"boats in transit at the kill: {[names[i] for i in moved]}")


def _record(path, phases=("started",), lease=True, assign=True):
    """A small daemon record as a killed tank run leaves it."""
    import numpy as np

    from ground_station.daemon.station import run_config
    from ground_station.recorder import StreamingRecord

    tank = load_mission(TANK)
    rec = StreamingRecord(str(path))
    rec.add("/daemon/config", 0, **run_config(tank, np.random.default_rng(1), 1), duration_s=10.0,
            policy="commanded", transit_aware=False)
    if lease:
        rec.add("/daemon/lease", 0, radio=0, command_id_end=700, signing_ts_end=5, next_command_id=1,
                signing_ts=1)
    for k, ph in enumerate(phases):
        rec.add("/daemon/phase", 1_000_000 * (k + 1), phase=ph, x=[1, 1, 1, 1])
    if assign:
        for b in tank.boats:
            rec.add("/daemon/assign", 1_000_000, boat=b.name, task=0)
    rec.add("/daemon/counts", 2_500_000, x=[4, 0, 0, 0], team=4, time_s=2.5)
    rec.flush()                                  # cut: no summary, no footer
    return path


@pytest.mark.parametrize("case,want", [
    ("other boats", "recorded with boats boat1 (system 1), boat2 (system 2), boat3 (system 3), "
                    "boat4 (system 4), the mission"),
    ("other tasks", "recorded with tasks t1, t2, t3, t4, the mission"),
    ("never started", "the mission never started in it"),
    ("finished", "the mission had finished"),
    ("no lease", "no command id reservation (/daemon/lease) for every radio"),
    ("no assignment", "no commanded task recorded for boat1, boat2, boat3, boat4"),
    ("same log", "is the record being resumed"),
    ("with --duration", "--resume takes --duration from the run it resumes"),
    ("with --sim", "--resume is for a hardware run in one process"),
])
def test_what_cannot_be_resumed_is_one_line_exit_2(tmp_path, capsys, case, want):
    log = _record(tmp_path / "cut.mcap", phases={"never started": (), "finished": (
        "started", "finished")}.get(case, ("started",)), lease=case != "no lease",
        assign=case != "no assignment")
    mission = tmp_path / "m.yaml"
    text = TANK.read_text()
    if case == "other boats":
        text = text.replace("name: boat4", "name: boat9")
    if case == "other tasks":
        text = re.sub(r"\bt4\b", "t9", text)
    mission.write_text(text)
    argv = ["run", str(mission), "--resume", str(log)]
    argv += {"same log": ["--log", str(log)], "with --duration": ["--duration", "5"],
             "with --sim": ["--sim"]}.get(case, [])
    size = log.stat().st_size
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and want in err, err
    assert log.stat().st_size == size                    # the record is never touched


def test_a_cut_record_gives_the_resume_point(tmp_path):
    from ground_station.daemon.resume import read_resume_point, ticks_to_unix_s

    point = read_resume_point(_record(tmp_path / "cut.mcap"), load_mission(TANK))
    assert point.assignment == {"boat1": 0, "boat2": 0, "boat3": 0, "boat4": 0}
    assert point.first_ids == (700,) and point.signing_floor_unix_s == ticks_to_unix_s(5)
    # started at 1.0 s, the file ends at 2.5 s: 1.5 s had run of 10
    assert (point.elapsed_s, point.remaining_s) == (1.5, 8.5)
    assert point.policy == "commanded" and point.resumes == 0


class _Counter:
    _next_id = 65000


class _Mav:
    signing = True
    signing_timestamp = 1_000


class _Bridge:
    index = 0
    cmds, mav = _Counter(), _Mav()


class _Rec:
    """A record that counts the chunks it wrote, as a StreamingRecord does."""

    def __init__(self):
        self.entries, self.chunks, self.written = [], 0, 0

    def add(self, topic, t_us, **m):
        self.entries.append((topic, m))

    def flush(self):
        if self.written < len(self.entries):
            self.written = len(self.entries)
            self.chunks += 1


class _Clock:
    now_us = 0


def test_the_reservation_is_renewed_at_half_and_forced_to_disk_before_it_runs_out():
    from ground_station.daemon.resume import TS_BLOCK_S, Lease, id_ahead

    bridge, rec = _Bridge(), _Rec()
    lease = Lease(bridge, rec, _Clock())
    first = rec.entries[-1][1]
    assert first["command_id_end"] == id_ahead(65000, ID_BLOCK) == 489      # wraps past 65535
    assert first["signing_ts_end"] == 1_000 + int(TS_BLOCK_S * 1e5)
    rec.flush()
    bridge.cmds._next_id = id_ahead(65000, ID_BLOCK // 2 + 1)               # half used
    lease.tick()
    assert len(rec.entries) == 2 and rec.chunks == 1                          # renewed, not forced
    # a stalled loop uses ids up to the end of the reservation on disk before the renewal
    # reached the disk: the id is not used before the renewal is flushed
    lease.take_id(id_ahead(489, -1))
    assert rec.chunks == 2 and lease.forced == 1
    # a frame whose timestamp nears the end on disk forces a renewal first
    bridge.mav.signing_timestamp = lease.ts_end - 10
    lease.frame()
    assert rec.chunks == 3 and lease.ts_end > bridge.mav.signing_timestamp + 50 * 100_000


def test_the_signing_clock_never_falls_below_the_floor():
    from ground_station.daemon.resume import FloorClock

    wall, mono = [1000.0], [50.0]
    clock = FloorClock(2000.0, now=lambda: wall[0], monotonic=lambda: mono[0])
    assert clock() == 2000.0
    mono[0], wall[0] = 51.5, 999.0                      # the wall clock went back further
    assert clock() == 2001.5                             # runs on from the floor
    wall[0] = 3000.0
    assert clock() == 3000.0


def test_the_operators_stops_and_pause_are_read_from_the_cut_record(tmp_path):
    from ground_station.daemon.resume import read_resume_point
    from ground_station.recorder import StreamingRecord

    path = _record(tmp_path / "cut.mcap")
    rec = StreamingRecord(str(path) + ".more")
    ops = [("hold", "boat2", "done"), ("estop", "boat3", "done"), ("hold", "boat1", "done"),
           ("release", "boat1", "done"), ("pause", "all", "done"), ("hold", "boat4", "refused")]
    entries = read_mcap(path)
    for k, (action, target, result) in enumerate(ops):
        entries.append(("/daemon/operator", 2_000_000 + k, {"action": action, "target": target,
                        "result": result, "sender": "u@h pid 1", "detail": ""}))
    for tp, t, m in entries:
        rec.add(tp, t, **m)
    rec.flush()
    point = read_resume_point(str(path) + ".more", load_mission(TANK))
    assert point.stopped == {"boat2": "hold", "boat3": "estop"} and point.paused


def test_a_resumed_station_keeps_the_operators_hold_and_pause(tmp_path):
    """In lockstep: the station resumed with boat2 held and switching paused sends boat2
    no go (the radio withholds it), holds it, draws no switch; the others get their go."""
    import numpy as np

    from ground_station.daemon.resume import ResumePoint
    from ground_station.daemon.station import DaemonStation
    from hil_tests.world import LockstepWorld

    m = load_mission(TANK)
    point = ResumePoint("cut.mcap", {"boat1": 0, "boat2": 1, "boat3": 2, "boat4": 3}, (700,), None,
                        1.0, 6.0, "commanded", False, 0, 1_000_000, 1, {"boat2": "hold"}, True)

    def station(mission, serial, mocap, clock, record, key):
        return DaemonStation(mission, serial, mocap, clock, record, key=key,
                             rng=np.random.default_rng(4), module=mission.radio["module"],
                             resume=point)

    world = LockstepWorld(m, seed=4, station=station)
    d = world.station
    try:
        while not d.done and world.time() < 12.0:
            world.step()
    finally:
        world.shutdown()
    rec = world.record
    ops = [mm for _t, mm in rec.topic("/daemon/operator")]
    assert ops and ops[0]["action"] == "restore" and ops[0]["stopped"] == {"boat2": "hold"}
    assert d.operator.stopped == {"boat2": "hold"} and d.allocation.paused
    assert not rec.topic("/daemon/switch")
    goes = {mm["boat"] for _t, mm in rec.topic("/daemon/command")
            if mm.get("command") == "go" and mm.get("event") == "acked"}
    assert goes == {1, 3, 4}                        # system ids: boat2 got no go
    held = [mm for _t, mm in rec.topic("/daemon/command")
            if mm.get("boat") == 2 and mm.get("command") == "hold" and mm.get("event") == "acked"]
    assert held
