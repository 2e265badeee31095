"""Onboard switching in the lockstep HIL: the station only broadcasts X and counts, the
boats' own code (host, unix and wasm MicroPython, the firmware under simavr) draws.

The test mission is the tank ring with k = 0.25 /s on every edge and no beta:
then a boat leaves its task at 0.5 /s whatever X is, so the switches of a run are
Poisson with the mean the exact master equation gives for the mission (not a
number typed here), as long as every boat is eligible; the tests hold the count
to the 99.9 % interval of that Poisson law.
"""

from pathlib import Path

import numpy as np
import pytest

from ground_station.commands.run import run_sim
from ground_station.mission.loader import load_mission
from ground_station.model.master import MasterEquation
from ground_station.model.rates import EdgeRates

TANK = Path("config/missions/tank_experiment.yaml")
Z999 = 3.29


def fast_mission(tmp_path, n_boats=4, duration_s=40.0, k=0.25):
    """The tank's ring and site, ``n_boats`` starting at t1, gain ``k`` (1/s) both ways on every edge."""
    tasks = [("t1", 1.0, 0.75), ("t2", 3.5, 0.75), ("t3", 3.5, 2.25), ("t4", 1.0, 2.25)]
    ring = [("t1", "t2"), ("t2", "t3"), ("t3", "t4"), ("t4", "t1")]
    lines = [f"name: fast_ring", "site: mcoste_tank", f"duration_s: {duration_s:g}", "tasks:"]
    lines += [f"  - {{name: {n}, position_m: [{x}, {y}]}}" for n, x, y in tasks]
    lines += ["graph:"] + [f"  - [{a}, {b}]" for a, b in ring] + ["team:", "  boats:"]
    lines += [f'    - {{name: boat{i}, system_id: {i}, xbee_address: "0013A20040A1B2C{i}", '
              f"rigid_body_id: {i}}}" for i in range(1, n_boats + 1)]
    target = [n_boats // 4 + (i < n_boats % 4) for i in range(4)]
    lines += [f"initial: [{n_boats}, 0, 0, 0]", f"target: {target}", "gains:", "  explicit:"]
    lines += [f'    "{a}->{b}": {k}' for e in ring for a, b in (e, e[::-1])]
    lines += ["beta: 0.0", "switching: onboard"]
    p = tmp_path / "fast.yaml"
    p.write_text("\n".join(lines) + "\n")
    return load_mission(p)


def expected_switches(mission):
    me = MasterEquation(EdgeRates(mission.K, mission.beta, mission.edges), mission.n_robots)
    return me.expected_switches(me.point_mass(mission.initial), mission.duration_s)


def boat_counters(world):
    """{boat name: the switch counter of its last FLOTILLA_SWITCH heard by the station}."""
    names = {b.system_id: b.name for b in world.boats}
    out = {}
    for _t, m in world.record.topic("/station/rx"):
        if m["message"] == "FLOTILLA_SWITCH":
            out[names[m["boat"]]] = m["switches"]
    return out


def check_run(world, daemon, mission):
    s = daemon.summary()
    assert s["switching"] == "onboard" and s["commands"]["failed"] == 0
    # the station sent only the start's go commands and the end's holds: the boats switched
    assert s["commands"]["sent"] - s["commands"]["retries"] == 2 * mission.n_robots
    switches = [m for _, m in world.record.topic("/daemon/switch")]
    assert switches and all(m["source"] == "onboard" for m in switches)
    ring = {(0, 1), (1, 2), (2, 3), (0, 3)}
    assert all(tuple(sorted((m["src"], m["dst"]))) in ring for m in switches)
    # the station counted exactly what the boats say they did (less what they drew
    # after the end, before the stop reached them)
    late = {}
    for _, x in world.record.topic("/daemon/switch_late"):
        late[x["boat"]] = late.get(x["boat"], 0) + x["counted"]
    assert s["onboard"]["late"] == sum(late.values()) <= mission.n_robots
    counted = {k: v + late.get(k, 0) for k, v in s["switches_per_boat"].items()}
    assert boat_counters(world) == {k: v for k, v in counted.items() if v}
    # and each boat ends where the fleet has it: the task the boat said last (in its
    # telemetry or its last switch report, whichever came later)
    names = {b.system_id: b.name for b in world.boats}
    said = {}
    for _t, x in world.record.topic("/station/rx"):
        if x["message"] == "FLOTILLA_BOAT_STATUS":
            said[names[x["boat"]]] = x["task"]
        elif x["message"] == "FLOTILLA_SWITCH":
            said[names[x["boat"]]] = x["dst"]
    assert said == {name: daemon.fleet.commanded(name) for name in daemon.boats}
    return s["switches"]


def poisson_ok(count, mean):
    return abs(count - mean) <= Z999 * np.sqrt(mean)


def test_host_agents_switch_onboard_as_the_model_expects(tmp_path):
    m = fast_mission(tmp_path, duration_s=60.0)
    want = expected_switches(m)
    assert want == pytest.approx(4 * 0.5 * 60.0, rel=1e-6)     # the law the docstring states
    world, daemon = run_sim(m, seed=3)
    n = check_run(world, daemon, m)
    assert poisson_ok(n, want), (n, want)
    # a replay is the same to the bit; another seed draws other switches
    again = run_sim(m, seed=3)[0]
    assert again.record.digest() == world.record.digest()
    other = [(x["boat"], x["dst"]) for _, x in run_sim(m, seed=4)[0].record.topic("/daemon/switch")]
    assert other != [(x["boat"], x["dst"]) for _, x in world.record.topic("/daemon/switch")]


@pytest.mark.parametrize("agents", ["micropython", "wasm"])
def test_micropython_boats_switch_exactly_as_the_host_boats(tmp_path, agents):
    """Same seed, same switches at the same instants: the MicroPython ports run the
    same arithmetic (doubles, 32-bit masked integers) as CPython."""
    m = fast_mission(tmp_path, n_boats=3, duration_s=15.0)
    host_world, _ = run_sim(m, seed=7, agents="host")
    world, daemon = run_sim(m, seed=7, agents=agents)
    n = check_run(world, daemon, m)
    sw = lambda w: [(t, x["boat"], x["src"], x["dst"], x["boat_ms"])  # noqa: E731
                    for t, x in w.record.topic("/daemon/switch")]
    assert n > 0 and sw(world) == sw(host_world)


def test_firmware_boats_switch_onboard_as_the_model_expects(tmp_path):
    """The AVR draws in float32 and runs on a resonator 0.5 % off, so its switches
    are not the host's; their number follows the same Poisson law."""
    m = fast_mission(tmp_path, n_boats=2, duration_s=20.0)
    world, daemon = run_sim(m, seed=5, agents="firmware")
    n = check_run(world, daemon, m)
    want = expected_switches(m)
    assert poisson_ok(n, want), (n, want)


def run_with_faults(mission, seed, faults):
    """What run_sim does, with air faults in the world (run_sim takes none)."""
    from ground_station.daemon.station import DaemonStation
    from hil_tests.world import LockstepWorld

    seq = np.random.SeedSequence([seed, 0x0D4E])

    def station(mission, serial, mocap, clock, record, key):
        return DaemonStation(mission, serial, mocap, clock, record, key=key, rng=np.random.default_rng(seq),
                             module=mission.radio["module"])

    world = LockstepWorld(mission, seed=seed, faults=faults, station=station)
    d = world.station
    try:
        while not d.done and world.time() < d.ready_timeout_s + d.duration_s + 10.0:
            world.step()
    finally:
        world.shutdown()
    return world, d


def test_lost_broadcasts_and_reports_are_made_good(tmp_path):
    """30 % of every frame lost, both ways: the boats still get the configuration and
    the counts (both repeated), keep switching at the model's rate, and the station
    still counts what the boats report and ends with every boat where it is."""
    from hil_tests.faults import parse_faults

    m = fast_mission(tmp_path, duration_s=60.0)
    faults = parse_faults({"faults": [{"at_s": 0, "until_s": 1000, "kind": "loss", "node": "all", "p": 0.3}]},
                          nodes=["station"] + [b.name for b in m.boats])
    world, daemon = run_with_faults(m, 2, faults)
    n = check_run(world, daemon, m)
    st = daemon.summary()["onboard"]
    assert st["repeats"] > 0 and st["reports"] > 0
    assert poisson_ok(n, expected_switches(m)), n


def test_the_operators_pause_stops_the_boats_drawing(tmp_path):
    """An operator pause under switching: onboard is the allocation's pause "operator": the
    counts go out with ENABLED clear, so the boats draw nothing until the resume."""
    from drivers.bus import CtlRequest
    from ground_station.daemon.station import DaemonStation
    from hil_tests.world import LockstepWorld

    m = fast_mission(tmp_path, duration_s=20.0, k=0.5)
    seq = np.random.SeedSequence([3, 0x0D4E])

    def station(mission, serial, mocap, clock, record, key):
        return DaemonStation(mission, serial, mocap, clock, record, key=key,
                             rng=np.random.default_rng(seq), module=mission.radio["module"])

    world = LockstepWorld(m, seed=3, station=station)
    d = world.station
    asked, window = [], None
    try:
        while not d.done and world.time() < d.ready_timeout_s + d.duration_s + 10.0:
            if d.started_s is not None and window is None:
                window = (d.started_s + 5.0, d.started_s + 12.0)
            for i, (t, action) in enumerate(zip(window or (), ("pause", "resume"))):
                if world.time() >= t and action not in asked:
                    asked.append(action)
                    d.operator.submit(CtlRequest(i + 1, action, "all", "test@lockstep", 1, 0.0, 3.0))
            world.step()
    finally:
        world.shutdown()
    assert asked == ["pause", "resume"] and d.done
    t_switch = [t_us / 1e6 for topic, t_us, _ in d.record.entries if topic == "/daemon/switch"]
    p0, p1 = window
    # a report drawn just before the boat heard the pause may still arrive: 0.5 s of slack
    assert not [t for t in t_switch if p0 + 0.5 <= t <= p1], t_switch
    assert len([t for t in t_switch if t > p1]) >= 3           # drawing again after the resume
    assert d.summary()["paused_s"] == pytest.approx(p1 - p0, abs=0.05)


def test_flotilla_run_sim_reports_an_onboard_mission(tmp_path, capsys):
    """The live status and the summary's prediction read the switching's edge rates: under
    switching: onboard those are the boats' (the model's rate function, as the allocator's)."""
    import json

    from ground_station.cli import main

    m = fast_mission(tmp_path, duration_s=4.0)
    assert main(["run", m.source, "--sim", "--json", "--log", str(tmp_path / "r.mcap")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["switching"] == "onboard" and out["onboard"]["counts_sent"] > 0
    assert set(out["predicted"]["tasks"]) == {"t1", "t2", "t3", "t4"}
