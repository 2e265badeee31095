"""flotilla run without --sim: the daemon's hardware path, against the wall-clock HIL.

The wall-clock harness (hil_tests.wallclock, external_station=True) puts a pty
where the station's XBee would be and a NatNet server on loopback where Motive
would be; the mission file names them exactly as it would name the tank's
/dev/ttyUSB0 and Motive PC. The daemon runs unchanged (real pyserial, real NatNet
client, wall clock).
"""

import threading

import pytest

from drivers.bus import free_loopback_endpoint
from ground_station.cli import main
from ground_station.mission.loader import load_mission
from hil_tests.record import read_mcap
from hil_tests.wallclock import WallClockWorld

TANK = "config/missions/tank_experiment.yaml"


@pytest.fixture
def tank_hil(tmp_path):
    tank = load_mission(TANK)
    world = WallClockWorld(tank, seed=9, free_ports=True, external_station=True, transport="unicast")
    done = threading.Event()

    def steps():    # 30 s at most
        world.run(30.0, stop=done.is_set)

    th = threading.Thread(target=steps, daemon=True)
    th.start()
    text = open(TANK).read()
    text = text.replace("port: /dev/ttyUSB0", f"port: {world.station_module.port}")
    text = text.replace("transport: multicast", "transport: unicast")
    text = text.replace("command_port: 1510", f"command_port: {world.publisher.command_port}")
    text += f"\nbus:\n  listen: [\"{free_loopback_endpoint()}\"]\n"   # the daemon's ctl queryable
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


def test_daemon_runs_the_fleet_through_a_serial_port_and_natnet(tank_hil, tmp_path, capsys):
    mission, key, world = tank_hil
    log = tmp_path / "hw.mcap"
    rc = main(["run", str(mission), "--key", str(key), "--duration", "4", "--seed", "1",
               "--log", str(log), "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    import json

    s = json.loads(out.out)
    assert s["agents"] == ["hardware"] and s["duration_s"] == pytest.approx(4.0, abs=0.2)
    assert s["commands"]["failed"] == 0 and s["commands"]["acked"] >= 8   # 4 goes, 4 holds
    entries = read_mcap(log)
    phases = [m["phase"] for t, _, m in entries if t == "/daemon/phase"]
    assert phases == ["started", "finished"]
    # the poses came through NatNet and the boats answered through the pty
    assert any(t == "/mocap/frame" and m["boat"] for t, _, m in entries)
    heard = {m["boat"] for t, _, m in entries if t == "/station/rx"}
    assert heard == {b.system_id for b in world.boats}
