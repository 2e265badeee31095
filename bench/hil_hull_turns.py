"""What the hull can do: straight-line stability and the fastest steady circles, per hull.

Prints, for the nominal hull, the same hull without its skeg and the 16
corners of RANGES: top speed, spin rate (equal forward/reverse thrust), the
smallest straight-line margin over 0.005..0.9 m/s, the open-loop turn radius
at cruise (both thrusters at the old full thrust, the right one 0.1 %
stronger), the steady circle at full differential (left -1, right +1) and
steady circles of 0.1 m and 0.25 m radius found by bisection along one path
of thrust pairs: left full astern with the right from no net thrust to full
ahead, then the right full ahead with the left from full astern to full
ahead (the radius grows along it from 0 to straight). Not necessarily the
fastest circle of that radius; a pair still changing after 300 s is flagged.
All hulls simulated together (hil_tests.hull.Hulls, dt 10 ms, still water).
Figures, not timings.
"""

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hil_tests.hull import Hulls  # noqa: E402
from hil_tests.hull_params import NOMINAL, THRUST_FACTOR, corners, straight_line_margin  # noqa: E402

DT_S = 0.01
SPEEDS = np.geomspace(0.005, 0.9, 40)


def steady(hulls, cmd, seconds=300.0):
    """(speed m/s, radius m, settled) per boat after ``seconds`` at the constant pairs ``cmd``."""
    h = Hulls(hulls)
    steps = int(round(seconds / DT_S))
    for k in range(steps):
        h.step(DT_S, cmd)
        if k == steps - 1 - int(10.0 / DT_S):
            before = h.nu.copy()
    u, v, r = h.nu.T
    speed = np.hypot(u, v)
    radius = np.where(np.abs(r) > 1e-12, speed / np.maximum(np.abs(r), 1e-12), np.inf)
    return speed, radius, np.abs(h.nu - before).max(axis=1) < 1e-5


def pair_on_path(hulls, s):
    """Thrust pairs (n, 2) at path parameter s in 0..2 (see the module docstring)."""
    c0 = np.array([math.sqrt(p.thrust_rev_n / p.thrust_fwd_n) for p in hulls])
    first = s <= 1.0
    cl = np.where(first, -1.0, -1.0 + 2.0 * (s - 1.0))
    cr = np.where(first, c0 + s * (1.0 - c0), 1.0)
    return np.stack([cl, cr], axis=1)


def circles(hulls, radius_m, iterations=24):
    lo, hi = np.zeros(len(hulls)), np.full(len(hulls), 2.0)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        _, radius, _ = steady(hulls, pair_on_path(hulls, mid))
        tight = radius < radius_m
        lo, hi = np.where(tight, mid, lo), np.where(tight, hi, mid)
    cmd = pair_on_path(hulls, 0.5 * (lo + hi))
    speed, radius, settled = steady(hulls, cmd)
    return speed, radius, settled, cmd


def cruise_radius(hulls):
    c = 1.0 / math.sqrt(THRUST_FACTOR)
    _, radius, _ = steady(hulls, np.tile([c, c * math.sqrt(1.001)], (len(hulls), 1)))
    return radius


def main():
    names = ["nominal", "no skeg"] + [f"corner{i:02d}" for i in range(16)]
    hulls = [NOMINAL, NOMINAL.with_(skeg_lift_n_s2pm2=0.0)] + corners()
    full_v, full_r, full_ok = steady(hulls, np.tile([-1.0, 1.0], (len(hulls), 1)))
    cruise = cruise_radius(hulls)
    c10, c25 = circles(hulls, 0.1), circles(hulls, 0.25)
    print("hull      top m/s  spin/s  min margin  cruise R m  -1/+1: R m at m/s   "
          "0.1 m circle: m/s (left, right)   0.25 m circle")

    def circ(c, i):
        speed, radius, settled, cmd = c
        return f"{speed[i]:6.3f} ({cmd[i, 0]:+5.2f},{cmd[i, 1]:+5.2f}) R {radius[i]:5.3f}{'' if settled[i] else '*'}"

    for i, (name, p) in enumerate(zip(names, hulls)):
        margin = min(straight_line_margin(p, u) for u in SPEEDS)
        print(f"{name:9s} {p.top_speed_mps():7.3f} {p.spin_rate_rps():7.2f} {margin:+11.2e} "
              f"{cruise[i]:10.0f}  {full_r[i]:6.3f} at {full_v[i]:5.3f}{'' if full_ok[i] else '*'}   "
              f"{circ(c10, i)}   {circ(c25, i)}")
    print("* still changing after 300 s (no steady turn at that pair)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
