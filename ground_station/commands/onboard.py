"""``flotilla onboard``: put the MicroPython boat code on a board."""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from ground_station import board_hold
from ground_station.boards import BOARDS, DEFAULT_BOARD, wiring
from ground_station.errors import FlotillaError, UsageError

NAME = "onboard"
HELP = "copy the MicroPython boat code to a board (deploy) or to a folder (stage)"
DESCRIPTION = """\
Put the MicroPython code of one boat (onboard/) on its board with mpremote.

  flotilla onboard deploy --port /dev/ttyUSB0 --system-id 3
      generates the MAVLink table from drivers/mavlink/flotilla.xml, writes
      boat_id.py (system id, signing key, pins),
      holds the board first (a running boat's watchdog cannot be stopped:
      Ctrl-C until main.py, in its boot window after the watchdog's reset,
      says it is held), copies main.py, boat_id.py, mavlink_table.py and
      flotboat/ to the board and resets it; the boat starts on boot.
  flotilla onboard deploy --port /dev/ttyACM0 --mission config/missions/tank_experiment.yaml \\
          --boat boat1 --key-file ~/.flotilla/link.key
      takes the system id from the mission's team; signs with the 32-byte key.
      With --mission the key must be given exactly when radio.signing is on
      (the default), and radio.module must be xbee-802.15.4 (the boat's framing).
      (The boat answers the XBee address the ground station sends from.)
  flotilla onboard stage --out /tmp/boat3 --system-id 3
      writes the same files into a folder instead (inspect, or copy by hand).
  flotilla onboard deploy --port /dev/ttyUSB0 --system-id 3 --dry-run
      stages and prints the mpremote command without running it (or holding).

{boards}"""

BOARDS_HELP = """\
--board names the board (default esp32, a classic ESP32 WROOM); its wiring is
the default, and any pin given with --uart-id, --tx-pin, --rx-pin, --left-pin,
--right-pin is checked against the board before anything is written (a pin
it does not have, one wired to its flash, PSRAM or USB, an input-only pin as
an output, the REPL's UART 0, a pin given twice):

  board          UART  TX  RX  left ESC  right ESC
{table}
"""

BOARDS_HELP = BOARDS_HELP.format(table="\n".join(
    f"  {b.name:<13}  {d['uart_id']:>4}  {d['tx_pin']:>2}  {d['rx_pin']:>2}  {d['left_pin']:>8}  {d['right_pin']:>9}"
    for b, d in ((b, b.defaults) for b in BOARDS.values())))
DESCRIPTION = DESCRIPTION.format(boards=BOARDS_HELP)

ROOT = Path(__file__).resolve().parents[2]
ONBOARD = ROOT / "onboard"
HOST_ONLY = {"hw_host.py"}   # test-only modules, not copied to a board


class OnboardError(FlotillaError):
    """Deployment problem (missing port, mpremote failure, bad identity)."""


def _int_auto(text):
    try:
        return int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def _identity_arguments(p):
    who = p.add_argument_group("identity")
    who.add_argument("--system-id", type=_int_auto, help="MAVLink system id of the boat (1..254)")
    who.add_argument("--mission", help="mission YAML whose team lists the boat (with --boat)")
    who.add_argument("--boat", help="boat name in the mission's team.boats")
    who.add_argument("--key-file", help="MAVLink 2 signing key: a file of 32 raw bytes or 64 hex "
                     "digits; without it the boat neither signs nor requires signatures")
    pins = p.add_argument_group("wiring (default: the board's, in the table above)")
    pins.add_argument("--board", choices=sorted(BOARDS), default=DEFAULT_BOARD,
                      help=f"the MicroPython board (default {DEFAULT_BOARD})")
    pins.add_argument("--uart-id", type=int, help="machine.UART id of the XBee")
    pins.add_argument("--tx-pin", type=int, help="UART TX pin (GPIO number)")
    pins.add_argument("--rx-pin", type=int, help="UART RX pin (GPIO number)")
    pins.add_argument("--left-pin", type=int, help="left ESC PWM pin (GPIO number)")
    pins.add_argument("--right-pin", type=int, help="right ESC PWM pin (GPIO number)")


def add_arguments(parser):
    sub = parser.add_subparsers(dest="onboard_command", metavar="ACTION")
    sub.required = True
    d = sub.add_parser("deploy", help="copy the boat code to a board over USB serial (mpremote)",
                       description="Stage the boat code and copy it to a MicroPython board with "
                       "mpremote, then reset the board.\n\nExample:  flotilla onboard deploy "
                       "--port /dev/ttyUSB0 --system-id 3\n\n" + BOARDS_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    d.add_argument("--port", required=True, help="serial device of the board, e.g. /dev/ttyUSB0")
    d.add_argument("--dry-run", action="store_true", help="stage and print the mpremote command only")
    _identity_arguments(d)
    s = sub.add_parser("stage", help="write the files a board gets into a folder",
                       description="Write main.py, boat_id.py, mavlink_table.py and flotboat/ "
                       "into a folder.\n\nExample:  flotilla onboard stage --out /tmp/boat3 "
                       "--system-id 3\n\n" + BOARDS_HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("--out", required=True, help="folder to write (created; must be empty if it exists)")
    _identity_arguments(s)


def _identity(args):
    """(system id, mission or None) from --system-id or --mission/--boat."""
    if args.mission or args.boat:
        if not (args.mission and args.boat):
            raise UsageError("--mission and --boat go together")
        if args.system_id is not None:
            raise UsageError("give --system-id or --mission/--boat, not both")
        from ground_station.mission.loader import load_mission

        mission = load_mission(args.mission)
        for b in mission.boats:
            if b.name == args.boat:
                return b.system_id, mission
        names = ", ".join(b.name for b in mission.boats) or "none (team given as N)"
        raise UsageError(f"--boat {args.boat}: not in {args.mission} (boats: {names})")
    if args.system_id is None:
        raise UsageError("--system-id N (or --mission FILE --boat NAME) is required")
    if not 1 <= args.system_id <= 254:
        raise UsageError(f"--system-id {args.system_id}: a boat's system id is 1..254")
    return args.system_id, None


def _check_against_mission(args, mission, key):
    """A boat staged from a mission must be able to talk to that mission's station."""
    radio = mission.radio
    if radio.get("signing", True) and key is None:
        raise UsageError(f"--mission {args.mission}: radio.signing is on, give --key-file (the "
                         "station's key): an unsigned boat's replies would be dropped by the station")
    if not radio.get("signing", True) and key is not None:
        raise UsageError(f"--mission {args.mission}: radio.signing is off, drop --key-file: a "
                         "signing boat would drop every unsigned station frame")
    if radio.get("module", "xbee-802.15.4") != "xbee-802.15.4":
        raise UsageError(f"--mission {args.mission}: radio.module is {radio['module']}; the "
                         "MicroPython boat speaks XBee 802.15.4 (RX64/TX64 frames) only")


def _key(path):
    if not path:
        return None
    p = Path(path).expanduser()
    try:
        raw = p.read_bytes()
    except OSError as err:
        raise UsageError(f"--key-file {path}: {err.strerror}") from None
    text = raw.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(raw) == 32:
        return raw
    raise UsageError(f"--key-file {path}: expected 32 raw bytes or 64 hex digits, got {len(raw)} bytes")


def boat_id_source(system_id, key, uart_id, tx_pin, rx_pin, left_pin, right_pin):
    """Text of boat_id.py (MicroPython)."""
    key_text = "None" if key is None else repr(bytes(key))
    return (
        '"""Identity and wiring of this boat. Written by `flotilla onboard deploy`."""\n\n'
        f"SYSTEM_ID = {int(system_id)}\n"
        f"KEY = {key_text}\n"
        f"UART_ID = {int(uart_id)}\n"
        f"TX_PIN = {int(tx_pin)}\n"
        f"RX_PIN = {int(rx_pin)}\n"
        f"LEFT_PIN = {int(left_pin)}\n"
        f"RIGHT_PIN = {int(right_pin)}\n"
    )


def stage(out, system_id, key=None, uart_id=2, tx_pin=17, rx_pin=16,
          left_pin=25, right_pin=26):
    """Write the board's files into ``out``; returns the list of written paths (relative)."""
    from drivers.mavlink.onboard_table import write_onboard_table

    out = Path(out)
    try:
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise UsageError(f"--out {out}: exists and is not an empty folder")
        (out / "flotboat").mkdir(parents=True, exist_ok=True)
        written = []
        for src in sorted((ONBOARD / "flotboat").glob("*.py")):
            if src.name in HOST_ONLY:
                continue
            shutil.copyfile(src, out / "flotboat" / src.name)
            written.append(f"flotboat/{src.name}")
        shutil.copyfile(ONBOARD / "main.py", out / "main.py")
        write_onboard_table(out / "mavlink_table.py")
        (out / "boat_id.py").write_text(boat_id_source(system_id, key, uart_id, tx_pin,
                                                       rx_pin, left_pin, right_pin))
    except OSError as err:
        where = err.filename or out
        raise UsageError(f"--out {out}: cannot write {where}: {err.strerror or err}") from None
    written += ["main.py", "mavlink_table.py", "boat_id.py"]
    return written


def mpremote_command(port):
    """The mpremote invocation (run inside the staged folder)."""
    return [sys.executable, "-m", "mpremote", "connect", port,
            "cp", "-r", "flotboat", ":", "+",
            "cp", "main.py", "boat_id.py", "mavlink_table.py", ":", "+",
            "reset"]


def _stage_from_args(args, out):
    system_id, mission = _identity(args)
    key = _key(args.key_file)
    if mission is not None:
        _check_against_mission(args, mission, key)
    w = wiring(args.board, args.uart_id, args.tx_pin, args.rx_pin, args.left_pin, args.right_pin)
    return stage(out, system_id, key, w["uart_id"], w["tx_pin"], w["rx_pin"], w["left_pin"], w["right_pin"])


def run(args):
    if not ONBOARD.is_dir():
        raise OnboardError(f"{ONBOARD}: onboard code not found (run from a source checkout)")
    if args.onboard_command == "stage":
        files = _stage_from_args(args, args.out)
        print(f"staged {len(files)} files in {args.out}: {', '.join(files)}")
        return 0
    port = args.port
    if not args.dry_run and not os.path.exists(port):
        raise OnboardError(f"--port {port}: no such serial device (board unplugged? "
                           "`mpremote connect list` shows the ports)")
    with tempfile.TemporaryDirectory(prefix="flotilla-onboard-") as tmp:
        files = _stage_from_args(args, tmp)
        cmd = mpremote_command(port)
        if args.dry_run:
            print(f"staged {len(files)} files: {', '.join(files)}")
            print("would hold the board first (Ctrl-C until main.py reports it held), then run "
                  "(in the staged folder): " + " ".join(cmd))
            return 0
        how = _hold(port)
        try:
            proc = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, timeout=120)
        except subprocess.TimeoutExpired:
            raise OnboardError(f"mpremote on {port}: no answer within 120 s (board busy or not "
                               "running MicroPython?)") from None
        if proc.returncode != 0:
            lines = (proc.stderr.strip() or proc.stdout.strip() or "no output").splitlines()
            raise OnboardError(f"mpremote on {port} failed: {lines[-1]}")
    print(f"deployed {len(files)} files to {port} ({'held in its boot window' if how == 'held' else 'was at its REPL'}); board reset")
    return 0


def _hold(port):
    """Stop a running boat so that no watchdog resets the board during the copy."""
    import serial

    try:
        link = board_hold.SerialLink(port)
    except (serial.SerialException, OSError) as err:
        raise OnboardError(f"--port {port}: cannot open: {err}") from None
    try:
        return board_hold.hold(link)
    except board_hold.HoldError as err:
        raise OnboardError(f"--port {port}: {err}") from None
    finally:
        link.close()
