"""The components as processes are woken by what they relay: the component loop
(process.run) runs a pass when a watched socket turns readable or a bus subscriber's
message arrives, without using up a deadline; the mocap bridge and the radio bridge on
the Zenoh bus carry each frame to the serial port in the passes it wakes, so the pose
relay keeps the mission's 20 Hz even with deadlines half a second apart."""

import socket
import threading
import time

import pytest

from drivers.bus import BusConfig, free_loopback_endpoint
from drivers.mocap.base import Frame, MocapSource, Pose
from ground_station.daemon.components import process
from ground_station.daemon.components.mocap_bridge import MocapBridge
from ground_station.daemon.components.radio import RadioComponent
from ground_station.daemon.components.wake import Wake
from ground_station.daemon.components.zenoh_bus import ZenohBus
from ground_station.daemon.hardware import WallClock
from ground_station.mission.loader import load_mission
from ground_station.recorder import Record

TANK = "config/missions/tank_experiment.yaml"
POSE_RELAY_ID = (44660).to_bytes(3, "little")     # FLOTILLA_POSE_RELAY in a MAVLink 2 header


class _Sub:
    """A bus subscriber stand-in: the loop sets ``on_data``; the test calls it."""

    on_data = None


class _Comp:
    """Records each pass's time; drains its socket (as the mocap bridge drains NatNet)."""

    def __init__(self, clock, sock, stop_s):
        self.clock, self.sock, self.stop_s = clock, sock, stop_s
        self.passes, self.done = [], False

    def step(self):
        now = self.clock.monotonic()
        self.passes.append(now)
        while True:
            try:
                self.sock.recv(64)
            except BlockingIOError:
                break
        self.done = now >= self.stop_s


def test_a_component_loop_runs_a_pass_when_data_comes_not_at_its_next_deadline():
    """Deadlines 0.4 s apart; a datagram at 0.1 s, a subscriber's message at 0.25 s: a pass
    follows each at once, and the timer passes still fall on 0, 0.4, 0.8 s."""
    rx, tx = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.setblocking(False)
    clock = WallClock()
    comp, sub = _Comp(clock, rx, stop_s=0.75), _Sub()
    built = process.Built("test", comp, fds=[rx.fileno()], subscribers=[sub])
    told = []

    def feed():
        time.sleep(max(0.0, 0.1 - clock.monotonic()))
        told.append(clock.monotonic())
        tx.send(b"frame")
        time.sleep(max(0.0, 0.25 - clock.monotonic()))
        told.append(clock.monotonic())
        sub.on_data()                          # a zenoh thread's call
    th = threading.Thread(target=feed)
    th.start()
    wake = Wake()
    try:
        process.run(built, clock, step_s=0.4, limit_s=5.0, wake=wake)
    finally:
        th.join()
        wake.close()
        rx.close()
        tx.close()
    assert wake.by_data == 2, comp.passes
    for t in told:
        after = [p for p in comp.passes if p >= t]
        assert after and after[0] - t < 0.1, (t, comp.passes)   # not 0.15-0.3 s later
    timer = [p for p in comp.passes if not any(0 <= p - t < 0.1 for t in told)]
    assert [round(p, 1) for p in timer] == [0.0, 0.4, 0.8], comp.passes
    assert sub.on_data is None                  # unhooked when the loop ends


class _SocketSource(MocapSource):
    """Frames as datagrams on a socket pair (its filenos), as NatNet's come."""

    def __init__(self, bodies):
        self.rx, self.tx = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.rx.setblocking(False)
        self.bodies = bodies

    def connect(self):
        pass

    def filenos(self):
        return (self.rx.fileno(),)

    def poll(self, timeout_s=0.1):
        try:
            n = int(self.rx.recv(64))
        except BlockingIOError:
            return None
        return Frame(n, n / 120, {b: Pose(1.0 + b, 1.0, 0.0, n / 120, True) for b in self.bodies})

    def close(self):
        self.rx.close()
        self.tx.close()

    @property
    def rigid_body_names(self):
        return {b: f"body{b}" for b in self.bodies}


class _Serial:
    in_waiting = 0

    def __init__(self):
        self.relays = []              # the mocap frame the radio bridge had taken, each relay
        self.carried = lambda: None

    def read(self, n):
        return b""

    def write(self, data):
        if POSE_RELAY_ID in bytes(data):
            self.relays.append(self.carried())
        return len(data)


def _zenoh_pair(mission):
    hub = free_loopback_endpoint()
    a = ZenohBus.for_mission(mission, BusConfig.from_section({"mode": "peer", "listen": [hub]}))
    b = ZenohBus.for_mission(mission, BusConfig.from_section({"mode": "peer", "connect": [hub]}))
    return a, b


def test_mocap_and_radio_processes_relay_at_the_pose_rate_with_half_second_deadlines():
    """The mocap bridge and the radio bridge each in a process.run loop (threads here, each
    with its own Zenoh session), deadlines 0.5 s apart: frames at 120 Hz wake the mocap
    bridge (its socket) and the radio bridge (its mocap subscriber), so the relays go out
    at the mission's 20 Hz, each carrying a frame newer than the last; with the 0.5 s
    deadlines alone there would be two a second."""
    mission = load_mission(TANK)
    bodies = [b.rigid_body_id for b in mission.boats]
    bus_m, bus_r = _zenoh_pair(mission)
    src, ser = _SocketSource(bodies), _Serial()
    clock = WallClock()
    mocap = process.Built("mocap", MocapBridge(bus_m, src, clock), fds=src.filenos())
    radio_comp = RadioComponent(mission, bus_r, ser, clock, Record(), ready_timeout_s=60.0)
    radio_comp.relay_on_frame = True
    ser.carried = lambda: radio_comp.mocap_frame
    radio = process.Built("radio-under-test", radio_comp, subscribers=[radio_comp.mocap.sub])
    stop = threading.Event()
    wakes = {"mocap": Wake(), "radio": Wake()}
    threads = [threading.Thread(target=process.run, args=(b, clock),
                                kwargs={"step_s": 0.5, "stop": stop.is_set, "wake": wakes[n]})
               for n, b in (("mocap", mocap), ("radio", radio))]
    for th in threads:
        th.start()
    try:
        # the sessions find each other: frames until the radio bridge has taken one
        n, t0 = 0, time.monotonic()
        while radio_comp.mocap_frame == 0:
            assert time.monotonic() - t0 < 10.0, "no frame crossed the bus in 10 s"
            n += 1
            src.tx.send(str(n).encode())
            time.sleep(1 / 120)
        before, woke_before = len(ser.relays), wakes["radio"].by_data
        t1 = time.monotonic()
        for _ in range(240):                        # 2 s at 120 Hz
            n += 1
            src.tx.send(str(n).encode())
            time.sleep(1 / 120)
        span = time.monotonic() - t1
    finally:
        stop.set()
        for th in threads:
            th.join(timeout=10)
        for w in wakes.values():
            w.close()
        for c in (mocap, radio):
            c.component.close()
        bus_m.close()
        bus_r.close()
        src.close()
    relays = ser.relays[before:]
    rate = len(relays) / span
    # 20 Hz on a quiet machine; at most 2 a second from the 0.5 s deadlines alone (a loaded
    # machine delays some woken passes past the next relay's due time, which skips one)
    assert 5 <= rate <= 21, (len(relays), span)
    assert wakes["radio"].by_data - woke_before > 100        # ~120 frames a second woke it
    assert all(a < b for a, b in zip(relays, relays[1:])), relays   # a newer frame each time


if __name__ == "__main__":
    pytest.main([__file__, "-q"])
