"""The lockstep HIL end to end: the tank mission with the boats' real code on every runtime.

One simulated clock steps the physics, the virtual OptiTrack, the virtual
XBee air, the boats (host CPython in-process, unix MicroPython, WebAssembly
MicroPython, the firmware under simavr) and a scripted ground station that
speaks the real wire formats. Each run is cached per module and judged from
its record, as a recorded tank run would be.
"""

import math

import pytest

from drivers.mavlink.budget import link_budget
from ground_station.mission.loader import load_mission
from hil_tests import analysis as A
from hil_tests.run import run_mission
from hil_tests.station import HilReadinessError

MISSION = "config/missions/tank_experiment.yaml"
KINDS = ("host", "micropython", "wasm", "firmware")
GO_S = 2.0
SPREAD_S = 100.0          # simulated seconds: every boat from the start ring to its own task
FAULTS_S = 80.0
_runs = {}


def mission():
    return load_mission(MISSION)


def spread_script(clockwise_boat="boat3"):
    tasks = ("t1", "t2", "t3", "t4")
    return {"commands": [{"at_s": GO_S, "send": "go", "boat": f"boat{i + 1}", "task": t,
                          "clockwise": f"boat{i + 1}" == clockwise_boat}
                         for i, t in enumerate(tasks)]}


def spread(kind):
    key = ("spread", kind)
    if key not in _runs:
        _runs[key] = run_mission(mission(), spread_script(), seed=11, agents=kind,
                                 duration_s=SPREAD_S, truth_every=5)
    return _runs[key]


# --- a boat told to go to a task reaches its circle and holds it -------------------------

@pytest.mark.parametrize("kind", KINDS)
def test_boats_reach_their_circles_and_hold_them(kind):
    res = spread(kind)
    m = mission()
    report = A.circle_report(res.record, m, res.world.boats, hold_s=5.0)
    assert len(report) == 4
    for c in report:
        assert c["reached_s"] is not None, f"{kind} {c['boat']}: never settled on task {c['task']}"
        assert c["max_error_m"] <= A.CIRCLE_TOLERANCE_M, (
            f"{kind} {c['boat']}: radius error {1000 * c['max_error_m']:.1f} mm after capture")
        # boat3 was sent clockwise, the others counter-clockwise; at least a quarter turn held
        want = -1 if c["boat"] == "boat3" else 1
        assert c["turned_rad"] * want > math.pi / 2, f"{kind} {c['boat']}: turned {c['turned_rad']:.2f} rad"
    # every go command was acknowledged once, none retried into a second execution
    st = res.world.station.stats
    assert st.commands_sent == 4 and st.commands_acked == 4 and st.commands_failed == 0


@pytest.mark.parametrize("kind", KINDS)
def test_boats_report_circling_their_task(kind):
    res = spread(kind)
    for i, b in enumerate(res.world.boats):
        status = res.world.station.boats[b.name].last_status
        assert status is not None, f"{kind} {b.name}: no FLOTILLA_BOAT_STATUS heard"
        assert (status["state"], status["task"]) == (2, i), f"{kind} {b.name}: {status}"


def test_wasm_agents_are_32_bit():
    res = spread("wasm")
    boots = res.record.events("boat_boot")
    assert len(boots) == 4 and all(e["runtime"] == "micropython" for _, e in boots)
    assert all(a.info.get("maxsize_bits") == 32 for a in res.world.agents)


# --- poses at the configured rate; bytes and channel occupancy against the budget ---------

@pytest.mark.parametrize("kind", ("host", "firmware"))
def test_poses_reach_every_boat_at_the_configured_rate(kind):
    res = spread(kind)
    want = res.world.mission.radio["pose_rate_hz"]
    for b in res.world.boats:
        rate = A.pose_rate_at_boat(res.record, b.name, 10.0, 90.0)
        assert rate == pytest.approx(want, rel=0.02), f"{kind} {b.name}: {rate:.2f} relays/s"


def test_serial_bytes_and_channel_occupancy_match_the_link_budget():
    """Boats idle at their start (no commands): every stream but commands runs at its
    nominal rate, so each virtual serial line and the channel carry what link-budget says."""
    m = mission()
    res = run_mission(m, None, seed=5, agents="host", duration_s=45.0)
    budget = link_budget(m)
    streams = {s["name"]: s for s in budget["streams"]}
    up = streams["pose_relay"]["bytes_per_s"] + streams["gcs_heartbeat"]["bytes_per_s"]
    down = streams["boat_heartbeat"]["bytes_per_s"] + streams["boat_status"]["bytes_per_s"]
    n = len(m.boats)
    t0, t1 = 5.0, 45.0
    span = t1 - t0
    got = {"station TX": (A.uart_bytes(res.record, "station", "host_tx", t0, t1) / span, up)}
    for b in m.boats:
        got[f"{b.name} RX"] = (A.uart_bytes(res.record, b.name, "host_rx", t0, t1) / span, up)
        got[f"{b.name} TX"] = (A.uart_bytes(res.record, b.name, "host_tx", t0, t1) / span, down / n)
    air = res.world.air.stats()["channels"][12]
    busy = sum(s["air_busy_per_s"] for k, s in streams.items()
               if k in ("pose_relay", "gcs_heartbeat", "boat_heartbeat", "boat_status"))
    got["channel busy"] = (sum(air["busy_us"].values()) / 1e6 / res.world.time(), busy)
    for name, (measured, want) in got.items():
        assert measured == pytest.approx(want, rel=0.05), f"{name}: {measured:.1f} vs budget {want:.1f}"


def test_station_rx_line_matches_the_budget():
    res = spread("host")
    st = res.world.air.stats()["modules"]["station"]["uart"]["module_to_host"]
    budget = link_budget(res.world.mission)
    streams = {s["name"]: s for s in budget["streams"]}
    down = streams["boat_heartbeat"]["bytes_per_s"] + streams["boat_status"]["bytes_per_s"]
    # 4 commands in 100 s: their ACKs and TX statuses are a 0.5 % extra, inside the tolerance
    assert st["bytes_sent"] / res.world.time() == pytest.approx(down, rel=0.05)


# --- the same seed replays to the bit -------------------------------------------------

def test_same_seed_gives_a_bit_identical_record():
    a = run_mission(mission(), spread_script(), seed=3, agents="host", duration_s=12.0)
    b = run_mission(mission(), spread_script(), seed=3, agents="host", duration_s=12.0)
    c = run_mission(mission(), spread_script(), seed=4, agents="host", duration_s=12.0)
    assert a.digest == b.digest
    assert a.record.entries == b.record.entries
    assert c.digest != a.digest


def test_record_round_trips_through_mcap(tmp_path):
    from hil_tests.record import read_mcap

    res = run_mission(mission(), spread_script(), seed=3, agents="host", duration_s=4.0,
                      out=tmp_path / "run.mcap")
    assert read_mcap(tmp_path / "run.mcap") == res.record.entries
    topics = {t for t, _, _ in res.record.entries}
    assert {"/truth/pose", "/mocap/frame", "/boat/motors", "/uart", "/station/rx", "/station/tx"} <= topics


# --- failsafes: mocap dropout stops, heartbeat loss holds, e-stop latches ----------------

FAULT_SCRIPT = {
    "faults": [
        {"at_s": 40.0, "until_s": 42.0, "kind": "mocap_dropout", "body": 1},
        {"at_s": 50.5, "until_s": 56.5, "kind": "heartbeat_off"},
    ],
    "commands": spread_script()["commands"] + [
        {"at_s": 62.0, "send": "estop", "boat": "boat3"},
        {"at_s": 64.0, "send": "go", "boat": "boat3", "task": "t3"},
        {"at_s": 67.0, "send": "resume", "boat": "boat3"},
        {"at_s": 70.0, "send": "go", "boat": "boat3", "task": "t3"},
    ],
}


def faults(kind):
    key = ("faults", kind)
    if key not in _runs:
        _runs[key] = run_mission(mission(), FAULT_SCRIPT, seed=13, agents=kind, duration_s=FAULTS_S,
                                 truth_every=5)
    return _runs[key]


def statuses(res, boat_id, t0, t1):
    return [(t / 1e6, m) for t, m in res.record.topic("/station/rx")
            if m["boat"] == boat_id and m["message"] == "FLOTILLA_BOAT_STATUS" and t0 <= t / 1e6 <= t1]


def running_between(res, boat_id, t0, t1):
    return any(t0 <= t / 1e6 <= t1 and any(v is not None and abs(v - 1500.0) > 1e-6
                                           for v in (m["left_us"], m["right_us"]))
               for t, m in res.record.topic("/boat/motors") if m["boat"] == boat_id)


@pytest.mark.parametrize("kind", KINDS)
def test_mocap_dropout_stops_that_boat_and_it_resumes(kind):
    res = faults(kind)
    # within the pose timeout (1 s) plus a control tick and the UART, motors off, until the poses return
    assert A.motors_off_between(res.record, 1, 41.2, 42.0), f"{kind}: boat1 still driving in the dropout"
    assert running_between(res, 1, 42.0, 49.0), f"{kind}: boat1 did not resume after the dropout"
    assert running_between(res, 2, 40.0, 42.0), f"{kind}: boat2 stopped though its body was tracked"
    fs = [m["failsafe"] for _, m in statuses(res, 1, 41.2, 42.2)]
    assert fs and all(f & 1 for f in fs), f"{kind}: boat1 did not report pose lost ({fs})"


@pytest.mark.parametrize("kind", KINDS)
def test_heartbeat_loss_holds_every_boat_and_it_resumes(kind):
    res = faults(kind)
    for b in res.world.boats:
        if b.name == "boat3":
            continue
        # the last heartbeat goes out at 50 s; GCS timeout 3 s: off from 53 s (+ a loop pass,
        # the UART and the radio) until the first heartbeat after the fault, at 57 s
        assert running_between(res, b.system_id, 45.0, 52.9), f"{kind} {b.name} held too early"
        assert A.motors_off_between(res.record, b.system_id, 53.2, 56.9), f"{kind} {b.name} kept driving"
        assert running_between(res, b.system_id, 57.0, 61.5), f"{kind} {b.name} did not resume"
        fs = [m["failsafe"] for _, m in statuses(res, b.system_id, 53.3, 56.9)]
        assert fs and all(f & 2 for f in fs), f"{kind} {b.name}: no gcs_lost report ({fs})"


@pytest.mark.parametrize("kind", KINDS)
def test_estop_latches_until_resume(kind):
    res = faults(kind)
    assert A.motors_off_between(res.record, 3, 62.2, 70.0), f"{kind}: boat3 moved while e-stopped"
    acks = [(t / 1e6, m) for t, m in res.record.topic("/station/rx")
            if m["boat"] == 3 and m["message"] == "COMMAND_ACK" and t / 1e6 > 62.0]
    results = [m["result"] for _, m in acks]
    assert results[:4] == [0, 2, 0, 0], f"{kind}: ACK results {results} (estop, go denied, resume, go)"
    states = [m["state"] for _, m in statuses(res, 3, 63.0, 66.5)]
    assert states and all(s == 4 for s in states), f"{kind}: states while latched {states}"
    assert running_between(res, 3, 70.0, 80.0), f"{kind}: boat3 did not drive after resume + go"


# --- misconfiguration gives a clear error, not a hang -------------------------------------

def with_simulation(tmp_path, text):
    p = tmp_path / "mission.yaml"
    p.write_text(open(MISSION).read() + "simulation:\n" + text)
    return load_mission(p)


@pytest.mark.parametrize("section, words", [
    ("  boats:\n    boat2:\n      radio: {address: \"0013A20040A1B2FF\"}\n",
     ["boat2: heard from XBee 0013A20040A1B2FF but the mission says 0013A20040A1B2C2"]),
    ("  boats:\n    boat2:\n      radio: {api_mode: 0}\n",
     ["boat2: no telemetry from system 2"]),
    ("  boats:\n    boat4:\n      radio: {my16: 0x1234}\n",
     ["boat4: no telemetry from system 4", "16-bit source addresses: set MY=FFFE"]),
    ("  station_radio: {api_mode: 0}\n",
     ["station radio: no answer to AT command SH", "AP=0 transparent mode"]),
    ("  boats:\n    boat3:\n      mocap: undefined\n",
     ["boat3: rigid body 3 not seen by the motion capture"]),
])
def test_misconfigured_fleet_is_a_one_line_error(tmp_path, section, words):
    m = with_simulation(tmp_path, section)
    with pytest.raises(HilReadinessError) as err:
        run_mission(m, spread_script(), seed=1, agents="host", duration_s=30.0, ready_timeout_s=5.0)
    text = str(err.value)
    assert "\n" not in text
    for w in words:
        assert w in text, text
    # only the misconfigured part is named
    others = {"boat1", "boat2", "boat3", "boat4"} - {w.split(":")[0] for w in words}
    assert not any(f"{o}:" in text for o in others), text


def test_correct_fleet_passes_readiness():
    res = run_mission(mission(), None, seed=1, agents="host", duration_s=6.0, ready_timeout_s=5.0)
    assert res.world.station.ready


@pytest.mark.parametrize("kind", ("host", "micropython"))
def test_record_follows_each_boats_own_state(kind):
    """/boat/state holds every change a runtime reports: each boat boots IDLE,
    goes GO on its command and CIRCLE on its circle, in that order."""
    res = spread(kind)
    for b in res.world.boats:
        states = [m["state"] for t, m in res.record.topic("/boat/state") if m["boat"] == b.system_id]
        firsts = [s for k, s in enumerate(states) if s in (0, 1, 2) and s not in states[:k]]
        assert firsts[:3] == [0, 1, 2], f"{kind} {b.name}: states {states[:12]}"
