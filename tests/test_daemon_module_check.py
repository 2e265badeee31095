"""The station's own XBee checked again when its serial port comes back: the virtual module
(drivers.xbee.virtual_module, the wall-clock HIL's) behind a symlinked pty is unplugged and a
module with other settings plugged back; the radio bridge, on the reconnecting link as the
hardware path wires it, says what changed in one line and is not ready until a module set
as before is back. One module check also runs against the whole daemon in the wall-clock
HIL: the allocation issues no switch while its radio is not ready."""

import asyncio
import os
import threading
import time

import numpy as np

from drivers.xbee.virtual import VirtualAir
from drivers.xbee.virtual_module import VirtualXBeeModule
from ground_station.daemon.hardware import WallClock
from ground_station.daemon.links import Backoff, ReconnectingSerial
from ground_station.daemon.module_check import ModuleCheck
from ground_station.daemon.radio_bridge import RadioBridge
from ground_station.mission.loader import load_mission
from ground_station.recorder import Record
from hil_tests.record import read_mcap

TANK = "config/missions/tank_experiment.yaml"
STATION64 = 0x0013A20040A10000


class _Plug:
    """A virtual module behind a symlink, unplugged and plugged back with any settings."""

    def __init__(self, link):
        self.link, self.module = str(link), None
        self.plug()

    def plug(self, **settings):
        self.module = VirtualXBeeModule(STATION64, air=VirtualAir(), **settings)
        os.symlink(self.module.port, self.link + ".new")
        os.replace(self.link + ".new", self.link)

    def unplug(self):
        self.module.close()
        os.unlink(self.link)


class _NoMocap:
    def poll(self, timeout_s=0.0):
        return None


async def _steps(bridge, until, timeout_s=5.0):
    end = time.monotonic() + timeout_s
    while not until():
        assert time.monotonic() < end, "timed out"
        bridge.step()
        await asyncio.sleep(0.01)


def test_a_module_that_comes_back_otherwise_is_named_and_the_bridge_is_not_ready(tmp_path):
    mission = load_mission(TANK)
    plug = _Plug(tmp_path / "ttyUSB0")
    record, clock, lines = Record(), WallClock(), []
    ser = ReconnectingSerial(plug.link, 57600, Backoff(np.random.default_rng(1), 0.02, 0.05),
                             record, clock)
    bridge = RadioBridge(mission, ser, _NoMocap(), clock, record, ready_timeout_s=60.0)
    bridge.module_check.settings = True           # as the hardware path builds it
    bridge.say = lines.append
    ser.on_reconnect = bridge.port_reconnected
    check = bridge.module_check

    async def away_and_back(**settings):
        n = check.rechecks
        plug.unplug()
        await _steps(bridge, lambda: not ser.up)
        plug.plug(**settings)
        await _steps(bridge, lambda: check.rechecks > n and check._check is None, 6.0)

    async def scenario():
        await ser.start()
        task = asyncio.create_task(ser.run())
        await _steps(bridge, lambda: len(check.reference) == 3)
        assert check.reference == {"AP": 2, "CH": 0x0C, "ID": 0x3332} and check.problem is None
        bridge.ready = True                        # the fleet was ready with this module
        await away_and_back(channel=0x0E, pan_id=0x1234)
        assert not bridge.ready and bridge.problems(1.0)[0] == check.problem
        assert lines[-1] == check.problem
        await asyncio.sleep(0.3)
        bridge.step()
        assert check.problem is not None           # still not as it was: still a problem
        await away_and_back()                      # the right module again
        assert check.problem is None and lines[-1].startswith("station radio: answers again")
        assert not [p for p in bridge.problems(1.0) if p.startswith("station radio")]
        await away_and_back(api_mode=1)
        assert "API mode AP 1, was 2" in check.problem
        task.cancel()

    try:
        asyncio.run(scenario())
    finally:
        ser.close()
        plug.module.close()
    changed, ok, api = [m for _, m in record.topic("/daemon/module")]
    assert changed["event"] == "changed" and changed["changed"] == {"CH": [0x0C, 0x0E],
                                                                   "ID": [0x3332, 0x1234]}
    assert changed["line"] == ("station radio: came back with other settings: channel CH 0xE, "
                               "was 0xC; PAN id ID 0x1234, was 0x3332: the boats cannot hear it; "
                               "set it back (flotilla radio probe shows its settings) and plug it "
                               "in again")
    assert ok["event"] == "ok" and ok["settings"] == {"AP": 2, "CH": 0x0C, "ID": 0x3332}
    assert api["event"] == "changed" and api["changed"] == {"AP": [2, 1]}


class _Answer:
    def __init__(self, command, value, status=0):
        self.command, self.status = command, status
        self.data = value.to_bytes({"SH": 4, "ID": 2}.get(command, 1), "big")

    @property
    def ok(self):
        return self.status == 0


def test_a_module_silent_after_its_port_came_back_is_a_problem_and_asked_again():
    """On the check's own clock: queries every 0.25 s, a problem line 2 s in, then one query
    round a second; the first full answer that matches clears it."""
    c = ModuleCheck(api_mode=2, settings=True)
    for cmd, v in (("AP", 2), ("CH", 0x0C), ("ID", 0x3332)):
        c.on_answer(_Answer(cmd, v))
    c.port_back()
    asked, events = [], []
    t = 0.0
    while t < 3.5:
        ev = c.step(t, lambda cmd: asked.append((round(t, 2), cmd)))
        if ev:
            events.append((round(t, 2), ev[0]))
        t += 0.01
    rounds = sorted({s for s, _ in asked})
    assert rounds[:9] == [0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0]
    assert rounds[9:] == [3.0], rounds                       # then once a second
    assert {cmd for _, cmd in asked} == {"SH", "AP", "CH", "ID"}
    assert events == [(2.0, "silent")] and "not in API mode 2" in c.problem
    for cmd, v in (("SH", 0x13A200), ("AP", 2), ("CH", 0x0C), ("ID", 0x3332)):
        c.on_answer(_Answer(cmd, v))
    assert c.step(3.5, asked.append)[0] == "ok" and c.problem is None


def test_the_queries_read_the_same_in_either_api_mode():
    """No byte of a query needs escaping, so a module that came back in API mode 1 answers
    them (its AP answer names the change) instead of dropping a frame with a bad checksum."""
    from drivers.xbee import frames as XF
    from ground_station.daemon.module_check import FRAME_IDS

    for cmd, fid in FRAME_IDS.items():
        frame = XF.at_command(fid, cmd)
        assert XF.encode_frame(frame, True) == XF.encode_frame(frame, False), cmd
