"""The operator desk and several radio bridges on one bus: each bridge takes the orders for
its own boats, the desk collects one outcome per boat whichever bridge sends it.

Two radio bridges' operator sides (:class:`OperatorOrders`, each with a real
CommandManager) with two boats each, and the real :class:`OperatorDesk` on a lockstep bus
carrying bytes (the wire layout of the new messages); the boats' answers are fed to the
command managers as the radio bridges would (ACKs and statuses).
"""

from types import SimpleNamespace

import pytest

from drivers.bus import CtlRequest
from ground_station.daemon.commands import CommandManager
from ground_station.daemon.components.lockstep_bus import LockstepBus
from ground_station.daemon.components.operator_orders import OperatorOrders
from ground_station.daemon.fleet import Fleet
from ground_station.daemon.operator import OperatorDesk
from ground_station.mission.loader import load_mission
from ground_station.recorder import Record
from tests.fake_station import FakeClock as Clock

TANK = "config/missions/tank_experiment.yaml"
ESTOP, CIRCLE = 4, 2


def radio(bus, clock, node, boats):
    """A radio bridge's operator side with its own boats {name: system id}."""
    sent = []
    r = SimpleNamespace(boats={n: SimpleNamespace(system_id=i) for n, i in boats.items()},
                        stopped={}, last_go=dict.fromkeys(boats), record=Record(), clock=clock,
                        presence=SimpleNamespace(node=node), event_hooks=[], sent=sent)
    r.cmds = CommandManager(lambda sysid, msg: sent.append((sysid, msg.command)), clock.monotonic,
                            first_id=100 * len(boats))
    r.telemetry_state = lambda name: "circle"
    r.orders = OperatorOrders(r, bus)
    return r


@pytest.fixture
def site():
    mission = load_mission(TANK)
    clock = Clock()
    bus = LockstepBus(mission.site, wire=True)
    fleet = Fleet(mission, 0.5)
    alloc = SimpleNamespace(fleet=fleet, pauses=set(), finished_s=None, record=Record(), clock=clock)
    desk = OperatorDesk(alloc, bus)
    radios = [radio(bus, clock, "radio0", {"boat1": 1, "boat2": 2}),
              radio(bus, clock, "radio1", {"boat3": 3, "boat4": 4})]
    replies = []

    def ask(action, target, rid):
        desk.submit(CtlRequest(rid, action, target, "t@x", 1, 0.0, 3.0),
                    lambda r, final: replies.append(r))

    def step(dt=0.01, answer=None):
        """One step: the desk applies, the bus delivers, each radio takes its orders, the
        boats answer (``answer(radio, sysid, command)`` -> feed its CommandManager)."""
        clock.t += dt
        bus.step()
        for r in radios:
            r.orders.tick(clock.t)
            r.cmds.poll()
            if answer is not None:
                for sysid, command in list(r.sent):
                    answer(r, sysid, command)
                r.sent.clear()
            for ev in r.cmds.pop_events():
                r.orders.on_event(ev)
        desk.apply(clock.t)
        desk.poll(clock.t)

    return SimpleNamespace(desk=desk, radios=radios, replies=replies, ask=ask, step=step,
                           fleet=fleet)


def test_estop_all_is_each_radios_burst_and_every_boat_is_confirmed(site):
    site.ask("estop", "all", 7)
    site.step()                                          # applied: the order goes out
    assert [r.status for r in site.replies] == ["accepted"]
    assert site.fleet.team_size == 0                     # out of X at once
    site.step()                                          # each radio: its own burst
    for r, mine in zip(site.radios, ((1, 2), (3, 4))):
        assert r.cmds.estop_waiting == set(mine) and r.stopped == {f"boat{i}": "estop" for i in mine}

    def status_estop(r, sysid, command):                 # every boat answers with its status
        for b in r.boats.values():
            r.cmds.on_status(b.system_id, ESTOP)

    for _ in range(20):                                  # 15 copies, then the confirmations
        site.step(answer=status_estop)
    final = site.replies[-1]
    assert final.status == "done" and {b.boat: b.outcome for b in final.boats} == \
        {f"boat{i}": "confirmed" for i in range(1, 5)}
    assert [r.cmds.stats.estop_copies for r in site.radios] == [15, 15]


def test_an_order_to_one_boat_is_taken_by_its_radio_only(site):
    site.ask("hold", "boat3", 8)
    site.step()
    site.step()
    r0, r1 = site.radios
    assert [c.kind for c in r1.cmds.pending(3)] == ["hold"] and not r0.cmds.pending(1)
    assert r1.stopped == {"boat3": "hold"} and r0.stopped == {}
    cid = r1.cmds.pending(3)[0].command_id

    def ack(r, sysid, command):
        if sysid == 3:
            r.cmds.on_ack(3, command, 0, cid)

    site.step(answer=ack)
    site.step()                                          # the outcome crosses the bus
    final = site.replies[-1]
    assert final.status == "done" and [(b.boat, b.outcome) for b in final.boats] == [("boat3", "held")]
    # release: the radio that has it sends the go the allocation last gave it
    from drivers.bus import Command

    r1.last_go["boat3"] = Command(5, 2, 1.0, 0.75, 0.25)
    site.ask("release", "boat3", 9)
    site.step()
    site.step()
    assert [c.kind for c in r1.cmds.pending(3)] == ["go"] and not r1.stopped


def test_a_boat_no_radio_has_times_out_and_is_named(site):
    site.radios.pop()                                    # boat3 and boat4's radio is not there
    site.ask("hold", "all", 10)
    for _ in range(400):                                 # 2.7 s: the sender's 3 s less the margin
        site.step(answer=lambda r, sysid, command: r.cmds.on_ack(
            sysid, command, 0, r.cmds.pending(sysid)[0].command_id) if r.cmds.pending(sysid) else None)
        if site.replies[-1].status != "accepted":
            break
    final = site.replies[-1]
    assert final.status == "incomplete"
    assert {b.boat: b.outcome for b in final.boats} == {"boat1": "held", "boat2": "held",
                                                        "boat3": "timeout", "boat4": "timeout"}


def test_a_radio_forgets_the_outcomes_of_a_desk_that_is_gone(site):
    """The allocation lost: its open orders are dropped, so a restarted desk (whose action ids
    start again at 1) is never answered for an order of the old one."""
    site.ask("hold", "boat1", 11)
    site.step()
    site.step()
    r0 = site.radios[0]
    assert [w.action_id for w in r0.orders._waits["boat1"]] == [1]
    r0.orders.forget()
    cid = r0.cmds.pending(1)[0].command_id
    site.step(answer=lambda r, sysid, command: r.cmds.on_ack(1, command, 0, cid) if sysid == 1 else None)
    site.step()
    assert [r.status for r in site.replies] == ["accepted"]           # no outcome came
