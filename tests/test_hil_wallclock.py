"""The HIL's wall-clock mode: the deployed topology on the real transports.

One module-scoped run of the tank mission with host agents (6 s of wall
time, loopback only) backs most tests: readiness through NatNet and the
ptys, a go command acknowledged and the boat moving (physics truth), the
station's frames being the virtual mocap's, and `flotilla radio probe` on a
pty module on the same air while the world runs. The pacing rule is tested
on a fake clock; a short run with unix MicroPython agents; shutdown and
build errors leave nothing open.
"""

import json
import math
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import serial

from drivers.mocap.natnet import NatNetSource
from drivers.xbee import frames as XF
from drivers.xbee.virtual_module import VirtualXBeeModule
from ground_station.mission.loader import load_mission
from hil_tests.faults import parse_faults
from hil_tests.run import script_for
from hil_tests.wallclock import Pacer, WallClock, WallClockWorld
from hil_tests.world import HilError

ROOT = Path(__file__).resolve().parents[1]
TANK = ROOT / "config" / "missions" / "tank_experiment.yaml"
FLOTILLA = Path(sys.executable).with_name("flotilla")
RUN_S = 6.0
GO_AT_S = 1.0
PROBE64 = 0x0013A20040BEEF01


def _dist(x, y, p):
    return math.hypot(x - p[0], y - p[1])


def _open_fds():
    return set(os.listdir("/proc/self/fd"))


@pytest.fixture(scope="module")
def tank():
    return load_mission(TANK)


@pytest.fixture(scope="module")
def run(tank):
    """The tank mission on the wall clock, boat1 sent to t2 at 1 s, a probe mid-run."""
    _, commands = script_for(tank, {"commands": [{"at_s": GO_AT_S, "send": "go", "boat": "boat1",
                                                  "task": "t2"}]}, "test")
    world = WallClockWorld(tank, seed=4, script=commands, free_ports=True, ready_timeout_s=2.5)
    probe = {}
    spare = VirtualXBeeModule(PROBE64, module=tank.radio["module"], baud=tank.radio["baud"],
                              air=world.air, node_id="PROBE")

    def probe_it():
        probe["started_s"] = world.time()
        p = subprocess.run([str(FLOTILLA), "radio", "probe", "--port", spare.port, "--baud",
                            str(tank.radio["baud"]), "--json"],
                           capture_output=True, text=True, timeout=30)
        probe.update(rc=p.returncode, out=p.stdout, err=p.stderr, ended_s=world.time())

    thread = threading.Thread(target=probe_it)
    try:
        world.start()
        thread.start()
        world.run(RUN_S)
        thread.join(timeout=30)
    finally:
        world.shutdown()
        spare.close()
    print("pacing", world.pacing())
    return world, probe


def test_wall_clock_reads_the_monotonic_clock_from_its_origin():
    t = [100.0]
    c = WallClock(origin_s=99.5, clock=lambda: t[0])
    assert c.monotonic() == 0.5 and c.now_us == 500_000
    t[0] = 101.25
    assert c.now_us == 1_750_000
    c.restart()
    assert c.monotonic() == 0.0


def test_pacer_catches_up_after_a_stall_without_drift():
    """Fake clock: 1 ms a step, one step stalls 200 ms; later steps run back to
    back until caught up, then every step starts at its absolute deadline."""
    t = [10.0]
    pacer = Pacer(0.01, origin_s=10.0, now=lambda: t[0], sleep=lambda d: t.__setitem__(0, t[0] + d))
    lags = []
    for k in range(100):
        lags.append(pacer.wait(k))
        t[0] += 0.2 if k == 10 else 0.001
    late = [k for k, lag in enumerate(lags) if lag > 0.01]
    assert late == list(range(11, 11 + len(late))) and 15 <= len(late) <= 25
    assert pacer.overruns == len(late)
    assert pacer.max_lag_s == pytest.approx(0.19)         # step 11, due at 0.11, began at 0.30
    assert lags[-1] == 0.0                                  # caught up: no drift
    assert t[0] == pytest.approx(10.0 + 99 * 0.01 + 0.001)


def test_readiness_passes_through_the_real_transports(run, tank):
    world, _ = run
    st = world.station
    assert isinstance(world.station_serial, serial.Serial)
    assert world.station_serial.port == world.station_module.port and "/dev/pts/" in world.station_module.port
    assert isinstance(world.mocap_source, NatNetSource) and world.mocap_source.client.transport == tank.mocap["transport"]
    assert st.ready and st.problems(world.clock.monotonic()) == []
    assert st.bodies_seen == {b.rigid_body_id for b in world.boats}
    for b in world.boats:
        link = st.boats[b.name]
        assert link.heard_from64 == b.xbee_address, b.name
    # every boat's bytes went through its own module's pty: its UART read the
    # station's frames there, and its module parsed the boat's API frames
    uart = _records(world, "/uart")
    for b, m in zip(world.boats, world.modules):
        assert any(u["node"] == b.name and u["direction"] == "host_rx" for u in uart), b.name
        assert any(isinstance(f, (XF.Tx64Request, XF.TxRequest)) for f in m.host_frames), b.name
    assert any(isinstance(f, XF.AtCommand) for f in world.station_module.host_frames)


def test_go_is_acknowledged_and_the_boat_moves_to_its_task(run, tank):
    world, _ = run
    acks = [e for e in _records(world, "/events") if e["kind"] == "ack"]
    assert [a["boat"] for a in acks] == ["boat1"] and world.station.stats.commands_acked == 1
    t2 = dict((t.name, t.position_m) for t in tank.tasks)["t2"]
    truth = _records(world, "/truth/pose")
    end = {r["boat"]: r for r in truth}
    start = {}
    for r in truth:
        start.setdefault(r["boat"], r)
    d0 = _dist(start[1]["x_m"], start[1]["y_m"], t2)
    d1 = _dist(end[1]["x_m"], end[1]["y_m"], t2)
    assert d0 - d1 > 0.3, (d0, d1)                          # boat1 closed in on t2
    for sid in (2, 3, 4):                                   # the others were not told to move
        assert math.hypot(end[sid]["x_m"] - start[sid]["x_m"], end[sid]["y_m"] - start[sid]["y_m"]) < 0.05


def test_station_frames_are_the_virtual_mocaps_frames_through_natnet(run):
    world, _ = run
    sent = {f.frame_number: f for f in world.mocap_log.sent}
    got = _records(world, "/mocap/frame")
    assert got and world.mocap_source.stats["frames"] > 0.9 * len(sent)
    for r in got:
        f = sent[r["frame"]]                                # only frames the mocap made
        assert r["stamp_s"] == f.timestamp_s
        assert sorted(r["boat"]) == sorted(b.system_id for b in world.boats)
        for sid, x, y in zip(r["boat"], r["x_m"], r["y_m"]):
            p = f.poses[_body(world, sid)]
            assert abs(x - p.x_m) < 1e-6 and abs(y - p.y_m) < 1e-6   # float32 on the wire
    frames = [r["frame"] for r in got]
    assert frames == sorted(set(frames))                    # in order, each once


def test_radio_probe_answers_on_a_pty_module_while_the_world_runs(run):
    world, probe = run
    assert probe["rc"] == 0, probe["err"]
    assert probe["ended_s"] < RUN_S                          # answered while the world stepped
    result = json.loads(probe["out"])
    assert int(result["address64"].replace(" ", ""), 16) == PROBE64
    assert result["settings"]["NI"]["value"] == "PROBE"


def test_air_faults_are_refused_in_one_line(tank):
    faults = parse_faults({"faults": [{"at_s": 1, "until_s": 2, "kind": "link_down", "node": "boat1"}]},
                          where="t", bodies=(1, 2, 3, 4), nodes=["station", "boat1"], boats=["boat1"])
    before = _open_fds()
    with pytest.raises(HilError, match="lockstep air"):
        WallClockWorld(tank, faults=faults, free_ports=True)
    assert _open_fds() <= before


def test_an_error_while_building_closes_what_was_opened(tank):
    before = _open_fds()
    threads = {t.name for t in threading.enumerate()}
    with pytest.raises(HilError, match="not one of"):
        WallClockWorld(tank, agents="abacus", free_ports=True)   # after NatNet and a module are up
    assert _open_fds() <= before
    assert {t.name for t in threading.enumerate() if t.is_alive()} <= threads


def test_micropython_agents_get_ready_and_ack_and_close_their_processes(tank):
    _, commands = script_for(tank, {"commands": [{"at_s": 1.0, "send": "go", "boat": "boat2",
                                                  "task": "t3"}]}, "test")
    before = _open_fds()
    world = WallClockWorld(tank, seed=2, agents="micropython", script=commands, free_ports=True,
                           ready_timeout_s=2.5, transport="unicast")
    procs = [a.proc for a in world.agents]
    ports = [m.port for m in world.modules]
    try:
        world.run(3.5)
    finally:
        world.shutdown()
    assert world.station.ready and world.station.stats.commands_acked == 1
    assert world.mocap_source.client.transport == "unicast"
    assert all(p.poll() is not None for p in procs)         # children gone
    assert not any(os.path.exists(p) for p in ports)        # ptys closed
    assert _open_fds() <= before


def _records(world, topic):
    return [m for _t, m in world.record.topic(topic)]


def _body(world, system_id):
    return next(b.rigid_body_id for b in world.boats if b.system_id == system_id)


def test_an_external_station_finds_the_pty_and_the_natnet_server_waiting(tank):
    """The daemon's hook-up: no station runs inside; another client opens the
    station pty with the real XBeeSerialLink and the mocap with the real
    NatNet client, and hears the boats and the bodies."""
    from drivers.mavlink import messages as P
    from drivers.mavlink.link import MavlinkEndpoint
    from drivers.mocap import open_mocap
    from drivers.xbee.probe import probe_module
    from drivers.xbee.serial_link import XBeeSerialLink

    world = WallClockWorld(tank, seed=5, free_ports=True, external_station=True, transport="unicast")
    try:
        assert world.station is None and world.station_serial is None
        src = open_mocap("natnet", server="127.0.0.1", command_port=world.publisher.command_port,
                         transport="unicast")
        with XBeeSerialLink(world.station_module.port, baud=tank.radio["baud"],
                            api_mode=tank.radio["api_mode"], module=tank.radio["module"]) as link:
            src.connect()
            assert set(src.rigid_body_names) == {b.rigid_body_id for b in world.boats}
            assert int(probe_module(link)["address64"].replace(" ", ""), 16) == world.station_module.address64
            gcs = MavlinkEndpoint(P.GCS_SYSTEM_ID, P.GCS_COMPONENT_ID, signing_key=world.key)
            world.start()
            for k in range(250):                              # boats boot within 1 s
                world.pacer.wait(k)
                if k % 50 == 0:                               # the daemon's GCS heartbeat, signed
                    link.broadcast(gcs.encode(P.gcs_heartbeat()))
                world.step()
            heard = set()
            while (got := link.receive(timeout_s=0.0)) is not None:
                heard.add(got.source64)
            bodies = set()
            while (f := src.poll(0.0)) is not None:
                bodies |= {rb for rb, p in f.poses.items() if p.valid}
        src.close()
    finally:
        world.shutdown()
    assert heard == {b.xbee_address for b in world.boats}
    assert bodies == {b.rigid_body_id for b in world.boats}
    assert world.pacing()["frames_received"] is None


def test_run_ends_at_the_first_step_its_stop_says_so(tank):
    """``stop``: how a test stepping the world in a thread ends it (before: six copies of the
    loop in the tests)."""
    world = WallClockWorld(tank, seed=2, free_ports=True, transport="unicast")
    try:
        world.run(30.0, stop=lambda: world._k >= 40)
        assert world._k == 40
    finally:
        world.shutdown()


def test_start_freezes_what_was_built_so_full_collections_skip_it(tank):
    """The wall-clock world freezes the built world at its start (gc.freeze): without it a
    full collection of everything loaded stopped the virtual Motive's frames for ~90 ms."""
    import gc

    world = WallClockWorld(tank, seed=2, free_ports=True, transport="unicast")
    try:
        built = world.__dict__                      # a tracked object made while building
        assert any(o is built for o in gc.get_objects())
        world.start()
        assert gc.get_freeze_count() > 0
        assert not any(o is built for o in gc.get_objects())   # no collection scans it now
    finally:
        world.shutdown()
    assert gc.get_freeze_count() == 0
