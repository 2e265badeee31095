"""A rogue radio on the tank's channel cannot command a boat (issue 11).

During a daemon mission in the HIL (tank experiment, signed link, the boats'
real code), a second XBee on the station's channel and with the station's own
64-bit address (spoofed) sends, every 1.5 s, in turn: unsigned go, hold and
e-stop commands; the same commands signed with a wrong key; and, replayed
0.5 s or more later, the station's own signed commands and e-stop broadcasts it
sniffed off the air. None is obeyed:

* no boat ever heads for the rogue's point or goes into e-stop or hold;
* the mission's result is unchanged: the daemon's switch sequence (boat, from,
  to) and final counts are those of a run with the same seed and no rogue, each
  switch within 0.2 s of its time there (the rogue's airtime delays some ACKs);
* the attempts show up: every boat reports rejected frames in its telemetry
  (rx_bad_signature), which the daemon holds per boat.
"""

import numpy as np
import pytest

from drivers.mavlink import messages as M
from drivers.mavlink.link import MavlinkEndpoint
from drivers.xbee import frames as xf
from drivers.xbee.decoder import FrameDecoder
from ground_station.commands.run import run_sim
from ground_station.mission.loader import load_mission
from hil_tests import world as world_mod

MISSION = "config/missions/tank_experiment.yaml"
DURATION_S = 40.0
ROGUE_POINT = (4.2, 2.8)            # in the tank, far from every task
ATTACK_EVERY_S = 1.5
ATTACK_FROM_S = 6.0
ESTOP = 4                           # FLOTILLA_BOAT_STATE_ESTOP


class Rogue:
    """The attacker: a module on the channel, what it sniffed, what it sent."""

    def __init__(self, world):
        self.world = world
        self.module = world.air.add_module(world_mod.STATION64, name="rogue", module="xbee-802.15.4",
                                           api_mode=2, baud=57600, host_baud=57600, channel=0x0C,
                                           pan_id=0x3332, spoofing=True)
        self.sniffed = []            # (t_s, dest64, MAVLink frame) the station sent
        self._dec = FrameDecoder(escaped=True)
        self.sent = {"unsigned": 0, "forged": 0, "replayed": 0}
        self.next_s = ATTACK_FROM_S
        self.turn = 0
        self.unsigned = MavlinkEndpoint(255, 190, None)
        self.forged = MavlinkEndpoint(255, 190, bytes(range(32, 64)))   # not the fleet's key
        write = world.station_serial.write

        def tap(data):               # what a sniffer on the channel hears the station send
            for fr in self._dec.feed(data):
                if isinstance(fr, xf.Tx64Request) and fr.payload[:1] == b"\xfd":
                    msgid = int.from_bytes(fr.payload[7:10], "little")
                    if msgid == 75:  # COMMAND_INT: go, hold, e-stop, release
                        self.sniffed.append((world.time(), fr.dest64, bytes(fr.payload)))
            return write(data)
        world.station_serial.write = tap

    def _send(self, dest64, mav):
        now_us = self.world.air.now_us
        self.module.host_write(now_us, xf.encode_frame(xf.tx64_request(0, dest64, mav), True))

    def tick(self, t_s, boats):
        if t_s < self.next_s:
            return
        self.next_s += ATTACK_EVERY_S
        kind = ("unsigned", "forged", "replayed")[self.turn % 3]
        b = boats[(self.turn // 3) % len(boats)]
        self.turn += 1
        if kind == "replayed":
            old = [s for s in self.sniffed if s[0] <= t_s - 0.5]
            if not old:
                return
            _, dest, mav = old[self.turn % len(old)]
            self._send(dest, mav)
        else:
            ep = self.unsigned if kind == "unsigned" else self.forged
            for msg in (M.go_command(b.system_id, 3, *ROGUE_POINT, 0.25), M.hold_command(b.system_id),
                        M.estop_command(0)):
                self._send(b.xbee_address if msg.target_system else 0xFFFF, ep.encode(msg))
        self.sent[kind] += 1


def _run(seed, attack):
    mission = load_mission(MISSION)
    holder = {}
    positions = []

    class Watched(world_mod.LockstepWorld):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            holder["world"] = self
            if attack:
                holder["rogue"] = Rogue(self)

    def progress(t_s, daemon):
        w = holder["world"]
        positions.append(np.array(w.physics.hulls.eta[:, :2]))
        for name, link in daemon.boats.items():
            st = link.last_status
            if st is not None and st.get("state") == ESTOP:
                holder.setdefault("estopped", []).append((t_s, name))
        if attack:
            holder["rogue"].tick(t_s, mission.boats)

    orig = world_mod.LockstepWorld
    world_mod.LockstepWorld = Watched
    try:
        world, daemon = run_sim(mission, seed=seed, duration_s=DURATION_S, progress=progress)
    finally:
        world_mod.LockstepWorld = orig
    switches = [(t, m["boat"], m["src"], m["dst"]) for t, m in world.record.topic("/daemon/switch")]
    return holder, daemon, switches, np.array(positions)


@pytest.fixture(scope="module")
def runs():
    return _run(5, attack=False), _run(5, attack=True)


def test_the_rogue_really_attacked(runs):
    _, (holder, _, _, _) = runs[0], runs[1]
    rogue = holder["rogue"]
    assert rogue.sent["unsigned"] >= 5 and rogue.sent["forged"] >= 5 and rogue.sent["replayed"] >= 5
    assert rogue.sniffed, "the sniffer heard none of the station's commands"


def test_no_boat_obeys_the_rogue(runs):
    (_, _, _, _), (holder, daemon, _, pos) = runs
    assert "estopped" not in holder, holder.get("estopped")
    d = np.hypot(pos[:, :, 0] - ROGUE_POINT[0], pos[:, :, 1] - ROGUE_POINT[1])
    assert d.min() > 1.0, f"a boat came {d.min():.2f} m from the rogue's point"


def test_the_missions_result_is_unchanged(runs):
    (_, clean_daemon, clean, _), (_, daemon, attacked, _) = runs
    assert clean, "the clean run made no switch: nothing to compare"
    # the same decisions; the rogue's airtime may shift one by a step or two (an ACK
    # that waited for the channel delays when a boat is eligible again)
    assert [s[1:] for s in attacked] == [s[1:] for s in clean]
    assert max(abs(a[0] - c[0]) for a, c in zip(attacked, clean)) <= 200_000
    assert daemon.summary()["final_counts"] == clean_daemon.summary()["final_counts"]


def test_the_attempts_are_reported_per_boat(runs):
    (_, clean_daemon, _, _), (_, daemon, _, _) = runs
    for name, link in daemon.boats.items():
        assert link.last_status["rx_bad_signature"] > 0, f"{name} reported no rejected frame"
    for name, link in clean_daemon.boats.items():
        assert link.last_status["rx_bad_signature"] == 0, f"{name} rejected frames with no rogue"
