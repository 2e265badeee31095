"""The boats' circle guidance (onboard/flotboat/guidance.py, imported under
CPython with the MicroPython shim) on the 3-DOF hull of hil_tests.hull driven
through the ESC model: the boat sees only its pose at 20 Hz (here with 2 mm of
noise), runs every CONTROL_PERIOD_MS, and must reach its circle from the four
corners of the 4.5 m x 3.0 m tank and then hold the radius within +-3 cm
(from SETTLE_S after capture), going round the way it was told.

Hulls: the nominal one, every corner of hull_params.corners() and hulls drawn
from hull_params.RANGES; radii 0.1 / 0.25 / 0.5 m, both directions. All boats
of a sweep run in one vectorised Hulls. bench/guidance_sweep.py runs more
random hulls and prints the figures (docs/onboard.md).
"""

import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
# FLOTILLA_ONBOARD_DIR: another copy of onboard/ (a mutant's, boat_mutants/judge.py)
ONBOARD = Path(os.environ.get("FLOTILLA_ONBOARD_DIR") or ROOT / "onboard")
sys.path[:0] = [str(ONBOARD / "host"), str(ONBOARD)]
import cpython_shim  # noqa: E402

cpython_shim.install()
from flotboat import config as C  # noqa: E402
from flotboat import guidance as G  # noqa: E402

from hil_tests import hull_params as HP  # noqa: E402
from hil_tests.esc import Esc, permille_to_pulse_us  # noqa: E402
from hil_tests.hull import Hulls  # noqa: E402

TANK_M = (4.5, 3.0)
CENTRE = (2.25, 1.5)
STARTS = [(0.3, 0.3, 0.0), (4.2, 2.7, 2.0), (0.3, 2.7, -1.0), (4.2, 0.3, 3.0)]
RADII = (0.1, 0.25, 0.5)
HOLD_M = 0.03
CAPTURE_M = 0.08    # the boat's CIRCLE state starts at |d - R| < 8 cm (docs/onboard.md)
SETTLE_S = 30.0     # the radius is held from this long after capture
DURATION_S = 120.0
SPEED_FLOOR_MPS = {0.1: 0.03, 0.25: 0.08, 0.5: 0.12}   # nominal hull, along the circle


def fly(cases, duration_s, noise_m, seed=0, external=None, settle_s=SETTLE_S):
    """cases: [(HullParams, (x, y, yaw) start, (cx, cy, R, direction))];
    external: (n, 3) constant body force X N, Y N, moment N m (or None).
    Returns per case (capture time s or None, worst |d - R| m from settle_s
    after capture on, angle turned round the centre then rad, mean speed along
    the circle then m/s, top surge speed before capture m/s)."""
    n = len(cases)
    rng = np.random.default_rng(seed)
    hull = Hulls([c[0] for c in cases])
    for i, c in enumerate(cases):
        hull.place(i, *c[1])
    esc = Esc((n, 2))
    guides = [G.Guidance() for _ in cases]
    circling = [False] * n
    t_cap = [None] * n
    worst = [0.0] * n
    ang0 = [None] * n
    turned = [0.0] * n
    top = [0.0] * n
    ctl = C.CONTROL_PERIOD_MS / 1000.0
    cmd = np.zeros((n, 2))
    t = 0.0
    for k in range(int(duration_s / ctl)):
        noise = rng.normal(0.0, noise_m, (n, 2)) if noise_m else np.zeros((n, 2))
        for i, (_, _, (cx, cy, r, d)) in enumerate(cases):
            x, y, yaw = (float(v) for v in hull.eta[i])
            g = guides[i]
            g.observe(x + noise[i, 0], y + noise[i, 1], yaw, ctl)
            if t < C.ESC_ARM_MS / 1000.0:
                cmd[i] = (0, 0)
                continue
            left, right, dist = g.command(cx, cy, r, d, 0.0, circling[i], ctl)
            if not circling[i] and abs(dist - r) < CAPTURE_M:
                circling[i], t_cap[i] = True, t
            cmd[i] = (left, right)
        pulse = permille_to_pulse_us(cmd)
        for _ in range(5):
            hull.step(0.01, esc.command(pulse, t), external=external)
            t += 0.01
        for i, (_, _, (cx, cy, r, d)) in enumerate(cases):
            if t_cap[i] is None:
                top[i] = max(top[i], float(hull.nu[i, 0]))
            elif t - t_cap[i] >= settle_s:
                dx, dy = hull.eta[i, 0] - cx, hull.eta[i, 1] - cy
                worst[i] = max(worst[i], abs(math.hypot(dx, dy) - r))
                a = math.atan2(dy, dx)
                if ang0[i] is not None:
                    turned[i] += math.atan2(math.sin(a - ang0[i]), math.cos(a - ang0[i]))
                ang0[i] = a
    speed = [abs(a) * c[2][2] / (t - tc - settle_s) if tc is not None and t - tc > settle_s else 0.0
             for a, c, tc in zip(turned, cases, t_cap)]
    return t_cap, worst, turned, speed, top


def sweep(hulls, duration_s=DURATION_S, noise_m=0.002, starts=STARTS, radii=RADII, external=None,
          settle_s=SETTLE_S):
    cases = [(p, s, (CENTRE[0], CENTRE[1], r, d)) for p in hulls for s in starts
             for r in radii for d in (1, -1)]
    ext = None if external is None else np.tile(np.asarray(external, float), (len(cases), 1))
    return cases, fly(cases, duration_s, noise_m, external=ext, settle_s=settle_s)


def _check(cases, result, hold_m):
    t_cap, worst, turned = result[:3]
    bad = []
    for (p, s, (cx, cy, r, d)), tc, w, a in zip(cases, t_cap, worst, turned):
        what = f"R={r} dir={d:+d} start={s}"
        if tc is None:
            bad.append(f"{what}: never reached the circle")
        elif w > hold_m:
            bad.append(f"{what}: |d - R| up to {w * 1000:.0f} mm after capture at {tc:.0f} s")
        elif a * d < 0.5:
            bad.append(f"{what}: went {a:+.2f} rad round the centre (direction {d:+d})")
    return bad


@pytest.fixture(scope="module")
def nominal():
    return sweep([HP.NOMINAL])


def test_nominal_hull_reaches_and_holds_every_circle_from_every_corner(nominal):
    cases, result = nominal
    bad = _check(cases, result, HOLD_M)
    print(f"nominal hull: worst |d - R| {max(result[1]) * 1000:.1f} mm, "
          f"last capture {max(result[0]):.0f} s")
    assert not bad, "\n".join(bad)


def test_nominal_hull_goes_at_useful_speeds(nominal):
    """Transit at 0.18 m/s or more, on the circle within 16.5 s of the start
    from every tank corner (measured <= 15.3 s for up to 2.2 m, turn
    included; 18.4 s with a third of GO_SLOWDOWN_PER_S), and round the
    circle at least at SPEED_FLOOR_MPS (docs/onboard.md: 0.038 / 0.091 /
    0.139 m/s measured): the schedule and the governor must not leave the
    nominal hull crawling."""
    cases, (t_cap, _, _, speed, top) = nominal
    for (p, s, (cx, cy, r, d)), tc, v, vt in zip(cases, t_cap, speed, top):
        assert tc <= 16.5, f"R={r} dir={d:+d} start={s}: on the circle only {tc:.1f} s after the start"
        assert v >= SPEED_FLOOR_MPS[r], f"R={r} dir={d:+d} start={s}: {v:.3f} m/s round the circle"
        assert vt >= 0.18, f"R={r} start={s}: transit at {vt:.3f} m/s at most"


def test_hull_corners_reach_and_hold():
    """Every corner of hull_params.corners() (light/heavy, little/much
    damping, weak/strong thrust, 0.05/0.3 s motors), every radius and
    direction, from the four corners of the tank."""
    cases, result = sweep(HP.corners())
    print(f"corners: worst |d - R| {max(result[1]) * 1000:.1f} mm")
    bad = _check(cases, result, HOLD_M)
    assert not bad, "\n".join(bad[:20])


def test_random_hulls_reach_and_hold():
    """Hulls drawn from hull_params.RANGES (seeded), every radius, direction and start."""
    rng = np.random.default_rng(20240608)
    hulls = [HP.sample(rng) for _ in range(12)]
    cases, result = sweep(hulls)
    print(f"random hulls: worst |d - R| {max(result[1]) * 1000:.1f} mm")
    bad = _check(cases, result, HOLD_M)
    assert not bad, "\n".join(bad[:20])


def test_steady_yaw_moment_is_taken_up_by_the_integral():
    """A constant yaw moment (a fouled propeller, weed on the skeg) of 15 % of
    the nominal hull's full differential moment leaves a standing radial
    error of ~14 mm with the feed-forward and the PD alone; the integral of
    the radial error must remove it: within 5 mm from 15 s after capture
    (measured 1.8 mm; 7 mm with a third of the integral gain)."""
    p = HP.NOMINAL
    moment = 0.15 * p.thruster_arm_m * (p.thrust_fwd_n + p.thrust_rev_n)
    for sign in (1, -1):
        cases, result = sweep([p], starts=STARTS[:1], external=(0.0, 0.0, sign * moment), settle_s=15.0)
        bad = _check(cases, result, 0.005)
        assert not bad, f"moment {sign * moment:+.2e} N m:\n" + "\n".join(bad)


def test_turning_on_the_spot_toward_a_task_is_damped():
    """Sent to a task 4 m behind it, every hull (nominal and corners) turns
    to face it within 14 s (the weak-thrust, much-damped hulls spin at
    0.39 rad/s at most) and overshoots the bearing by at most 0.45 rad
    (measured 0.385 rad on the worst corner, a light low-damped hull with a
    0.3 s motor; 0.52 rad with a third of the yaw-rate damping)."""
    hulls = [HP.NOMINAL] + HP.corners()
    n = len(hulls)
    hull = Hulls(hulls)
    tx, ty = 4.3, 1.5
    for i in range(n):
        hull.place(i, 0.3, 1.5, (math.pi - 0.3) * (1 if i % 2 else -1))
    esc = Esc((n, 2))
    guides = [G.Guidance() for _ in range(n)]
    cmd = np.zeros((n, 2))
    ctl = C.CONTROL_PERIOD_MS / 1000.0
    side = [None] * n
    over = [0.0] * n
    err_14s = [None] * n
    t = 0.0
    for _ in range(int(16.0 / ctl)):
        for i in range(n):
            x, y, yaw = (float(v) for v in hull.eta[i])
            guides[i].observe(x, y, yaw, ctl)
            if t < C.ESC_ARM_MS / 1000.0:
                continue
            left, right, _ = guides[i].command(tx, ty, 0.25, 1, 0.0, False, ctl)
            cmd[i] = (left, right)
            e = G.wrap_pi(math.atan2(ty - y, tx - x) - yaw)
            side[i] = side[i] or math.copysign(1.0, e)
            over[i] = max(over[i], -e * side[i])
            if err_14s[i] is None and t >= 14.0:
                err_14s[i] = abs(e)
        pulse = permille_to_pulse_us(cmd)
        for _ in range(5):
            hull.step(0.01, esc.command(pulse, t))
            t += 0.01
    print(f"worst overshoot {max(over):.3f} rad, worst heading error at 14 s {max(err_14s):.3f} rad")
    for i in range(n):
        assert err_14s[i] <= 0.35, f"hull {i}: heading error {err_14s[i]:.2f} rad after 14 s"
        assert over[i] <= 0.45, f"hull {i}: overshot the bearing by {over[i]:.2f} rad"


def test_speed_schedule_grows_with_the_radius():
    assert G.circle_speed(0.1, 0.0) < G.circle_speed(0.25, 0.0) < G.circle_speed(0.5, 0.0) \
        <= C.CIRCLE_SPEED_MMPS / 1000.0
    assert G.circle_speed(0.5, 0.02) == 0.02   # a commanded speed below the schedule is kept


def test_mixer_sqrt_thrust_reverse_and_esc_dead_band():
    assert G.mix_forces(0.0, 0.0) == (0, 0)
    assert G.mix_forces(2.0, 0.0) == (1000, 1000)          # full force, full command
    left, right = G.mix_forces(0.5, 0.0)                    # a quarter of the force each side
    db = C.ESC_DEAD_BAND_PERMILLE
    assert left == right == round(db + 0.5 * (1000 - db))   # sqrt(0.25) of the span
    left, right = G.mix_forces(-2 * C.REVERSE_THRUST_PERMILLE / 1000.0, 0.0)
    assert left == right == -1000                           # full reverse force
    left, right = G.mix_forces(0.0, 10.0)                   # surge first: no net force
    assert left == -1000 and right == round(db + math.sqrt(C.REVERSE_THRUST_PERMILLE / 1000.0) * (1000 - db))
    # surge first at 0.8 of one thruster's force: there the forward side's full
    # thrust is the limit (turn room 2 - 0.8 = 1.2, sides -0.2 and 1.0), not the
    # reverse side's (0.8 + 2 * 0.4 = 1.6 would ask 1.2 of the forward side)
    left, right = G.mix_forces(0.8, 10.0)
    assert right == 1000 and left == -round(db + math.sqrt(0.2 / (C.REVERSE_THRUST_PERMILLE / 1000.0)) * (1000 - db))
    assert G.turn_room(0.8) == pytest.approx(1.2) and G.turn_room(0.2) == pytest.approx(1.0)
