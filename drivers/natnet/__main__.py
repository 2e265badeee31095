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


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m drivers.natnet", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", choices=sorted(VERSIONS), default="4.1")
    p.add_argument("--rate", type=float, default=120.0, help="frames per second")
    p.add_argument("--bodies", type=int, default=2)
    p.add_argument("--transport", choices=("unicast", "multicast"), default="unicast")
    p.add_argument("--command-port", type=int, default=1510)
    p.add_argument("--data-port", type=int, default=1511)
    p.add_argument("--seconds", type=float, default=None)
    args = p.parse_args(argv)
    names = {i + 1: f"boat{i + 1}" for i in range(args.bodies)}
    srv = VirtualNatNetServer(names, circling(args.bodies), version=args.version, rate_hz=args.rate,
                              command_port=args.command_port, data_port=args.data_port,
                              transport=args.transport)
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
