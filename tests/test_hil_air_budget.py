"""Measured against the budget: the tank mission's real streams through the lockstep air.

The station relays poses at 20 Hz and its HEARTBEAT at 1 Hz (broadcast,
frame id 0) and sends the budget's upper-bound command rate (COMMAND_INT
unicast with a TX status); each boat (a Fio host at 58,824 baud) sends
HEARTBEAT and FLOTILLA_BOAT_STATUS at 1 Hz and a COMMAND_ACK per command,
unicast with frame id 0. Every frame is a real MAVLink 2 frame (signed)
from MavlinkEndpoint in a real XBee API frame. The bytes counted on every
virtual UART line and the channel's busy time must match
``link_budget`` within 5 %.
"""

import hashlib
from pathlib import Path

import numpy as np
import pytest

from drivers.mavlink import messages as M
from drivers.mavlink.budget import link_budget
from drivers.mavlink.link import MavlinkEndpoint
from drivers.xbee import frames as fr
from drivers.xbee.link import tx_frame_data
from ground_station.mission.loader import load_mission
from hil_tests.air import Air

MISSION = Path(__file__).resolve().parents[1] / "config" / "missions" / "tank_experiment.yaml"
GS64 = 0x0013A20040A1B200
DURATION_S = 50
STEP_US = 10_000
KEY = hashlib.sha256(b"hil air budget test").digest()


def _run(mission, seed):
    rng = np.random.default_rng(seed)
    air = Air(rng=np.random.default_rng(seed + 1))
    gs = air.add_module(GS64, name="station")
    boats = [(b, air.add_module(b.xbee_address, name=b.name, host_baud=58824)) for b in mission.boats]
    clock = [0.0]
    unix = lambda: 1.8e9 + clock[0]  # noqa: E731
    gcs = MavlinkEndpoint(M.GCS_SYSTEM_ID, M.GCS_COMPONENT_ID, KEY, clock=unix)
    eps = {b.name: MavlinkEndpoint(b.system_id, M.BOAT_COMPONENT_ID, KEY, clock=unix) for b, _ in boats}
    pose_period = int(1e6 / float(mission.radio["pose_rate_hz"]))
    command_period = int(1e6 / (len(boats) * 2 * 0.01))      # N * max outflow (two 0.01 edges)
    lo = np.array([0.5, 0.5])
    hi = np.array([4.0, 2.5])
    fid, frame = 0, 0
    for step in range(DURATION_S * 1_000_000 // STEP_US):
        t = step * STEP_US
        clock[0] = t * 1e-6
        air.advance(t)
        out = b""
        if t % pose_period == 0:
            poses = {b.system_id: (*rng.uniform(lo, hi), float(rng.uniform(-np.pi, np.pi))) for b, _ in boats}
            for msg in M.pose_relay_messages(poses, frame):
                out += fr.encode_frame(tx_frame_data(gs.core.module, 0, fr.BROADCAST64, gcs.encode(msg)), True)
            frame += 1
        if t % 1_000_000 == 0:
            out += fr.encode_frame(tx_frame_data(gs.core.module, 0, fr.BROADCAST64,
                                                 gcs.encode(M.gcs_heartbeat())), True)
        command_to = None
        if t % command_period == command_period // 2:
            b, _ = boats[(t // command_period) % len(boats)]
            fid = fid % 255 + 1
            x, y = mission.tasks[1].position_m
            out += fr.encode_frame(tx_frame_data(gs.core.module, fid, b.xbee_address,
                                                 gcs.encode(M.go_command(b.system_id, 1, x, y, 0.25))), True)
            command_to = b.name
        if out:
            gs.host_write(t, out)
        for i, (b, m) in enumerate(boats):
            m.host_read(t)
            msgs = []
            if t % 1_000_000 == 250_000 * i + 100_000:     # each boat on its own second
                msgs += [M.boat_heartbeat(1, 0), M.boat_status(t // 1000, 1, 0, fid, 0, 10, 0, 0, 0, 0, 0)]
            if command_to == b.name:
                msgs.append(M.command_ack(M.go_command(b.system_id, 1, 0, 0, 0.25).command, 0, fid))
            if msgs:
                m.host_write(t, b"".join(fr.encode_frame(tx_frame_data(m.core.module, 0, GS64,
                                                                       eps[b.name].encode(x)), True)
                                         for x in msgs))
        gs.host_read(t)
    air.advance(DURATION_S * 1_000_000)
    return air, gs, boats


def test_measured_uart_bytes_and_channel_occupancy_match_the_link_budget(capsys):
    mission = load_mission(MISSION)
    budget = link_budget(mission)
    air, gs, boats = _run(mission, seed=3)
    st = air.stats()
    ch = st["channels"][12]
    station = st["modules"]["station"]["uart"]
    measured = {
        "uplink (station TX)": (station["host_to_module"]["bytes_sent"] / DURATION_S,
                                budget["directions"]["uplink"]["bytes_per_s"]),
        "downlink (station RX)": (station["module_to_host"]["bytes_sent"] / DURATION_S,
                                  budget["directions"]["downlink"]["bytes_per_s"]),
        "air busy": (sum(ch["busy_us"].values()) * 1e-6 / DURATION_S, budget["air"]["busy_per_s"]),
    }
    for b, m in boats:
        u = st["modules"][b.name]["uart"]
        measured[f"{b.name} RX"] = (u["module_to_host"]["bytes_sent"] / DURATION_S,
                                    budget["boat_line"]["rx_bytes_per_s"])
        measured[f"{b.name} TX"] = (u["host_to_module"]["bytes_sent"] / DURATION_S,
                                    budget["boat_line"]["tx_bytes_per_s"])
    with capsys.disabled():
        print(f"\nHIL air vs link budget over {DURATION_S} s (collided {ch['collided']}, "
              f"occupancy {100 * ch['occupancy']:.2f} %):")
        for k, (got, want) in measured.items():
            print(f"  {k:<22} measured {got:9.4g}  budget {want:9.4g}  {100 * (got / want - 1):+5.1f} %")
    for k, (got, want) in measured.items():
        assert got == pytest.approx(want, rel=0.05), k
    # every frame arrived: no UART damage on the Fio pair, nothing lost on an idle tank channel
    assert all(u["framing_errors"] == 0 for mod in st["modules"].values() for u in mod["uart"].values())
    assert st["modules"]["station"]["mac"]["received"] == 2 * len(boats) * DURATION_S + 4
