"""The dashboard's server and data without a browser: snapshots of a lockstep run, the
Host check, the flags' errors, and the dashboard on the daemon's hardware path against
the wall-clock HIL (the browser test is tests/test_dashboard_browser.py)."""

import http.client
import json
import socket

import pytest

from ground_station.cli import main
from ground_station.commands.run import run_sim
from ground_station.dashboard.server import Dashboard
from ground_station.dashboard.snapshot import Snapshotter, mission_info
from ground_station.mission.loader import load_mission
from tests.browser import fast_tank


def test_snapshots_follow_the_station_and_the_switch_log_is_the_decisions(tmp_path):
    mission = load_mission(fast_tank(tmp_path / "fast.yaml", k=0.3))
    snaps, holder = [], {}

    def progress(t_s, station):          # a snapshot after every step: no switch merged
        if "s" not in holder:
            holder["s"] = Snapshotter(station)
        snaps.append(holder["s"].snapshot())
        holder["station"] = station

    world, daemon = run_sim(mission, seed=2, duration_s=8.0, progress=progress)
    info = mission_info(daemon)
    assert info["boats"] == ["boat1", "boat2", "boat3", "boat4"]
    assert info["site_size_m"] == [4.5, 3.0] and info["capture_radius_m"] == 0.5
    running = [s for s in snaps if s["phase"] == "running"]
    assert running
    for s in running[::50]:
        b = s["boats"]
        assert sum(s["counts"]) == s["team"] == 4
        assert all(0 < x < 4.5 for x in b["x_m"]) and all(0 < y < 3.0 for y in b["y_m"])
        assert [b["task"].count(i) for i in range(4)] == s["counts"]
    # the page's switch log is the allocator's decisions (boat, from, to), in order
    decided = [(m["boat"], m["src"], m["dst"]) for t, m in world.record.topic("/daemon/switch")]
    names = {link.system_id: name for name, link in daemon.boats.items()}
    logged = [(b, src, dst) for t, b, src, dst in holder["s"].switch_log]
    assert len(decided) > 5
    assert logged == [(names.get(b, b), s, d) for b, s, d in decided][-len(logged):]
    assert snaps[-1]["switches"] == len(decided)


def _get(port, host):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    c.request("GET", "/", headers={"Host": host})
    r = c.getresponse()
    return r.status, r.read()


def test_the_page_is_served_to_localhost_names_only():
    with Dashboard(port=0) as dash:
        status, body = _get(dash.port, f"127.0.0.1:{dash.port}")
        assert status == 200 and b"E-STOP" in body and dash.token.encode() not in body
        assert _get(dash.port, f"localhost:{dash.port}")[0] == 200
        assert _get(dash.port, "rebound.example.com")[0] == 400     # DNS rebinding
        c = http.client.HTTPConnection("127.0.0.1", dash.port, timeout=10)
        c.request("POST", "/api/ctl", body=json.dumps({"action": "estop", "target": "all"}),
                  headers={"X-Flotilla-Token": dash.token, "Content-Type": "application/json"})
        r = c.getresponse()
        assert r.status == 503 and json.loads(r.read())["status"] == "refused"   # no daemon yet


@pytest.mark.parametrize("argv, problem", [
    (["--dashboard-port", "8750"], "--dashboard-port goes with --dashboard"),
    (["--sim", "--dashboard", "--dashboard-port", "70000"], "--dashboard-port must be a TCP port"),
    (["--foxglove-port", "8765"], "--foxglove-port goes with --foxglove"),
    (["--dashboard", "--processes"], "--dashboard and --foxglove need the station in this process"),
])
def test_flag_errors_are_one_line(argv, problem, capsys, tmp_path):
    rc = main(["run", "config/missions/tank_experiment.yaml", "--log", str(tmp_path / "r.mcap"), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and problem in err and len(err.strip().splitlines()) == 1, err


def test_a_busy_dashboard_port_is_one_line(capsys, tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        rc = main(["run", "config/missions/tank_experiment.yaml", "--sim", "--dashboard",
                   "--dashboard-port", str(port), "--log", str(tmp_path / "r.mcap")])
    err = capsys.readouterr().err
    assert rc == 2 and f"cannot listen on 127.0.0.1:{port}" in err, err


def test_the_dashboard_on_the_hardware_path_e_stops_the_fleet(tmp_path):
    """run_hardware (pyserial on a pty, NatNet, the wall clock, the supervisor's asyncio
    loop) against the wall-clock HIL, with the Dashboard as its progress callback: a
    snapshot reaches a WebSocket client, and an e-stop with the token is done for every boat."""
    import asyncio
    import threading
    import time

    import websockets

    from ground_station.daemon.hardware import run_hardware
    from ground_station.recorder import Record
    from hil_tests.wallclock import WallClockWorld
    from tests.test_daemon_ctl import TANK, fast_mission_text

    world = WallClockWorld(load_mission(TANK), seed=4, free_ports=True, external_station=True,
                           transport="unicast")
    text = fast_mission_text().replace("port: /dev/ttyUSB0", f"port: {world.station_module.port}")
    text = text.replace("transport: multicast", "transport: unicast")
    text = text.replace("command_port: 1510", f"command_port: {world.publisher.command_port}")
    text += "\nbus:\n  listen: [\"tcp/127.0.0.1:0\"]\n"
    (tmp_path / "m.yaml").write_text(text)
    mission = load_mission(tmp_path / "m.yaml")
    done, holder = threading.Event(), {}

    def steps():
        world.run(60.0, stop=done.is_set)

    with Dashboard(port=0) as dash:
        def daemon():
            try:
                run_hardware(mission, Record(), key=world.key, seed=3, duration_s=60.0,
                             progress=dash, stop=done.is_set)
            except BaseException as err:     # noqa: BLE001 - reported below
                holder["error"] = err
        threads = [threading.Thread(target=f, daemon=True) for f in (steps, daemon)]
        for th in threads:
            th.start()
        try:
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and "error" not in holder and not (
                    dash.station is not None and dash.station.started_s is not None):
                time.sleep(0.05)
            assert "error" not in holder, holder.get("error")
            assert dash.station.started_s is not None

            async def one_snapshot():          # the first after the start
                async with websockets.connect(f"ws://127.0.0.1:{dash.port}/ws") as ws:
                    async with asyncio.timeout(10):
                        while (snap := json.loads(await ws.recv()))["phase"] != "running":
                            pass
                        return snap
            snap = asyncio.run(one_snapshot())
            assert snap["type"] == "state" and snap["phase"] == "running" and snap["team"] == 4

            c = http.client.HTTPConnection("127.0.0.1", dash.port, timeout=15)
            c.request("POST", "/api/ctl", body=json.dumps({"action": "estop", "target": "all"}),
                      headers={"X-Flotilla-Token": dash.token, "Content-Type": "application/json"})
            r = c.getresponse()
            answer = json.loads(r.read())
            assert r.status == 200 and answer["status"] == "done", answer
            assert sorted(b[0] for b in answer["boats"]) == ["boat1", "boat2", "boat3", "boat4"]
            assert {b[1] for b in answer["boats"]} == {"confirmed"}
            assert answer["detail"] == "every boat confirmed"
        finally:
            done.set()
            for th in threads:
                th.join(timeout=15)
            world.shutdown()
