"""Several coordinator radios (docs/daemon.md, "Several radios"; docs/missions.md, "radios").

The mission schema and its one-line errors, the per-radio link budget (the same 30 boats
on one radio are refused), and the daemon in the lockstep HIL with two radios on two
802.15.4 channels: both carry traffic, each radio's relays, commands and .tlog hold only
its own boats, and one radio's port going away silences only that radio's boats while the
other radio's boats keep switching.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from drivers.mavlink import messages as P
from ground_station.cli import main
from ground_station.daemon.tlog import IFLAG_SIGNED, SIGNATURE_LEN, frame_length, read_tlog, tlog_paths
from ground_station.errors import MissionError
from ground_station.mission.loader import load_mission

ROOT = Path(__file__).resolve().parents[1]
TWO = ROOT / "config" / "missions" / "example1_30_two_radios.yaml"
TANK = ROOT / "config" / "missions" / "tank_experiment.yaml"
RADIO0 = set(range(1, 16))          # system ids radio 0 carries in the shipped mission
RADIO1 = set(range(16, 31))


def _write(tmp_path, text, name="m.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _line_of(text, needle, nth=0):
    lines = [i + 1 for i, line in enumerate(text.splitlines()) if needle in line]
    return lines[nth]


# --- the schema ---------------------------------------------------------------------------
def test_the_shipped_mission_has_two_radios_on_two_channels_each_carrying_its_boats():
    m = load_mission(TWO)
    assert [(r["index"], r["port"], r["channel"], r["baud"]) for r in m.radio_list] == \
        [(0, "/dev/ttyUSB0", 12, 57600), (1, "/dev/ttyUSB1", 15, 57600)]
    assert {b.system_id for b in m.boats if b.radio == 0} == RADIO0
    assert {b.system_id for b in m.boats if b.radio == 1} == RADIO1
    assert m.radio["port"] == "/dev/ttyUSB0" and "index" not in m.radio    # radio 0, as before


def test_a_single_radio_section_is_one_radio_carrying_every_boat():
    m = load_mission(TANK)
    assert len(m.radio_list) == 1 and m.radio_list[0]["channel"] == 12
    assert {b.radio for b in m.boats} == {0}


def _mutate(text, old, new, count=1):
    assert old in text, old
    return text.replace(old, new, count)


CASES = [
    # (what, old, new, needle of the offending line, field, problem part)
    ("duplicate channel", "channel: 15", "channel: 12", "channel: 12, address: \"0013A20040000002",
     "radios[1].channel", "channel 12 is also radios[0]'s: each radio needs its own 802.15.4 channel"),
    ("two radios on one port", "/dev/ttyUSB1", "/dev/ttyUSB0", "address: \"0013A20040000002",
     "radios[1].port", "is also radios[0]'s: two radios cannot share one serial port"),
    ("a boat on an unknown radio", "rigid_body_id: 30, radio: 1}", "rigid_body_id: 30, radio: 2}",
     "name: boat30", "team.boats[29].radio", "radio 2 is not in radios (0..1)"),
    ("a boat naming no radio", "rigid_body_id: 30, radio: 1}", "rigid_body_id: 30}",
     "name: boat30", "team.boats[29].radio", "missing: the mission lists 2 radios"),
    ("a channel outside 802.15.4", "channel: 15", "channel: 27", "channel: 27",
     "radios[1].channel", "must be in 11..26"),
    ("radio.port beside a radios list", "radio:                           # shared by both radios\n",
     "radio:                           # shared by both radios\n  port: /dev/ttyUSB0\n",
     "  port: /dev/ttyUSB0", "radio.port", "give each radio its own port in radios[k]"),
    ("the same address twice", "0013A20040000002", "0013A20040000001", "channel: 15",
     "radios[1].address", "is also radios[0]'s: two radios cannot be one module"),
]


@pytest.mark.parametrize("what, old, new, needle, field, problem", CASES, ids=[c[0] for c in CASES])
def test_bad_radios_are_one_line_naming_file_line_and_field(tmp_path, what, old, new, needle,
                                                            field, problem):
    text = _mutate(TWO.read_text(), old, new)
    path = _write(tmp_path, text)
    with pytest.raises(MissionError) as err:
        load_mission(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}:{_line_of(text, needle)}: {field}: "), msg
    assert problem in msg, msg


def test_an_idle_radio_is_an_error_at_its_entry(tmp_path):
    text = re.sub(r"radio: 1\}", "radio: 0}", TWO.read_text())
    path = _write(tmp_path, text)
    with pytest.raises(MissionError) as err:
        load_mission(path)
    assert str(err.value).startswith(f"{path}:{_line_of(text, 'port: /dev/ttyUSB1')}: radios[1]: "
                                     "no boat of team.boats names radio 1"), err.value


def _one_radio_list(text):
    """The same 30 boats on radio 0 only (the radios list keeps one entry)."""
    text = re.sub(r"radio: 1\}", "radio: 0}", text)
    return _mutate(text, '  - {port: /dev/ttyUSB1, channel: 15, address: "0013A20040000002"}\n', "")


def test_the_same_fleet_on_one_radio_is_refused_by_its_link_budget(tmp_path):
    text = _one_radio_list(TWO.read_text())
    path = _write(tmp_path, text)
    with pytest.raises(MissionError) as err:
        load_mission(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}:{_line_of(text, 'port: /dev/ttyUSB0')}: radios[0]: radio 0: "
                          "30 boats at 20 Hz pose need "), msg
    assert "57600 baud uplink (limit 70 %)" in msg and "it carries at most 16 boats" in msg, msg


def test_interleaved_system_ids_are_told_to_be_consecutive(tmp_path):
    """Odd boats on radio 0, even on radio 1: 4 relay messages a cycle each, over budget."""
    text = re.sub(r"system_id: (\d+), (.*?) radio: \d\}",
                  lambda m: f"system_id: {m.group(1)}, {m.group(2)} radio: {int(m.group(1)) % 2}}}",
                  TWO.read_text())
    with pytest.raises(MissionError, match=r"radios\[\d\]: .*4 pose relay messages a cycle: give a "
                                           r"radio's boats consecutive system ids"):
        load_mission(_write(tmp_path, text))


def test_the_one_radio_section_is_flagged_not_refused_and_budgets_print_per_radio(tmp_path, capsys):
    """The old single radio section with the 30 boats loads (backward compatible) and is
    flagged by flotilla check and link-budget; the two-radio mission fits on both."""
    text = re.sub(r", radio: \d\}", "}", TWO.read_text())
    text = _mutate(text, text[text.index("radios:"):text.index("simulation:")], "")
    legacy = _write(tmp_path, text, "legacy.yaml")
    assert len(load_mission(legacy).radio_list) == 1
    assert main(["check", str(legacy)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"radio 0 +/dev/ttyUSB0 channel 12 57600 baud: 30 boats, uplink 1\d\d\.\d %.*"
                     r"DOES NOT FIT \(at most 16 boats\)", out), out
    assert main(["link-budget", str(legacy)]) == 1
    capsys.readouterr()
    assert main(["check", str(TWO)]) == 0
    lines = [l for l in capsys.readouterr().out.splitlines() if l.strip().startswith("radio ")]
    assert len(lines) == 2 and all(l.endswith("fits") and "15 boats" in l for l in lines), lines
    assert main(["link-budget", str(TWO), "--json"]) == 0
    b = json.loads(capsys.readouterr().out)
    assert b["fits"] and [(r["radio"], r["channel"], r["n_boats"]) for r in b["radios"]] == \
        [(0, 12, 15), (1, 15, 15)]
    assert all(r["load"] <= 0.70 for r in b["radios"])
    assert main(["link-budget", str(TWO)]) == 0
    text = capsys.readouterr().out
    assert text.count("== radio ") == 2 and "channel 15 (0x0F)" in text


# --- the daemon on two radios in the lockstep HIL ---------------------------------------------
def test_two_radios_both_carry_their_own_boats_traffic(tmp_path, capsys):
    log = tmp_path / "run.mcap"
    assert main(["run", str(TWO), "--sim", "--duration", "5", "--seed", "3", "--log", str(log),
                 "--json", "--quiet"]) == 0
    s = json.loads(capsys.readouterr().out)
    radios = s["link"]["radios"]
    assert [r["radio"] for r in radios] == [0, 1] and [r["channel"] for r in radios] == [12, 15]
    for r in radios:
        assert r["relays_sent"] > 100 and r["commands"]["acked"] >= 15 and r["commands"]["failed"] == 0
        assert 0.3 < r["load_out"] < 1.0 and r["load_in"] > 0.1, r
    assert sum(s["switches_per_boat"][f"boat{i}"] for i in RADIO0) > 0
    assert sum(s["switches_per_boat"][f"boat{i}"] for i in RADIO1) > 0
    mine = {0: RADIO0, 1: RADIO1}
    for k, path in enumerate(tlog_paths(log, 2)):
        frames = read_tlog(path)                        # pymavlink's own reader
        kinds = {m.get_type() for _, m in frames}
        assert {"FLOTILLA_POSE_RELAY", "HEARTBEAT", "COMMAND_INT", "COMMAND_ACK",
                "FLOTILLA_BOAT_STATUS"} <= kinds, (k, kinds)
        relayed = {e[0] for _, m in frames if m.get_type() == "FLOTILLA_POSE_RELAY"
                   for e in P.pose_relay_entries(m)}
        assert relayed == mine[k], (k, relayed)         # only its own boats' poses, all of them
        targets = {m.target_system for _, m in frames if m.get_type() == "COMMAND_INT"}
        heard = {m.get_srcSystem() for _, m in frames if m.get_type() == "FLOTILLA_BOAT_STATUS"}
        assert targets <= mine[k] and heard == mine[k], (k, targets, heard)
        # its own signing stream: every frame the station signed carries link id k
        assert {f[-SIGNATURE_LEN] for f in _raw_frames(path)
                if f[5] == P.GCS_SYSTEM_ID and f[2] & IFLAG_SIGNED} == {k}
    from ground_station.recorder import read_mcap

    stats = [m for t, _, m in read_mcap(log) if t == "/daemon/link_stats"]
    assert {m["radio"] for m in stats} == {0, 1}
    assert {n for m in stats if m["radio"] == 1 for n in m["no_ack"]} == {f"boat{i}" for i in RADIO1}


def _raw_frames(path):
    """The MAVLink 2 frames of a .tlog as bytes (after each 8-byte timestamp)."""
    data, out, i = Path(path).read_bytes(), [], 0
    while i + 8 < len(data):
        n = frame_length(data[i + 8:])
        out.append(data[i + 8:i + 8 + n])
        i += 8 + n
    return out


class Unplugged:
    """A station serial port pulled out while ``down()``: what the daemon sees of a
    ReconnectingSerial whose device is gone (writes dropped, nothing read; the bytes the
    module put on the line meanwhile are lost with it)."""

    def __init__(self, ser, down):
        self.ser, self.down = ser, down
        self.dropped = 0

    @property
    def in_waiting(self):
        if self.down():
            n = self.ser.in_waiting
            if n:
                self.dropped += len(self.ser.read(n))
            return 0
        return self.ser.in_waiting

    def read(self, n=1):
        return b"" if self.down() else self.ser.read(n)

    def write(self, data):
        if self.down():
            self.dropped += len(data)
            return len(data)
        return self.ser.write(data)


def test_one_radios_port_going_away_silences_only_its_boats(tmp_path):
    from ground_station.daemon.station import DaemonStation
    from hil_tests.world import LockstepWorld

    out_s, back_s = 4.0, 9.0
    mission = load_mission(TWO)
    seq = np.random.SeedSequence([5, 0x0D4E])
    box = {}

    def station(mission, serial, mocap, clock, record, key):
        assert isinstance(serial, list) and len(serial) == 2
        port = Unplugged(serial[1], lambda: out_s <= clock.monotonic() < back_s)
        box["port"] = port
        return DaemonStation(mission, [serial[0], port], mocap, clock, record, key=key,
                             rng=np.random.default_rng(seq), duration_s=12.0)

    world = LockstepWorld(mission, seed=5, station=station)
    d = world.station
    states = {}
    try:
        while not d.done and world.time() < 30.0:
            world.step()
            t = round(world.time(), 2)
            if t in (3.5, 8.5, 12.5):
                states[t] = dict(d.fleet.states)
    finally:
        world.shutdown()
    assert box["port"].dropped > 0 and d.started_s is not None and d.started_s < out_s
    names0 = {f"boat{i}" for i in RADIO0}
    names1 = {f"boat{i}" for i in RADIO1}
    live = ("at_task", "transit")
    assert all(states[3.5][n] in live for n in names0 | names1), states[3.5]
    # 4.5 s into the outage: radio 1's boats silent or lost, radio 0's as they were
    odd = sorted((n, states[8.5][n]) for n in names1 if states[8.5][n] not in ("silent", "lost"))
    assert not odd, odd
    assert all(states[8.5][n] in live for n in names0), sorted((n, states[8.5][n]) for n in names0)
    # back: radio 1's boats heard and counted again
    assert all(states[12.5][n] in live for n in names1), states[12.5]
    sw = [(t / 1e6, m["boat"]) for t, m in world.record.topic("/daemon/switch")]
    assert any(out_s <= t < back_s and b in names0 for t, b in sw)          # radio 0 kept switching
    # no switch for radio 1's boats once they were silent (3 s of no telemetry) until back
    assert not [(t, b) for t, b in sw if out_s + 3.1 <= t < back_s and b in names1]
    assert any(t >= back_s and b in names1 for t, b in sw) or \
        any(t < out_s and b in names1 for t, b in sw)
    # the boats of radio 1 (and only they) went to failsafe: their GCS heartbeat stopped
    fs = {m["boat"] for t, m in world.record.topic("/boat/state")
          if m.get("failsafe") and out_s <= t / 1e6 < back_s + 1.0}
    assert fs == RADIO1, fs


# --- the status: one link row per radio -------------------------------------------------
def test_the_status_has_a_link_row_per_radio_and_warns_for_the_loaded_one():
    from drivers.mocap.mock import MockSource
    from ground_station.daemon import status as S
    from ground_station.daemon.station import DaemonStation, RadioCommands
    from ground_station.recorder import Record
    from tests.test_daemon_status import Clock, Port

    mission = load_mission(TWO)
    clock = Clock()
    src = MockSource(max_frames=0)
    src.connect()
    st = DaemonStation(mission, [Port(), Port()], src, clock, Record(), rng=np.random.default_rng(1))
    assert [r.radio["channel"] for r in st.radios] == [12, 15] and isinstance(st.cmds, RadioCommands)
    assert [set(r.boats) for r in st.radios] == [{f"boat{i}" for i in RADIO0},
                                                 {f"boat{i}" for i in RADIO1}]
    assert list(st.boats) == [b.name for b in mission.boats]
    # each boat's commands go to its own radio's command manager, with that radio's ids
    st.cmds.hold(3)
    st.cmds.hold(20)
    assert [len(r.cmds.pending(3)) for r in st.radios] == [1, 0]
    assert [len(r.cmds.pending(20)) for r in st.radios] == [0, 1]
    cap = 57600 / 10
    clock.t = 10.0
    for r, out in zip(st.radios, (int(0.5 * cap * 10), int(0.75 * cap * 10))):
        r.stats.mocap_frames = 1200
        r.stats.bytes_out, r.stats.bytes_in = out, 2000
    status = S.build_status(st, S.LinkMeter(st).sample())
    rows = {r.name: r for r in status.links}
    assert list(rows) == ["mocap rate", "lost frames", "radio 0, ch 12", "radio 1, ch 15"]
    assert rows["radio 0, ch 12"].warning is None and "out 2880 B/s (50%)" in rows["radio 0, ch 12"].value
    assert rows["radio 1, ch 15"].warning.startswith("radio 1, ch 15: radio load out 75%"), rows
    summary = S.link_summary(st)
    assert [(r["radio"], r["channel"], len(r["boats"])) for r in summary["radios"]] == \
        [(0, 12, 15), (1, 15, 15)]
    assert summary["bytes_out"] == int(0.5 * cap * 10) + int(0.75 * cap * 10)
    assert summary["load_out"] == pytest.approx(0.75, abs=1e-3)
    assert any(w.startswith("radio 1: radio load out 75%") for w in summary["warnings"]), summary
    st.close()


def test_a_radio_bridge_process_needs_its_radio_named(tmp_path, capsys):
    assert main(["component", "radio", str(TWO), "--for", "1"]) == 2
    assert "lists 2 radios: give --radio K (0..1)" in capsys.readouterr().err
    assert main(["component", "radio", str(TWO), "--radio", "2", "--for", "1"]) == 2
    assert "--radio 2: not a radio of" in capsys.readouterr().err
    assert main(["component", "mocap", str(TWO), "--radio", "0", "--for", "1"]) == 2
    assert "--radio is for the radio component" in capsys.readouterr().err
    from drivers.bus import bus_config_from_mission
    from ground_station.daemon.components.supervise import Supervisor

    sup = Supervisor(TWO, load_mission(TWO), bus_config_from_mission(load_mission(TWO)),
                     tmp_path / "run.mcap", seed=4)
    assert sup.names == ["recorder", "mocap", "radio0", "radio1", "allocation"]
    a = sup.argv("radio1")
    assert a[a.index("component") + 1] == "radio" and a[a.index("--radio") + 1] == "1"
    assert a[a.index("--seed") + 1] == "6" and a[a.index("--log") + 1].endswith("run.radio1.mcap")
    one = Supervisor(TANK, load_mission(TANK), bus_config_from_mission(load_mission(TANK)),
                     tmp_path / "t.mcap")
    assert one.names == ["recorder", "mocap", "radio", "allocation"] and "--radio" not in one.argv("radio")


# --- one radio bridge process per radio ------------------------------------------------------
def _two_radio_tank(ports=("/dev/ttyUSB0", "/dev/ttyUSB1")):
    """The tank experiment on two radios (boats 1-2 on channel 12, 3-4 on channel 15), fast
    gains (k = 0.2/s: a switch every second or so)."""
    text = TANK.read_text().replace("0.01\n", "0.2\n")
    text = _mutate(text, "  port: /dev/ttyUSB0\n", "")
    for i in (1, 2, 3, 4):
        text = _mutate(text, f"rigid_body_id: {i}}}", f"rigid_body_id: {i}, radio: {(i - 1) // 2}}}")
    return text + (f"\nradios:\n  - {{port: {ports[0]}, channel: 12}}\n"
                   f"  - {{port: {ports[1]}, channel: 15}}\n")


def test_processes_run_one_radio_bridge_per_radio(tmp_path):
    """flotilla run --processes on a two-radio mission against the wall-clock HIL (a pty
    and an instant air per channel): two radio bridge children, each talking to its own
    boats only, the allocation switching boats of both."""
    import threading

    from drivers.bus import bus_config_from_mission, free_loopback_endpoint
    from ground_station.daemon.components.supervise import Supervisor
    from hil_tests.record import read_mcap
    from hil_tests.wallclock import WallClockWorld

    placeholder = _write(tmp_path, _two_radio_tank(), "placeholder.yaml")
    world = WallClockWorld(load_mission(placeholder), seed=9, free_ports=True,
                           external_station=True, transport="unicast")
    assert [m.port != world.station_modules[0].port for m in world.station_modules] == [False, True]
    done = threading.Event()

    def steps():
        world.run(90.0, stop=done.is_set)

    th = threading.Thread(target=steps, daemon=True)
    th.start()
    try:
        text = _two_radio_tank([m.port for m in world.station_modules])
        text = text.replace("transport: multicast", "transport: unicast")
        text = text.replace("command_port: 1510", f"command_port: {world.publisher.command_port}")
        text += f"\nbus:\n  listen: [\"{free_loopback_endpoint()}\"]\n"
        path = _write(tmp_path, text, "two_radios_here.yaml")
        key = tmp_path / "fleet.key"
        key.write_bytes(world.key)
        key.chmod(0o600)
        mission = load_mission(path)
        sup = Supervisor(path, mission, bus_config_from_mission(mission), tmp_path / "run.mcap",
                         key=key, seed=2, duration_s=5.0, ready_timeout_s=60.0)
        with sup:
            assert set(sup.children) == {"recorder", "mocap", "radio0", "radio1", "allocation"}
            summary = sup.wait(limit_s=90.0)
    finally:
        done.set()
        th.join(timeout=10)
        world.shutdown()
    assert summary["done"] and summary["switches"] >= 2, summary
    for k, mine in ((0, {1, 2}), (1, {3, 4})):
        rec = read_mcap(sup.logs[f"radio{k}"])
        acked = {m["boat"] for t, _, m in rec if t == "/daemon/command" and m["event"] == "acked"}
        heard = {m["boat"] for t, _, m in rec if t == "/station/rx"}
        assert acked == mine and heard == mine, (k, acked, heard)
    topics = {t for t, _, _ in read_mcap(tmp_path / "run.mcap")}
    assert {"/bus/heartbeat/radio0", "/bus/heartbeat/radio1"} <= topics, topics
    assert sup.command_stats()["failed"] == 0


def test_hardware_run_loses_one_radios_port_and_keeps_the_other_radios_boats_switching(tmp_path,
                                                                                       capsys):
    """flotilla run (hardware path, the supervisor, one ReconnectingSerial per radio) on the
    tank's two radios against the wall-clock HIL: radio 1's USB XBee is pulled out for good
    mid-mission. Only its link goes down and is retried; only its boats fail safe; radio 0's
    boats keep switching; the run ends with every hold of radio 0's boats acknowledged."""
    import threading
    import time

    from hil_tests.record import read_mcap
    from hil_tests.wallclock import WallClockWorld

    gcs_lost = 2
    world = WallClockWorld(load_mission(_write(tmp_path, _two_radio_tank(), "p.yaml")), seed=9,
                           free_ports=True, external_station=True, transport="unicast")
    done, marks = threading.Event(), {}

    def steps():
        world.run(60.0, stop=done.is_set)

    def pull():
        while not (world._states and all(world._states.get(i, (None,))[0] in (1, 2)
                                         for i in range(4))):
            if done.is_set():
                return
            time.sleep(0.01)                       # the mission started: every boat sent
        time.sleep(1.0)
        marks["off_us"] = world._k * world.step_us
        world.station_modules[1].close()           # radio 1's adapter gone, its pty with it

    th = threading.Thread(target=steps, daemon=True)
    th.start()
    puller = threading.Thread(target=pull, daemon=True)
    puller.start()
    try:
        ports = [m.port for m in world.station_modules]
        text = _two_radio_tank(ports).replace("transport: multicast", "transport: unicast")
        text = text.replace("command_port: 1510", f"command_port: {world.publisher.command_port}")
        path = _write(tmp_path, text, "here.yaml")
        key = tmp_path / "fleet.key"
        key.write_bytes(world.key)
        key.chmod(0o600)
        log = tmp_path / "hw.mcap"
        rc = main(["run", str(path), "--key", str(key), "--duration", "7", "--seed", "1",
                   "--log", str(log), "--json"])
        out = capsys.readouterr()
    finally:
        done.set()
        puller.join(timeout=10)
        th.join(timeout=10)
        world.shutdown()
    assert rc == 0, out.err
    assert "off_us" in marks
    entries = read_mcap(log)
    off_s = marks["off_us"] / 1e6
    links = [m for t, _, m in entries if t == "/daemon/link" and m["link"] == "serial"]
    assert links and {m["name"] for m in links} == {f"serial {ports[1]}"}, links
    assert links[0]["event"] == "down" and any(m["event"] == "attempt" for m in links)
    # the record's clock is the daemon's (the world's is its own): radio 1 down at its down record
    down_s = next(us / 1e6 for t, us, m in entries if t == "/daemon/link" and m["link"] == "serial"
                  and m["event"] == "down")
    sw = [(us / 1e6, m["boat"]) for t, us, m in entries if t == "/daemon/switch"]
    fs = {m["boat"] for t, m in world.record.topic("/boat/state")
          if m["failsafe"] & gcs_lost and t >= marks["off_us"]}
    assert fs == {3, 4}, fs                          # only radio 1's boats lost their GCS
    late = [b for t, b in sw if t > down_s and b in ("boat1", "boat2")]
    assert late, (down_s, sw)                        # radio 0's boats kept switching
    assert not [b for t, b in sw if t > down_s + 3.1 and b in ("boat3", "boat4")], (down_s, sw)
    acked = {m["boat"] for t, _, m in entries if t == "/daemon/command" and m["event"] == "acked"
             and m["command"] == "hold"}
    assert {1, 2} <= acked, acked                    # radio 0's final holds acknowledged
    assert f"serial {ports[1]}: down" in out.err and f"serial {ports[0]}" not in out.err
    s = json.loads(out.out)
    assert [r["radio"] for r in s["link"]["radios"]] == [0, 1]
    assert s["link"]["radios"][0]["commands"]["failed"] == 0


def test_the_operator_estops_and_releases_both_radios_boats_and_holds_one_of_radio_1():
    """flotilla ctl's desk on a two-radio daemon (lockstep): an e-stop of all is a burst on
    each radio, confirmed for all 30 boats; a release brings them back; a hold of boat20
    goes out on radio 1 only."""
    from drivers.bus.messages import CtlRequest
    from ground_station.daemon.station import DaemonStation
    from hil_tests.world import LockstepWorld

    mission = load_mission(TWO)
    seq = np.random.SeedSequence([2, 0x0D4E])

    def station(mission, serial, mocap, clock, record, key):
        return DaemonStation(mission, serial, mocap, clock, record, key=key,
                             rng=np.random.default_rng(seq), duration_s=6.0)

    world = LockstepWorld(mission, seed=2, station=station)
    d = world.station
    script = [(2.0, "estop", "all"), (3.5, "release", "all"), (5.0, "hold", "boat20")]
    replies, k = [], 0
    try:
        while not d.done and world.time() < 20.0:
            while k < len(script) and world.time() >= script[k][0]:
                _, action, target = script[k]
                d.operator.submit(CtlRequest(k + 1, action, target, "test@lockstep", 1, 0.0, 3.0),
                                  lambda r, final, a=(action, target): replies.append((*a, r)))
                k += 1
            world.step()
    finally:
        world.shutdown()
    final = {(a, t): r for a, t, r in replies}
    est = final[("estop", "all")]
    assert est.status == "done" and {b.boat for b in est.boats} == {b.name for b in mission.boats}
    assert {b.outcome for b in est.boats} == {"confirmed"}
    assert [r.cmds.stats.estop_copies for r in d.radios] == [15, 15]    # a burst on each radio
    rel = final[("release", "all")]
    assert rel.status == "done" and {b.outcome for b in rel.boats} == {"released"}, rel
    hold = final[("hold", "boat20")]
    assert hold.status == "done" and [(b.boat, b.outcome) for b in hold.boats] == [("boat20", "held")]
    holds = [m for t, m in world.record.topic("/daemon/command") if m["command"] == "hold"
             and m["event"] == "acked" and t < 5.9e6]
    assert {m["boat"] for m in holds} == {20}, holds


def test_onboard_switching_on_two_radios_reaches_both_radios_boats(tmp_path, capsys):
    """switching: onboard: each radio bridge broadcasts the setup and counts on its channel and
    passes its boats' reports on; boats of both radios draw and report switches. (At 20 Hz
    the setup and counts put each radio over its budget: the loader says so; 15 Hz fits.)"""
    text = TWO.read_text() + "switching: onboard\n"
    with pytest.raises(MissionError, match=r"radios\[0\]: radio 0: 15 boats at 20 Hz pose need"):
        load_mission(_write(tmp_path, text, "onboard20.yaml"))
    path = _write(tmp_path, _mutate(text, "  pose_rate_hz: 20", "  pose_rate_hz: 15"), "onboard.yaml")
    assert main(["run", str(path), "--sim", "--duration", "6", "--seed", "4",
                 "--log", str(tmp_path / "o.mcap"), "--json", "--quiet"]) == 0
    s = json.loads(capsys.readouterr().out)
    per = s["switches_per_boat"]
    assert sum(per[f"boat{i}"] for i in RADIO0) > 0 and sum(per[f"boat{i}"] for i in RADIO1) > 0, per
    assert s["onboard"]["reports"] > 0 and s["onboard"]["lost_reports"] == 0, s["onboard"]
    assert all(r["commands"]["failed"] == 0 for r in s["link"]["radios"])
