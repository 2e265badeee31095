"""``flotilla link-budget MISSION``: bytes per second of every radio stream and the link load."""

import json

from drivers.mavlink.budget import AIR_LIMIT, LOAD_LIMIT, budget_summary, link_budget

from ..errors import UsageError
from ..mission.loader import load_mission

NAME = "link-budget"
HELP = "radio link load of a mission: every MAVLink stream with XBee framing, escaping and signing"
DESCRIPTION = """\
Count the bytes the mission's radio link carries, per stream and per direction,
and say whether it fits. Every figure comes from really encoded frames: the
MAVLink 2 messages of docs/protocol.md (signed when radio.signing, 13 bytes),
wrapped in the XBee API frame of radio.module (802.15.4: TX64 0x00 / RX64 0x80
/ TX status 0x89, 15/14/7 bytes of framing; Zigbee: TX 0x10 / RX 0x90 / 0x8B),
escaped for radio.api_mode 2 (the mean over 256 sample frames; "worst" escapes
every byte), at 10 bits per byte on the UART (8N1).

Streams: pose relay at radio.pose_rate_hz (8 boats per FLOTILLA_POSE_RELAY,
broadcast), ground-station HEARTBEAT, each boat's HEARTBEAT and
FLOTILLA_BOAT_STATUS at radio.heartbeat_hz, commands at the upper bound
N * max_i(-K[i,i]) switches per second with their COMMAND_ACK and the module's
TX status. The UART is full duplex: uplink (ground station TX, the boats' RX)
and downlink (ground station RX) are budgeted separately; the load is the
larger. "largest fleet" is the most boats (system ids 1..n) that keep the load
under the limit at the mission's pose rate.

The air: every RF frame also takes time on the one shared 802.15.4 channel
(250 kbit/s, 32 us per byte): PHY header 6 bytes, MAC header and FCS
(17 bytes for a broadcast, 23 for a 64-bit unicast), the MAVLink bytes,
and for a unicast the 11-byte MAC ACK after a 192 us turnaround. "busy" is
the time with energy on the air; "air time" adds the mean first CSMA-CA
backoff (XBee RN, default 0), CCA and turnarounds. The link fits only when
both the UART load is under --limit and the air time is under --air-limit
(default 50 %: unslotted CSMA-CA collides steeply past about half the
channel). The boat line is one boat's own UART (RX: broadcasts and its
commands; TX: its telemetry).

A mission with several coordinator radios (a radios list, docs/missions.md)
gets one budget per radio: its own boats, its own baud, the shared pose
rate (--boats N then budgets N boats on each radio); --json prints
{"radios": [budget, ...]} then.

Exit status 0 when the load fits under the limit (every radio's), 1 when it
does not, 2 for a bad mission or bad arguments.

Examples:
  flotilla link-budget config/missions/tank_experiment.yaml
  flotilla link-budget config/missions/tank_experiment.yaml --boats 16
  flotilla link-budget config/missions/tank_experiment.yaml --json
  flotilla link-budget config/missions/example1_30_two_radios.yaml
"""


def add_arguments(parser):
    parser.add_argument("mission", metavar="MISSION", help="mission YAML file")
    parser.add_argument("--boats", type=int, default=None, metavar="N",
                        help="budget a fleet of N boats (system ids 1..N) instead of the mission's team")
    parser.add_argument("--limit", type=float, default=LOAD_LIMIT, metavar="FRACTION",
                        help=f"load limit as a fraction of the baud rate (default {LOAD_LIMIT})")
    parser.add_argument("--air-limit", type=float, default=AIR_LIMIT, metavar="FRACTION",
                        help=f"air-time limit as a fraction of the 802.15.4 channel (default {AIR_LIMIT})")
    parser.add_argument("--json", action="store_true", help="print the budget as JSON")


def _pct(x):
    return f"{100.0 * x:5.1f}%"


def render(b):
    sign = "signed" if b["signing"] else "unsigned"
    lines = [
        f"link budget: {b['mission']}: {b['n_boats']} boats, {b['module']} API mode {b['api_mode']}, "
        f"{b['baud']} baud 8N1 ({b['uart_bits_per_byte']} bits/byte), MAVLink 2 {sign}",
        f"pose relay {b['pose_rate_hz']:g} Hz: {b['pose_messages_per_cycle']} message(s) per cycle, "
        f"up to {b['boats_per_pose_message']} boats each",
        (f"commands: {b['n_boats']} boats x max outflow {b['max_outflow_per_s']:g}/s = "
         f"{b['commands_per_s']:.3g}/s (upper bound), each with an ack and a TX status"
         if b.get("switching") != "onboard" else
         f"switching: onboard: no switch commands; setup and counts broadcasts, and per switch "
         f"(at most {b['n_boats']} x {b['max_outflow_per_s']:g}/s) one counts broadcast and a report sent 3 times"),
        "",
        f"{'stream':<15} {'dir':<8} {'frames/s':>9} {'MAVLink B':>9} {'wire B':>7} {'worst':>6} {'B/s':>8} {'load':>7} {'air us':>7} {'air':>6}",
    ]
    for s in b["streams"]:
        mav = f"{s['mavlink_bytes_per_frame']:9.1f}" if s["cast"] != "local" else f"{'-':>9}"
        lines.append(
            f"{s['name']:<15} {s['direction']:<8} {s['frames_per_s']:9.3f} {mav} "
            f"{s['bytes_per_frame']:7.2f} {s['bytes_per_frame_worst']:6.0f} {s['bytes_per_s']:8.1f} "
            f"{_pct(s['bytes_per_s'] * b['uart_bits_per_byte'] / b['baud']):>7} "
            f"{s['air_time_us_per_frame']:7.0f} {_pct(s['air_time_per_s']):>6}")
    up, down = b["directions"]["uplink"], b["directions"]["downlink"]
    lines += [
        "",
        f"uplink   (station TX, boats RX): {up['bytes_per_s']:8.1f} B/s = {up['bits_per_s']:7.0f} bit/s = {_pct(up['load'])}",
        f"downlink (station RX):           {down['bytes_per_s']:8.1f} B/s = {down['bits_per_s']:7.0f} bit/s = {_pct(down['load'])}",
        f"boat line (one boat's UART):     RX {b['boat_line']['rx_bytes_per_s']:7.1f} B/s, "
        f"TX {b['boat_line']['tx_bytes_per_s']:7.1f} B/s = {_pct(b['boat_line']['load'])}",
        f"air (802.15.4, 250 kbit/s, RN={b['rn']}): busy {_pct(b['air']['busy_per_s']).strip()}, "
        f"air time {_pct(b['air']['time_per_s']).strip()} of the channel, limit "
        f"{_pct(b['air']['limit']).strip()}: " + ("fits" if b["air"]["fits"] else "DOES NOT FIT"),
        f"load {_pct(b['load']).strip()} of the link, limit {_pct(b['limit']).strip()}: "
        + ("fits" if b["fits"] else "DOES NOT FIT"),
    ]
    if b["frames_over_rf_limit"]:
        lines.append(f"frames larger than the RF payload limit {b['rf_payload_limit']}: "
                     + ", ".join(b["frames_over_rf_limit"]))
    if b["largest_fleet"]:
        lines.append(f"largest fleet at {b['pose_rate_hz']:g} Hz pose under {_pct(b['limit']).strip()}: "
                     f"{b['largest_fleet']} boats (load {_pct(b['largest_fleet_load']).strip()}, "
                     f"air {_pct(b['largest_fleet_air_load']).strip()})")
    else:
        lines.append(f"no fleet fits at {b['pose_rate_hz']:g} Hz pose under {_pct(b['limit']).strip()}")
    return "\n".join(lines)


def run(args):
    if args.boats is not None and not 1 <= args.boats <= 254:
        raise UsageError(f"--boats: {args.boats} is not a fleet size in 1..254")
    if not 0 < args.limit <= 1:
        raise UsageError(f"--limit: {args.limit} is not a fraction in (0, 1]")
    if not 0 < args.air_limit <= 1:
        raise UsageError(f"--air-limit: {args.air_limit} is not a fraction in (0, 1]")
    mission = load_mission(args.mission)
    radios = mission.radio_list
    if len(radios) == 1:
        budget = link_budget(mission, n_boats=args.boats, limit=args.limit, air_limit=args.air_limit)
        if args.json:
            print(json.dumps(budget_summary(budget), indent=2))
        else:
            print(render(budget))
        return 0 if budget["fits"] else 1
    from ..mission.radios import radio_budgets

    budgets = radio_budgets(mission, n_boats=args.boats, limit=args.limit, air_limit=args.air_limit)
    if args.json:
        print(json.dumps({"mission": mission.name, "fits": all(b["fits"] for b in budgets),
                          "radios": [dict(budget_summary(b), radio=k, port=r["port"],
                                          channel=r["channel"])
                                     for k, (b, r) in enumerate(zip(budgets, radios))]}, indent=2))
    else:
        parts = []
        for k, (b, r) in enumerate(zip(budgets, radios)):
            parts.append(f"== radio {k}: {r['port']}, channel {r['channel']} "
                         f"(0x{r['channel']:02X}) ==\n" + render(b))
        print("\n\n".join(parts))
    return 0 if all(b["fits"] for b in budgets) else 1
