"""Mocap frame in to relay bytes out in one pass (the hardware path): the supervisor's loop
wakes when a link has data, the mocap link reads a source's sockets from the event loop,
and the pose relay that is due goes out from the pass that takes the next frame, at the
mission's pose rate. Lockstep (relay_on_frame off) keeps one hop a step."""

import asyncio
import socket
import time

import numpy as np
import pytest

from drivers.mocap.base import Frame, MocapSource, Pose
from ground_station.daemon.links import Backoff, ReconnectingMocap
from ground_station.daemon.radio_bridge import RadioBridge
from ground_station.daemon.station import DaemonStation
from ground_station.daemon.supervisor import Supervisor
from ground_station.mission.loader import load_mission
from ground_station.recorder import Record
from tests.fake_station import FakeClock, FakeSerial, Frames

TANK = "config/missions/tank_experiment.yaml"


@pytest.fixture(scope="module")
def tank():
    return load_mission(TANK)


def _bridge(mission, relay_on_frame):
    clock, mocap = FakeClock(), Frames(mission)
    b = RadioBridge(mission, FakeSerial(), mocap, clock, Record())
    b.relay_on_frame = relay_on_frame
    return b, clock, mocap


def _run(bridge, clock, mocap, frame_times, pass_times):
    """Passes at the union of the timer's and the frames' times (a frame wakes a pass);
    returns [(t, frame carried)] of every pass that relayed."""
    frames = sorted(frame_times)
    relays = []
    for t in sorted(set(pass_times) | set(frames)):
        clock.t = t
        while frames and frames[0] <= t + 1e-12:
            mocap.add(frames.pop(0))
        before = bridge.stats.relays_sent
        bridge.step()
        if bridge.stats.relays_sent > before:
            relays.append((round(t, 6), bridge.mocap_frame))
    return relays


def test_a_due_relay_goes_out_from_the_pass_that_takes_the_next_frame(tank):
    """Timer passes every 10 ms, frames every 1/120 s offset from them: with relay_on_frame
    every relay leaves from a frame's own pass and carries that frame, 20 a second as the
    mission says; without it the relay leaves from the timer pass that finds it due."""
    timer = [k * 0.01 for k in range(201)]                      # 2 s
    frames = [0.0037 + k / 120 for k in range(240)]
    b, clock, mocap = _bridge(tank, relay_on_frame=True)
    relays = _run(b, clock, mocap, frames, timer)
    assert 39 <= len(relays) <= 41                               # 20 Hz: no extra relays
    by_frame = {round(t, 6): k + 1 for k, t in enumerate(frames)}
    for t, carried in relays[1:]:
        assert t in by_frame and carried == by_frame[t], (t, carried)   # its own frame
    due = [k * 0.05 for k in range(1, 41)]
    for (t, _), d in zip(relays[1:], due):
        assert d <= t < d + 1 / 120 + 1e-9                      # the first frame once due
    b, clock, mocap = _bridge(tank, relay_on_frame=False)
    plain = _run(b, clock, mocap, frames, timer)
    assert 39 <= len(plain) <= 41
    assert [t for t, _ in plain] == pytest.approx(due[:len(plain)])   # the timer's passes


def test_without_frames_a_due_relay_waits_at_most_its_grace(tank):
    """Frames stop: the relay due is sent by a timer pass once two frame periods have passed
    (it carries what is still fresh), and none once the poses are 0.1 s old."""
    b, clock, mocap = _bridge(tank, relay_on_frame=True)
    assert b.relay_grace_s == pytest.approx(2 / 120)
    relays = _run(b, clock, mocap, [0.0, 0.0401], [k * 0.01 for k in range(40)])
    # due at 0.05 and 0.10, each sent 16.7 ms later; at 0.17 the pose of 0.0401 is too old
    assert [t for t, _ in relays] == [0.0, 0.07, 0.12]
    assert relays[1][1] == relays[2][1] == 2


def test_the_station_relays_a_frame_in_the_pass_that_takes_it(tank):
    """DaemonStation: with relay_on_frame the mocap bridge's frame reaches the radio bridge in
    the same pass (the bus hop taken inside it); without, one pass later (lockstep)."""
    for on, lag in ((True, 0), (False, 1)):
        clock, mocap = FakeClock(), Frames(tank)
        st = DaemonStation(tank, FakeSerial(), mocap, clock, Record(), rng=np.random.default_rng(1),
                           relay_on_frame=on)
        seen, relays = [], []
        for k in range(4):
            clock.t = k * 0.01
            mocap.add(clock.t)
            st.step()
            seen.append(st.radio.mocap_frame)
            relays.append(st.radio.stats.relays_sent)
        assert seen == [0] * lag + [1, 2, 3, 4][:4 - lag], (on, seen)
        # the relay due at 0 goes with the first frame's pass; lockstep's waits for 0.05 s
        assert relays == ([1, 1, 1, 1] if on else [0, 0, 0, 0]), (on, relays)


# --- the supervisor's wake-up -----------------------------------------------------------

class _Daemon:
    """What the supervisor steps: records each pass's time; done after ``passes``."""

    done = False
    started_s = finished_s = None
    boats = {}

    def __init__(self, clock, stop_s):
        self.clock, self.stop_s, self.passes = clock, stop_s, []

    def step(self):
        now = self.clock.monotonic()
        self.passes.append(now)
        self.done = now >= self.stop_s


class _Link:
    """A link that has data at the times given (and calls on_data then)."""

    name = "fake"
    up = True
    stats = {"outages": 0}

    def __init__(self, clock, at_s):
        self.clock, self.at_s, self.on_data, self.told = clock, at_s, None, []

    async def start(self):
        pass

    async def run(self):
        for t in self.at_s:
            await asyncio.sleep(max(0.0, t - self.clock.monotonic()))
            self.told.append(self.clock.monotonic())
            self.on_data()
        await asyncio.sleep(3600)

    def close(self):
        pass


class _Notifier:
    enabled = False
    watchdog_s = None

    def status(self, line):
        pass


def test_the_loop_runs_a_pass_when_a_link_has_data_not_at_its_next_deadline():
    """Deadlines 0.4 s apart; data at 0.1 s and 0.25 s: a pass follows each at once, and the
    timer passes still fall on their deadlines (a woken pass does not use one up)."""
    from ground_station.daemon.hardware import WallClock

    clock = WallClock()
    d = _Daemon(clock, stop_s=0.75)
    link = _Link(clock, [0.1, 0.25])
    sup = Supervisor(d, [link], clock, limit_s=5.0, notifier=_Notifier(), step_s=0.4)
    asyncio.run(sup.run())
    assert sup.wake.by_data == 2
    for told in link.told:
        after = [p for p in d.passes if p >= told]
        assert after and after[0] - told < 0.1, (told, d.passes)   # not 0.15-0.3 s later
    timer = [p for p in d.passes if not any(0 <= p - t < 0.1 for t in link.told)]
    assert [round(p, 1) for p in timer] == [0.0, 0.4, 0.8], d.passes


# --- the mocap link reads a source's sockets from the loop -------------------------------

class _SocketSource(MocapSource):
    """A source whose frames come as datagrams on a socket pair (its filenos)."""

    def __init__(self):
        self.rx, self.tx = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.rx.setblocking(False)
        self.polled_with = []

    def connect(self):
        pass

    def filenos(self):
        return (self.rx.fileno(),)

    def poll(self, timeout_s=0.1):
        self.polled_with.append(timeout_s)
        try:
            n = int(self.rx.recv(64))
        except BlockingIOError:
            return None
        return Frame(n, n / 120, {1: Pose(1.0, 1.0, 0.0, n / 120, True)})

    def close(self):
        self.rx.close()
        self.tx.close()

    @property
    def rigid_body_names(self):
        return {1: "boat1"}


def test_mocap_link_takes_frames_when_the_socket_is_readable_and_wakes_the_loop():
    src = _SocketSource()
    link = ReconnectingMocap(lambda: src, Backoff(np.random.default_rng(1)), Record(), FakeClock(),
                             quiet_s=0.5, poll_s=0.05)
    woken = []

    async def scenario():
        await link.start()
        link.on_data = lambda: woken.append(time.monotonic())
        task = asyncio.create_task(link.run())
        await asyncio.sleep(0.02)
        t0 = time.monotonic()
        src.tx.send(b"7")
        src.tx.send(b"8")
        while not woken:
            assert time.monotonic() - t0 < 2.0, "never woken"
            await asyncio.sleep(0)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(scenario())
    assert [link.poll().frame_number, link.poll().frame_number] == [7, 8] and link.poll() is None
    assert set(src.polled_with) == {0.0}          # read from the loop: never a waiting poll
    assert link.frames == 2


class _Order(list):
    """One log of what the port and the record were asked, in order."""


class _LoggingSerial(FakeSerial):
    def __init__(self, log):
        super().__init__()
        self.log = log

    @property
    def in_waiting(self):
        self.log.append("read port")
        return 0

    def write(self, data):
        self.log.append("relay" if (44660).to_bytes(3, "little") in bytes(data) else "write")
        return super().write(data)


class _LoggingRecord(Record):
    def __init__(self, log):
        super().__init__()
        self.log = log

    def add(self, topic, t_us, **fields):
        self.log.append(topic)
        super().add(topic, t_us, **fields)


@pytest.mark.parametrize("on", [True, False])
def test_in_a_relaying_pass_only_the_frame_precedes_the_relay_write(tank, on):
    """relay_on_frame: the frame's record and the port's bytes (telemetry, the module check)
    come after the relay's write; lockstep keeps its order (port, frame record, relay)."""
    log = _Order()
    clock, mocap = FakeClock(), Frames(tank)
    b = RadioBridge(tank, _LoggingSerial(log), mocap, clock, _LoggingRecord(log))
    b.relay_on_frame = on
    b.step()                                   # the first pass: the AT queries, no frame
    clock.t = 0.05
    mocap.add(clock.t)
    del log[:]
    b.step()
    assert b.stats.relays_sent == 1
    assert log == (["relay", "/mocap/frame", "read port"] if on
                   else ["read port", "/mocap/frame", "relay"]), log


class _WritesSerial(FakeSerial):
    def __init__(self):
        super().__init__()
        self.writes = []

    def write(self, data):
        self.writes.append(bytes(data))
        return super().write(data)


@pytest.mark.parametrize("on", [True, False])
def test_a_relay_of_several_messages_is_one_write_on_the_wall_clock(on):
    """50 boats: a relay is 7 FLOTILLA_POSE_RELAY messages; with relay_on_frame they reach
    the port in one write (one syscall), the same XBee frames as the 7 writes of lockstep."""
    from drivers.xbee import frames as XF
    from drivers.xbee.decoder import FrameDecoder

    fleet = load_mission("config/missions/hil_fleet50.yaml")
    clock, mocap, ser = FakeClock(), Frames(fleet), _WritesSerial()
    b = RadioBridge(fleet, ser, mocap, clock, Record())
    b.relay_on_frame = on
    b.step()
    clock.t = b.next_pose_s                    # the next relay is due
    mocap.waiting.append(Frame(1, clock.t, {body: Pose(0.1 * body, 1.0, 0.0, clock.t, True)
                                            for body in mocap.bodies}))
    del ser.writes[:]
    b.step()
    relay_id = (44660).to_bytes(3, "little")
    writes = [w for w in ser.writes if relay_id in w]
    frames = [f for w in writes for f in FrameDecoder(escaped=b.escaped).feed(w)]
    assert len(frames) == b.stats.relays_sent == 7
    assert all(isinstance(f, (XF.Tx64Request, XF.TxRequest)) for f in frames)
    assert len(writes) == (1 if on else 7)
