"""flotilla link-budget: figures equal the bytes of really encoded frames; the 16-boat target."""

import json

import numpy as np
import pytest
import yaml

from drivers.mavlink import dialect
from drivers.mavlink import messages as M
from drivers.mavlink.budget import LOAD_LIMIT, BudgetError, budget_summary, link_budget
from drivers.mavlink.link import MavlinkEndpoint
from drivers.xbee import frames as xf
from ground_station.cli import main
from ground_station.mission.loader import load_mission

SAMPLE = 48


def write_mission(tmp_path, n=4, boats=None, radio=None, k=0.01, name="budget_test"):
    tasks = [{"name": f"t{i + 1}", "position_m": p}
             for i, p in enumerate([[1.0, 0.75], [3.5, 0.75], [3.5, 2.25], [1.0, 2.25]])]
    names = [t["name"] for t in tasks]
    ring = [[names[i], names[(i + 1) % 4]] for i in range(4)]
    gains = {}
    for a, b in ring:
        gains[f"{a}->{b}"] = k
        gains[f"{b}->{a}"] = k
    team = {"boats": boats} if boats else {"N": n}
    count = len(boats) if boats else n
    doc = {
        "name": name, "site": "test_tank", "duration_s": 60, "circle_radius_m": 0.25,
        "tasks": tasks, "graph": ring, "team": team,
        "initial": [count, 0, 0, 0], "target": {"fractions": [0.25, 0.25, 0.25, 0.25]},
        "target_tolerance": float(count),
        "gains": {"explicit": gains}, "beta": 0.0,
        "radio": {"baud": 57600, "api_mode": 2, "module": "xbee-802.15.4", "pose_rate_hz": 20,
                  "heartbeat_hz": 1, "signing": True, **(radio or {})},
    }
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _mission(tmp_path, **kw):
    return load_mission(write_mission(tmp_path, **kw))


def _stream(budget, name):
    return next(s for s in budget["streams"] if s["name"] == name)


# XBee API framing bytes around the RF data (start, length, type, ..., checksum)
OVERHEAD = {("xbee-802.15.4", "tx"): 1 + 2 + 1 + 1 + 8 + 1 + 1,          # TX64 0x00
            ("xbee-802.15.4", "rx"): 1 + 2 + 1 + 8 + 1 + 1 + 1,          # RX64 0x80
            ("xbee-zigbee", "tx"): 1 + 2 + 1 + 1 + 8 + 2 + 1 + 1 + 1,    # TX 0x10
            ("xbee-zigbee", "rx"): 1 + 2 + 1 + 8 + 2 + 1 + 1}            # RX 0x90
TX_STATUS_BYTES = {"xbee-802.15.4": 1 + 2 + 3 + 1, "xbee-zigbee": 1 + 2 + 7 + 1}
# MAVLink 2 frame: 10 header + payload (trailing zeros cut) + 2 CRC (+ 13 signature)
PAYLOAD = {"pose_relay": 51, "gcs_heartbeat": 9, "command": 33, "boat_heartbeat": 9,
           "boat_status": 19, "command_ack": 10}


@pytest.mark.parametrize("module", ["xbee-802.15.4", "xbee-zigbee"])
@pytest.mark.parametrize("signing", [True, False])
def test_api_mode_1_frame_sizes_equal_independent_arithmetic(tmp_path, module, signing):
    b = link_budget(_mission(tmp_path, radio={"api_mode": 1, "module": module, "signing": signing}),
                    sample_frames=SAMPLE)
    for s in b["streams"]:
        if s["name"] == "tx_status":
            assert all(len(f) == TX_STATUS_BYTES[module] for f in s["sample"])
            continue
        mav = 10 + PAYLOAD[s["name"]] + 2 + (13 if signing else 0)
        side = "rx" if s["direction"] == "downlink" else "tx"
        assert all(len(m) == mav for m in s["mavlink_sample"]), s["name"]
        assert s["bytes_per_frame"] == OVERHEAD[(module, side)] + mav, s["name"]


def test_api_mode_2_figures_are_the_mean_of_real_decodable_frames(tmp_path):
    mission = _mission(tmp_path, n=16)
    b = link_budget(mission, sample_frames=SAMPLE)
    key = None  # the sample key is internal; verify framing and MAVLink CRC, accept the signature as-is
    kinds = {"pose_relay": "FLOTILLA_POSE_RELAY", "gcs_heartbeat": "HEARTBEAT", "command": "COMMAND_INT",
             "boat_heartbeat": "HEARTBEAT", "boat_status": "FLOTILLA_BOAT_STATUS", "command_ack": "COMMAND_ACK"}
    for s in b["streams"]:
        lengths = []
        for raw, mav in zip(s["sample"], s["mavlink_sample"]):
            data = xf.decode_frame(raw, escaped=True)            # the XBee helper's parser
            body = raw[1:]
            unescaped = len(xf.unescape(body))
            assert len(raw) == 1 + unescaped + sum(b_ in xf.SPECIAL_BYTES for b_ in xf.unescape(body))
            lengths.append(len(raw))
            if s["name"] == "tx_status":
                continue
            assert data.endswith(mav)
            msgs = MavlinkEndpoint(1, 1, key).feed(mav)
            assert [m.get_type() for m in msgs] == [kinds[s["name"]]]
            assert bool(mav[2] & 1)                              # signed
        assert s["bytes_per_frame"] == pytest.approx(np.mean(lengths))
        assert s["bytes_per_s"] == pytest.approx(s["frames_per_s"] * np.mean(lengths))
        assert s["bytes_per_frame"] <= s["bytes_per_frame_worst"]
    for direction in ("uplink", "downlink"):
        total = sum(s["bytes_per_s"] for s in b["streams"] if s["direction"] == direction)
        assert b["directions"][direction]["bytes_per_s"] == pytest.approx(total)
        assert b["directions"][direction]["load"] == pytest.approx(total * 10 / 57600)
    assert b["load"] == max(b["directions"][d]["load"] for d in ("uplink", "downlink"))


def test_pose_relay_frame_matches_one_built_by_plain_pymavlink_and_drivers_xbee(tmp_path):
    """Independent path: pymavlink's own signing and send(), the XBee helper's TX64 framing."""
    b = link_budget(_mission(tmp_path, n=16, radio={"api_mode": 1}), sample_frames=SAMPLE)
    d = dialect()

    class Sink:
        data = b""

        def write(self, buf):
            Sink.data = bytes(buf)

    mav = d.MAVLink(Sink(), 255, 190)
    mav.signing.secret_key = bytes(32)
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = 1
    msg = M.pose_relay_messages({s: (0.5, 0.5, 0.5) for s in range(1, 9)}, 1)[0]
    mav.send(msg)
    frame = xf.encode_frame(xf.tx64_request(0, xf.BROADCAST64, Sink.data), escaped=False)
    assert _stream(b, "pose_relay")["bytes_per_frame"] == len(frame)


def test_rates_follow_the_mission(tmp_path):
    b = link_budget(_mission(tmp_path, n=12, k=0.03, radio={"pose_rate_hz": 10, "heartbeat_hz": 2}),
                    sample_frames=SAMPLE)
    rates = {s["name"]: s["frames_per_s"] for s in b["streams"]}
    assert b["max_outflow_per_s"] == pytest.approx(0.06)     # two edges of 0.03 leave every task
    assert rates == pytest.approx({"pose_relay": 10 * 2, "gcs_heartbeat": 2, "command": 12 * 0.06,
                                   "boat_heartbeat": 24, "boat_status": 24, "command_ack": 0.72,
                                   "tx_status": 0.72})


def test_non_consecutive_ids_cost_more_pose_messages(tmp_path):
    boats = [{"name": f"b{i}", "system_id": s, "xbee_address": f"0013A20040A1B2{s:02X}", "rigid_body_id": i}
             for i, s in enumerate([1, 2, 3, 20, 21, 40], start=1)]
    b = link_budget(_mission(tmp_path, boats=boats), sample_frames=SAMPLE)
    assert b["pose_messages_per_cycle"] == 3
    assert _stream(b, "pose_relay")["frames_per_s"] == 60


def test_target_sixteen_boats_at_20_hz_signed_under_70_percent_of_57600(tmp_path, capsys):
    b = link_budget(_mission(tmp_path, n=16))
    up = b["directions"]["uplink"]
    with capsys.disabled():
        print(f"\nlink budget, 16 boats @ {b['pose_rate_hz']:g} Hz pose, signed, {b['baud']} baud: "
              f"uplink {up['bytes_per_s']:.0f} B/s = {100 * up['load']:.1f}%, "
              f"downlink {100 * b['directions']['downlink']['load']:.1f}%, "
              f"largest fleet {b['largest_fleet']} boats")
    assert b["signing"] and b["pose_rate_hz"] == 20 and b["baud"] == 57600 and b["n_boats"] == 16
    assert b["load"] <= LOAD_LIMIT and b["fits"]
    assert b["largest_fleet"] >= 16
    # "largest" is the edge: one more boat breaks the limit
    more = link_budget(_mission(tmp_path, n=b["largest_fleet"] + 1), sample_frames=SAMPLE)
    assert more["load"] > LOAD_LIMIT


def test_compact_relay_beats_att_pos_mocap_and_crazyswarm_per_boat(tmp_path):
    b = link_budget(_mission(tmp_path, n=16), sample_frames=SAMPLE)
    relay = _stream(b, "pose_relay")
    per_boat_wire = relay["bytes_per_frame"] / M.POSE_SLOTS
    # one signed ATT_POS_MOCAP (36-byte payload, covariance extension truncated):
    # 61 bytes; 76 in a TX64 frame, 79 in a Zigbee 0x10 frame (the figure)
    d = dialect()
    att = MavlinkEndpoint(255, 190, bytes(32)).encode(
        d.MAVLink_att_pos_mocap_message(123456789, [1.0, 0.0, 0.0, 0.0], 1.2, 0.7, 0.05))
    assert len(att) == 10 + 36 + 2 + 13
    att_wire = len(xf.encode_frame(xf.tx64_request(0, xf.BROADCAST64, att), escaped=True))
    assert att_wire >= 76
    assert len(xf.encode_frame(xf.tx_request(0, xf.BROADCAST64, att), escaped=False)) == 79
    assert per_boat_wire * 6 < att_wire
    # Crazyswarm's packed pose: 11 payload bytes per robot (id, 3 x int16 mm, 32-bit quaternion)
    assert d.MAVLink_flotilla_pose_relay_message.unpacker.size / M.POSE_SLOTS < 11


def test_frames_fit_the_rf_payload_of_both_modules(tmp_path):
    for module, limit in (("xbee-802.15.4", 100), ("xbee-zigbee", 84)):
        b = link_budget(_mission(tmp_path, n=8, radio={"module": module}), sample_frames=SAMPLE)
        assert b["frames_over_rf_limit"] == []
        assert max(len(m) for s in b["streams"] for m in s["mavlink_sample"]) <= limit


def test_bad_radio_section_is_one_clear_error(tmp_path):
    mission = _mission(tmp_path)
    broken = type(mission).__new__(type(mission))
    broken.__dict__.update(mission.__dict__)
    object.__setattr__(broken, "radio", dict(mission.radio, module="xbee-wifi"))
    with pytest.raises(BudgetError, match="radio.module"):
        link_budget(broken)


def test_cli_prints_table_and_json(tmp_path, capsys):
    path = write_mission(tmp_path, n=16)
    assert main(["link-budget", str(path)]) == 0
    out = capsys.readouterr().out
    assert "pose_relay" in out and "largest fleet at 20 Hz pose" in out and "fits" in out
    assert main(["link-budget", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["n_boats"] == 16 and data["load"] <= 0.7 and "sample" not in data["streams"][0]
    assert data == json.loads(json.dumps(budget_summary(link_budget(load_mission(path)))))


def test_cli_exit_status_when_the_link_is_overloaded_and_on_bad_input(tmp_path, capsys):
    path = write_mission(tmp_path, n=4)
    assert main(["link-budget", str(path), "--boats", "40"]) == 1
    assert "DOES NOT FIT" in capsys.readouterr().out
    assert main(["link-budget", str(path), "--boats", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("flotilla link-budget: --boats") and len(err.strip().splitlines()) == 1
    assert main(["link-budget", str(tmp_path / "missing.yaml")]) == 2


@pytest.mark.parametrize("api_mode", [1, 2])
def test_worst_case_escapes_the_unescaped_frame_once(tmp_path, api_mode):
    # Worst case in API mode 2: every byte after 0x7E of the *unescaped* frame doubled
    # (it was computed from the already escaped frame, so escapes were counted twice);
    # API mode 1 never escapes, so its worst case is the frame itself.
    b = link_budget(_mission(tmp_path, n=16, radio={"api_mode": api_mode}), sample_frames=SAMPLE)
    for s in b["streams"]:
        plain = [len(xf.encode_frame(xf.decode_frame(raw, escaped=(api_mode == 2)), False))
                 for raw in s["sample"]]
        expect = max(plain) if api_mode == 1 else max(1 + 2 * (n - 1) for n in plain)
        assert s["bytes_per_frame_worst"] == expect, s["name"]
    pose = next(s for s in b["streams"] if s["name"] == "pose_relay")
    assert pose["mavlink_bytes_per_frame"] == 76
    if api_mode == 2:
        assert pose["bytes_per_frame_worst"] == 1 + 2 * (76 + 15 - 1)   # TX64: 15 bytes of framing


# -- the air (802.15.4 channel) ---------------------------------------------------

def test_air_figures_equal_independent_802154_arithmetic(tmp_path):
    b = link_budget(_mission(tmp_path, n=8), sample_frames=SAMPLE)
    for s in b["streams"]:
        if s["cast"] == "local":
            assert s["air_busy_us_per_frame"] == 0 and s["air_time_per_s"] == 0
            continue
        mac = 2 + 1 + 2 + (2 if s["cast"] == "broadcast" else 8) + 8 + 2   # FCF seq PAN dst src FCS
        assert s["air_psdu_bytes"] == pytest.approx(s["mavlink_bytes_per_frame"] + mac)
        frame_us = (6 + s["air_psdu_bytes"]) * 32                          # PHY header, 250 kbit/s
        ack_us = (6 + 5) * 32 if s["cast"] == "unicast" else 0
        assert s["air_busy_us_per_frame"] == pytest.approx(frame_us + ack_us)
        # RN = 0 (Digi default): no mean backoff; CCA 128 us + turnaround 192 us (+ 192 before the ACK)
        extra = 128 + 192 + (192 if s["cast"] == "unicast" else 0)
        assert s["air_time_us_per_frame"] == pytest.approx(frame_us + ack_us + extra)
        assert s["air_time_per_s"] == pytest.approx(s["frames_per_s"] * s["air_time_us_per_frame"] * 1e-6)
    assert b["air"]["busy_per_s"] == pytest.approx(sum(s["air_busy_per_s"] for s in b["streams"]))
    assert b["air"]["time_per_s"] == pytest.approx(sum(s["air_time_per_s"] for s in b["streams"]))
    slow = link_budget(_mission(tmp_path, n=8), sample_frames=SAMPLE, rn=3)
    pose = _stream(slow, "pose_relay")
    assert pose["air_time_us_per_frame"] - _stream(b, "pose_relay")["air_time_us_per_frame"] == 3.5 * 320


@pytest.mark.parametrize("module", ["xbee-zigbee", "xbee-802.15.4"])
def test_a_fleet_the_uart_carries_but_the_channel_cannot_does_not_fit(tmp_path, module, capsys):
    path = write_mission(tmp_path, n=24, radio={"module": module, "baud": 230400, "pose_rate_hz": 40})
    b = link_budget(load_mission(path), sample_frames=SAMPLE)
    assert b["uart_fits"] and b["load"] <= LOAD_LIMIT
    assert b["air"]["time_per_s"] > b["air"]["limit"] and not b["air"]["fits"] and not b["fits"]
    assert b["largest_fleet"] < 24 and b["largest_fleet_air_load"] <= b["air"]["limit"]
    assert main(["link-budget", str(path)]) == 1
    out = capsys.readouterr().out
    assert "air (802.15.4" in out and "DOES NOT FIT" in out
    assert main(["link-budget", str(path), "--air-limit", "0.9"]) == 0
    assert main(["link-budget", str(path), "--air-limit", "0"]) == 2


def test_boat_line_counts_rx64_frames_of_the_broadcasts(tmp_path):
    b = link_budget(_mission(tmp_path, n=4, radio={"api_mode": 1}), sample_frames=SAMPLE)
    pose, hb = _stream(b, "pose_relay"), _stream(b, "gcs_heartbeat")
    cmd = _stream(b, "command")
    # RX64 framing (start, length, type, source64, RSSI, options, checksum) is 15 bytes,
    # like TX64's; API mode 1 never escapes
    rx = (pose["frames_per_s"] * (pose["mavlink_bytes_per_frame"] + 15)
          + hb["frames_per_s"] * (hb["mavlink_bytes_per_frame"] + 15)
          + cmd["frames_per_s"] / 4 * (cmd["mavlink_bytes_per_frame"] + 15))
    assert b["boat_line"]["rx_bytes_per_s"] == pytest.approx(rx)
    tx = sum(_stream(b, n)["frames_per_s"] / 4 * (_stream(b, n)["mavlink_bytes_per_frame"] + 15)
             for n in ("boat_heartbeat", "boat_status", "command_ack"))
    assert b["boat_line"]["tx_bytes_per_s"] == pytest.approx(tx)


def test_a_team_beyond_the_mavlink_id_space_is_one_line_not_a_traceback(tmp_path, capsys):
    path = write_mission(tmp_path, n=400)
    assert main(["link-budget", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"{path}:0: team.N: 400 boats")
    assert "1..254" in err
    assert main(["link-budget", str(path), "--boats", "16"]) == 0      # part of it still budgets
