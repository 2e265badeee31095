"""``flotilla radio``: talk to the XBee module on this computer."""

from __future__ import annotations

import argparse
import json

from ground_station.errors import UsageError

from drivers.cli_args import positive

NAME = "radio"
HELP = "inspect the local XBee radio module (probe its identity and settings)"
DESCRIPTION = """\
Inspect the XBee module plugged into this computer.

  flotilla radio probe --port /dev/ttyUSB0
      reads SH/SL (64-bit address), NI, ID (PAN), CH (channel), AP (API mode),
      BD (baud), VR (firmware), HV (hardware) and a few more with local AT
      commands, and prints them decoded.
  flotilla radio probe --port /dev/ttyUSB0 --baud 9600 --api-mode 1 --json
      a factory-fresh module talks at 9600 baud; --json prints one object.

The module must be in API mode (AP=1 or AP=2, set once with XCTU); the mission
default is AP=2 (escaped) at 57600 baud. A module that stays silent usually has
a different BD, is in transparent mode (AP=0), or in the other API mode.
"""


def add_arguments(parser):
    sub = parser.add_subparsers(dest="radio_command", metavar="ACTION")
    sub.required = True
    p = sub.add_parser("probe", help="read the module's address, network and serial settings",
                       description="Read the XBee module's identity and settings with local "
                       "AT commands (0x08 frames) and print them decoded.\n\n"
                       "Example:  flotilla radio probe --port /dev/ttyUSB0 --baud 57600",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--port", required=True, help="serial device, e.g. /dev/ttyUSB0 or "
                   "/dev/serial/by-id/usb-FTDI_...")
    p.add_argument("--baud", type=positive(int), default=57600,
                   help="host serial speed; must equal the module's BD (default 57600)")
    p.add_argument("--api-mode", type=int, choices=(1, 2), default=2,
                   help="the module's AP setting: 1 plain, 2 escaped (default 2)")
    p.add_argument("--module", choices=("xbee-802.15.4", "xbee-zigbee"), default="xbee-802.15.4",
                   help="firmware family (default xbee-802.15.4)")
    p.add_argument("--timeout", type=positive(float), default=1.0,
                   help="seconds to wait for each AT answer (default 1.0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(_radio_run=_run_probe)


def run(args) -> int:
    handler = getattr(args, "_radio_run", None)
    if handler is None:
        raise UsageError("radio: give an action, e.g. flotilla radio probe --port /dev/ttyUSB0")
    return handler(args)


LABELS = (("SH", "serial high"), ("SL", "serial low"), ("MY", "16-bit address"),
          ("NI", "node identifier"), ("ID", "PAN id"), ("CH", "channel"),
          ("AP", "API mode"), ("BD", "baud"), ("VR", "firmware"), ("HV", "hardware"),
          ("CE", "role"), ("MM", "MAC mode"), ("RR", "MAC retries"), ("PL", "power level"),
          ("NP", "max payload"), ("AI", "association"))


def _run_probe(args) -> int:
    from drivers.xbee.probe import probe_module
    from drivers.xbee.serial_link import XBeeSerialLink

    with XBeeSerialLink(args.port, baud=args.baud, api_mode=args.api_mode,
                        module=args.module) as link:
        result = probe_module(link, timeout_s=args.timeout)
    if args.json:
        print(json.dumps(result, indent=2, sort_keys=True))
        return 0
    print(f"XBee on {result['port']} ({result['baud']} baud, API mode {result['api_mode']})")
    if result["address64"]:
        print(f"  {'address (64-bit)':<18} {result['address64']}")
    for cmd, label in LABELS:
        entry = result["settings"].get(cmd)
        if entry is not None:
            print(f"  {cmd} {label:<15} {entry['text']}")
    for warning in result["warnings"]:
        print(f"  warning: {warning}")
    return 0
