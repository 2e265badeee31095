"""Operator control: `flotilla ctl` against a running daemon, and the same desk in lockstep.

Wall clock: the daemon's hardware path (run_hardware: pyserial on a pty, the
NatNet client, the wall clock, the bus on a free loopback port) runs against
the wall-clock HIL (external_station=True) in a thread; `flotilla ctl` runs
as a subprocess and talks to it over real Zenoh. The gains are 100 times the
tank experiment's (1/s a direction) so that switches come about 8 a second
and "none while paused" says something (a second without one: e^-8).

Lockstep: the same OperatorDesk queue is fed at scripted simulated times,
so pause, hold, e-stop and release are checked without any Zenoh timing.
"""

import contextlib
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from drivers.bus import (Bus, BusConfig, CtlReply, CtlRequest, decode, encode, free_loopback_endpoint,
                         keys, open_listening)
from ground_station.daemon.operator import OperatorServer
from ground_station.daemon.fleet import Fleet
from ground_station.daemon.hardware import run_hardware
from ground_station.daemon.station import DaemonStation
from ground_station.mission.loader import load_mission
from ground_station.recorder import Record
from hil_tests.wallclock import WallClockWorld
from hil_tests.run import script_for
from hil_tests.world import LockstepWorld

TANK = "config/missions/tank_experiment.yaml"
IDLE, GO, CIRCLE, ESTOP = 0, 1, 2, 4          # FLOTILLA_BOAT_STATE


def fast_mission_text():
    text = open(TANK).read()
    fast = text.replace('": 0.01\n', '": 1.0\n')                 # the eight "src->dst" gains
    assert fast.count('": 1.0\n') == 8
    return fast


def ctl(*argv, timeout=None):
    """`flotilla ctl ...` as a subprocess: (exit status, stdout, stderr, wall seconds)."""
    t0 = time.monotonic()
    more = [] if timeout is None else ["--timeout", str(timeout)]
    p = subprocess.run([sys.executable, "-m", "ground_station.cli", "ctl", *map(str, argv), *more],
                       capture_output=True, text=True, timeout=60)
    return p.returncode, p.stdout, p.stderr, time.monotonic() - t0


def ctl_json(*argv):
    rc, out, err, wall = ctl(*argv, "--json")
    assert rc == 0, err
    return json.loads(out), wall


@contextlib.contextmanager
def running_daemon(tmp_path, seed=4):
    """(mission path, world, holder): the daemon's hardware path (run_hardware) running the
    fast mission in a thread against the wall-clock HIL stepping in another, its bus on a
    free loopback port (holder['endpoint']), the mission started; holder['daemon'] is the
    DaemonStation and holder['record'] its record. Also used by bench/ctl_latency.py."""
    world = WallClockWorld(load_mission(TANK), seed=seed, free_ports=True, external_station=True,
                           transport="unicast")
    done = threading.Event()
    text = fast_mission_text()
    text = text.replace("port: /dev/ttyUSB0", f"port: {world.station_module.port}")
    text = text.replace("transport: multicast", "transport: unicast")
    text = text.replace("command_port: 1510", f"command_port: {world.publisher.command_port}")
    endpoint = free_loopback_endpoint()
    text += f"\nbus:\n  listen: [\"{endpoint}\"]\n"
    mission_path = Path(tmp_path) / "tank_here.yaml"
    mission_path.write_text(text)
    mission = load_mission(mission_path)
    holder = {"record": Record(), "endpoint": endpoint}

    def steps():    # 120 s at most
        world.run(120.0, stop=done.is_set)

    def daemon():
        try:
            holder["result"] = run_hardware(
                mission, holder["record"], key=world.key, seed=3, duration_s=110.0,
                progress=lambda t, d: holder.setdefault("daemon", d), stop=done.is_set)
        except BaseException as err:     # noqa: BLE001 - reported by the caller
            holder["error"] = err

    th = threading.Thread(target=steps, daemon=True)
    th.start()
    td = threading.Thread(target=daemon, daemon=True)
    td.start()
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and "error" not in holder and (
                holder.get("daemon") is None or holder["daemon"].started_s is None):
            time.sleep(0.05)
        assert "error" not in holder, holder.get("error")
        assert holder["daemon"].started_s is not None, "the daemon did not start the mission"
        yield mission_path, world, holder
    finally:
        done.set()
        td.join(timeout=10)
        th.join(timeout=10)
        world.shutdown()


@pytest.fixture
def daemon_on_hil(tmp_path):
    with running_daemon(tmp_path) as running:
        yield running


def driving(entries, sysid, lo_us, hi_us):
    """The boat ran its task all through [lo_us, hi_us] (HIL truth at its pins and in its
    state machine): thrusters on and state GO or CIRCLE from before lo_us to hi_us."""
    motors = [(t, m) for topic, t, m in entries if topic == "/boat/motors" and m["boat"] == sysid]
    states = [(t, m["state"]) for topic, t, m in entries if topic == "/boat/state" and m["boat"] == sysid]
    seen_m = [m for t, m in motors if t <= lo_us][-1:] + [m for t, m in motors if lo_us < t <= hi_us]
    seen_s = [s for t, s in states if t <= lo_us][-1:] + [s for t, s in states if lo_us < t <= hi_us]
    return bool(seen_m and seen_s) and all(m["left_permille"] or m["right_permille"] for m in seen_m) \
        and all(s in (GO, CIRCLE) for s in seen_s)


def operator_entries(record):
    return [(t / 1e6, m) for topic, t, m in record.entries if topic == "/daemon/operator"]


def applied_at(record, action, target):
    """Daemon time (s) the operator action was applied (its first answer)."""
    return next(t for t, m in operator_entries(record) if m["action"] == action and m["target"] == target)


def test_ctl_pauses_holds_estops_and_releases_a_running_daemon(daemon_on_hil):
    mission, world, holder = daemon_on_hil
    d, record = holder["daemon"], holder["record"]
    where = ["--site", "mcoste_tank", "--connect", holder["endpoint"]]   # quick: no mission loading

    time.sleep(1.0)                                      # some switches before the pause
    s, _ = ctl_json("pause", "--mission", mission)       # the site and endpoint from the mission
    assert s["status"] == "done" and "paused" in s["detail"]
    time.sleep(1.0)
    s, _ = ctl_json("resume", "all", *where)
    assert s["status"] == "done"
    time.sleep(1.0)
    t_pause, t_resume = applied_at(record, "pause", "all"), applied_at(record, "resume", "all")
    switches = [t / 1e6 for topic, t, _ in record.entries if topic == "/daemon/switch"]
    assert not [t for t in switches if t_pause <= t <= t_resume], "a switch while paused"
    assert any(t < t_pause for t in switches) and any(t > t_resume for t in switches)
    # boats keep circling while paused (HIL truth, on the world's clock)
    offset = d.clock.origin_s - world.clock.origin_s
    lo, hi = (t_pause + offset) * 1e6, (t_resume + offset) * 1e6
    assert all(driving(world.record.entries, b.system_id, lo, hi) for b in world.boats)
    assert d.summary()["paused_s"] == pytest.approx(t_resume - t_pause, abs=0.05)

    s, _ = ctl_json("hold", "boat2", *where)
    assert s["status"] == "done" and s["boats"]["boat2"]["outcome"] == "held"
    time.sleep(0.3)
    motors = [m for topic, _, m in world.record.entries if topic == "/boat/motors" and m["boat"] == 2]
    assert motors[-1]["left_permille"] == 0 and motors[-1]["right_permille"] == 0
    assert d.fleet.state("boat2") == "held" and d.fleet.counted_at("boat2") is None

    s, wall = ctl_json("estop", "all", *where)
    assert s["status"] == "done"
    assert {b: v["outcome"] for b, v in s["boats"].items()} == {b.name: "confirmed" for b in world.boats}
    holder["estop"] = (wall, s["elapsed_s"], max(v["after_s"] for v in s["boats"].values()))
    print(f"\ne-stop all: ctl process {wall:.3f} s, ctl request to the last confirmation "
          f"{s['elapsed_s']:.3f} s, daemon applied to last confirmation {holder['estop'][2]:.3f} s")
    time.sleep(0.3)
    last_state = {}
    for topic, _, m in world.record.entries:
        if topic == "/boat/state":
            last_state[m["boat"]] = m["state"]
    assert all(last_state[b.system_id] == ESTOP for b in world.boats), last_state

    s, _ = ctl_json("release", "all", *where)
    assert s["status"] == "done"
    assert {b: v["outcome"] for b, v in s["boats"].items()} == {b.name: "released" for b in world.boats}
    time.sleep(0.3)
    for topic, _, m in world.record.entries:
        if topic == "/boat/state":
            last_state[m["boat"]] = m["state"]
    assert all(last_state[b.system_id] not in (ESTOP, IDLE) for b in world.boats), last_state
    assert not d.operator.stopped
    deadline = time.monotonic() + 2.5          # the fleet hears each boat's new state at 1 Hz
    while d.fleet.team_size < 4 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert d.fleet.team_size == 4, d.fleet.states

    rc, out, err, _ = ctl("hold", "boat9", *where)
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and "unknown boat 'boat9'" in err and err.startswith("flotilla ctl:")

    # every action is in the record with its sender (user@host pid N)
    entries = operator_entries(record)
    actions = {(m["action"], m["target"]) for _, m in entries}
    assert actions == {("pause", "all"), ("resume", "all"), ("hold", "boat2"), ("estop", "all"),
                       ("release", "all"), ("hold", "boat9")}
    assert all("@" in m["sender"] and " pid " in m["sender"] for _, m in entries)
    assert [m["result"] for _, m in entries if m["action"] == "estop"] == ["accepted", "done"]
    assert [m["result"] for _, m in entries if m["target"] == "boat9"] == ["refused"]


def test_ctl_without_a_daemon_names_the_key_and_endpoint():
    endpoint = free_loopback_endpoint()
    rc, out, err, wall = ctl("estop", "all", "--site", "nowhere", "--connect", endpoint, timeout=0.5)
    assert rc == 1 and out == "" and err.count("\n") == 1
    assert "flotilla/nowhere/ctl" in err and endpoint in err and "within 0.5 s" in err


def test_ctl_help_teaches():
    rc, out, _, _ = ctl("--help")
    assert rc == 0
    for words in ("estop BOAT|all", "release BOAT|all", "--site S --connect", "Exit status", "Examples:",
                  "flotilla ctl estop all --mission"):
        assert words in out, words


def test_ctl_bad_input_is_one_line_exit_2():
    for argv, words in [(["jump", "all"], "ACTION 'jump'"), (["hold"], "hold needs a target"),
                        (["hold", "boat/1", "--site", "s", "--connect", "tcp/127.0.0.1:1"], "BOAT 'boat/1'"),
                        (["pause"], "--mission MISSION, or --site S --connect ENDPOINT"),
                        (["pause", "--site", "s", "--connect", "tcp/nohost"], "--connect: 'tcp/nohost'"),
                        (["pause", "--mission", "nothere.yaml"], "nothere.yaml"),
                        (["estop", "all", "--site", "s", "--connect", "tcp/127.0.0.1:1", "--timeout", "0"],
                         "--timeout must be in")]:
        rc, out, err, _ = ctl(*argv)
        assert rc == 2 and err.count("\n") == 1 and words in err, (argv, err)


def test_the_server_hands_requests_over_and_refuses_garbage_on_the_callers_line():
    """The queryable over real Zenoh, with a desk that only collects what it is handed:
    a CtlRequest goes to the desk with a replier whose last answer ends the query; an
    undecodable payload is answered with an error at once and handed over as its reason."""
    import zenoh

    class Desk:
        def __init__(self):
            self.got = []

        def submit(self, request, reply=None):
            self.got.append((request, reply))
            if reply is not None:                    # answer from another thread, as the daemon does
                threading.Thread(target=lambda: (
                    reply(CtlReply(request.request_id, "accepted", 1.0), False),
                    reply(CtlReply(request.request_id, "done", 2.0, "ok"), True))).start()

    desk = Desk()
    with open_listening("srv") as daemon_bus:
        server = OperatorServer(daemon_bus, desk)
        cfg = BusConfig.from_section({"mode": "peer", "listen": [], "connect": list(daemon_bus.config.listen)})
        with Bus(cfg, site="srv") as bus:
            q = bus.session.declare_querier(keys.ctl("srv"), consolidation=zenoh.ConsolidationMode.NONE,
                                            timeout=5.0)
            deadline = time.monotonic() + 5
            while not q.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.005)
            req = CtlRequest(11, "pause", "all", "a@b", 5, 0.0, 5.0)
            t0 = time.monotonic()
            got = [decode(r.ok.payload.to_bytes()) for r in q.get(payload=encode(req))]
            assert time.monotonic() - t0 < 2.0                 # ended by the last reply, not the timeout
            assert [r.status for r in got] == ["accepted", "done"] and got[1].request_id == 11
            bad = list(q.get(payload=b"FB\x01\x05junk"))
            assert len(bad) == 1 and bad[0].ok is None
            assert "not a CtlRequest" in bad[0].err.payload.to_string()
            other = list(q.get(payload=encode(CtlReply(1, "done", 0.0))))
            assert other[0].ok is None and "a CtlReply, not a CtlRequest" in other[0].err.payload.to_string()
            q.undeclare()
        server.close()
    assert desk.got[0][0] == req
    assert [type(r).__name__ for r, _ in desk.got] == ["CtlRequest", "str", "str"]


def test_a_held_boat_leaves_x_and_is_never_eligible():
    m = load_mission(TANK)
    f = Fleet(m, 0.5)
    x, y = m.tasks[0].position_m
    for b in f.boats:
        f.update_pose(b, x, y, 0.0, 0.0)
        f.update_telemetry(b, {"state": CIRCLE}, 0.0)
    f.tick(0.0)
    assert list(f.counts()) == [4, 0, 0, 0] and f.n_eligible(0) == 4
    f.set_held("boat2", True, 0.01)
    assert list(f.counts()) == [3, 0, 0, 0] and f.team_size == 3
    assert "boat2" not in f.eligible(0) and f.state("boat2") == "held"
    f.tick(0.02)
    assert f.state("boat2") == "held" and f.counted_at("boat2") is None
    f.update_telemetry("boat2", {"state": ESTOP}, 0.03)
    f.tick(0.03)
    assert f.state("boat2") == "estopped"                 # the boat's own word comes first
    f.update_telemetry("boat2", {"state": CIRCLE}, 0.04)
    f.set_held("boat2", False, 0.04)
    assert list(f.counts()) == [4, 0, 0, 0] and "boat2" in f.eligible(0)


# --- lockstep: the same desk, scripted at simulated times ---------------------------------------

def lockstep_run(script, seed=1, duration_s=16.0, faults=None, timeout_s=3.0):
    """The fast mission in the lockstep HIL with ``script`` [(t_s, action, target)] submitted
    to the daemon's operator desk; returns (world, daemon, replies [(t_s, action, target, CtlReply)])."""
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as fh:
        fh.write(fast_mission_text())
    mission = load_mission(fh.name)
    seq = np.random.SeedSequence([seed, 0x0D4E])

    def station(mission, serial, mocap, clock, record, key):
        return DaemonStation(mission, serial, mocap, clock, record, key=key,
                             rng=np.random.default_rng(seq), duration_s=duration_s,
                             module=mission.radio["module"])

    world = LockstepWorld(mission, seed=seed, station=station,
                          faults=script_for(mission, {"faults": faults or []}, "test")[0])
    d = world.station
    replies, k = [], 0
    try:
        while not d.done and world.time() < duration_s + 10:
            while k < len(script) and world.time() >= script[k][0]:
                _, action, target = script[k]
                d.operator.submit(CtlRequest(k + 1, action, target, "test@lockstep", 1, 0.0, timeout_s),
                                  lambda r, final, a=(action, target): replies.append(
                                      (world.time(), *a, r)))
                k += 1
            world.step()
    finally:
        world.shutdown()
    return world, d, replies


@pytest.fixture(scope="module")
def scripted():
    return lockstep_run([(3.0, "pause", "all"), (6.0, "resume", "all"), (7.0, "hold", "boat2"),
                         (9.0, "release", "boat2"), (10.0, "estop", "all"), (12.0, "release", "all"),
                         (12.5, "hold", "boat9"), (13.0, "pause", "boat1")])


def applied(replies, action, target):
    """Daemon time (s) an action was applied: its first answer's."""
    return next(r.t_s for _, a, tg, r in replies if (a, tg) == (action, target))


def test_lockstep_pause_draws_nothing_and_resume_redraws(scripted):
    world, d, replies = scripted
    tp, tr = applied(replies, "pause", "all"), applied(replies, "resume", "all")
    assert 3.0 < tp < 3.02 and 6.0 < tr < 6.02                # at the step after the submission
    sw = [(t / 1e6, m) for t, m in world.record.topic("/daemon/switch")]
    assert not [t for t, _ in sw if tp <= t <= tr]            # none while paused ...
    assert any(tp - 1 < t < tp for t, _ in sw) and any(tr < t < tr + 1 for t, _ in sw)
    # ... and none drawn at a paused instant on resume: the first is after the resume, by a fresh clock
    assert min(t for t, _ in sw if t > tp) > tr
    s = d.summary()
    assert s["paused_s"] == pytest.approx(tr - tp, abs=1e-9)
    assert s["duration_s"] == pytest.approx(16.0 - 3.0, abs=0.02)
    # boats kept circling (or going to their task) while paused
    assert all(driving(world.record.entries, b.system_id, 3.0e6, 6.0e6) for b in world.boats)


def test_lockstep_hold_stops_the_motors_and_release_brings_the_boat_back(scripted):
    world, d, replies = scripted
    motors = [(t / 1e6, m) for t, m in world.record.topic("/boat/motors") if m["boat"] == 2]
    during = [m for t, m in motors if 7.2 <= t <= 9.0]
    last_before = [m for t, m in motors if t <= 7.2][-1]
    assert last_before["left_permille"] == 0 and last_before["right_permille"] == 0
    assert all(m["left_permille"] == 0 and m["right_permille"] == 0 for m in during)
    after = [m for t, m in motors if 9.0 < t < 10.0]
    assert any(m["left_permille"] != 0 for m in after)          # driving again after release
    sw = [(t / 1e6, m) for t, m in world.record.topic("/daemon/switch")]
    th, trel = applied(replies, "hold", "boat2"), applied(replies, "release", "boat2")
    assert not [m for t, m in sw if th <= t <= trel and m["boat"] == "boat2"]   # held: never chosen
    held = [r for t, a, tg, r in replies if a == "hold" and tg == "boat2"]
    assert [r.status for r in held] == ["accepted", "done"] and held[-1].boats[0].outcome == "held"


def test_lockstep_estop_is_confirmed_for_every_boat_and_release_undoes_it(scripted):
    world, d, replies = scripted
    est = [r for t, a, tg, r in replies if a == "estop"]
    assert [r.status for r in est] == ["accepted", "done"]
    assert {b.boat: b.outcome for b in est[-1].boats} == {b.name: "confirmed" for b in world.boats}
    assert max(b.after_s for b in est[-1].boats) < 0.5
    assert d.cmds.stats.estop_copies == 15                        # the broadcast burst
    states = {}
    for t, m in world.record.topic("/boat/state"):
        if t <= 11.9e6:
            states[m["boat"]] = m["state"]
    assert all(states[b.system_id] == ESTOP for b in world.boats), states
    sw = [t / 1e6 for t, m in world.record.topic("/daemon/switch")]
    te, trel = applied(replies, "estop", "all"), applied(replies, "release", "all")
    assert not [t for t in sw if te <= t <= trel]                 # X was empty
    rel = [r for t, a, tg, r in replies if a == "release" and tg == "all"]
    assert rel[-1].status == "done" and {b.outcome for b in rel[-1].boats} == {"released"}
    for b in world.boats:
        last = [m["state"] for t, m in world.record.topic("/boat/state") if m["boat"] == b.system_id][-1]
        assert last != ESTOP, b.name
    assert any(t > 12.0 for t in sw)


def test_lockstep_refusals_and_the_record(scripted):
    world, d, replies = scripted
    refused = {(a, tg): r for t, a, tg, r in replies if r.status == "refused"}
    assert set(refused) == {("hold", "boat9"), ("pause", "boat1")}
    assert "unknown boat 'boat9'" in refused[("hold", "boat9")].detail
    assert all(isinstance(r, CtlReply) for *_, r in replies)
    rec = [m for _, m in world.record.topic("/daemon/operator")]
    assert len(rec) == len(replies)                               # every answer recorded
    assert all(m["sender"] == "test@lockstep pid 1" for m in rec)


def test_lockstep_operator_run_replays():
    script = [(1.5, "pause", "all"), (2.5, "resume", "all"), (3.0, "estop", "all"),
              (4.0, "release", "all")]
    a = lockstep_run(script, seed=2, duration_s=5.0)[0].record.digest()
    b = lockstep_run(script, seed=2, duration_s=5.0)[0].record.digest()
    assert a == b


def test_lockstep_a_boat_that_does_not_answer_is_named_before_the_sender_gives_up():
    """boat3 is powered off: its hold is never acknowledged, so the answer (due 0.3 s before
    the sender's 1 s run out) is incomplete and names it; boat1's hold is done."""
    _, d, replies = lockstep_run([(3.0, "hold", "boat3"), (3.0, "hold", "boat1")], duration_s=5.0,
                                 faults=[{"at_s": 2.0, "until_s": 9.0, "kind": "boat_off", "boat": "boat3"}],
                                 timeout_s=1.0)
    final = {tg: r for _, a, tg, r in replies if r.status != "accepted"}
    assert final["boat3"].status == "incomplete" and final["boat3"].detail == "boat3 timeout"
    assert final["boat3"].boats[0].after_s == pytest.approx(0.7, abs=0.011)
    assert final["boat1"].status == "done"


def test_a_go_published_in_the_step_of_a_hold_does_not_undo_it():
    """The composition's order: the operator's hold crosses the bus as an order, and a go
    the allocation decided in the same step arrives with it (or, between processes, after it).
    The radio bridge takes the orders first, so that go is withheld (the boat stays held)
    until the release, which sends its own."""
    from drivers.bus import Command

    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as fh:
        fh.write(fast_mission_text())
    mission = load_mission(fh.name)
    seq = np.random.SeedSequence([2, 0x0D4E])

    def station(mission, serial, mocap, clock, record, key):
        return DaemonStation(mission, serial, mocap, clock, record, key=key,
                             rng=np.random.default_rng(seq), duration_s=6.0,
                             module=mission.radio["module"])

    world = LockstepWorld(mission, seed=2, station=station)
    d = world.station
    sysid = d.boats["boat2"].system_id
    try:
        while d.started_s is None or world.time() < d.started_s + 1.0:
            world.step()
        d.operator.submit(CtlRequest(1, "hold", "boat2", "test@lockstep", 1, 0.0, 3.0))
        world.step()                                        # the hold applied at this step's end
        x, y = mission.tasks[2].position_m
        d.allocation._cmd["boat2"].put(Command(999, 2, x, y, mission.circle_radius_m))
        for _ in range(5):
            world.step()
        assert not [c for c in d.cmds.pending(sysid) if c.kind == "go"]
        assert d.radio.withheld_gos == 1
        assert d.operator.stopped == {"boat2": "hold"}
        d.operator.submit(CtlRequest(2, "release", "boat2", "test@lockstep", 1, 0.0, 3.0))
        world.step()                                        # applied; the order crosses the bus
        world.step()                                        # the radio bridge takes it
        assert [c.kind for c in d.cmds.pending(sysid)][-1:] == ["go"]     # the release's own go
    finally:
        world.shutdown()
