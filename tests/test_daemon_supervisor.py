"""The hardware run's supervision: links that reconnect, the stop on a signal, systemd readiness.

Unit tests drive the link wrappers on a bare pty and a fake mocap source;
the rest runs the daemon's hardware path unchanged against the wall-clock
HIL (hil_tests.wallclock, external_station=True), as tests/test_daemon_hardware.py
does: the station's pty pulled out and plugged back at the same path mid
mission, the NatNet server silent for 2 s, and `flotilla run` as a
subprocess stopped by SIGTERM / SIGINT with a unix datagram socket as its
NOTIFY_SOCKET.
"""

import asyncio
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from drivers.mocap.base import Frame, MocapSource, Pose
from drivers.natnet.client import NatNetError
from drivers.xbee.serial_link import open_serial
from ground_station.cli import main
from ground_station.daemon.links import Backoff, ReconnectingMocap, ReconnectingSerial
from ground_station.daemon.sdnotify import Notifier, NotifyError
from ground_station.mission.loader import load_mission
from ground_station.recorder import Record
from hil_tests.record import read_mcap
from hil_tests.wallclock import WallClock, WallClockWorld

ROOT = Path(__file__).resolve().parents[1]
TANK = ROOT / "config" / "missions" / "tank_experiment.yaml"
IDLE, GO, CIRCLE, FAILSAFE = 0, 1, 2, 3
GCS_LOST = 2


def _links(record, kind=None):
    return [m for t, m in record.topic("/daemon/link") if kind is None or m["link"] == kind]


# --- backoff ------------------------------------------------------------------------------


def _phases(entries):
    """The mission's phases; not "stalled" (the allocation redrew its clock after the loop
    was held up over 0.5 s, which a loaded test machine does now and then)."""
    return [m["phase"] for t, _, m in entries if t == "/daemon/phase" and m["phase"] != "stalled"]

def test_backoff_doubles_to_its_cap_jittered_from_the_seeded_generator():
    b = Backoff(np.random.default_rng(5), base_s=0.1, cap_s=1.0)
    delays = [b.next_s() for _ in range(8)]
    for n, d in enumerate(delays):
        top = min(1.0, 0.1 * 2 ** n)
        assert top / 2 <= d < top
    assert len(set(delays[4:])) == 4                        # capped, but still jittered
    again = Backoff(np.random.default_rng(5), base_s=0.1, cap_s=1.0)
    assert [again.next_s() for _ in range(8)] == delays     # a seed replays its delays
    b.reset()
    assert b.next_s() < 0.1


# --- the serial link on a bare pty ------------------------------------------------------------

class _Pty:
    """A pty named by a symlink, replaced as a USB serial adapter is unplugged and plugged back."""

    def __init__(self, link):
        self.link = str(link)
        self.master = None
        self.plug()

    def plug(self):
        self.master, slave = os.openpty()
        os.set_blocking(self.master, False)
        os.symlink(os.ttyname(slave), self.link + ".new")
        os.replace(self.link + ".new", self.link)
        os.close(slave)

    def unplug(self):
        os.close(self.master)
        os.unlink(self.link)

    def read(self):
        try:
            return os.read(self.master, 4096)
        except BlockingIOError:
            return b""


async def _wait(cond, timeout_s=3.0):
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, "timed out"
        await asyncio.sleep(0.005)


def test_serial_link_goes_down_when_the_pty_closes_and_reopens_at_the_same_path(tmp_path):
    pty = _Pty(tmp_path / "ttyUSB0")
    record, clock, lines = Record(), WallClock(), []
    ser = ReconnectingSerial(pty.link, 57600, Backoff(np.random.default_rng(1), 0.02, 0.1),
                             record, clock, log=lines.append,
                             opener=lambda p, b: open_serial(p, b, read_timeout_s=0))

    async def scenario():
        await ser.start()
        task = asyncio.create_task(ser.run())
        ser.write(b"hello")
        await _wait(lambda: pty.read() == b"hello")
        os.write(pty.master, b"world")
        await _wait(lambda: ser.in_waiting == 5)
        assert ser.read(10) == b"world"
        pty.unplug()
        await _wait(lambda: not ser.up)
        assert ser.write(b"lost") == 4 and ser.tx_dropped >= 4          # dropped, counted
        await asyncio.sleep(0.3)                                         # attempts fail
        pty.plug()
        await _wait(lambda: ser.up)
        ser.write(b"again")
        await _wait(lambda: pty.read() == b"again")
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(scenario())
    events = _links(record)
    assert events[0]["event"] == "down" and ("hung up" in events[0]["reason"]
                                             or "read failed" in events[0]["reason"])
    attempts = [e for e in events if e["event"] == "attempt"]
    assert len(attempts) >= 2 and not attempts[0]["ok"] and "no such device" in attempts[0]["error"]
    assert attempts[-1]["ok"] and events[-1]["event"] == "up"
    assert len(lines) == len(events)                                    # one line each


# --- the mocap link on a fake source ------------------------------------------------------------

class _Stream(MocapSource):
    """A frame every 10 ms of wall time while ``world['on']``; counts connects."""

    def __init__(self, world):
        self.world = world
        self.next_s = time.monotonic()

    def connect(self):
        self.world["connects"] += 1

    def poll(self, timeout_s=0.1):
        wait = self.next_s - time.monotonic()
        if wait > timeout_s or not self.world["on"]:
            time.sleep(timeout_s)
            return None
        time.sleep(max(0.0, wait))
        self.next_s = max(self.next_s + 0.01, time.monotonic() - 0.05)
        self.world["n"] += 1
        return Frame(self.world["n"], self.world["n"] / 100, {1: Pose(1.0, 1.0, 0.0, 0.0, True)})

    def close(self):
        pass

    @property
    def rigid_body_names(self):
        return {1: "boat1"}


def test_mocap_link_reconnects_when_the_stream_goes_quiet_and_never_makes_the_station_wait():
    world = {"on": True, "n": 0, "connects": 0}
    record = Record()
    src = ReconnectingMocap(lambda: _Stream(world), Backoff(np.random.default_rng(2), 0.05, 0.2),
                            record, WallClock(), quiet_s=0.2, poll_s=0.01)

    async def scenario():
        await src.start()
        task = asyncio.create_task(src.run())
        await _wait(lambda: src.frames >= 5)
        world["on"] = False
        await _wait(lambda: not src.up)
        while src.poll() is not None:
            pass
        t0 = time.monotonic()
        assert src.poll(1.0) is None and time.monotonic() - t0 < 0.01     # never waits
        await asyncio.sleep(0.5)
        world["on"] = True
        seen = src.frames
        await _wait(lambda: src.frames > seen + 5)
        assert src.poll() is not None
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(scenario())
    kinds = [e["event"] for e in _links(record)]
    assert kinds[0] == "down" and "no frame in 0.2 s" in _links(record)[0]["reason"]
    assert kinds.count("attempt") >= 2 and world["connects"] >= 3
    assert src.stats["outages"] >= 1


def test_mocap_link_goes_down_on_a_poll_error():
    class Broken(_Stream):
        def poll(self, timeout_s=0.1):
            raise NatNetError("cannot send to 10.0.0.9:1510: Network is unreachable")

    record = Record()
    src = ReconnectingMocap(lambda: Broken({"connects": 0}), Backoff(np.random.default_rng(3)),
                            record, WallClock(), quiet_s=0.2, poll_s=0.01)

    async def scenario():
        await src.start()
        task = asyncio.create_task(src.run())
        await _wait(lambda: _links(record))
        task.cancel()

    asyncio.run(scenario())
    assert "Network is unreachable" in _links(record)[0]["reason"]


# --- sd_notify ------------------------------------------------------------------------------------

def test_notifier_is_a_no_op_without_notify_socket_and_sends_datagrams_with_it(tmp_path):
    off = Notifier({})
    assert not off.enabled and off.ready("x") is False and off.watchdog_s is None
    path = str(tmp_path / "notify.sock")
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(path)
    try:
        n = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "4000000"})
        assert n.watchdog_s == 2.0
        n.ready("fleet ready")
        assert srv.recv(4096) == b"READY=1\nSTATUS=fleet ready"
        n.close()
    finally:
        srv.close()
    abstract = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    abstract.bind(f"\0flotilla-test-{os.getpid()}")
    try:
        Notifier({"NOTIFY_SOCKET": f"@flotilla-test-{os.getpid()}"}).status("two\nlines")
        assert abstract.recv(4096) == b"STATUS=two lines"
    finally:
        abstract.close()
    warned = []
    gone = Notifier({"NOTIFY_SOCKET": path}, warn=warned.append)     # nobody listens any more
    assert gone.status("a") is False and gone.status("b") is False and len(warned) == 1
    assert Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1", "WATCHDOG_PID": "1"}).watchdog_s \
        is None                                                       # someone else's watchdog
    with pytest.raises(NotifyError, match="NOTIFY_SOCKET='run/notify': not a unix socket path"):
        Notifier({"NOTIFY_SOCKET": "run/notify"})


# --- the hardware path against the wall-clock HIL -------------------------------------------------

class _Hil:
    """A wall-clock world stepped in a thread, with a mission file naming its pty and NatNet server."""

    def __init__(self, tmp_path, faults=(), station_link=None, gains=None, limit_s=60.0):
        tank = load_mission(TANK)
        self.world = WallClockWorld(tank, seed=9, free_ports=True, external_station=True,
                                    transport="unicast", faults=faults, station_link=station_link)
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._steps, args=(limit_s,), daemon=True)
        self._thread.start()
        port = station_link or self.world.station_module.port
        text = TANK.read_text().replace("port: /dev/ttyUSB0", f"port: {port}")
        text = text.replace("transport: multicast", "transport: unicast")
        text = text.replace("command_port: 1510", f"command_port: {self.world.publisher.command_port}")
        if gains is not None:       # every edge's k_ij, no beta: switches every fraction of a second
            text = re.sub(r'("t\d->t\d"): [0-9.]+', rf"\1: {gains}", text)
            text = text.replace("beta: 0.005", "beta: 0")
        self.mission = tmp_path / "tank_here.yaml"
        self.mission.write_text(text)
        self.key = tmp_path / "fleet.key"
        self.key.write_bytes(self.world.key)
        self.key.chmod(0o600)

    def _steps(self, limit_s):
        self.world.run(limit_s, stop=self._done.is_set)

    def states(self, i):
        """[(t_us, state, failsafe)] of boat i as the HIL recorded them."""
        sid = self.world.boats[i].system_id
        return [(t, m["state"], m["failsafe"]) for t, m in self.world.record.topic("/boat/state")
                if m["boat"] == sid]

    def now_state(self, i):
        got = self.world._states.get(i)
        return None if got is None else got[0]

    def wait_all(self, states, timeout_s=15.0):
        end = time.monotonic() + timeout_s
        while not all(self.now_state(i) in states for i in range(len(self.world.boats))):
            assert time.monotonic() < end, f"boats never all in {states}"
            time.sleep(0.01)

    def close(self):
        self._done.set()
        self._thread.join(timeout=10)
        self.world.shutdown()


@pytest.fixture
def hil_factory(tmp_path):
    made = []

    def make(**kw):
        made.append(_Hil(tmp_path, **kw))
        return made[-1]

    yield make
    for h in made:
        h.close()


def _run(hil, log, duration_s, seed=1):
    return main(["run", str(hil.mission), "--key", str(hil.key), "--duration", str(duration_s),
                 "--seed", str(seed), "--log", str(log), "--json"])


def test_station_radio_pulled_out_mid_mission_and_plugged_back(hil_factory, tmp_path, capsys):
    """The station's pty closes and its path vanishes for 3.5 s (longer than the boats' 3 s
    heartbeat timeout): the daemon reopens it at the same path, the heartbeat and relays
    resume, the boats leave their failsafe and circle again, the mission runs to its end."""
    hil = hil_factory(station_link=tmp_path / "ttyUSB0")
    w = hil.world
    marks = {}

    def pull():
        hil.wait_all((GO, CIRCLE))                       # the mission started: every boat sent
        time.sleep(0.3)
        marks["off_us"] = w._k * w.step_us
        w.unplug_station()
        time.sleep(3.5)
        w.replug_station()
        marks["on_us"] = w._k * w.step_us

    th = threading.Thread(target=pull, daemon=True)
    th.start()
    log = tmp_path / "unplug.mcap"
    rc = _run(hil, log, 6.5)
    th.join(timeout=20)
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert "on_us" in marks, "the mission ended before the radio was plugged back"
    s = json.loads(out.out)
    assert s["stopped_by"] is None and s["commands"]["failed"] == 0
    entries = read_mcap(log)
    assert _phases(entries) == ["started", "finished"]
    link = [(us, m) for t, us, m in entries if t == "/daemon/link"]
    assert [m["event"] for _, m in link][0] == "down" and link[-1][1]["event"] == "up"
    assert any(not m["ok"] and "no such device" in m["error"] for _, m in link if m["event"] == "attempt")
    up_us = link[-1][0]
    heard = {m["boat"] for t, us, m in entries if t == "/station/rx" and us > up_us}
    assert heard == {b.system_id for b in w.boats}          # every boat heard again
    assert "reconnect attempt" in out.err                    # one line per attempt
    for i in range(len(w.boats)):
        during = [(st, fs) for t, st, fs in hil.states(i) if marks["off_us"] < t <= marks["on_us"]]
        assert any(st == FAILSAFE and fs & GCS_LOST for st, fs in during), (i, during)  # stopped
        after = [st for t, st, _ in hil.states(i) if t > marks["on_us"] and st != FAILSAFE]
        assert after[:2] in ([GO, IDLE], [CIRCLE, IDLE], [GO, CIRCLE, IDLE][:2]), (i, after)


def test_station_radio_plugged_back_on_another_channel_pauses_switching_until_it_is_right(
        hil_factory, tmp_path, capsys):
    """Mid mission (k_ij = 1/s: switches several times a second) the station's module is
    pulled out and a module on channel 0x0E plugged back: the daemon says so in one line,
    records /daemon/module, and the allocation pauses ("radio not ready"): no switch until the
    module on the mission's channel is back, then it resumes."""
    hil = hil_factory(station_link=tmp_path / "ttyUSB0", gains=1.0)
    w = hil.world
    marks = {}

    def swap():
        hil.wait_all((GO, CIRCLE))                       # the mission started
        time.sleep(0.5)
        w.unplug_station()
        time.sleep(0.3)
        w.replug_station(channel=0x0E)
        time.sleep(1.5)
        marks["fix_s"] = time.monotonic()
        w.unplug_station()
        time.sleep(0.3)
        w.replug_station()

    th = threading.Thread(target=swap, daemon=True)
    th.start()
    log = tmp_path / "swap.mcap"
    rc = _run(hil, log, 5.5, seed=2)
    th.join(timeout=20)
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert "fix_s" in marks, "the mission ended before the module was put right"
    assert "station radio: came back with other settings: channel CH 0xE, was 0xC" in out.err
    entries = read_mcap(log)
    module = [(us, m) for t, us, m in entries if t == "/daemon/module"]
    assert [m["event"] for _, m in module] == ["changed", "ok"], module
    assert module[0][1]["changed"] == {"CH": [0x0C, 0x0E]}
    phases = [(us, m) for t, us, m in entries if t == "/daemon/phase" and m["phase"] != "stalled"]
    paused = [us for us, m in phases if m["phase"] == "paused" and m["reason"] == "radio not ready"]
    resumed = [us for us, m in phases if m["phase"] == "resumed"]
    assert len(paused) == 1 and resumed and resumed[-1] > paused[0]
    # the radio's readiness crosses the bus to the allocation: a step or two after the check
    assert 0 <= paused[0] - module[0][0] <= 100_000
    switches = [us for t, us, _ in entries if t == "/daemon/switch"]
    assert not [us for us in switches if paused[0] < us < resumed[-1]]
    assert sum(us < module[0][0] for us in switches) >= 1 and sum(us > resumed[-1] for us in switches) >= 1


def test_mocap_stream_silent_for_two_seconds_no_switch_in_the_gap(hil_factory, tmp_path, capsys):
    """The NatNet server sends nothing for 2 s, 1 s into the mission: the mocap link goes
    down (no frame in 0.5 s) and reconnects; every boat turns stale, so no switch is drawn
    in the gap, though this mission (k_ij = 1/s, no beta) switches several times a second
    otherwise; the run goes on to its end."""
    hil = hil_factory(gains=1.0)

    def mute():
        hil.wait_all((GO, CIRCLE))                       # the mission started
        time.sleep(1.0)
        hil.world.mute_mocap(2.0)

    th = threading.Thread(target=mute, daemon=True)
    th.start()
    log = tmp_path / "gap.mcap"
    rc = _run(hil, log, 5, seed=3)
    th.join(timeout=20)
    out = capsys.readouterr()
    assert rc == 0, out.err
    entries = read_mcap(log)
    assert _phases(entries) == ["started", "finished"]
    poses = sorted(us for t, us, _ in entries if t == "/mocap/frame")
    gaps = [(a, b) for a, b in zip(poses, poses[1:]) if b - a > 1_500_000]
    assert len(gaps) == 1, gaps
    last_us, first_us = gaps[0]
    switches = [us for t, us, _ in entries if t == "/daemon/switch"]
    # fires up to the tick that found the poses 100 ms old, one 10 ms pass late at most
    assert not [us for us in switches if last_us + 120_000 < us <= first_us]
    assert sum(us <= last_us for us in switches) >= 3 and sum(us > first_us for us in switches) >= 3
    link = [m for t, _, m in entries if t == "/daemon/link"]
    assert link[0]["link"] == "mocap" and link[0]["event"] == "down"
    assert "no frame in 0.5 s" in link[0]["reason"] and link[-1]["event"] == "up"
    assert "reconnect attempt" in out.err


@pytest.mark.parametrize("sig,status", [(signal.SIGTERM, 0), (signal.SIGINT, 130)])
def test_a_signal_holds_every_boat_writes_the_log_and_systemd_hears_the_run(hil_factory, tmp_path,
                                                                           sig, status):
    """`flotilla run` as a subprocess with a unix datagram socket as NOTIFY_SOCKET: STATUS
    lines while it waits for the fleet, READY=1 once the mission started, STATUS and
    WATCHDOG=1 as it runs; then SIGTERM (exit 0) or SIGINT (exit 130): STOPPING=1, every boat held in the
    HIL, the log written and readable."""
    hil = hil_factory()
    w = hil.world
    path = str(tmp_path / "notify.sock")
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(path)
    srv.settimeout(0.1)
    got = []

    def drain(until):
        while not until():
            try:
                got.append(srv.recv(4096).decode())
            except socket.timeout:
                assert proc.poll() is None, proc.stderr.read()

    log = tmp_path / "signal.mcap"
    env = dict(os.environ, NOTIFY_SOCKET=path, WATCHDOG_USEC="400000", PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "ground_station.cli", "run", str(hil.mission),
                             "--key", str(hil.key), "--duration", "60", "--seed", "4",
                             "--log", str(log), "--json"], env=env, cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 20
        drain(lambda: any(m.startswith("READY=1") for m in got) or time.monotonic() > end)
        hil.wait_all((GO, CIRCLE))
        end = time.monotonic() + 5
        drain(lambda: any(m.startswith("STATUS=running: ") for m in got) or time.monotonic() > end)
        sig_us = w._k * w.step_us
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=15)
        exit_us = w._k * w.step_us
        got.extend(_pending(srv))
    finally:
        if proc.poll() is None:
            proc.kill()
        srv.close()
    assert proc.returncode == status, err
    assert json.loads(out)["stopped_by"] == sig.name
    # systemd heard: opening, waiting, READY=1 after those, running, STOPPING=1
    ready = next(i for i, m in enumerate(got) if m.startswith("READY=1"))
    assert got[0].startswith("STATUS=opening the links")
    waiting = [i for i, m in enumerate(got) if m.startswith("STATUS=waiting for the fleet: ")]
    assert waiting and max(waiting) < ready          # the readiness problems, all before READY
    assert got[ready] == "READY=1\nSTATUS=fleet ready, mission started (4 boats, 60 s)"
    assert any(m.startswith("STATUS=running: ") for m in got[ready:])
    assert got.count("WATCHDOG=1") >= 3                # every 0.2 s: half of WatchdogSec
    assert f"STOPPING=1\nSTATUS={sig.name}: holding every boat" in got[ready:]
    # every boat held: the HIL saw each go from its task to IDLE after the signal and never
    # move again (once the daemon is gone its relays stop: 1 s later the boat's own failsafe)
    # (the daemon, woken at once, may hold a boat inside the very HIL step the signal left in,
    # so the hold is looked for after each boat's last go or circle up to that step)
    for i in range(len(w.boats)):
        states = hil.states(i)
        going = [k for k, (t, st, _) in enumerate(states) if st in (GO, CIRCLE) and t <= sig_us]
        assert going, states                                     # sent to its task first
        after = [st for t, st, _ in states[going[-1] + 1:] if t <= exit_us]
        assert after[:1] == [IDLE] and set(after) <= {IDLE, FAILSAFE}, states
    entries = read_mcap(log)
    assert _phases(entries) == ["started", "finished"]
    held = {m["boat"] for t, _, m in entries if t == "/daemon/command" and m["event"] == "acked"
            and m["command"] == "hold"}
    assert held == {b.system_id for b in w.boats}


def _pending(srv):
    out = []
    srv.settimeout(0)
    while True:
        try:
            out.append(srv.recv(4096).decode())
        except (BlockingIOError, socket.timeout):
            return out


def test_the_systemd_unit_verifies_and_waits_for_readiness(tmp_path):
    """config/flotilla.service passes systemd-analyze verify (ExecStart pointed at this
    venv's flotilla) and is Type=notify with a watchdog the daemon's loop can feed."""
    text = (ROOT / "config" / "flotilla.service").read_text()
    settings = dict(line.split("=", 1) for line in text.splitlines()
                    if "=" in line and not line.startswith("#"))
    assert settings["Type"] == "notify" and settings["NotifyAccess"] == "main"
    assert settings["ExecStart"].split()[1:3] == ["run", "/etc/flotilla/mission.yaml"]
    assert float(settings["WatchdogSec"]) >= 1.0 and settings["KillSignal"] == "SIGTERM"
    exe = Path(sys.executable).with_name("flotilla")
    unit = tmp_path / "flotilla.service"
    unit.write_text(text.replace("/opt/flotilla/.venv/bin/flotilla", str(exe)))
    done = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True)
    assert done.returncode == 0 and not done.stdout.strip() and not done.stderr.strip(), done
