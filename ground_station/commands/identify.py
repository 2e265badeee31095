"""``flotilla identify RUN``: hull parameters by least squares from a recorded run."""

import json

import numpy as np

from ..errors import UsageError
from ..identify import RunError, hull_params, identify, read_run, render

NAME = "identify"
HELP = "fit a boat's hull parameters (masses, damping, thrust, motor lag) from a recorded run"
DESCRIPTION = """\
Fit the 3-DOF hull model of hil_tests/hull.py to a recorded run and print
the parameters with their standard errors and a `simulation: hull:` YAML
snippet (the fields of hil_tests.hull_params.HullParams) to paste into the
site's boat model. docs/identify.md has the method and the input formats.

RUN is either
  an MCAP recording (HIL or daemon) with /mocap/frame (or /mocap/pose) and /boat/motors
  (JSON messages); pick the boat with --boat ID when it holds several; or
  a Motive CSV export of rigid-body poses (quaternions, header on) with
  --thrust THRUST.csv: time_s,boat,left_us,right_us (pulse microseconds) or
  time_s,boat,left_permille,right_permille, on the mocap's clock (else
  --time-offset); pick the body with --body NAME.

The run must excite the hull: forward and reverse thrust at several levels,
turns both ways at speed, 20 s or more (a minute or two is better).

Poses and commands alone determine forces per unit mass; one measured force
fixes the scale: --thrust-fwd-n (one propeller's thrust at full command, N).
Without it the nominal hull's is assumed and said so. --arm-m takes the
thruster arm as measured instead of identifying it; --mass-kg the dry mass
to split m11, m22 into mass and added mass (else Fossen's X_udot = -0.1 m).

Exit status 0 on a fit, 2 for a file that cannot be read or a run that
cannot be fitted (one line: FILE: problem, naming the parameter and why).

Examples:
  flotilla identify runs/hil_seed3.mcap --boat 2 --thrust-fwd-n 0.0081
  flotilla identify take1.csv --thrust take1_thrust.csv --body boat1 --thrust-fwd-n 0.0081
  flotilla identify take1.csv --thrust take1_thrust.csv --up-axis z --json
"""




def add_arguments(parser):
    parser.add_argument("run", metavar="RUN", help="an MCAP recording, or a Motive CSV export with --thrust")
    parser.add_argument("--thrust", metavar="THRUST.csv", default=None,
                        help="thrust log for a Motive CSV: time_s,boat,left_us,right_us or ..._permille")
    parser.add_argument("--body", metavar="NAME", default=None, help="Motive rigid body name (CSV runs)")
    parser.add_argument("--boat", metavar="ID", default=None,
                        help="boat system id (MCAP runs; in a thrust log, the boat column)")
    parser.add_argument("--up-axis", choices=("y", "z"), default="y",
                        help="Motive's up axis in the CSV export (default y, Motive's default)")
    parser.add_argument("--thrust-fwd-n", type=float, default=None, metavar="N",
                        help="measured thrust of one propeller at full forward command, N (fixes the scale)")
    parser.add_argument("--arm-m", type=float, default=None, metavar="M",
                        help="measured thruster offset from the centre line, m (else identified)")
    parser.add_argument("--mass-kg", type=float, default=None, metavar="KG",
                        help="dry mass, kg, to split rigid-body and added mass (else X_udot = -0.1 m)")
    parser.add_argument("--window", type=float, default=0.4, metavar="S",
                        help="Savitzky-Golay window for velocities and accelerations, s (default 0.4)")
    parser.add_argument("--time-offset", type=float, default=0.0, metavar="S",
                        help="thrust log time minus mocap time, s (default 0: one clock)")
    parser.add_argument("--esc-start", choices=("armed", "disarmed"), default="armed",
                        help="ESC state at the start of the record (default armed)")
    parser.add_argument("--replicas", type=int, default=200, metavar="R",
                        help="block-bootstrap refits for the standard errors (default 200)")
    parser.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the report")


def run(args):
    for name in ("thrust_fwd_n", "arm_m", "mass_kg", "window"):
        v = getattr(args, name)
        if v is not None and not (np.isfinite(v) and v > 0):
            raise UsageError(f"--{name.replace('_', '-')}: {v} must be a number > 0")
    if args.replicas < 20:
        raise UsageError(f"--replicas: {args.replicas} is too few for a standard error (>= 20)")
    if args.seed < 0:
        raise UsageError(f"--seed: {args.seed} must be >= 0")
    rec = read_run(args.run, thrust=args.thrust, body=args.body, boat=args.boat, up_axis=args.up_axis)
    summ = identify(rec, np.random.default_rng(args.seed), thrust_fwd_n=args.thrust_fwd_n,
                    mass_kg=args.mass_kg, arm_m=args.arm_m, window_s=args.window,
                    replicas=args.replicas, start_armed=args.esc_start == "armed",
                    time_offset_s=args.time_offset)
    try:
        hull_params(summ)
    except ValueError as err:
        raise RunError(f"{args.run}: the identified hull is not a valid one ({err}); "
                       "the run does not determine it: excite it more") from None
    print(json.dumps(summ, indent=2) if args.json else render(summ))
    return 0
