"""A world whose boats run on different agent kinds: the host boats are stepped in one call
and the child-process boats are all asked before any reply is read; each boat still gets
its own bytes and reports its own motors (the record is that of the same boats all on the
host build, whose bytes and motors the MicroPython runtime matches: tests/test_hil_agents.py)."""

import dataclasses

from ground_station.mission.loader import load_mission
from hil_tests.run import run_mission
from scenarios import runtimes

TANK = runtimes.ROOT / "config" / "missions" / "tank_experiment.yaml"


def _record(mission, kinds):
    sim = dict(mission.simulation)
    sim["boats"] = {b.name: dict(sim.get("boats", {}).get(b.name, {}), agents=k)
                    for b, k in zip(mission.boats, kinds)}
    m = dataclasses.replace(mission, simulation=sim)
    script = {"commands": [{"at_s": 2, "send": "go", "boat": b.name, "task": t}
                           for b, t in zip(m.boats, m.task_names)]}
    res = run_mission(m, script, seed=9, duration_s=8.0)
    return [(tp, t, f) for tp, t, f in res.record.entries
            if not (tp == "/events" and f.get("kind") == "boat_boot")]


def test_mixed_kinds_give_the_record_of_one_kind():
    mission = load_mission(TANK)
    n = len(mission.boats)
    mixed = _record(mission, ["micropython" if k % 2 else "host" for k in range(n)])
    assert mixed == _record(mission, ["host"] * n)
    motors = {f["boat"] for tp, _t, f in mixed if tp == "/boat/motors" and f["left_permille"]}
    assert motors == {b.system_id for b in mission.boats}        # every boat drove
