"""The daemon's components on a bus: the lockstep bus, liveness, the safe reactions,
and the components as separate processes on Zenoh against the wall-clock HIL."""

import math
import os
import signal
import threading
import time

import numpy as np
import pytest

from drivers.bus import BusConfig, Command, MocapFrame, Order, Pose, keys
from drivers.bus.errors import EncodeError
from ground_station.daemon.components.liveness import HEARTBEAT_S, SILENT_S, Presence
from ground_station.daemon.components.radio import ALLOCATION_GRACE_S
from ground_station.daemon.components.lockstep_bus import LockstepBus, key_matches
from ground_station.daemon.station import DaemonStation
from ground_station.mission.loader import load_mission
from hil_tests.world import LockstepWorld
from tests.fake_station import FakeClock as Clock

TANK = "config/missions/tank_experiment.yaml"
IDLE, GO, CIRCLE = 0, 1, 2          # FLOTILLA_BOAT_STATE


# --- the lockstep bus ---------------------------------------------------------------

def test_key_expressions_match_like_zenoh():
    assert key_matches("flotilla/s/cmd/*", "flotilla/s/cmd/boat1")
    assert not key_matches("flotilla/s/cmd/*", "flotilla/s/cmd/boat1/x")
    assert not key_matches("flotilla/s/cmd/*", "flotilla/s/telemetry/boat1")
    assert key_matches("flotilla/s/**", "flotilla/s/cmd/boat1")
    assert key_matches("flotilla/s/**", "flotilla/s/mocap")
    assert not key_matches("flotilla/s/**", "flotilla/t/mocap")
    assert key_matches("flotilla/s/mocap", "flotilla/s/mocap")


def test_lockstep_bus_delivers_at_the_next_step_in_publish_order():
    bus = LockstepBus("s")
    cmds, everything = bus.subscriber(keys.cmd_all("s")), bus.subscriber(keys.all_keys("s"))
    p1, p2 = bus.publisher(keys.cmd("s", "boat1")), bus.publisher(keys.cmd("s", "boat2"))
    p1.put(Command(1, 0, 1.0, 2.0, 0.25))
    p2.put(Order(1, "hold"))
    p1.put(Order(2, "hold"))
    assert cmds.drain() == []                       # nothing before the step
    bus.step()
    got = cmds.drain()
    assert [(k.rsplit("/", 1)[1], m) for k, m in got] == [
        ("boat1", Command(1, 0, 1.0, 2.0, 0.25)), ("boat2", Order(1, "hold")), ("boat1", Order(2, "hold"))]
    assert len(everything.drain()) == 3 and cmds.drain() == []
    bus.step()
    assert cmds.drain() == []                       # delivered once


def test_wire_mode_carries_bytes_and_refuses_what_the_wire_cannot():
    bus = LockstepBus("s", wire=True)
    sub = bus.subscriber(keys.mocap("s"))
    frame = MocapFrame(1.5, 7, (Pose(1, 0.1 + 0.2, 2.0, -1.0, True),))
    bus.publisher(keys.mocap("s")).put(frame)
    bus.step()
    (_, got), = sub.drain()
    assert got == frame and got is not frame        # decoded from its bytes, the same doubles
    with pytest.raises(EncodeError):
        bus.publisher(keys.mocap("s")).put(MocapFrame(math.nan, 0, ()))


# --- liveness --------------------------------------------------------------------------

def test_a_silent_peer_is_lost_within_silent_s_and_a_closed_one_at_once():
    bus, clock = LockstepBus("s"), Clock()
    a = Presence(bus, "allocation", watch=("radio",))
    b = Presence(bus, "radio")
    seen = []
    while clock.t < 1.0:                            # both running
        bus.step()
        b.step(clock.t, ready=True)
        seen += a.step(clock.t)
        clock.t = round(clock.t + 0.01, 2)
    assert [(c.node, c.alive) for c in seen] == [("radio", True)] and a.peers["radio"].ready
    frozen_at = clock.t                             # b stops stepping: frozen
    while not seen[-1].alive is False:
        bus.step()
        seen += a.step(clock.t)
        clock.t = round(clock.t + 0.01, 2)
    lag = seen[-1].t_s - frozen_at
    assert seen[-1].why == "silent" and SILENT_S - 0.1 < lag <= SILENT_S + 0.02, lag
    b.step(clock.t)                                 # thawed: the next heartbeat brings it back
    bus.step()
    back = a.step(clock.t)
    assert [(c.node, c.alive, c.why) for c in back] == [("radio", True, "heartbeat")]
    b.close()                                       # closed: the token goes, lost at once
    bus.step()
    gone = a.step(clock.t)
    assert [(c.node, c.alive, c.why) for c in gone] == [("radio", False, "token")]


def test_a_stall_of_the_observer_itself_loses_no_peer():
    """One process, its loop held up for 0.8 s (> SILENT_S): every component stalled
    together, so nobody was silent; the peer is judged from the observer's return."""
    bus, clock = LockstepBus("s"), Clock()
    a = Presence(bus, "allocation", watch=("radio",))
    b = Presence(bus, "radio")
    seen = []

    def run(until):
        nonlocal seen
        while clock.t < until:
            bus.step()
            b.step(clock.t, ready=True)
            seen += a.step(clock.t)
            clock.t = round(clock.t + 0.01, 2)

    run(1.0)
    clock.t = round(clock.t + 0.8, 2)               # both held up
    run(3.0)
    assert [(c.node, c.alive) for c in seen] == [("radio", True)]


def test_zenoh_lease_is_one_second():
    import json

    z = BusConfig().to_zenoh()
    assert json.loads(z.get_json("transport/link/tx/lease")) == 1000
    assert json.loads(z.get_json("transport/link/tx/keep_alive")) == 4


# --- the composition in the lockstep HIL -----------------------------------------------

def _world(mission, seed, wire=False, stall=None):
    seq = np.random.SeedSequence([seed, 0x0D4E])

    def station(mission, serial, mocap, clock, record, key):
        return DaemonStation(mission, serial, mocap, clock, record, key=key,
                             rng=np.random.default_rng(seq), duration_s=30.0,
                             module=mission.radio["module"], wire=wire)

    return LockstepWorld(mission, seed=seed, station=station)


def _run(world, until_s, stall=None):
    """Step the world; ``stall(t)`` names components that miss this step (frozen)."""
    d = world.station
    try:
        while world.time() < until_s and not d.done:
            if stall is None:
                world.step()
                continue
            frozen = stall(world.time())
            if frozen:
                real = d.components
                d.components = tuple(c for c in real if c.presence.node not in frozen)
                world.step()
                d.components = real
            else:
                world.step()
    finally:
        world.shutdown()
    return world.record


def test_same_seed_same_record_and_the_wire_changes_nothing():
    m = load_mission("config/missions/tank_experiment_nobeta.yaml")
    a = _run(_world(m, 4), 36.0)
    b = _run(_world(m, 4), 36.0)
    c = _run(_world(m, 4, wire=True), 36.0)
    assert a.digest() == b.digest() == c.digest()
    assert [x for _, x in a.topic("/daemon/phase")][-1]["phase"] == "finished"


def _phases(record):
    return [(t / 1e6, x["phase"]) for t, x in record.topic("/daemon/phase")]


def fast_tank(tmp_path):
    """The tank experiment with k = 0.2 on every edge: a switch every second or so."""
    p = tmp_path / "fast_tank.yaml"
    p.write_text(open(TANK).read().replace("0.01\n", "0.2\n"))
    return p


def test_allocation_stops_switching_while_the_radio_bridge_is_lost(tmp_path):
    """The radio bridge misses every step from 12 s to 14 s: the allocation finds it lost
    SILENT_S after its last heartbeat, issues no switch until it is back, then goes on."""
    m = load_mission(fast_tank(tmp_path))
    rec = _run(_world(m, 3), 40.0, stall=lambda t: {"radio"} if 12.0 <= t < 14.0 else set())
    ph = _phases(rec)
    paused = [t for t, p in ph if p == "paused"]
    resumed = [t for t, p in ph if p == "resumed"]
    assert len(paused) == 1 and len(resumed) == 1
    # its last heartbeat came at most HEARTBEAT_S before 12 s
    assert 12.0 + SILENT_S - HEARTBEAT_S <= paused[0] <= 12.0 + SILENT_S + 0.05, paused
    assert 14.0 <= resumed[0] <= 14.1, resumed
    sw = [t / 1e6 for t, _ in rec.topic("/daemon/switch")]
    assert not [t for t in sw if paused[0] <= t < resumed[0]]
    assert [t for t in sw if t < paused[0]] and [t for t in sw if t > resumed[0]]
    lost = [x for _, x in rec.topic("/daemon/peer") if x["node"] == "allocation" and not x["alive"]]
    assert [x["peer"] for x in lost] == ["radio"]


def test_radio_bridge_holds_the_boats_while_the_allocation_is_gone():
    """The allocation misses every step from 12 s to 15 s: 1 s after its last heartbeat
    the radio bridge holds every boat; when it is back each boat is sent its task again."""
    m = load_mission(TANK)
    rec = _run(_world(m, 3), 40.0, stall=lambda t: {"allocation"} if 12.0 <= t < 15.0 else set())
    safety = [(t / 1e6, x["action"]) for t, x in rec.topic("/daemon/safety")]
    assert [a for _, a in safety] == ["hold_all", "resume_tasks"]
    grace = ALLOCATION_GRACE_S                      # after its last heartbeat, <= HEARTBEAT_S before 12 s
    assert 12.0 + grace - HEARTBEAT_S <= safety[0][0] <= 12.0 + grace + 0.05, safety
    assert 15.0 <= safety[1][0] <= 15.1, safety
    cmds = [(t / 1e6, x) for t, x in rec.topic("/daemon/command") if x["event"] == "acked"]
    held = {x["boat"] for t, x in cmds if 13.0 <= t < 15.0 and x["command"] == "hold"}
    resumed = {x["boat"] for t, x in cmds if 15.0 <= t < 17.0 and x["command"] == "go"}
    assert held == resumed == {1, 2, 3, 4}
    for sysid in (1, 2, 3, 4):                      # stopped while held, circling again after
        st = [(t / 1e6, x["state"]) for t, x in rec.topic("/boat/state") if x["boat"] == sysid]
        assert [s for t, s in st if t < 15.0][-1] == IDLE, st
        assert [s for t, s in st if t < 25.0][-1] in (GO, CIRCLE), st


# --- separate processes on the wall clock ------------------------------------------------

@pytest.fixture
def wallclock_tank(tmp_path):
    """The wall-clock HIL with no station: a pty and a NatNet server for the components,
    and a mission naming them and a free loopback port for the bus hub."""
    from drivers.bus import free_loopback_endpoint
    from hil_tests.wallclock import WallClockWorld

    text = open(TANK).read().replace("0.01\n", "0.2\n")       # a switch every second or so
    world = WallClockWorld(load_mission(TANK), seed=9, free_ports=True, external_station=True,
                           transport="unicast")
    done = threading.Event()

    def steps():    # 120 s at most
        world.run(120.0, stop=done.is_set)

    th = threading.Thread(target=steps, daemon=True)
    th.start()
    text = text.replace("port: /dev/ttyUSB0", f"port: {world.station_module.port}")
    text = text.replace("transport: multicast", "transport: unicast")
    text = text.replace("command_port: 1510", f"command_port: {world.publisher.command_port}")
    text += f"\nbus:\n  listen: [\"{free_loopback_endpoint()}\"]\n"
    mission = tmp_path / "tank_here.yaml"
    mission.write_text(text)
    key = tmp_path / "fleet.key"
    key.write_bytes(world.key)
    key.chmod(0o600)
    try:
        yield mission, key, world
    finally:
        done.set()
        th.join(timeout=10)
        world.shutdown()


def _until(sup, cond, limit_s, what, also=None):
    t0 = time.monotonic()
    while not cond():
        if sup.poll() is not None:
            raise AssertionError(f"the allocation ended while waiting for {what}")
        if also is not None:
            also()
        if time.monotonic() - t0 > limit_s:
            raise AssertionError(f"no {what} in {limit_s:g} s")
        time.sleep(0.005)
    return time.monotonic()


def test_components_as_processes_run_the_fleet_and_notice_a_frozen_one(wallclock_tank, tmp_path):
    """mocap, radio, allocation and recorder each in its own process on loopback Zenoh,
    against the wall-clock HIL: the boats are allocated and switched; a SIGSTOPped radio
    bridge is noticed within 1 s (its heartbeats stop; its liveliness token goes at the
    1 s lease) and the allocation pauses; a SIGSTOPped allocation makes the radio bridge
    hold the boats, and after SIGCONT every boat is sent its task again."""
    from drivers.bus import bus_config_from_mission
    from ground_station.daemon.components.supervise import Supervisor
    from hil_tests.record import read_mcap

    mission_path, key, world = wallclock_tank
    mission = load_mission(mission_path)
    log = tmp_path / "run.mcap"
    sup = Supervisor(mission_path, mission, bus_config_from_mission(mission), log, key=key,
                     seed=1, duration_s=16.0, ready_timeout_s=60.0)
    tokens = []
    with sup:
        raw = sup.bus.watch_alive()
        take = lambda: tokens.extend((time.monotonic(), n, up) for n, up in raw.drain())  # noqa: E731
        peers = sup.presence.peers
        _until(sup, lambda: peers["allocation"].ready, 60.0, "start of the mission", take)
        time.sleep(4.0)                                    # some switches

        radio = sup.children["radio"]
        t_stop = time.monotonic()
        os.kill(radio.pid, signal.SIGSTOP)
        t_silent = _until(sup, lambda: not peers["radio"].alive, 5.0, "radio loss", take)
        _until(sup, lambda: any(n == "radio" and not up for _, n, up in tokens), 5.0,
               "radio token loss", take)
        t_token = next(t for t, n, up in tokens if n == "radio" and not up)
        os.kill(radio.pid, signal.SIGCONT)
        t_cont = time.monotonic()
        t_back = _until(sup, lambda: peers["radio"].alive, 10.0, "radio back", take)
        time.sleep(2.0)

        alloc = sup.children["allocation"]
        os.kill(alloc.pid, signal.SIGSTOP)
        time.sleep(2.0)                                    # > the radio's 1 s grace
        os.kill(alloc.pid, signal.SIGCONT)
        _until(sup, lambda: peers["allocation"].alive, 10.0, "allocation back", take)
        summary = sup.wait(limit_s=90.0)

    lost = next(ch for t, ch in sup.changes if ch.node == "radio" and not ch.alive and t >= t_stop)
    detect_hb, detect_token, recover = t_silent - t_stop, t_token - t_stop, t_back - t_cont
    print(f"\nfrozen radio bridge noticed: heartbeats {detect_hb * 1000:.0f} ms, "
          f"liveliness token {detect_token * 1000:.0f} ms; back {recover * 1000:.0f} ms after SIGCONT")
    assert lost.why == "silent" and detect_hb < 1.0, (lost, detect_hb)     # the heartbeats told
    assert detect_token < 1.5, detect_token          # the 1 s lease (zenoh's default: 10 s)

    assert summary["done"] and summary["switches"] >= 3, summary
    alloc_rec = read_mcap(sup.logs["allocation"])
    phases = [m["phase"] for t, _, m in alloc_rec if t == "/daemon/phase"]
    assert phases[0] == "started" and phases[-1] == "finished", phases
    assert "paused" in phases and "resumed" in phases, phases
    radio_rec = read_mcap(sup.logs["radio"])
    safety = [m["action"] for t, _, m in radio_rec if t == "/daemon/safety"]
    assert safety[:2] == ["hold_all", "resume_tasks"], safety
    events = [m for t, _, m in radio_rec if t == "/daemon/command"]
    assert not [m for m in events if m["event"] == "failed"]
    acked = [m["command"] for m in events if m["event"] == "acked"]
    assert acked.count("go") >= 4 + 4 + summary["switches"] - 1    # start, resume, switches
    bus = read_mcap(log)                                    # the recorder's: every component
    topics = {t for t, _, _ in bus}
    assert {"/bus/mocap", "/bus/state", "/bus/heartbeat/radio", "/bus/telemetry/boat1",
            "/bus/cmd/boat1"} <= topics, topics


def test_processes_is_for_hardware_runs(capsys):
    from ground_station.cli import main

    assert main(["run", TANK, "--sim", "--processes"]) == 2
    assert "--processes is for hardware runs" in capsys.readouterr().err
    assert main(["component", "recorder", TANK]) == 2
    assert "needs --log" in capsys.readouterr().err


def test_a_component_that_fails_stops_the_run_with_its_own_line(tmp_path):
    """The radio bridge cannot open its port: the supervisor stops every child and says
    which component failed and why, in one line."""
    from drivers.bus import bus_config_from_mission, free_loopback_endpoint
    from ground_station.daemon.components.supervise import Supervisor, SupervisorError

    text = open(TANK).read().replace("port: /dev/ttyUSB0", "port: /nonexistent/ttyUSB9")
    mission = tmp_path / "m.yaml"
    mission.write_text(text + f"\nbus:\n  listen: [\"{free_loopback_endpoint()}\"]\n")
    key = tmp_path / "fleet.key"
    key.write_bytes(bytes(32))
    key.chmod(0o600)
    m = load_mission(mission)
    sup = Supervisor(mission, m, bus_config_from_mission(m), tmp_path / "run.mcap", key=key,
                     ready_timeout_s=60.0)             # the allocation would give up after that
    with pytest.raises(SupervisorError) as err, sup:
        sup.wait(limit_s=120.0)
    msg = str(err.value)
    assert msg.startswith("component radio exited with status 1: ") and "/nonexistent/ttyUSB9" in msg
    assert "\n" not in msg
    assert all(p.poll() is not None for p in sup.children.values())   # nobody left behind
