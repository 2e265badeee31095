"""Every malformed mission gives exit 2 and one stderr line ``FILE:LINE: field: problem``.

Each case mutates a shipped, valid mission (text replacement in tmp_path) and
names the line by a marker string found in the *mutated* text, so the expected
line number follows the file rather than being typed in.
"""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from ground_station.cli import main

MISSIONS = Path(__file__).resolve().parents[1] / "config" / "missions"
TANK = "tank_experiment.yaml"
EX1 = "paper_example1.yaml"
T16 = "paper_table1_n16.yaml"


def case(base, edits, mark, field, problem, id):
    """``edits``: [(old, new)] each replacing exactly one occurrence; ``mark``:
    text on the expected line of the mutated file (must be unique there)."""
    return pytest.param(base, edits, mark, field, problem, id=id)


ROOT = "name: tank_experiment"
CASES = [
    # --- YAML syntax, duplicate keys, document shape
    case(TANK, [("name: tank_experiment", "name: tank: experiment")], "name: tank: experiment",
         "yaml", "mapping values are not allowed", "yaml-syntax-colon"),
    case(TANK, [("  - [t2, t3]", "\t- [t2, t3]")], "\t- [t2, t3]",
         "yaml", "found character '\\t' that cannot start any token", "yaml-syntax-tab"),
    case(TANK, [("beta: 0.005", "beta: 0.005\nbeta: 0.001")], "beta: 0.001",
         "beta", "duplicate key (first given on line", "duplicate-key"),
    case(TANK, [("rate_hz: 120", "rate_hz: 120\n  rate_hz: 100")], "rate_hz: 100",
         "mocap.rate_hz", "duplicate key", "duplicate-key-nested"),
    # --- unknown keys (with a suggestion) and missing required keys
    case(TANK, [("circle_radius_m: 0.25", "circle_radius: 0.25")], "circle_radius: 0.25",
         "circle_radius", "unknown key 'circle_radius' (did you mean 'circle_radius_m'?)", "unknown-key"),
    case(TANK, [("  rate_hz: 120", "  rate: 120")], "  rate: 120",
         "mocap.rate", "unknown key 'rate' (did you mean 'rate_hz'?)", "unknown-key-mocap"),
    case(TANK, [("{name: t3, position_m", "{name: t3, positon_m")], "positon_m",
         "tasks[2].positon_m", "did you mean 'position_m'?", "unknown-key-task"),
    case(TANK, [("site: mcoste_tank\n", "")], ROOT, "site", "missing (required)", "missing-key"),
    # --- wrong types
    case(TANK, [("duration_s: 240", 'duration_s: "240"')], 'duration_s: "240"',
         "duration_s", "must be a number s, got the text '240'", "type-str-for-number"),
    case(TANK, [("duration_s: 240", "duration_s: true")], "duration_s: true",
         "duration_s", "got a boolean", "type-bool-for-number"),
    case(TANK, [("position_m: [3.5, 0.75]", "position_m: [3.5, abc]")], "[3.5, abc]",
         "tasks[1].position_m[1]", "must be a number m", "type-position"),
    case(TANK, [("position_m: [3.5, 0.75]", "position_m: [3.5, 0.75, 0.0]")], "[3.5, 0.75, 0.0]",
         "tasks[1].position_m", "must have 2 entries, got 3", "position-length"),
    case(TANK, [("system_id: 2,", "system_id: 2.0,")], "system_id: 2.0",
         "team.boats[1].system_id", "must be a MAVLink system id", "type-float-sysid"),
    case(TANK, [("  signing: true", "  signing: 1")], "signing: 1",
         "radio.signing", "must be true or false", "type-int-for-bool"),
    case(TANK, [("  - {name: t1, position_m: [1.0, 0.75]}", "  - t1")], "  - t1",
         "tasks[0]", "must be a task {name: ..., position_m: [x, y]}, got the text 't1'", "type-task"),
    case(TANK, [("team:", "team:\n  N: four")], "N: four", "team.N", "must be a whole number of robots (>= 1), "
         "got the text 'four'", "type-team-n"),
    case(TANK, [("name: tank_experiment", "name: Tank Experiment")], "name: Tank Experiment",
         "name", "must be an identifier", "name-pattern"),
    # --- tasks and positions
    case(TANK, [("{name: t3,", "{name: t2,")], "{name: t2, position_m: [3.5, 2.25]",
         "tasks[2].name", "duplicate task name 't2'", "duplicate-task"),
    case(TANK, [("[3.5, 2.25]", "[3.5, .inf]")], ".inf", "tasks[2].position_m[1]", "finite", "position-inf"),
    case(TANK, [("[3.5, 2.25]", "[.nan, 2.25]")], ".nan", "tasks[2].position_m[0]", "finite", "position-nan"),
    case(TANK, [("[3.5, 0.75]", "[1.3, 0.75]")], "[1.3, 0.75]",
         "tasks[1].position_m", "circles of radius 0.25 m overlap", "circles-overlap"),
    # --- graph
    case(TANK, [("- [t3, t4]", "- [t3, t5]")], "[t3, t5]", "graph[2][1]", "unknown task 't5'", "edge-unknown-task"),
    case(TANK, [("- [t3, t4]", "- [t3, t3]")], "[t3, t3]", "graph[2]", "self-loop", "self-loop"),
    case(TANK, [("- [t3, t4]", "- [t2, t1]")], "[t2, t1]", "graph[2]", "duplicate edge t1-t2", "duplicate-edge"),
    case(TANK, [("  - [t2, t3]\n", ""), ("  - [t4, t1]\n", "")], "graph:",
         "graph", "graph is not connected: t3 cannot be reached from t1", "disconnected"),
    # --- team and boats
    case(TANK, [("team:", "team:\n  N: 5")], "N: 5", "team.N", "N is 5 but 4 boats are listed", "n-vs-boats"),
    case(TANK, [("{name: boat3,", "{name: boat1,")], "{name: boat1, system_id: 3",
         "team.boats[2].name", "duplicate name boat1", "boat-dup-name"),
    case(TANK, [("system_id: 3,", "system_id: 2,")], "system_id: 2, xbee_address: \"0013A20040A1B2C3\"",
         "team.boats[2].system_id", "duplicate system_id 2", "boat-dup-sysid"),
    case(TANK, [("0013A20040A1B2C4", "0013a20040a1b2c1")], "0013a20040a1b2c1",
         "team.boats[3].xbee_address", "duplicate xbee_address", "boat-dup-address"),
    case(TANK, [("rigid_body_id: 4}", "rigid_body_id: 2}")], "boat4",
         "team.boats[3].rigid_body_id", "duplicate rigid_body_id 2", "boat-dup-rigid-body"),
    case(TANK, [("system_id: 4,", "system_id: 255,")], "system_id: 255",
         "team.boats[3].system_id", "must be in 1..254, got 255", "sysid-range-high"),
    case(TANK, [("system_id: 1,", "system_id: 0,")], "system_id: 0",
         "team.boats[0].system_id", "must be in 1..254, got 0", "sysid-range-low"),
    case(TANK, [('"0013A20040A1B2C2"', '"0013A20040A1B2"')], '"0013A20040A1B2"',
         "team.boats[1].xbee_address", "16 hex digits", "xbee-short"),
    case(TANK, [('"0013A20040A1B2C2"', '"0013A20040A1B2CG"')], "B2CG",
         "team.boats[1].xbee_address", "16 hex digits", "xbee-not-hex"),
    case(TANK, [('"0013A20040A1B2C2"', "0013200040100202")], "0013200040100202",
         "team.boats[1].xbee_address", "must be quoted", "xbee-unquoted-number"),
    # --- allocations
    case(TANK, [("initial: [4, 0, 0, 0]", "initial: [4, 1, 0, 0]")], "initial: [4, 1, 0, 0]",
         "initial", "counts sum to 5, but N is 4", "initial-sum"),
    case(TANK, [("target: [1, 1, 1, 1]", "target: {t1: 2, t2: 1}")], "target: {t1: 2, t2: 1}",
         "target", "counts sum to 3, but N is 4", "target-sum-mapping"),
    case(TANK, [("initial: [4, 0, 0, 0]", "initial: [5, -1, 0, 0]")], "[5, -1, 0, 0]",
         "initial[1]", "must be >= 0, got -1", "count-negative"),
    case(TANK, [("initial: [4, 0, 0, 0]", "initial: [3.5, 0.5, 0, 0]")], "[3.5, 0.5, 0, 0]",
         "initial[0]", "must be a whole number of robots", "count-non-integer"),
    case(TANK, [("initial: [4, 0, 0, 0]", "initial: [4, 0, 0]")], "initial: [4, 0, 0]",
         "initial", "must have 4 entries, got 3", "count-length"),
    case(TANK, [("initial: [4, 0, 0, 0]", "initial: {t1: 4, t9: 0}")], "t9: 0",
         "initial.t9", "unknown task 't9'", "count-unknown-task"),
    case(T16, [("initial: {fractions: [0.25, 0.25, 0, 0.5]}", "initial: {fractions: [0.25, 0.25, 0, 0.4]}")],
         "0.4]}", "initial.fractions", "fractions sum to 0.9, not 1", "fractions-sum"),
    case(T16, [("target: {fractions: [0.5, 0.5, 0, 0]}", "target: {fractions: [0.5, 0.5, 0], N: 3}")],
         "target: {fractions", "target.N", "cannot mix fractions", "fractions-mixed"),
    # --- gains
    case(TANK, [('"t3->t4": 0.01', '"t3->t4": -0.01')], '"t3->t4": -0.01',
         'gains.explicit."t3->t4"', "must be >= 0 1/s, got -0.01", "gain-negative"),
    case(TANK, [('"t3->t4": 0.01', '"t3->t4": 0.01\n    "t1->t3": 0.01')], '"t1->t3"',
         'gains.explicit."t1->t3"', "t1-t3 is not an edge of graph", "gain-non-edge"),
    case(TANK, [('"t3->t4": 0.01', '"t3->t4": 0.01\n    "t1->t5": 0.01')], '"t1->t5"',
         'gains.explicit."t1->t5"', "unknown task 't5'", "gain-unknown-task"),
    case(TANK, [('"t3->t4": 0.01', '"t3->t4": 0.01\n    "t3 -> t4": 0.02')], '"t3 -> t4"',
         'gains.explicit."t3 -> t4"', "t3->t4 is given twice", "gain-duplicate-direction"),
    case(TANK, [('"t3->t4": 0.01', '"t3=>t4": 0.01')], '"t3=>t4"',
         'gains.explicit."t3=>t4"', 'must be written "src->dst"', "gain-bad-key"),
    case(TANK, [('    "t4->t1": 0.01\n', "")], "  explicit:",
         'gains.explicit."t4->t1"', "missing: every edge needs a rate in both directions", "gain-missing-direction"),
    case(TANK, [("gains:", "gains:\n  design: {min_outflow: 1.5}")], "gains:",
         "gains", "exactly one of explicit or design", "gains-both"),
    case(TANK, [("target: [1, 1, 1, 1]", "target: [4, 0, 0, 0]")], "target: [4, 0, 0, 0]",
         "target", "the gains cannot hold this target: their stationary mean is [1.00, 1.00, 1.00, 1.00]",
         "target-not-held-mean"),
    case(TANK, [('"t1->t2": 0.01', '"t1->t2": 0'), ('"t1->t4": 0.01', '"t1->t4": 0')], "target: [1, 1, 1, 1]",
         "target", "t2 should hold 1 robots but the gains drain it (robots end up only at t1)",
         "target-not-held-drained"),
    case(EX1, [('"t2->t1": 2.1', '"t2->t1": 1.0')], "target: [13, 9, 6, 2]",
         "target", "the gains cannot hold this target", "target-not-held-example1"),
    case(EX1, [("target_tolerance: 1.0", "target_tolerance: 0.3")], "target: [13, 9, 6, 2]",
         "target", "t1 is 0.59 from its target 13 (target_tolerance 0.3 robots)", "target-tolerance-tight"),
    case(T16, [("design: {min_outflow: 1.5}", "design: {min_outflow: -1.5}")], "min_outflow: -1.5",
         "gains.design.min_outflow", "must be > 0 1/s", "design-negative-floor"),
    case(T16, [("design: {min_outflow: 1.5}", "design: {min_outflow: 1.5, max_rates: {}}")], "max_rates",
         "gains.design.max_rates", "did you mean 'max_rate'?", "design-unknown-key"),
    case(T16, [("design: {min_outflow: 1.5}", 'design: {min_outflow: 1.5, max_rate: {"t1->t3": 1}}')],
         "max_rate", 'gains.design.max_rate."t1->t3"', "not an edge", "design-max-rate-non-edge"),
    case(T16, [("design: {min_outflow: 1.5}",
                'design: {min_outflow: 1.5, max_rate: {"t1->t2": 0.1, "t1->t4": 0.1}}')],
         "max_rate", "gains.design", "cannot design gains: task t1", "design-infeasible"),
    # --- beta
    case(TANK, [("beta: 0.005", "beta: -0.005")], "beta: -0.005", "beta", "must be >= 0", "beta-negative"),
    case(TANK, [("beta: 0.005", "beta: atuo")], "beta: atuo", "beta", "(did you mean 'auto'?)", "beta-bad-word"),
    case(TANK, [("beta: 0.005", "beta: {per_task: {t1: 0.1}, per_edge: {}}")], "beta: {per_task",
         "beta", "exactly one of per_task or per_edge", "beta-both-forms"),
    case(EX1, [("t4: 0.052}", "t5: 0.052}")], "t5: 0.052", "beta.per_task.t5", "unknown task 't5'",
         "beta-per-task-unknown"),
    case(EX1, [(", t4: 0.052}", "}")], "  per_task:", "beta.per_task.t4",
         "missing: per_task needs a beta for every task", "beta-per-task-missing"),
    case(EX1, [("t2: 0.20,", "t2: -0.20,")], "t2: -0.20", "beta.per_task.t2", "must be >= 0", "beta-per-task-negative"),
    case(TANK, [("beta: 0.005", 'beta: {per_edge: {"t1-t3": 0.1}}')], "per_edge",
         'beta.per_edge."t1-t3"', "t1-t3 is not an edge of graph", "beta-per-edge-non-edge"),
    case(TANK, [("beta: 0.005", 'beta: {per_edge: {"t1-t2": 0.1, "t2-t1": 0.2}}')], "per_edge",
         'beta.per_edge."t2-t1"', "edge t1-t2 is given twice", "beta-per-edge-duplicate"),
    # --- mocap, radio, bus sections
    case(TANK, [("command_port: 1510", "command_port: 0")], "command_port: 0",
         "mocap.command_port", "must be in 1..65535, got 0", "port-zero"),
    case(TANK, [("data_port: 1511", "data_port: 70000")], "data_port: 70000",
         "mocap.data_port", "must be in 1..65535, got 70000", "port-high"),
    case(TANK, [("data_port: 1511", "data_port: 1510")], "data_port: 1510",
         "mocap.data_port", "must differ", "ports-equal"),
    case(TANK, [("transport: multicast", "transport: broadcast")], "transport: broadcast",
         "mocap.transport", "must be one of multicast, unicast", "transport"),
    case(TANK, [("multicast_group: 239.255.42.99", "multicast_group: 192.168.1.5")], "192.168.1.5",
         "mocap.multicast_group", "IPv4 multicast address", "multicast-group"),
    case(TANK, [("  rate_hz: 120", "  rate_hz: 0")], "rate_hz: 0", "mocap.rate_hz", "must be > 0 Hz", "rate-zero"),
    case(TANK, [("up_axis: y", "up_axis: x")], "up_axis: x", "mocap.up_axis", "must be one of y, z", "up-axis"),
    case(TANK, [("pose_timeout_s: 1.0", "pose_timeout_s: -1")], "pose_timeout_s: -1",
         "mocap.pose_timeout_s", "must be > 0 s", "pose-timeout"),
    case(TANK, [("baud: 57600", "baud: 56000")], "baud: 56000", "radio.baud", "XBee baud rate", "baud"),
    case(TANK, [(ROOT, ROOT + "\ndaemon: {policy: arrival}")], "daemon:", "daemon.policy",
         "did you mean 'arrivals'?", "daemon-policy"),
    case(TANK, [(ROOT, ROOT + "\ndaemon:\n  pose_stale_s: 2\n  pose_lost_s: 1")], "pose_stale_s: 2",
         "daemon.pose_stale_s", "must not exceed pose_lost_s", "daemon-stale-over-lost"),
    case(TANK, [(ROOT, ROOT + "\ndaemon: {capture_margin_m: 0}")], "daemon:", "daemon.capture_margin_m",
         "must be > 0 m", "daemon-margin"),
    case(TANK, [(ROOT, ROOT + "\ndaemon: {transit: true}")], "daemon:", "daemon.transit",
         "did you mean 'transit_aware'?", "daemon-unknown-key"),
    case(TANK, [("api_mode: 2", "api_mode: 3")], "api_mode: 3", "radio.api_mode", "must be 1 or 2", "api-mode"),
    case(TANK, [("module: xbee-802.15.4", "module: xbee-802.15")], "module: xbee-802.15\n",
         "radio.module", "did you mean 'xbee-802.15.4'?", "radio-module"),
    case(TANK, [("heartbeat_hz: 1", "heartbeat_hz: -1")], "heartbeat_hz: -1",
         "radio.heartbeat_hz", "must be > 0 Hz", "heartbeat"),
    case(TANK, [("  signing: true", "  signing: true\nbus: {mode: mesh}")], "bus: {mode: mesh}",
         "bus.mode", "'mesh' is not one of peer, client", "bus-mode"),
    case(TANK, [("  signing: true", '  signing: true\nbus: {listen: "tcp/127.0.0.1:7447"}')], "bus: {listen",
         "bus.listen", "must be a list of endpoints", "bus-listen-type"),
    case(TANK, [("  signing: true", '  signing: true\nbus:\n  listen:\n    - "tcp/127.0.0.1:7447"\n    - "tls/x:1"')],
         '"tls/x:1"', "bus.listen[1]", "protocol 'tls' not supported", "bus-endpoint-protocol"),
    # --- more shapes
    case(TANK, [("- [t3, t4]", "- [t3, t4, t1]")], "[t3, t4, t1]", "graph[2]", "must have 2 entries, got 3",
         "edge-not-pair"),
    case(TANK, [("- [t3, t4]", "- t3-t4")], "- t3-t4", "graph[2]", "must be an edge [task, task]", "edge-text"),
    case(TANK, [("initial: [4, 0, 0, 0]", "initial: {1: 4}")], "initial: {1: 4}",
         'initial."1"', "key '1' must be a string (quote it)", "key-not-string"),
    case(T16, [("design: {min_outflow: 1.5}", "explicit: [0.01]")], "explicit: [0.01]",
         "gains.explicit", 'must be a mapping of "src->dst": rate (1/s), got a list', "explicit-not-mapping"),
    case(EX1, [("per_task: {t1: 0.05, t2: 0.20, t3: 0.11, t4: 0.052}", "per_task: [0.05, 0.2, 0.11, 0.052]")],
         "per_task: [", "beta.per_task", "must be a mapping {task: beta}, got a list", "per-task-not-mapping"),
    case(EX1, [("team: {N: 30}", "team: {}")], "team: {}", "team", "needs N (number of robots) or boats",
         "team-empty"),
    case(EX1, [("team: {N: 30}", "team: {N: 0}")], "team: {N: 0}", "team.N", "must be in 1..1000000, got 0", "team-zero"),
    case(EX1, [("target_tolerance: 1.0", "target_tolerance: -1")], "target_tolerance: -1",
         "target_tolerance", "must be >= 0 robots", "tolerance-negative"),
    # --- top-level numbers
    case(TANK, [("duration_s: 240", "duration_s: 0")], "duration_s: 0", "duration_s", "must be > 0 s", "duration-zero"),
    case(TANK, [("circle_radius_m: 0.25", "circle_radius_m: -0.25")], "circle_radius_m: -0.25",
         "circle_radius_m", "must be > 0 m", "radius-negative"),
    case(TANK, [("  - {name: t2, position_m: [3.5, 0.75]}\n", ""),
                ("  - {name: t3, position_m: [3.5, 2.25]}\n", ""),
                ("  - {name: t4, position_m: [1.0, 2.25]}\n", "")], "tasks:", "tasks",
         "must have at least 2 entries, got 1", "one-task"),
    # --- hostile input, by class (issue 11): characters, nesting, size of numbers, YAML 1.1
    case(TANK, [("name: tank_experiment", "name: tank\x00experiment")], "tank\x00experiment", "yaml",
         "unacceptable character #x0000", "nul-character"),
    case(TANK, [("duration_s: 240", "duration_s: 24\x070")], "duration_s: 24", "yaml",
         "unacceptable character #x0007", "control-character"),
    case(TANK, [("circle_radius_m: 0.25", "circle_radius_m: " + "[" * 300 + "]" * 300)],
         "circle_radius_m: [[[", "circle_radius_m" + "[0]" * 32, "nested more than 32 levels deep",
         "nested-300-levels"),
    case(TANK, [("duration_s: 240", "duration_s: " + "9" * 400)], "duration_s: 999", "duration_s",
         "integer of 400 characters is too large", "integer-400-digits"),
    case(EX1, [("team: {N: 30}", "team: {N: 9223372036854775808}")], "team: {N: 9",
         "team.N", "must be in 1..1000000, got 9223372036854775808", "team-above-2-63"),
    case(EX1, [('"t2->t1": 2.1', '"t2->t1": 1e308')], '"t2->t1": 1e308', 'gains.explicit."t2->t1"',
         "must be at most 1e+09 in magnitude", "gain-1e308"),
    case(EX1, [('"t2->t1": 2.1', '"t2->t1": 1e150')], '"t2->t1": 1e150', 'gains.explicit."t2->t1"',
         "must be at most 1e+09 in magnitude", "gain-1e150"),
    case(EX1, [("team: {N: 30}", "team: {N: 030}")], "team: {N: 030}", "team.N",
         "leading zero, which YAML 1.1 reads as octal (24)", "yaml11-octal"),
    case(TANK, [("duration_s: 240", "duration_s: 4:00")], "duration_s: 4:00", "duration_s",
         "base-60", "yaml11-sexagesimal"),
]


def _line_of(text, mark):
    lines = [n for n, line in enumerate(text.splitlines(keepends=True), 1) if mark in line]
    if len(lines) != 1:
        # a marker ending in "\n" is matched against whole lines
        lines = [n for n, line in enumerate(text.splitlines(keepends=True), 1) if mark == line[-len(mark):]]
    assert len(lines) == 1, f"marker {mark!r} is on lines {lines}"
    return lines[0]


def _mutate(tmp_path, base, edits):
    text = (MISSIONS / base).read_text()
    for old, new in edits:
        assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times in {base}"
        text = text.replace(old, new)
    path = tmp_path / f"bad_{base}"
    path.write_text(text)
    return path, text


@pytest.mark.parametrize("base, edits, mark, field, problem", CASES)
def test_bad_mission_one_line_exit_2(tmp_path, capsys, base, edits, mark, field, problem):
    path, text = _mutate(tmp_path, base, edits)
    status = main(["check", str(path)])
    out, err = capsys.readouterr()
    assert status == 2
    assert out == ""
    assert err.endswith("\n") and err.count("\n") == 1, err
    line = _line_of(text, mark)
    prefix = f"{path}:{line}: {field}: "
    assert err.startswith(prefix), f"{err!r} does not start with {prefix!r}"
    assert problem in err[len(prefix):], err


def test_yaml_syntax_line_is_what_yaml_reports(tmp_path, capsys):
    """An unclosed flow list: PyYAML reports the problem where it notices it."""
    import yaml

    path, text = _mutate(tmp_path, TANK, [("target: [1, 1, 1, 1]", "target: [1, 1, 1, 1")])
    with pytest.raises(yaml.MarkedYAMLError) as exc:
        yaml.safe_load(text)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"{path}:{exc.value.problem_mark.line + 1}: yaml: "), err
    assert err.count("\n") == 1


def test_empty_and_missing_files(tmp_path, capsys):
    empty = tmp_path / "empty.yaml"
    empty.write_text("# nothing here\n")
    assert main(["check", str(empty)]) == 2
    assert capsys.readouterr().err == f"{empty}:1: mission: file is empty; expected a mapping of mission keys\n"
    missing = tmp_path / "nope.yaml"
    assert main(["check", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"{missing}:0: file: cannot read: ") and err.count("\n") == 1


def test_top_level_not_a_mapping(tmp_path, capsys):
    path = tmp_path / "list.yaml"
    path.write_text("\n- a\n- b\n")
    assert main(["check", str(path)]) == 2
    assert capsys.readouterr().err.startswith(f"{path}:2: mission: must be a mapping of mission keys")


def test_unsafe_tag_is_refused(tmp_path, capsys):
    path, text = _mutate(tmp_path, TANK, [("duration_s: 240", "duration_s: !!python/object:os.system 240")])
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"{path}:{_line_of(text, 'duration_s:')}: duration_s: "), err


def test_check_stops_at_first_bad_file(tmp_path, capsys):
    bad, _ = _mutate(tmp_path, TANK, [("beta: 0.005", "beta: -1")])
    good = MISSIONS / TANK
    assert main(["check", str(good), str(bad), str(good)]) == 2
    out, err = capsys.readouterr()
    assert out.count(": ok: ") == 1
    assert err.count("\n") == 1 and err.startswith(f"{bad}:")


@pytest.mark.parametrize("edits, field", [
    ([("- [t3, t4]", "- [t3, t5]")], "graph[2][1]"),
    ([("target: [1, 1, 1, 1]", "target: [4, 0, 0, 0]")], "target"),
])
def test_console_script_exit_2_one_line(tmp_path, edits, field):
    """The installed ``flotilla`` script, in its own process."""
    path, _ = _mutate(tmp_path, TANK, edits)
    exe = Path(sys.executable).with_name("flotilla")
    proc = subprocess.run([str(exe), "check", str(path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.count("\n") == 1
    assert re.match(rf"{re.escape(str(path))}:\d+: {re.escape(field)}: \S", proc.stderr), proc.stderr


def test_recursive_and_exploding_aliases(tmp_path, capsys):
    rec = tmp_path / "rec.yaml"
    rec.write_text("name: &a [*a]\n")
    assert main(["check", str(rec)]) == 2
    assert capsys.readouterr().err == f"{rec}:1: name[0]: recursive alias (a value contains itself)\n"
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 7)]
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("\n".join(lines) + "\n")
    assert main(["check", str(bomb)]) == 2
    err = capsys.readouterr().err
    assert re.match(rf"{re.escape(str(bomb))}:\d+: a\d+(\[\d+\])*: more than 100000 values", err), err


def test_yaml_12_exponent_floats_are_numbers(tmp_path, capsys):
    """PyYAML (YAML 1.1) reads ``1e-3`` as text; a mission reads it as the number it is."""
    path, _ = _mutate(tmp_path, TANK, [("beta: 0.005", "beta: 5e-3")])
    assert main(["check", str(path)]) == 0
    assert "scalar: 0.005" in capsys.readouterr().out


@pytest.mark.parametrize("kind", ["fifo", "dev-zero", "directory", "50-MB"])
def test_files_that_are_not_missions_are_refused_at_once(tmp_path, kind):
    """A FIFO would block the read for ever and /dev/zero fill memory: refused by stat, in
    bounded time (a subprocess with a timeout, so a regression fails instead of hanging)."""
    import os

    if kind == "fifo":
        path = tmp_path / "pipe.yaml"
        os.mkfifo(path)
        want = "is a FIFO"
    elif kind == "dev-zero":
        path, want = Path("/dev/zero"), "is a device"
    elif kind == "directory":
        path, want = tmp_path, "is a directory"
    else:
        path = tmp_path / "big.yaml"
        with open(path, "wb") as fh:
            fh.write((MISSIONS / TANK).read_bytes())
            fh.truncate(50 * 1024 * 1024)       # sparse: 50 MB without writing them
        want = "a mission file is at most 1048576 bytes"
    proc = subprocess.run([sys.executable, "-m", "ground_station.cli", "check", str(path)],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith(f"{path}:0: file: ")
    assert want in proc.stderr
