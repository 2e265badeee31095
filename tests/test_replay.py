"""`flotilla replay`: the allocator re-run on a run's recorded inputs makes the run's decisions.

Every kind of recorded HIL run the tests make is replayed: the tank experiment with and
without beta (and the fast tank: transit-aware, counting arrivals), operator pauses,
holds, e-stops and releases, a radio bridge lost for two seconds, a file cut short; an
altered recording is named at its first differing decision. Onboard switching has no
station decision to replay, and says so.
"""

import numpy as np
import pytest

from ground_station.cli import main
from ground_station.daemon.station import DaemonStation
from ground_station.mission.loader import load_mission
from ground_station.report.replay import replay
from ground_station.report.run import load_run, run_from_record
from hil_tests.world import LockstepWorld
from report_runs import DIR, TANK, cut, fast, fast_run, rewrite, trial_runs


def replay_line(capsys, path):
    rc = main(["replay", str(path)])
    out, err = capsys.readouterr()
    lines = (out + err).strip().splitlines()
    assert len(lines) == 1, lines
    return rc, lines[0]


@pytest.mark.parametrize("which", ["beta", "nobeta", "transit_aware", "arrivals"])
def test_every_fast_tank_run_replays(capsys, which):
    log, summary = fast_run(which)
    rc, line = replay_line(capsys, log)
    assert rc == 0, line
    assert f"{summary['switches']} decision(s) replayed, all the same" in line
    assert f"seed {summary['seed']}" in line and "gives the recorded generator" in line


def test_the_tank_experiment_with_and_without_beta_replays(capsys):
    for log, summary in trial_runs():
        rc, line = replay_line(capsys, log)
        assert rc == 0 and f"{summary['switches']} decision(s)" in line, line


def test_operator_actions_and_a_lost_radio_bridge_replay():
    from test_daemon_ctl import lockstep_run

    world, d, _ = lockstep_run([(3.0, "pause", "all"), (6.0, "resume", "all"), (7.0, "hold", "boat2"),
                                (9.0, "release", "boat2"), (10.0, "estop", "all"),
                                (12.0, "release", "all")])
    res = replay(run_from_record(world.record))
    assert res.ok and res.complete and res.decisions == sum(d.switches.values()) > 20

    # the radio bridge misses every step from 5 s to 7 s: the allocation pauses, resumes
    m = load_mission(fast(TANK, "fast_tank.yaml"))
    seq = np.random.SeedSequence([3, 0x0D4E])

    def station(mission, serial, mocap, clock, record, key):
        return DaemonStation(mission, serial, mocap, clock, record, key=key,
                             rng=np.random.default_rng(seq), duration_s=10.0,
                             module=mission.radio["module"])

    world = LockstepWorld(m, seed=3, station=station)
    d = world.station
    try:
        while not d.done and world.time() < 20.0:
            if 5.0 <= world.time() < 7.0:
                real = d.components
                d.components = tuple(c for c in real if c.presence.node != "radio")
                world.step()
                d.components = real
            else:
                world.step()
    finally:
        world.shutdown()
    phases = [m["phase"] for _t, m in world.record.topic("/daemon/phase")]
    assert "paused" in phases and "resumed" in phases
    res = replay(run_from_record(world.record))
    assert res.ok and res.complete and res.decisions == sum(d.switches.values()) > 5


def test_a_file_cut_short_replays_up_to_its_last_record(capsys):
    log, summary = fast_run("nobeta")
    part = cut(log, DIR / "cut-replay.mcap", 0.6)
    n = len(load_run(part).topic("/daemon/switch"))
    assert 0 < n < summary["switches"]
    rc, line = replay_line(capsys, part)
    assert rc == 0 and "cut short" in line, line
    assert int(line.split(": ")[1].split()[0]) >= n - 1     # the last one may be in the lost tail


def _switch(entries, k):
    """Index in ``entries`` of the k-th (1-based) /daemon/switch."""
    return [i for i, e in enumerate(entries) if e[0] == "/daemon/switch"][k - 1]


def test_an_altered_recording_names_the_first_differing_decision(capsys, tmp_path):
    log, summary = fast_run("beta")
    run = load_run(log)
    sw = [(t, m) for t, m in run.topic("/daemon/switch")]
    tasks = run.mission().task_names
    assert len(sw) >= 6

    # 1. the run's 4th decision said to have gone to another boat
    def other_boat(es):
        i = _switch(es, 4)
        boats = run.config["boats"]
        es[i][2]["boat"] = boats[(boats.index(es[i][2]["boat"]) + 1) % len(boats)]
        return es

    rc, line = replay_line(capsys, rewrite(log, tmp_path / "boat.mcap", other_boat))
    t4, m4 = sw[3]
    assert rc == 1, line
    assert "after 3 matching decision(s)" in line and "switch 4:" in line
    assert f"got {m4['boat']} {tasks[m4['src']]}->{tasks[m4['dst']]} at {t4 / 1e6:.6f} s" in line

    # 2. an input changed: after the first fleet change that came between two decisions
    #    (k-1 and k), the boat of decision k made ineligible at its source (one /daemon/fleet
    #    change more): the replay draws differently from decision k on
    entries = [(tp, t, m) for tp, t, m in run.entries]
    pos = [i for i, e in enumerate(entries) if e[0] == "/daemon/switch"]
    k, at = next((k, j) for k in range(2, len(pos) + 1) for j in range(pos[k - 2] + 1, pos[k - 1])
                 if entries[j][0] == "/daemon/fleet" and entries[j][2]["by"] != "decision")
    tk, mk = sw[k - 1]

    def ineligible(es):
        j = [i for i, e in enumerate(es) if e[0] == "/daemon/fleet"][
            sum(1 for e in entries[:at] if e[0] == "/daemon/fleet")]
        e = dict(es[j][2])
        e.update(boats=[run.config["boats"].index(mk["boat"])], where=[mk["src"]], eligible=[-1],
                 settled=[-1], by="tick")
        es.insert(j + 1, (es[j][0], es[j][1], e))
        return es

    rc, line = replay_line(capsys, rewrite(log, tmp_path / "input.mcap", ineligible))
    assert rc == 1 and f"after {k - 1} matching decision(s)" in line, line
    assert f"switch {k}: expected {mk['boat']} {tasks[mk['src']]}->{tasks[mk['dst']]} " \
           f"at {tk / 1e6:.6f} s, got " in line, line

    # 3. a generator the seed does not give
    def reseeded(es):
        for _tp, _t, m in es:
            if _tp == "/daemon/config":
                m["seed_entropy"] = "[99, 3406]"
        return es

    rc, line = replay_line(capsys, rewrite(log, tmp_path / "seed.mcap", reseeded))
    assert rc == 1 and "does not give the generator state" in line, line

    # 4. a decision the run never made (the last one dropped)
    def dropped(es):
        del es[_switch(es, len(sw))]
        return es

    rc, line = replay_line(capsys, rewrite(log, tmp_path / "dropped.mcap", dropped))
    assert rc == 1 and f"switch {len(sw)}: expected no switch" in line, line


def test_onboard_and_old_recordings_say_why_they_do_not_replay(capsys, tmp_path):
    from report_runs import sim_run

    text = fast(TANK, "fast_tank.yaml").read_text() + "switching: onboard\n"
    p = DIR / "fast_onboard.yaml"
    p.write_text(text)
    log, _ = sim_run(p, 1, 4.0)
    rc, line = replay_line(capsys, log)
    assert rc == 2 and "switching: onboard" in line and "the boats drew the switches" in line

    old = rewrite(fast_run("beta")[0], tmp_path / "old.mcap",
                  lambda es: [e for e in es if e[0] != "/daemon/config"])
    rc, line = replay_line(capsys, old)
    assert rc == 2 and "no /daemon/config record" in line


def test_the_allocation_as_a_process_records_its_configuration(monkeypatch):
    """`flotilla component allocation` (and `run --processes`) writes its own record: it
    starts with the /daemon/config a replay needs, its generator the seed's."""
    import ground_station.daemon.operator as operator
    from ground_station.daemon.components.lockstep_bus import LockstepBus

    class NoServer:                 # the ctl queryable wants a zenoh session: not needed here
        def __init__(self, bus, desk):
            pass

        def close(self):
            pass

    monkeypatch.setattr(operator, "OperatorServer", NoServer)
    from ground_station.daemon.components.process import build
    from ground_station.recorder import Record
    from ground_station.report.replay import check_seed
    from hil_tests.clock import SimClock

    mission = load_mission(TANK)
    record = Record()
    bus = LockstepBus(mission.site)
    bus.bus = None                  # the zenoh session a ZenohBus holds (NoServer takes none)
    built = build("allocation", mission, bus, SimClock(), record, seed=7)
    built.close()
    run = run_from_record(record, metadata={"flotilla": {"mission": str(TANK)}})
    cfg = run.config
    assert cfg["seed"] == 7 and cfg["switching"] == "station" and cfg["boats"] == [
        b.name for b in mission.boats]
    assert cfg["mission_text"] == TANK.read_text()
    assert check_seed(run) == (True, "seed 7 (entropy 7) gives the recorded generator")


from test_daemon_hardware import tank_hil  # noqa: E402,F401  (the wall-clock HIL behind a pty)


def test_a_hardware_run_on_the_wall_clock_replays_and_reports_its_summary(tank_hil, tmp_path, capsys):
    """The daemon's hardware path (pyserial on a pty, NatNet, the wall clock, a record
    that keeps nothing in memory) against the wall-clock HIL, at 1/s a direction."""
    import json

    from test_report import assert_same_figures

    mission, key, _world = tank_hil
    mission.write_text(mission.read_text().replace('": 0.01\n', '": 1.0\n'))
    log = tmp_path / "hw.mcap"
    assert main(["run", str(mission), "--key", str(key), "--duration", "3", "--seed", "2",
                 "--log", str(log), "--json", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["switches"] >= 5
    rc, line = replay_line(capsys, log)
    assert rc == 0 and f"{summary['switches']} decision(s) replayed, all the same" in line, line
    assert "seed 2 (entropy 2) gives the recorded generator" in line
    assert main(["report", str(log), "--json", "--replicas", "0"]) == 0
    assert_same_figures(json.loads(capsys.readouterr().out), summary)
