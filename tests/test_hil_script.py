"""The lockstep harness's own pieces: simulated clock, fault scripts, record, simulation section."""

import math

import pytest

from ground_station.errors import MissionError
from ground_station.mission.loader import load_mission
from hil_tests.clock import SimClock
from hil_tests.faults import FaultScriptError, load_faults, parse_faults
from hil_tests.record import Record, read_mcap

TANK = "config/missions/tank_experiment.yaml"


def test_clock_counts_whole_microseconds():
    c = SimClock()
    for _ in range(100_000):
        c.advance(10_000)
    assert c.now_us == 1_000_000_000          # no float drift after 10^5 steps
    assert c.monotonic() == 1000.0
    with pytest.raises(ValueError):
        c.advance(0)
    with pytest.raises(ValueError):
        c.advance(1.5)


def test_faults_sorted_and_windows():
    fs = parse_faults({"faults": [
        {"at_s": 5, "until_s": 7, "kind": "link_down", "node": "boat2"},
        {"at_s": 1, "kind": "rate", "rate_hz": 60},
        {"at_s": 1, "until_s": 2, "kind": "mocap_dropout", "body": "all"},
    ]}, nodes=("station", "boat2"))
    assert [f.kind for f in fs] == ["rate", "mocap_dropout", "link_down"]   # by time, then file order
    link = fs[2]
    assert link.subsystem == "air" and not link.active(4.99) and link.active(5) and not link.active(7)
    assert fs[0].active(1e9)                   # a single event stays in force


@pytest.mark.parametrize("entry, message", [
    ({"at_s": 1, "kind": "mocap_dropot"}, "faults[0].kind: unknown kind 'mocap_dropot' (did you mean 'mocap_dropout'?)"),
    ({"kind": "rate", "rate_hz": 60}, "faults[0].at_s: missing"),
    ({"at_s": 1, "kind": "link_down", "node": "boat2"}, "faults[0].until_s: missing"),
    ({"at_s": 3, "until_s": 2, "kind": "link_down", "node": "boat2"}, "must be after at_s 3"),
    ({"at_s": 1, "until_s": 2, "kind": "rate", "rate_hz": 60}, "single event, it takes no until_s"),
    ({"at_s": 1, "until_s": 2, "kind": "loss", "node": "boat2", "p": 1.5}, "faults[0].p: 1.5 outside 0.0..1.0"),
    ({"at_s": 1, "until_s": 2, "kind": "loss", "node": "boat9", "p": 0.1}, "'boat9' is not a radio node"),
    ({"at_s": 1, "until_s": 2, "kind": "lost_body", "body": 7}, "7 is not a rigid body of the mission"),
    ({"at_s": float("nan"), "kind": "rate", "rate_hz": 60}, "at_s: must be a finite number"),
    ({"at_s": 1, "until_s": 2, "kind": "lost_body", "body": 1, "colour": 3}, "lost_body takes no 'colour'"),
    ({"at_s": 1, "until_s": 2, "kind": "uart_corrupt", "node": "station", "p": -0.1}, "faults[0].p: -0.1 outside"),
    ({"at_s": 1, "kind": "uart_corrupt", "node": "station", "p": 0.1}, "faults[0].until_s: missing"),
])
def test_bad_fault_entries_are_one_line(entry, message):
    with pytest.raises(FaultScriptError) as err:
        parse_faults({"faults": [entry]}, where="f.yaml", bodies=(1, 2), nodes=("station", "boat2"))
    text = str(err.value)
    assert text.startswith("f.yaml: faults[0]") and message in text and "\n" not in text


def test_fault_file_errors(tmp_path):
    p = tmp_path / "f.yaml"
    p.write_text("faults: [ {at_s: 1\n")
    with pytest.raises(FaultScriptError, match=r"f.yaml:\d+: not valid YAML"):
        load_faults(p)
    with pytest.raises(FaultScriptError, match="not a regular file"):
        load_faults(tmp_path)
    p.write_text("faults:\n  - {at_s: 2, until_s: 4, kind: heartbeat_off}\n")
    (f,) = load_faults(p)
    assert (f.kind, f.subsystem, f.at_s, f.until_s) == ("heartbeat_off", "station", 2.0, 4.0)


def test_record_digest_is_canonical_and_sensitive():
    a, b, c = Record(), Record(), Record()
    for r in (a, b):
        r.add("/x", 10, y=1.0, x=b"\x01\x02", z=float("nan"))
    c.add("/x", 10, y=1.0000000001, x=b"\x01\x02", z=float("nan"))
    assert a.digest() == b.digest() != c.digest()
    assert a.entries[0][2] == {"y": 1.0, "x": "0102", "z": None}


def test_record_mcap_round_trip(tmp_path):
    r = Record()
    r.add("/mocap/pose", 8_333, boat=1, x_m=1.5, y_m=0.25, yaw_rad=-3.1, valid=True)
    r.add("/boat/motors", 10_000, boat=1, left_us=1600.0, right_us=float("nan"))
    back = read_mcap(r.write_mcap(tmp_path / "run.mcap", metadata={"seed": 3}))
    assert back == r.entries


def test_simulation_section_defaults_and_errors(tmp_path):
    m = load_mission(TANK)
    assert m.simulation["site_size_m"] == (4.5, 3.0) and m.simulation["agents"] == "host"
    text = open(TANK).read()
    cases = [
        ("simulation:\n  agents: firmwar\n", "simulation.agents: must be one of host, cpython, micropython, wasm, firmware"),
        ("simulation:\n  boats:\n    boat9: {agents: host}\n", "'boat9' is not a boat of team.boats"),
        ("simulation:\n  hull: {mass_kg: -1}\n", "simulation.hull.mass_kg: mass_kg = -1.0 (must be > 0)"),
        ("simulation:\n  hull: {x_u: 0.5}\n", "simulation.hull.x_u: x_u = 0.5 (Fossen's sign: must be <= 0)"),
        ("simulation:\n  step_ms: 0\n", "simulation.step_ms"),
        ("simulation:\n  current: {uniform: [0.1, 0], flow_tank: {speed_mps: 0.1}}\n", "give one of uniform or flow_tank"),
        ("simulation:\n  disturbance: {sigma: [1, 2], tau_s: 1}\n", "simulation.disturbance.sigma: must have 3 entries"),
        ("simulation:\n  boats:\n    boat2: {radio: {address: \"12\"}}\n", "16 hex digits"),
    ]
    for extra, message in cases:
        p = tmp_path / "m.yaml"
        p.write_text(text + extra)
        with pytest.raises(MissionError) as err:
            load_mission(p)
        line = str(err.value)
        assert line.startswith(str(p) + ":") and message in line, line
    p.write_text(text + "simulation:\n  boats:\n    boat2:\n      agents: firmware\n"
                 "      radio: {api_mode: 0, my16: 0x1234}\n  site_size_m: [9, 6]\n")
    sim = load_mission(p).simulation
    assert sim["boats"]["boat2"] == {"agents": "firmware", "radio": {"api_mode": 0, "my16": 0x1234}}
    assert sim["site_size_m"] == (9.0, 6.0) and math.isfinite(sim["site_size_m"][0])


def test_commands_sorted_and_checked():
    from hil_tests.faults import parse_commands

    cmds = parse_commands({"commands": [
        {"at_s": 5, "send": "estop", "boat": "boat2"},
        {"at_s": 1, "send": "go", "boat": "boat1", "task": "t2", "clockwise": True},
    ]}, boats=("boat1", "boat2"), tasks=("t1", "t2"))
    assert [c["send"] for c in cmds] == ["go", "estop"]
    assert cmds[0] == {"at_s": 1.0, "send": "go", "boat": "boat1", "task": "t2", "clockwise": True}
    for entry, message in [
        ({"at_s": 1, "send": "jump"}, "commands[0].send: must be one of go, estop"),
        ({"at_s": 1, "send": "go", "boat": "boat1"}, "commands[0].task: missing"),
        ({"at_s": 1, "send": "go", "task": "t9"}, "'t9' is not a task"),
        ({"at_s": 1, "send": "hold", "boat": "boat7"}, "'boat7' is not a boat"),
        ({"send": "hold"}, "commands[0].at_s: missing"),
        ({"at_s": 1, "send": "hold", "colour": 1}, "commands[0].colour: unknown key"),
    ]:
        with pytest.raises(FaultScriptError) as err:
            parse_commands({"commands": [entry]}, where="s.yaml", boats=("boat1", "boat2"),
                           tasks=("t1", "t2"))
        assert str(err.value).startswith("s.yaml: commands[0]") and message in str(err.value)
