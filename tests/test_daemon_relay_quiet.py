"""Work that can wait keeps out of the way of a pose relay (the hardware path, relay_on_frame):
from RELAY_QUIET_S before a relay is due until it is written, the record's chunk, the
.tlog flush and the garbage collector are put off, so the frame carrying the relay does not
wait in the socket behind them; they run in the relay's own pass, after its write."""

import asyncio

import numpy as np
import pytest

from ground_station.daemon.radio_bridge import RELAY_QUIET_S, RadioBridge
from ground_station.daemon.station import DaemonStation
from ground_station.daemon.supervisor import Supervisor
from ground_station.mission.loader import load_mission
from ground_station.recorder import Record
from tests.fake_station import FakeClock, FakeSerial, Frames

TANK = "config/missions/tank_experiment.yaml"


@pytest.fixture(scope="module")
def tank():
    return load_mission(TANK)


class CountingRecord(Record):
    """An in-memory record that notes when the loop gave it its turn to write a chunk."""

    def __init__(self, clock):
        super().__init__()
        self.clock, self.polls = clock, []

    def poll(self, t_us):
        self.polls.append(self.clock.t)


def test_relay_soon_from_the_quiet_margin_before_a_due_relay_until_it_is_written(tank):
    b = RadioBridge(tank, FakeSerial(), Frames(tank), FakeClock(), Record())
    b.relay_on_frame = True
    b.next_pose_s = 0.05
    assert not b.relay_soon(0.05 - RELAY_QUIET_S - 1e-4)
    assert b.relay_soon(0.05 - RELAY_QUIET_S + 1e-4)
    assert b.relay_soon(0.055)                     # due, waiting for its frame
    b.next_pose_s = 0.10                           # written: the next is 50 ms away
    assert not b.relay_soon(0.055)
    b.relay_on_frame = False                       # lockstep: nothing is put off
    assert not b.relay_soon(0.0999)


def test_the_record_chunk_waits_for_the_relay_and_follows_it_in_its_pass(tank):
    """Timer passes every 10 ms and frames at 120 Hz offset from them: no chunk is written
    between a relay's quiet margin and its write, one is written in each relay's own
    pass, and the record never waits longer than the grace and a frame period for its turn."""
    clock, mocap = FakeClock(), Frames(tank)
    record = CountingRecord(clock)
    st = DaemonStation(tank, FakeSerial(), mocap, clock, record, rng=np.random.default_rng(1),
                       relay_on_frame=True)
    frames = [0.0037 + k / 120 for k in range(240)]
    relays = []
    for t in sorted({round(k * 0.01, 6) for k in range(201)} | {round(f, 6) for f in frames}):
        clock.t = t
        while frames and frames[0] <= t + 1e-12:
            mocap.add(frames.pop(0))
        before = st.radio.stats.relays_sent
        st.step()
        if st.radio.stats.relays_sent > before:
            relays.append(t)
    assert len(relays) >= 39
    polls = record.polls
    for k, r in enumerate(relays[1:], start=1):
        due = k * st.radio.pose_period_s
        assert not [p for p in polls if due - RELAY_QUIET_S <= p < r], (due, r)
        assert r in polls                          # after the write, in the same pass
    gaps = np.diff(polls)
    assert gaps.max() <= RELAY_QUIET_S + st.radio.relay_grace_s + 0.01 + 1e-9


class _Daemon:
    done = False
    started_s = finished_s = None
    boats = {}

    stop_after = 8

    def __init__(self, clock, quiet):
        self.clock, self.quiet, self.passes = clock, quiet, 0

    def step(self):
        self.passes += 1
        self.done = self.passes >= self.stop_after

    def relay_soon(self):
        return self.passes in self.quiet


class _Notifier:
    enabled = False
    watchdog_s = None

    def status(self, line):
        pass


def test_the_supervisor_puts_the_collector_off_while_a_relay_is_near():
    from ground_station.daemon.hardware import WallClock

    clock = WallClock()
    d = _Daemon(clock, quiet={2, 3, 6})
    sup = Supervisor(d, [], clock, limit_s=5.0, notifier=_Notifier(), step_s=0.001)
    after = []
    sup.gc.after_pass = lambda: after.append(d.passes)
    asyncio.run(sup.run())
    assert after == [1, 4, 5, 7, 8]


def test_put_off_never_waits_longer_than_its_bound():
    """Several radios' quiet windows could tile a whole period: the work put off runs anyway
    once it has waited MAX_PUT_OFF_S, then a new wait may begin."""
    from ground_station.daemon.radio_bridge import MAX_PUT_OFF_S, PutOff

    clock, near = FakeClock(), [True]
    put_off = PutOff(lambda: near[0], clock)
    ran = []
    for k in range(41):                              # 200 ms of passes 5 ms apart, always near
        clock.t = k * 0.005
        if not put_off():
            ran.append(round(clock.t, 3))
    assert ran == [0.025, 0.055, 0.085, 0.115, 0.145, 0.175], ran
    assert MAX_PUT_OFF_S == 0.025
    near[0] = False
    assert not put_off()                             # no relay near: at once


def test_a_record_chunk_still_comes_when_relays_are_always_near(tank, monkeypatch):
    clock, mocap = FakeClock(), Frames(tank)
    record = CountingRecord(clock)
    st = DaemonStation(tank, FakeSerial(), mocap, clock, record, rng=np.random.default_rng(1),
                       relay_on_frame=True)
    monkeypatch.setattr(RadioBridge, "relay_soon", lambda self, now: True)
    for k in range(60):
        clock.t = k * 0.005
        st.step()
    assert len(record.polls) >= 9 and np.diff(record.polls).max() <= 0.03 + 1e-9, record.polls


def test_the_collector_still_runs_when_relays_are_always_near():
    clock = FakeClock()

    class Always(_Daemon):
        def step(self):
            clock.t += 0.005
            super().step()

        def relay_soon(self):
            return True

    d = Always(clock, quiet=set())
    d.stop_after = 30
    sup = Supervisor(d, [], clock, limit_s=5.0, notifier=_Notifier(), step_s=0.005)
    after = []
    sup.gc.after_pass = lambda: after.append(d.passes)
    asyncio.run(sup.run())
    assert after and np.diff([0] + after).max() <= 6, after
