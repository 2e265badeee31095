"""The station's XBee must be the one the mission names: a radios list states each radio's
channel (and maybe its address), and the module's first answers are checked against them."""

import pytest

from drivers.xbee.frames import AtResponse
from ground_station.commands.run import run_sim
from ground_station.daemon.module_check import ModuleCheck
from ground_station.mission.loader import load_mission

TWO = "config/missions/example1_30_two_radios.yaml"


def answer(mc, cmd, value, n):
    mc.on_answer(AtResponse(frame_id=0, command=cmd, status=0, data=value.to_bytes(n, "big")))


def test_a_module_on_another_channel_or_another_radios_module_is_one_line():
    mc = ModuleCheck(2, expect={"channel": 15, "address": 0x0013A20040000002, "where": "radios[1]"},
                     label="radio 1 (channel 15)")
    assert mc.first_queries() == ("SH", "CH", "SL")
    answer(mc, "SH", 0x0013A200, 4)
    assert mc.step(0.1, lambda c: None) is None          # not every answer in yet
    answer(mc, "SL", 0x40000001, 4)
    answer(mc, "CH", 14, 1)
    event, line, changed = mc.step(0.2, lambda c: None)
    assert event == "mismatch" and set(changed) == {"CH", "address"}
    assert line.startswith("radio 1 (channel 15): the module is not the one the mission names")
    assert "radios[1].channel is 15" in line and "0013A20040000001" in line
    assert mc.problem == line and "\n" not in line
    # the port comes back with the same (wrong) module: it stays a problem
    mc.port_back()
    mc.step(1.0, lambda c: None)
    for cmd, v, n in (("SH", 0x0013A200, 4), ("AP", 2, 1), ("CH", 14, 1), ("ID", 0x3332, 2)):
        answer(mc, cmd, v, n)
    mc.step(1.1, lambda c: None)
    assert mc.problem == line


def test_the_right_module_and_a_lone_radio_section_pass():
    mc = ModuleCheck(2, expect={"channel": 15, "address": None, "where": "radios[1]"})
    assert mc.first_queries() == ("SH", "CH")
    answer(mc, "SH", 0x0013A200, 4)
    answer(mc, "CH", 15, 1)
    assert mc.step(0.2, lambda c: None) is None and mc.problem is None
    assert ModuleCheck(2).first_queries() == ("SH",)     # nothing stated: nothing asked


def test_the_daemon_refuses_to_start_when_radio_0s_module_is_on_another_channel(tmp_path):
    text = open(TWO).read().replace("simulation:\n", "simulation:\n  station_radio: {channel: 13}\n", 1)
    path = tmp_path / "two.yaml"
    path.write_text(text)
    mission = load_mission(path)
    with pytest.raises(Exception) as err:
        run_sim(mission, seed=1, duration_s=5)
    msg = str(err.value)
    assert "the module is not the one the mission names" in msg
    assert "its channel is CH 0xD (13), the mission's radios[0].channel is 12" in msg
