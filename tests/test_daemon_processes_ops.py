"""Operator control and onboard switching with the daemon's components as separate processes.

The wall-clock HIL runs in this process (a pty for the station's XBee, a NatNet server on
loopback, the boats' host code); the supervisor of `flotilla run --processes` starts the
mocap bridge, the radio bridge, the allocation and the recorder as child processes on
loopback Zenoh. `flotilla ctl` runs as a subprocess: it dials the supervisor's hub, learns
the allocation's endpoint by gossip and asks its operator desk, which sends the e-stop to the
radio bridge process as a bus order; the bridge's per-boat outcomes come back over the bus.
"""

import contextlib
import json
import subprocess
import sys
import threading
import time

from drivers.bus import bus_config_from_mission, free_loopback_endpoint
from ground_station.daemon.components.supervise import Supervisor
from ground_station.mission.loader import load_mission
from ground_station.recorder import read_mcap

TANK = "config/missions/tank_experiment.yaml"
ESTOP = 4                                       # FLOTILLA_BOAT_STATE


@contextlib.contextmanager
def wallclock_hil(tmp_path, extra="", gain="0.2"):
    """(mission path, key path, world, hub endpoint): the wall-clock HIL stepping in a thread,
    and a mission naming its pty, its NatNet server and a free loopback port for the hub."""
    from hil_tests.wallclock import WallClockWorld

    world = WallClockWorld(load_mission(TANK), seed=9, free_ports=True, external_station=True,
                           transport="unicast")
    done = threading.Event()

    def steps():    # 120 s at most
        world.run(120.0, stop=done.is_set)

    th = threading.Thread(target=steps, daemon=True)
    th.start()
    hub = free_loopback_endpoint()
    text = open(TANK).read().replace("0.01\n", f"{gain}\n")
    text = text.replace("port: /dev/ttyUSB0", f"port: {world.station_module.port}")
    text = text.replace("transport: multicast", "transport: unicast")
    text = text.replace("command_port: 1510", f"command_port: {world.publisher.command_port}")
    text += f"\nbus:\n  listen: [\"{hub}\"]\n" + extra
    mission = tmp_path / "tank_here.yaml"
    mission.write_text(text)
    key = tmp_path / "fleet.key"
    key.write_bytes(world.key)
    key.chmod(0o600)
    try:
        yield mission, key, world, hub
    finally:
        done.set()
        th.join(timeout=10)
        world.shutdown()


def until(sup, cond, limit_s, what):
    t0 = time.monotonic()
    while not cond():
        if sup.poll() is not None:
            raise AssertionError(f"the allocation ended while waiting for {what}")
        if time.monotonic() - t0 > limit_s:
            raise AssertionError(f"no {what} in {limit_s:g} s")
        time.sleep(0.01)


def last_states(world):
    out = {}
    for topic, _, m in world.record.entries:
        if topic == "/boat/state":
            out[m["boat"]] = m["state"]
    return out


def test_ctl_estop_all_stops_every_boat_of_the_processes(tmp_path):
    with wallclock_hil(tmp_path) as (mission_path, key, world, hub):
        mission = load_mission(mission_path)
        log = tmp_path / "run.mcap"
        sup = Supervisor(mission_path, mission, bus_config_from_mission(mission), log, key=key,
                         seed=2, duration_s=8.0, ready_timeout_s=60.0)
        with sup:
            until(sup, lambda: sup.presence.peers["allocation"].ready, 60.0, "the mission's start")
            time.sleep(1.0)
            t0 = time.monotonic()
            p = subprocess.run([sys.executable, "-m", "ground_station.cli", "ctl", "estop", "all",
                                "--site", mission.site, "--connect", hub, "--json"],
                               capture_output=True, text=True, timeout=60)
            wall = time.monotonic() - t0
            assert p.returncode == 0, p.stderr
            answer = json.loads(p.stdout)
            time.sleep(0.3)
            states = last_states(world)
            summary = sup.wait(limit_s=60.0)
    print(f"\nctl estop all against the processes: {wall:.2f} s for the ctl process, "
          f"{answer['elapsed_s']:.3f} s from its request to the answer; confirmed after "
          + ", ".join(f"{b} {v['after_s']:.3f} s" for b, v in sorted(answer["boats"].items())))
    assert answer["status"] == "done", answer
    assert {b: v["outcome"] for b, v in answer["boats"].items()} == \
        {b.name: "confirmed" for b in world.boats}
    assert states == {b.system_id: ESTOP for b in world.boats}, states    # the boats' own word
    assert summary["done"]
    alloc = read_mcap(sup.logs["allocation"])
    ops = [m for t, _, m in alloc if t == "/daemon/operator"]
    assert [m["result"] for m in ops] == ["accepted", "done"] and ops[0]["action"] == "estop"
    radio = read_mcap(sup.logs["radio"])
    orders = [m for t, _, m in radio if t == "/daemon/operator_order"]
    assert [(m["kind"], m["target"]) for m in orders] == [("estop", "all")]
    bus = {t for t, _, _ in read_mcap(log)}                  # the recorder: what crossed the bus
    assert {"/bus/operator", "/bus/outcome/boat1", "/bus/outcome/boat4"} <= bus, bus


def _kind_of_switches(entries):
    return {tuple(sorted(m)) for t, _, m in entries if t == "/daemon/switch"}


def test_onboard_switching_runs_with_the_components_as_processes(tmp_path):
    """switching: onboard as processes: the allocation's setup and counts reach the boats
    through the radio bridge process, the boats' switch reports come back the same way; the
    records hold what the one-process run records (the same fields)."""
    from ground_station.commands.run import run_sim

    with wallclock_hil(tmp_path, extra="\nswitching: onboard\n") as (mission_path, key, world, hub):
        mission = load_mission(mission_path)
        log = tmp_path / "run.mcap"
        sup = Supervisor(mission_path, mission, bus_config_from_mission(mission), log, key=key,
                         seed=4, duration_s=10.0, ready_timeout_s=60.0)
        with sup:
            summary = sup.wait(limit_s=90.0)
    assert summary["done"] and summary["switching"] == "onboard", summary
    assert summary["switches"] >= 3, summary
    ob = summary["onboard"]
    assert ob["reports"] >= 3 and ob["setup_sent"] >= 5 and ob["counts_sent"] >= 20, ob
    alloc = read_mcap(sup.logs["allocation"])
    sw = [m for t, _, m in alloc if t == "/daemon/switch"]
    assert sum(m["counted"] for m in sw) == summary["switches"]
    assert all(m["source"] == "onboard" for m in sw)
    bus = {t for t, _, _ in read_mcap(log)}
    assert {"/bus/switching/setup", "/bus/switching/counts"} <= bus, bus
    assert any(t.startswith("/bus/switch/boat") for t in bus), bus
    # each boat drew its own: the switches are the boats' reports, none from the station
    acked = [m["command"] for t, _, m in read_mcap(sup.logs["radio"])
             if t == "/daemon/command" and m["event"] == "acked"]
    assert acked.count("go") == 4, acked                       # the start's gos only

    # the same mission in one process (lockstep): the same kind of record
    one = load_mission(mission_path)
    w1, d1 = run_sim(one, seed=4, duration_s=10.0)
    s1 = d1.summary()
    assert s1["switches"] >= 1
    assert set(s1["onboard"]) == set(ob)
    assert _kind_of_switches(w1.record.entries) == _kind_of_switches(alloc)
