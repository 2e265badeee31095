"""Run a virtual NatNet server from the shell (loopback only), for trying the client.

  python -m drivers.natnet --version 4.1 --rate 120 --bodies 4 --command-port 1510
  python -m drivers.natnet --transport multicast --data-port 1511 --seconds 30

Boats circle the tank centre (radius 0.5 m, one turn in 20 s), as Motive
would stream them with Y up. Stops after --seconds, or on Ctrl-C.
"""

import argparse
import math
import sys
import time

from drivers.cli_args import port, positive

from .server import VERSIONS, BodyState, VirtualNatNetServer


def circling(n_bodies, radius_m=0.5, period_s=20.0, up_axis="y"):
    def poses(t_s):
        out = {}
        for i in range(n_bodies):
            a = 2 * math.pi * (t_s / period_s + i / n_bodies)
            out[i + 1] = BodyState.from_tank(1.5 + radius_m * math.cos(a), 1.0 + radius_m * math.sin(a),
                                             a + math.pi / 2, up_axis)
        return out
    return poses


def _count(text):
    """An argparse type: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m drivers.natnet", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", choices=sorted(VERSIONS), default="4.1",
                   help="NatNet bitstream version to stream (default 4.1)")
    p.add_argument("--rate", type=positive(float), default=120.0, metavar="HZ",
                   help="frames per second (default 120)")
    p.add_argument("--bodies", type=_count, default=2, metavar="N",
                   help="rigid bodies boat1..boatN, ids 1..N (default 2; 0 streams frames "
                   "with no rigid body, as Motive does before any is defined)")
    p.add_argument("--transport", choices=("unicast", "multicast"), default="unicast",
                   help="how frames are sent (default unicast)")
    p.add_argument("--command-port", type=port, default=1510, metavar="PORT",
                   help="UDP command port on 127.0.0.1 (default 1510)")
    p.add_argument("--data-port", type=port, default=1511, metavar="PORT",
                   help="UDP data port (default 1511)")
    p.add_argument("--seconds", type=positive(float), default=None, metavar="S",
                   help="stop after S seconds (default: run until Ctrl-C)")
    args = p.parse_args(argv)
    if args.command_port == args.data_port:
        p.error(f"--command-port and --data-port must differ (both {args.data_port})")
    names = {i + 1: f"boat{i + 1}" for i in range(args.bodies)}
    try:
        srv = VirtualNatNetServer(names, circling(args.bodies), version=args.version, rate_hz=args.rate,
                                  command_port=args.command_port, data_port=args.data_port,
                                  transport=args.transport)
    except OSError as err:
        print(f"{p.prog}: cannot open UDP port 127.0.0.1:{args.command_port}: {err.strerror} "
              f"(another server running? choose --command-port)", file=sys.stderr)
        return 1
    print(f"virtual NatNet {args.version} server on 127.0.0.1:{srv.command_port} "
          f"({args.transport}, data port {srv.data_port}, {args.rate:g} Hz)", flush=True)
    srv.start()
    try:
        deadline = None if args.seconds is None else time.monotonic() + args.seconds
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        srv.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
