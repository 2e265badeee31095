"""Faults survived under the daemon (flotilla run --sim --faults), one behaviour a test.

Each fault runs once (module fixtures, a few seconds of CPU each) on the
lockstep HIL with host agents, watched from the boats' side
(hil_tests/command_audit.py: what each boat's own code acted on) and from
the record (hil_tests/fault_runs.py). The mocap dropouts use a fast tank
(k = 1/s on every edge, no beta: eight switches a second) so that a
2 s window would certainly see a stale boat switched if the allocator
allowed it; the radio faults use the tank experiment itself, which must
still reach its target. The figures over seeds 1-3 are bench/daemon_faults.py's.
"""

import re
from pathlib import Path

import pytest

from ground_station.mission.loader import load_mission
from hil_tests.fault_runs import FAILSAFE, MOVING, POSE_LOST, run_fault

ROOT = Path(__file__).resolve().parents[1]
TANK = ROOT / "config" / "missions" / "tank_experiment.yaml"
DROP = (6.0, 8.0)            # the 2 s mocap dropout, simulated seconds


def fast_tank(tmp_path_factory):
    text = TANK.read_text()
    text = re.sub(r'("t\d->t\d"): [0-9.]+', r"\1: 1.0", text).replace("beta: 0.005", "beta: 0")
    path = tmp_path_factory.mktemp("fast") / "tank_fast.yaml"
    path.write_text(text)
    return load_mission(path)


def states(world, name):
    sid = next(b.system_id for b in world.boats if b.name == name)
    return [(t / 1e6, m["state"], m["failsafe"]) for t, m in world.record.topic("/boat/state")
            if m["boat"] == sid]


def switches(world, lo, hi, who=None):
    return [(t / 1e6, m["boat"]) for t, m in world.record.topic("/daemon/switch")
            if lo <= t / 1e6 <= hi and (who is None or m["boat"] == who)]


@pytest.fixture(scope="module")
def one(tmp_path_factory):
    mission = fast_tank(tmp_path_factory)
    return run_fault(mission, 2, [{"at_s": DROP[0], "until_s": DROP[1], "kind": "mocap_dropout",
                                   "body": 2}], 12.0)


@pytest.fixture(scope="module")
def every(tmp_path_factory):
    mission = fast_tank(tmp_path_factory)
    return run_fault(mission, 2, [{"at_s": DROP[0], "until_s": DROP[1], "kind": "mocap_dropout",
                                   "body": "all"}], 12.0)


# ------------------------------------------------------------- mocap dropout, one boat

def test_one_boat_dropout_stops_that_boat_and_no_other(one):
    fig, world, _ = one
    assert fig["stopped"] == {"boat2": True}
    stop = [t for t, s, fs in states(world, "boat2") if t > DROP[0] and s == FAILSAFE and fs & POSE_LOST]
    assert DROP[0] + 0.9 < stop[0] < DROP[0] + 1.3      # the boat's own 1 s pose timeout
    assert fig["others_stopped"] == []


def test_one_boat_dropout_the_stale_boat_is_never_switched(one):
    fig, world, daemon = one
    stale = daemon.allocation.fleet.stale_s
    assert fig["stale_switches"] == []
    assert switches(world, DROP[0] + stale + 0.02, DROP[1], "boat2") == []
    # the others went on switching meanwhile: the window was not simply quiet
    assert len(switches(world, DROP[0], DROP[1])) >= 2


def test_one_boat_dropout_the_mission_resumes_by_itself(one):
    fig, world, _ = one
    assert fig["resume_s"] is not None and fig["resume_s"] < 0.5
    after = [s for t, s, fs in states(world, "boat2") if t > DROP[1]]
    assert after and after[0] in MOVING            # back on its go, not left idle
    assert switches(world, DROP[1], DROP[1] + 4.0)
    assert fig["given_up"] == 0 and fig["ran_twice"] == 0


# ------------------------------------------------------------- mocap dropout, every boat

def test_dropout_of_every_boat_stops_them_all_and_switches_none(every):
    fig, world, daemon = every
    assert fig["stopped"] == {f"boat{i}": True for i in range(1, 5)}
    stale = daemon.allocation.fleet.stale_s
    assert switches(world, DROP[0] + stale + 0.02, DROP[1]) == []
    team = [(t / 1e6, m["team"]) for t, m in world.record.topic("/daemon/counts")]
    during = [k for t, k in team if t <= DROP[0] + 1.1][-1:] + [k for t, k in team
                                                               if DROP[0] + 1.1 < t < DROP[1]]
    assert during == [0]                          # lost boats are out of X, not moved


def test_dropout_of_every_boat_the_mission_resumes_by_itself(every):
    fig, world, _ = every
    assert fig["resume_s"] is not None and fig["resume_s"] < 0.5
    assert len(switches(world, DROP[1], DROP[1] + 4.0)) >= 2
    assert fig["given_up"] == 0 and fig["ran_twice"] == 0


# ------------------------------------------------------------- radio faults, the tank itself

@pytest.fixture(scope="module")
def tank():
    return load_mission(TANK)


@pytest.fixture(scope="module")
def link_down(tank):
    # seed 1 draws a switch for boat4 at 10.12 s, inside the outage: its go must wait it out
    return run_fault(tank, 1, [{"at_s": 10.0, "until_s": 15.0, "kind": "link_down",
                                "node": "station"}], 40.0)


def test_link_down_5_s_a_go_is_retried_until_acknowledged(link_down):
    fig, world, _ = link_down
    assert switches(world, 10.0, 12.0, "boat4"), "the scenario lost its switch inside the outage"
    assert fig["given_up"] == 0 and fig["retries"] >= 10
    acked = [t / 1e6 for t, m in world.record.topic("/daemon/command")
             if m["event"] == "acked" and m["boat"] == 4 and m["command"] == "go"]
    assert any(15.0 <= t < 16.5 for t in acked)     # after the link is back


def test_link_down_5_s_every_go_acted_on_once(link_down):
    fig, _, _ = link_down
    assert fig["ran_twice"] == 0
    assert fig["gos_acted"] == fig["decisions"]


def test_link_down_5_s_boats_hold_then_resume_and_it_converges(link_down):
    fig, world, _ = link_down
    for i in range(1, 5):
        log = states(world, f"boat{i}")
        assert any(10.0 < t < 15.0 and s == FAILSAFE for t, s, _ in log)
    assert fig["resume_s"] is not None and fig["resume_s"] < 1.0
    assert fig["converged_s"] is not None and fig["converged_s"] < 40.0


@pytest.fixture(scope="module")
def bursts(tank):
    faults = [{"at_s": 2.0 + 3 * k, "until_s": 2.5 + 3 * k, "kind": "uart_corrupt", "node": "all",
               "p": 0.02} for k in range(12)]
    return run_fault(tank, 3, faults, 36.0)


def test_corrupted_bursts_hit_the_lines_and_commands_still_get_through(bursts):
    fig, world, _ = bursts
    hit = {name: m["uart_corrupted"] for name, m in world.air.stats()["modules"].items()}
    # both ways: bytes the modules drop (their frame checksum) and bytes the hosts' decoders get
    assert hit["station"]["to_module"] > 100 and hit["station"]["to_host"] > 0
    assert all(hit[f"boat{i}"]["to_host"] > 10 for i in range(1, 5))
    assert fig["retries"] > 0 and fig["given_up"] == 0
    assert fig["ran_twice"] == 0 and fig["gos_acted"] == fig["decisions"]
    assert fig["converged_s"] is not None


@pytest.fixture(scope="module")
def lossy(tank):
    return run_fault(tank, 2, [{"at_s": 0.0, "until_s": 1e6, "kind": "loss", "node": "all",
                                "p": 0.3}], 30.0)


def test_loss_30_percent_none_runs_twice_from_the_boats_side(lossy):
    fig, _, _ = lossy
    assert fig["retries"] > 0 and fig["given_up"] == 0
    assert fig["ran_twice"] == 0 and fig["gos_acted"] == fig["decisions"]
