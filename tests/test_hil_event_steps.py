"""The host agent runs a boat's loop only when bytes came or ``Boat.idle_ms()`` says a
deadline is due; that must give exactly what running it on every step gives.

Both ways are run side by side: in the lockstep world on a tank mission whose
script touches every timer of the boat (poses lost and back, the heartbeat
lost and back, a boat powered off and on, a link down, e-stop, resume, hold,
continue, re-tasking), and agent against agent on the bytes a boat received
in a real run, with irregular steps, bursts, ``uart_any_one`` and clock jumps.
"""

import random

import pytest

from drivers.mavlink import dialect

from ground_station.mission.loader import load_mission
from hil_tests.agents import inprocess, permille_to_pulse_us
from hil_tests.agents.inprocess import HostAgent
from hil_tests.run import run_mission
from scenarios import runtimes

TANK = runtimes.ROOT / "config" / "missions" / "tank_experiment.yaml"


def script(mission):
    go = [{"at_s": 2, "send": "go", "boat": b.name, "task": t}
          for b, t in zip(mission.boats, mission.task_names)]
    return {"faults": [{"at_s": 3, "until_s": 4.5, "kind": "mocap_dropout", "body": 3},
                       {"at_s": 4, "until_s": 8, "kind": "boat_off", "boat": "boat2"},
                       {"at_s": 6, "until_s": 10, "kind": "heartbeat_off"},
                       {"at_s": 11, "until_s": 12, "kind": "link_down", "node": "boat4"},
                       {"at_s": 21, "until_s": 23, "kind": "poses_off"}],
            "commands": go + [{"at_s": 12, "send": "estop", "boat": "boat1"},
                              {"at_s": 14, "send": "resume", "boat": "boat1"},
                              {"at_s": 15, "send": "hold", "boat": "boat3"},
                              {"at_s": 17, "send": "continue", "boat": "boat3"},
                              {"at_s": 18, "send": "go", "boat": "boat1", "task": "t3"}]}


def loop_passes(monkeypatch):
    """A list that gets one entry per Boat.step() any host agent runs."""
    boat = inprocess._onboard()["Boat"]
    step, passes = boat.step, []

    def counting(self):
        passes.append(id(self))
        step(self)

    monkeypatch.setattr(boat, "step", counting)
    return passes


def counted_run(monkeypatch, every_pass):
    """The scripted tank run, with the passes the boats' loops ran counted, and the steps."""
    init, send = HostAgent.__init__, HostAgent.step
    steps = []

    def patched_init(self, *a, **kw):
        init(self, *a, **kw)
        self.every_pass = every_pass

    def counting_send(self, dt_ms, rx):        # (send_step goes through step too)
        steps.append(dt_ms)
        return send(self, dt_ms, rx)

    monkeypatch.setattr(inprocess.HostAgent, "__init__", patched_init)
    monkeypatch.setattr(inprocess.HostAgent, "step", counting_send)
    passes = loop_passes(monkeypatch)
    m = load_mission(TANK)
    res = run_mission(m, script(m), seed=7, agents="host", duration_s=30.0)
    monkeypatch.undo()
    return res, len(passes), len(steps)


def test_stepping_when_due_gives_the_record_of_stepping_always(monkeypatch):
    ref, ref_passes, steps = counted_run(monkeypatch, True)
    new, new_passes, new_steps = counted_run(monkeypatch, False)
    assert ref_passes == steps == new_steps
    assert new_passes < 0.8 * steps            # the skipping is in use (4 boats, 20 Hz relays: a third)
    assert new.record.entries == ref.record.entries
    assert new.world.air.stats() == ref.world.air.stats()
    # the script did what it says: failsafes, the reboot, the e-stop all happened
    states = {(m["boat"], m["state"]) for _t, m in new.record.topic("/boat/state")}
    assert {(1, 4), (2, 3), (3, 3)} <= states       # ESTOP, FAILSAFE (pose), FAILSAFE (heartbeat)
    assert [m["boat"] for _t, m in new.record.events("boat_off_end")] == ["boat2"]


@pytest.fixture(scope="module")
def tank_run():
    m = load_mission(TANK)
    return run_mission(m, script(m), seed=3, agents="host", duration_s=20.0)


@pytest.fixture(scope="module")
def boat_rx(tank_run):
    """(t_us, bytes) that reached boat1's UART in a real run of the script."""
    return [(t, bytes.fromhex(x["data"])) for t, x in tank_run.record.topic("/uart")
            if x["node"] == "boat1" and x["direction"] == "host_rx"]


def test_motor_records_pair_each_pulse_with_its_command(tank_run):
    """/boat/motors: each pulse pair with the commands of the same boat and side."""
    rows = [m for _t, m in tank_run.record.topic("/boat/motors") if m["left_us"] is not None]
    assert len({(m["left_permille"], m["right_permille"]) for m in rows}) > 50
    for m in rows:
        assert m["left_us"] == permille_to_pulse_us(m["left_permille"]), m
        assert m["right_us"] == permille_to_pulse_us(m["right_permille"]), m


def test_a_step_reports_the_boat_as_its_pass_left_it(boat_rx):
    """Every step's Observation is the boat's state, failsafe bits, motors and pins after it,
    whether the pass made a new one or gave the last one again; among them passes that
    change the state and nothing else (the first pose ends the pose-lost failsafe with
    the motors at 0 and nothing sent)."""
    agent = HostAgent(1)
    agent.start()
    boat, k, prev, state_only = agent.boat, 0, None, 0
    for t_ms in range(10, boat_rx[-1][0] // 1000 + 5000, 10):
        chunk = b""
        while k < len(boat_rx) and boat_rx[k][0] // 1000 <= t_ms:
            chunk += boat_rx[k][1]
            k += 1
        out = agent.step(10, chunk)
        pins = tuple(p.pulse_ns() / 1000.0 for p in (agent.left, agent.right))
        assert (out.state, out.failsafe, out.left, out.right, out.pulse_us) == (
            boat.state(), boat.failsafe, agent.left.value, agent.right.value, pins), t_ms
        now = (out.state, out.failsafe, out.left, out.right)
        state_only += prev is not None and now[:2] != prev[:2] and now[2:] == prev[2:] and not out.tx
        prev = now
    assert state_only >= 2
    # a state that changes alone (failsafe bits, motors, bytes out all as before)
    while not agent.step(10, b"\x00").tx:
        pass                                         # a telemetry pass: the next is 1 s away
    before = agent.step(10, b"\x00")
    boat.estop = True
    out = agent.step(10, b"\x00")                  # a junk byte: the pass runs
    assert not out.tx and (out.failsafe, out.left, out.right) == (
        before.failsafe, before.left, before.right)
    assert out.state == boat.state() == dialect().FLOTILLA_BOAT_STATE_ESTOP != before.state


@pytest.mark.parametrize("any_one", [False, True])
def test_agent_against_agent_on_real_bytes(any_one, boat_rx, monkeypatch):
    rx = boat_rx
    rng = random.Random(11 + any_one)
    a = HostAgent(1, every_pass=True, uart_any_one=any_one)
    b = HostAgent(1, uart_any_one=any_one)
    a.start(), b.start()
    passes = loop_passes(monkeypatch)
    t_ms, k, steps, bursts = 0, 0, 0, 0
    end_ms = rx[-1][0] // 1000 + 5000
    while t_ms < end_ms:
        dt = rng.choice((10, 10, 10, 9, 11, 1, 37))
        t_ms += dt
        chunk = b""
        while k < len(rx) and rx[k][0] // 1000 <= t_ms:
            chunk += rx[k][1]
            k += 1
        quiet = k >= len(rx) or rx[k][0] // 1000 > t_ms + 12
        if any_one and chunk and quiet and rng.random() < 0.5:
            chunk = bytes(300) + chunk           # a burst: more than 256 reads of one byte
            bursts += 1                          # (the frame behind it waits for the next pass)
        if rng.random() < 0.002:
            for agent in (a, b):
                agent.jump_ms(70_000)            # past every timeout and age limit at once
        oa, ob = a.step(dt, chunk), b.step(dt, chunk)
        steps += 1
        assert ob == oa, t_ms
    assert passes.count(id(a.boat)) == steps and bursts >= 10 * any_one
    assert passes.count(id(b.boat)) < 0.9 * steps       # b skipped some (a third without bursts)

    for name in ("uptime_ms", "last_now", "pose_at", "gcs_at", "failsafe", "mode", "thrust"):
        assert getattr(b.boat, name) == getattr(a.boat, name), name
