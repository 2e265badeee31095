"""flotilla run MISSION --sim: the daemon closes the loop on the lockstep HIL."""

import json

import numpy as np
import pytest

from ground_station.cli import main
from ground_station.commands.run import run_sim
from ground_station.mission.loader import load_mission
from hil_tests.record import read_mcap

TANK = "config/missions/tank_experiment.yaml"
NOBETA = "config/missions/tank_experiment_nobeta.yaml"


def run_json(capsys, *argv):
    rc = main(["run", *map(str, argv), "--json"])
    out = capsys.readouterr().out
    assert rc == 0
    return json.loads(out)


def test_run_sim_prints_the_summary_and_records_every_switch(capsys, tmp_path):
    log = tmp_path / "run.mcap"
    s = run_json(capsys, TANK, "--sim", "--seed", 2, "--duration", 60, "--log", log)
    assert {"switches", "switches_per_boat", "final_counts", "time_average", "duration_s",
            "wall_s", "log"} <= set(s)
    assert s["duration_s"] == pytest.approx(60.0, abs=0.02)
    assert sum(s["switches_per_boat"].values()) == s["switches"]
    assert sum(s["final_counts"].values()) == 4
    means = [v["mean"] for v in s["time_average"].values()]
    assert sum(means) == pytest.approx(4.0, abs=1e-6)      # X always sums to the team
    entries = read_mcap(log)
    switches = [m for t, _, m in [(e[0], e[1], e[2]) for e in entries] if t == "/daemon/switch"]
    assert len(switches) == s["switches"]
    # every decision went out as a go that its boat acknowledged; none failed
    assert s["commands"]["failed"] == 0 and s["commands"]["acked"] >= 4 + s["switches"]
    # each switch moved a boat along an edge of the ring
    ring = {(0, 1), (1, 2), (2, 3), (0, 3)}
    assert all(tuple(sorted((m["src"], m["dst"]))) in ring for m in switches)


def test_same_seed_same_decisions_other_seed_other():
    m = load_mission(TANK)
    a = run_sim(m, seed=5, duration_s=40.0)[0].record
    b = run_sim(m, seed=5, duration_s=40.0)[0].record
    c = run_sim(m, seed=6, duration_s=40.0)[0].record
    sw = lambda r: [(t, x["boat"], x["src"], x["dst"]) for t, x in r.topic("/daemon/switch")]  # noqa: E731
    assert a.digest() == b.digest() and sw(a) == sw(b)
    assert sw(a) != sw(c)


def test_switches_follow_the_model_without_beta():
    """The tank experiment without beta: the exact model expects 19.2 switches in 240 s
    (docs/reproduction.md): with k = 0.01 both ways on a ring every boat leaves at
    0.02/s whatever X is, so while every boat is eligible the switches of a run are
    Poisson(0.08/s x 240 s). The total over four seeded runs is within its 99.9 %
    interval (4 x 8 s of CPU; the allocator's own tests check the law over hundreds)."""
    m = load_mission(NOBETA)
    counts = [run_sim(m, seed=s)[1].summary()["switches"] for s in range(4)]
    want = 0.08 * 240.0 * len(counts)
    assert abs(sum(counts) - want) <= 3.29 * np.sqrt(want), counts


def test_run_without_sim_or_with_bad_input_is_one_line(capsys, tmp_path):
    assert main(["run", TANK, "--log", str(tmp_path / "x.mcap")]) == 2      # signed, no key
    err = capsys.readouterr().err.strip()
    assert err.startswith("flotilla run:") and "--key" in err and "\n" not in err
    key = tmp_path / "fleet.key"
    key.write_bytes(bytes(32))
    key.chmod(0o644)
    assert main(["run", TANK, "--key", str(key), "--log", str(tmp_path / "x.mcap")]) == 2
    assert "lets group or others read it: chmod 600" in capsys.readouterr().err
    assert main(["run", TANK, "--sim", "--key", str(key)]) == 2
    assert "--key is for hardware runs" in capsys.readouterr().err
    assert main(["run", TANK, "--sim", "--duration", "-3"]) == 2
    assert "--duration" in capsys.readouterr().err
    assert main(["run", TANK, "--sim", "--log", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_not_ready_fleet_is_one_line(capsys, tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text(open(TANK).read() + "simulation:\n  boats:\n    boat2:\n      radio: {api_mode: 0}\n")
    assert main(["run", str(p), "--sim", "--log", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err.strip()
    assert "boat2: no telemetry from system 2" in err and "\n" not in err


def test_boats_end_where_the_allocator_sent_them():
    """Every decision reaches its boat: at the end each boat reports (in its own
    FLOTILLA_BOAT_STATUS) the task the fleet has it commanded to, and the fleet's
    decisions are the switches the daemon recorded and counted."""
    m = load_mission(TANK)
    world, daemon = run_sim(m, seed=2, duration_s=90.0)
    decided = [x for _, x in world.record.topic("/daemon/switch")]
    assert decided and len(decided) == daemon.summary()["switches"]
    for name, link in daemon.boats.items():
        assert link.last_status is not None
        assert link.last_status["task"] == daemon.fleet.commanded(name), name
    moved = {x["boat"] for x in decided}
    assert any(daemon.fleet.commanded(b) != 0 for b in moved)   # some boat left t1 for good


def test_the_missions_daemon_section_sets_the_policy_and_flags_override_it(capsys, tmp_path):
    text = open(TANK).read().replace(
        "name: tank_experiment",
        "name: tank_experiment\ndaemon: {policy: arrivals, transit_aware: true, pose_lost_s: 2.5, "
        "capture_margin_m: 0.3}", 1)
    path = tmp_path / "tank_daemon.yaml"
    path.write_text(text)
    world, daemon = run_sim(load_mission(path), seed=1, duration_s=5.0)
    assert daemon.fleet.policy == "arrivals" and daemon.transit_aware is True
    assert daemon.fleet.lost_s == 2.5 and daemon.fleet.stale_s == 0.1
    assert daemon.fleet.capture_radius_m == pytest.approx(0.25 + 0.3)
    assert daemon.allocator.transit_aware is True
    s = run_json(capsys, path, "--sim", "--duration", 5, "--policy", "commanded", "--no-transit-aware",
                 "--log", tmp_path / "o.mcap")
    assert (s["policy"], s["transit_aware"]) == ("commanded", False)
    s = run_json(capsys, path, "--sim", "--duration", 5, "--log", tmp_path / "m.mcap")
    assert (s["policy"], s["transit_aware"]) == ("arrivals", True)


def test_a_fault_script_runs_under_the_daemon(capsys, tmp_path):
    """--faults: 30 % of the frames on every link lost for the whole run; the daemon retries
    until each go is acknowledged and none is given up (and without --sim it is refused)."""
    script = tmp_path / "loss.yaml"
    script.write_text("faults:\n  - {at_s: 0, until_s: 1000, kind: loss, node: all, p: 0.3}\n")
    clean = run_json(capsys, TANK, "--sim", "--seed", 3, "--duration", 30, "--log", tmp_path / "a.mcap")
    lossy = run_json(capsys, TANK, "--sim", "--seed", 3, "--duration", 30, "--log", tmp_path / "b.mcap",
                     "--faults", script)
    assert clean["commands"]["retries"] == 0
    assert lossy["commands"]["retries"] > 0 and lossy["commands"]["failed"] == 0
    assert lossy["commands"]["acked"] >= 4 + lossy["switches"]
    assert main(["run", TANK, "--faults", str(script), "--log", str(tmp_path / "c.mcap")]) == 2
    assert "--faults" in capsys.readouterr().err


def test_a_boat_that_dies_and_reboots_20_s_later_is_lost_then_readmitted():
    """The fault script switches boat2 off 20 s into the run and on again 20 s later (a
    reboot: its code starts from scratch): the daemon marks it lost and the team X counts
    shrinks to 3, and when it answers again it is re-admitted (team 4) and switched again."""
    from hil_tests.run import load_script

    mission = load_mission(TANK)
    faults, _ = load_script(mission, {"faults": [
        {"at_s": 20.0, "until_s": 40.0, "kind": "boat_off", "boat": "boat2"}]})
    world, daemon = run_sim(mission, seed=4, duration_s=70, faults=faults)
    team = [(t / 1e6, m["team"]) for t, m in world.record.topic("/daemon/counts")]
    lost = [t for t, n in team if n == 3 and t > 10.0]     # (boats are counted one by one at the start)
    assert lost, "the team never shrank while boat2 was off"
    assert 20.0 < lost[0] < 26.0                      # silent, then lost, within a few seconds
    back = [t for t, n in team if n == 4 and t > lost[0]]
    assert back and 40.0 < back[0] < 50.0             # re-admitted once it answers again
    assert team[-1][1] == 4
    assert daemon.summary()["commands"]["acked"] > 0
