"""The 3-DOF hull, its parameters and the ESC: physical checks (hil_tests.hull, hull_params, esc)."""

import math

import numpy as np
import pytest

from hil_tests import hull_params as hp
from hil_tests.current import UniformCurrent
from hil_tests.esc import Esc, EscParams, permille_to_pulse_us
from hil_tests.hull import Hulls, _rates
from hil_tests.hull_params import FIELDS, NOMINAL, RANGES, corners, sample, straight_line_margin

DT = 0.01


def settle(hulls, cmd, seconds):
    for _ in range(int(round(seconds / DT))):
        hulls.step(DT, cmd)
    return hulls


def kinetic_energy(h):
    u, v, r = h.nu.T
    return 0.5 * (h.m11 * u * u + h.m22 * v * v + h.m33 * r * r)


# --- steady states -----------------------------------------------------------
@pytest.mark.parametrize("p", [NOMINAL] + corners()[::5], ids=lambda p: f"m{p.mass_kg:.3f}")
def test_full_ahead_reaches_top_speed(p):
    h = settle(Hulls(p, 1), [[1.0, 1.0]], 120.0)
    assert h.nu[0, 0] == pytest.approx(p.top_speed_mps(), rel=1e-6)
    assert abs(h.nu[0, 1]) < 1e-12 and abs(h.nu[0, 2]) < 1e-12 and abs(h.eta[0, 1]) < 1e-12


def test_nominal_figures():
    # derived here from the scaled CyberShip II figures, not read back from the code:
    # each thruster gives THRUST_FACTOR (2) times half the drag at the scaled 1 m/s,
    # D(U) = -X_u U - X_uu U^2 with X_u = -0.72253 lam^2.5, X_uu = -1.32742 lam^2
    lam = 0.25 / 1.255
    xu, xuu = -0.72253 * lam ** 2.5, -1.32742 * lam ** 2
    u0 = lam ** 0.5                                        # 0.446 m/s
    thrust = 2.0 * (-xu * u0 - xuu * u0 * u0) / 2.0         # 16.2 mN per thruster
    assert NOMINAL.thrust_fwd_n == pytest.approx(thrust, rel=1e-12)
    top = (xu + math.sqrt(xu * xu - 4 * xuu * 2 * thrust)) / (-2 * xuu)   # -xuu U^2 - xu U = 2 T
    assert top == pytest.approx(0.672, abs=5e-4)
    assert NOMINAL.top_speed_mps() == pytest.approx(top, rel=1e-9)
    # spin: arm (T_fwd + 0.6 T_fwd) = -N_r r - N_rr r^2, N_r = -1.9 lam^4.5, N_rr = -0.75 lam^5
    a, b, torque = 0.75 * lam ** 5, 1.9 * lam ** 4.5, 0.06 * 1.6 * thrust
    spin = (-b + math.sqrt(b * b + 4 * a * torque)) / (2 * a)
    assert spin == pytest.approx(0.99, abs=5e-3)
    assert NOMINAL.spin_rate_rps() == pytest.approx(spin, rel=1e-12)
    # the skeg: Y_s = -(1/2) rho pi s^2 at s = 0.04 m, 0.07 m aft
    assert NOMINAL.skeg_lift_n_s2pm2 == pytest.approx(-0.5 * 1000 * math.pi * 0.04 ** 2)
    assert NOMINAL.skeg_lift_n_s2pm2 == pytest.approx(-2.513, abs=5e-4)
    assert NOMINAL.skeg_x_m == -0.07


def test_spin_on_the_spot_rate():
    # equal forward and reverse thrust: a pure couple, the boat turns in place at spin_rate_rps
    p = NOMINAL.with_(thrust_rev_n=NOMINAL.thrust_fwd_n)
    h = settle(Hulls(p, 1), [[-1.0, 1.0]], 60.0)
    assert h.nu[0, 2] == pytest.approx(p.spin_rate_rps(), rel=1e-6)
    assert np.hypot(*h.nu[0, :2]) < 1e-12
    # the nominal hull's reverse is weaker (0.6), so it creeps forward at a few dm/s, and at that
    # speed the skeg damps the yaw by Y_s |u| x_s^2: it turns at the root of
    # -N_rr r^2 + (-N_r - Y_s |u| x_s^2) r = torque (Munk and side-slip terms are a few % here)
    h = settle(Hulls(NOMINAL, 1), [[-1.0, 1.0]], 60.0)
    u = h.nu[0, 0]
    assert 0.1 < u < 0.4
    a = -NOMINAL.n_rr
    b = -NOMINAL.n_r - NOMINAL.skeg_lift_n_s2pm2 * u * NOMINAL.skeg_x_m ** 2
    torque = NOMINAL.thruster_arm_m * (NOMINAL.thrust_fwd_n + NOMINAL.thrust_rev_n)
    assert h.nu[0, 2] == pytest.approx((-b + math.sqrt(b * b + 4 * a * torque)) / (2 * a), rel=0.1)
    assert h.nu[0, 2] < 0.5 * NOMINAL.spin_rate_rps()


def test_reverse_weaker_than_forward_by_the_ratio():
    h = Hulls(NOMINAL, 1)
    fwd, rev = h.thrust_n(np.array([[1.0, 1.0]])), h.thrust_n(np.array([[-1.0, -1.0]]))
    assert -rev[0, 0] / fwd[0, 0] == pytest.approx(NOMINAL.thrust_rev_n / NOMINAL.thrust_fwd_n)
    h = settle(h, [[-1.0, -1.0]], 120.0)
    expected = -NOMINAL.with_(thrust_fwd_n=NOMINAL.thrust_rev_n).top_speed_mps()
    assert h.nu[0, 0] == pytest.approx(expected, rel=1e-6)
    assert -h.nu[0, 0] < 0.8 * NOMINAL.top_speed_mps()


def test_motor_lag_reaches_63_percent_at_tau():
    p = NOMINAL.with_(motor_tau_s=0.2)
    h = Hulls(p, 1)
    for _ in range(20):                        # 0.2 s
        h.step(DT, [[1.0, -0.5]])
    assert h.prop[0] == pytest.approx([1 - math.exp(-1), -0.5 * (1 - math.exp(-1))], rel=1e-12)


def test_surge_time_constant_is_a_few_seconds():
    h = Hulls(NOMINAL, 1)
    top = NOMINAL.top_speed_mps()
    t = 0.0
    while h.nu[0, 0] < (1 - math.exp(-1)) * top:
        h.step(DT, [[1.0, 1.0]])
        t += DT
    assert 1.0 < t < 5.0


# --- energy and coupling ----------------------------------------------------------
def test_coasting_loses_energy_every_step():
    h = Hulls(NOMINAL, 1)
    h.nu[0] = (0.4, 0.05, 0.5)
    e = [kinetic_energy(h)[0]]
    for _ in range(6000):                       # 60 s: with the skeg it coasts straight, on surge drag
        h.step(DT, [[0.0, 0.0]])
        e.append(kinetic_energy(h)[0])
    d = np.diff(e)
    assert (d < 0).all()
    assert e[-1] < 1e-3 * e[0]


def test_turning_at_speed_drifts_outward_in_sway():
    for cmd, sign in (([0.0, 1.0], 1), ([1.0, 0.0], -1)):
        h = settle(Hulls(NOMINAL, 1), [cmd], 30.0)
        u, v, r = h.nu[0]
        assert u > 0.01 and sign * r > 0.1
        # centre of the turn on the side r points to; sway points away from it
        assert sign * v < -1e-3


# --- the skeg: directional stability and what it costs in turning ---------------------------
NO_SKEG = NOMINAL.with_(skeg_lift_n_s2pm2=0.0)
CRUISE_CMD = 1.0 / math.sqrt(hp.THRUST_FACTOR)   # the old full thrust: the scaled 1 m/s, 0.446 m/s
SPEEDS = np.geomspace(0.005, 0.9, 40)


def body_rates(p, u, v, r):
    """(m11 du/dt, m22 dv/dt, m33 dr/dt) of the compiled kernel, no thrust, still water."""
    h = Hulls(p, 1)
    _, _, _, du, dv, dr = _rates(h._pm, 0, 0.0, u, v, r, 0.0, 0.0, 0.0, 0.0, 0.0)
    return h.m11[0] * du, h.m22[0] * dv, h.m33[0] * dr


def test_skeg_force_opposes_side_slip_and_turns_the_bow_into_the_flow():
    u, v, r = 0.4, 0.02, 0.0              # moving ahead and drifting to port (+y, z up)
    ys, xs = NOMINAL.skeg_lift_n_s2pm2, NOMINAL.skeg_x_m
    _, fy, n = np.subtract(body_rates(NOMINAL, u, v, r), body_rates(NO_SKEG, u, v, r))
    assert fy < 0                         # the fin pushes against the drift
    assert n > 0                          # stern pushed to starboard: the bow swings to port, into the flow
    assert fy == pytest.approx(ys * u * v, rel=1e-12)
    assert n == pytest.approx(xs * fy, rel=1e-12)          # the lever is x_s
    # a yawing hull: the stern swings across the flow, the fin damps the yaw by Y_s |u| x_s^2
    _, fy, n = np.subtract(body_rates(NOMINAL, u, 0.0, 0.3), body_rates(NO_SKEG, u, 0.0, 0.3))
    assert fy > 0 and n == pytest.approx(ys * u * xs * xs * 0.3, rel=1e-12) and n < 0
    # lift grows with |u|: none at rest, the same going astern
    assert body_rates(NOMINAL, 0.0, v, 0.3) == body_rates(NO_SKEG, 0.0, v, 0.3)
    assert np.subtract(body_rates(NOMINAL, -u, v, r), body_rates(NO_SKEG, -u, v, r))[1] \
        == pytest.approx(ys * u * v, rel=1e-12)


@pytest.mark.parametrize("p", [NOMINAL, NO_SKEG, corners()[0], corners()[-1]],
                         ids=["nominal", "no_skeg", "corner0", "corner15"])
def test_straight_line_margin_is_the_determinant_of_the_compiled_sway_yaw_dynamics(p):
    eps = 1e-9                                # the |v| v, |r| r terms add O(eps) to the slope
    for u in (0.05, 0.446, 0.9, -0.05, -0.3):
        dv = [(np.subtract(body_rates(p, u, eps * a, eps * b), body_rates(p, u, -eps * a, -eps * b))
               / (2 * eps))[1:] for a, b in ((1, 0), (0, 1))]
        jac = np.array(dv).T                  # rows (m22 dv, m33 dr), columns (v, r)
        assert np.linalg.det(jac) == pytest.approx(straight_line_margin(p, u), rel=1e-6)
        assert np.trace(jac) < 0
        # margin > 0 <=> both eigenvalues of M^-1 A in the left half plane
        m = np.diag([p.mass_kg - p.y_vdot_kg, p.inertia_z_kgm2 - p.n_rdot_kgm2])
        stable = (np.linalg.eigvals(np.linalg.solve(m, jac)).real < 0).all()
        assert stable == (straight_line_margin(p, u) > 0)


def test_every_hull_of_the_ranges_is_straight_line_stable_at_every_speed():
    rng = np.random.default_rng(11)
    hulls = [NOMINAL] + corners() + [sample(rng) for _ in range(300)]
    worst = min(straight_line_margin(p, u) for p in hulls for u in SPEEDS)
    assert worst > 0
    # the documented instability: without the skeg the Munk moment wins at cruise and above
    for u in (0.2, 0.446, 0.672):
        assert straight_line_margin(NO_SKEG, u) < 0
    # astern the skeg leads: the hull is unstable going backwards above a few cm/s, as boats are
    assert straight_line_margin(NOMINAL, -0.01) > 0 and straight_line_margin(NOMINAL, -0.2) < 0


def imbalanced_cruise(p, seconds=60.0):
    h = Hulls(p, 1)
    cmd = [[CRUISE_CMD, CRUISE_CMD * math.sqrt(1.001)]]    # right thruster 0.1 % stronger
    return settle(h, cmd, seconds)


def test_a_small_thrust_imbalance_bends_the_course_only_slightly():
    h = imbalanced_cruise(NOMINAL)
    u, v, r = h.nu[0]
    assert u == pytest.approx(0.446, rel=0.01)
    assert abs(v) < 1e-4 and r > 0                          # turns to the weaker side's opposite, gently
    assert u / r > 5.0                                      # turn radius over 5 m (it is some km)
    # without the skeg the same imbalance ends in a spin: the old, unstable hull
    h = imbalanced_cruise(NO_SKEG)
    u, v, r = h.nu[0]
    assert r > 0.3 and np.hypot(u, v) / r < 0.5 and u < 0.2 and abs(v) > 0.01


def steady_turns(p, cmds, seconds=300.0):
    """Hulls of ``p`` after ``seconds`` at the constant pairs ``cmds`` (one boat each), and the
    largest change of any velocity over the last 10 s. Slow: at a few cm/s the surge lag is 16 s."""
    h = Hulls(p, len(cmds))
    steps = int(round(seconds / DT))
    for k in range(steps):
        h.step(DT, cmds)
        if k == steps - 1 - int(10.0 / DT):
            before = h.nu.copy()
    return h, np.abs(h.nu - before).max()


def circling_pair(p, radius_m, rounds=3, n=16):
    """Right thruster command that with the left full astern circles ``radius_m``.

    From no net thrust (radius 0) to full ahead (the full-differential radius, 0.58 m on the
    nominal hull) the radius grows; ``n`` candidates per round simulated together, the bracket
    narrowed each round. Not necessarily the fastest circle of that radius."""
    lo, hi = math.sqrt(p.thrust_rev_n / p.thrust_fwd_n), 1.0
    for _ in range(rounds):
        cr = np.linspace(lo, hi, n)
        h, _ = steady_turns(p, np.stack([np.full(n, -1.0), cr], axis=1))
        radius = np.hypot(h.nu[:, 0], h.nu[:, 1]) / h.nu[:, 2]
        k = int(np.searchsorted(radius, radius_m))     # radius[k - 1] < radius_m <= radius[k]
        assert 0 < k < n and (np.diff(radius) > 0).all()
        lo, hi = cr[k - 1], cr[k]
    return 0.5 * (lo + hi)


def test_the_nominal_hull_holds_a_01_m_circle_at_a_useful_speed():
    # full differential at full ahead turns wider than 0.1 m (weak reverse: it creeps forward)
    h, _ = steady_turns(NOMINAL, [[-1.0, 1.0]])
    u, v, r = h.nu[0]
    assert np.hypot(u, v) / r > 0.1
    cr = circling_pair(NOMINAL, 0.1)
    h, change = steady_turns(NOMINAL, [[-1.0, cr]])
    assert change < 1e-5                                    # a steady turn (3e-6 in 10 s), not a transient
    u, v, r = h.nu[0]
    speed = np.hypot(u, v)
    assert speed / r == pytest.approx(0.1, abs=1e-3)
    assert speed > 0.05                                     # 6.2 cm/s
    # and it holds the circle: one revolution of the path stays on 0.1 m
    xy = []
    for _ in range(int(2 * math.pi / r / DT)):
        h.step(DT, [[-1.0, cr]])
        xy.append(h.eta[0, :2].copy())
    xy = np.array(xy)
    d = np.hypot(*(xy - xy.mean(axis=0)).T)
    assert np.abs(d - 0.1).max() < 1e-3


# --- numerics --------------------------------------------------------------------
def manoeuvre(dt, seconds=6.0):
    h = Hulls(NOMINAL, 1)
    switch = int(round(2.0 / dt))
    for k in range(int(round(seconds / dt))):
        h.step(dt, [[1.0, 0.2 if k >= switch else 1.0]])
    return np.concatenate([h.eta[0], h.nu[0]])


def test_rk4_converges_at_fourth_order():
    a, b, c = manoeuvre(0.04), manoeuvre(0.02), manoeuvre(0.01)
    ratio = np.abs(a - b).max() / np.abs(b - c).max()
    assert 12 < ratio < 20                      # 2^4 = 16
    assert np.abs(b - c).max() < 1e-6


def test_vectorised_equals_boat_by_boat():
    hulls = corners()[::2]              # light and heavy, weak and strong, fast and slow motors
    rng = np.random.default_rng(5)
    cmds = rng.uniform(-1, 1, (400, len(hulls), 2))
    fleet = Hulls(hulls)
    single = [Hulls([p]) for p in hulls]
    for i, s in enumerate(single):
        fleet.place(i, i * 0.5, 1.0, 0.1 * i)
        s.place(0, i * 0.5, 1.0, 0.1 * i)
    cur = UniformCurrent(0.03, -0.01)
    for k in range(cmds.shape[0]):
        fleet.step(DT, cmds[k], current=cur)
        for i, s in enumerate(single):
            s.step(DT, cmds[k, i:i + 1], current=cur)
    for i, s in enumerate(single):
        assert np.array_equal(fleet.eta[i], s.eta[0])
        assert np.array_equal(fleet.nu[i], s.nu[0])


def test_any_callable_current_gives_the_compiled_fields_result():
    cur = UniformCurrent(0.05, 0.02)
    a, b = Hulls(NOMINAL, 2), Hulls(NOMINAL, 2)
    for _ in range(300):
        a.step(DT, [[1.0, 0.4], [0.2, -0.3]], current=cur)
        b.step(DT, [[1.0, 0.4], [0.2, -0.3]], current=lambda x, y: cur(x, y))
    assert np.abs(a.eta - b.eta).max() < 1e-12 and np.abs(a.nu - b.nu).max() < 1e-12


def test_yaw_stays_wrapped():
    h = settle(Hulls(NOMINAL, 1), [[-1.0, 1.0]], 30.0)
    assert -math.pi <= h.eta[0, 2] < math.pi


def test_misuse_fails_fast():
    h = Hulls(NOMINAL, 2)
    with pytest.raises(ValueError, match="shape"):
        h.step(DT, [[1.0, 1.0]])
    with pytest.raises(ValueError, match="NaN"):
        h.step(DT, [[1.0, np.nan], [0, 0]])
    with pytest.raises(ValueError, match="dt_s"):
        h.step(0.0, [[1.0, 1.0], [0, 0]])
    with pytest.raises(ValueError, match="n boats"):
        Hulls(NOMINAL)
    with pytest.raises(ValueError, match="x_u"):
        Hulls(NOMINAL.with_(x_u=0.1), 1)


# --- parameters ---------------------------------------------------------------------
def test_every_sampled_and_corner_hull_validates_and_stays_in_range():
    rng = np.random.default_rng(1)
    hulls = [sample(rng) for _ in range(200)] + corners()
    assert len(corners()) == 16
    for p in hulls:
        p.validate()
        for name, (lo, hi) in RANGES.items():
            v = getattr(p, name)
            if name == "motor_tau_s":
                assert lo <= v <= hi
            elif name == "thrust_rev_n":
                assert lo * p.thrust_fwd_n - 1e-15 <= v <= hi * p.thrust_fwd_n + 1e-15
            else:
                nom = getattr(NOMINAL, name)
                assert min(lo * nom, hi * nom) - 1e-15 <= v <= max(lo * nom, hi * nom) + 1e-15
        assert p.x_udot_kg == pytest.approx(-0.1 * p.mass_kg)
        assert p.n_rdot_kgm2 == pytest.approx(-1.7 * p.inertia_z_kgm2)
    assert set(FIELDS) >= set(RANGES)


def test_sample_is_reproducible_by_seed():
    a = sample(np.random.default_rng(3))
    assert a == sample(np.random.default_rng(3)) and a != sample(np.random.default_rng(4))


# --- ESC ---------------------------------------------------------------------------------
def armed_esc(n=1, t_arm=0.6):
    esc = Esc((n,))
    for t in np.arange(0.0, t_arm, 0.02):
        esc.command(np.full(n, 1500.0), t)
    return esc, t_arm


def test_esc_starts_disarmed_and_arms_after_neutral():
    esc = Esc((1,))
    assert esc.command([1700.0], 0.0)[0] == 0.0
    esc.command([1500.0], 0.02)
    assert esc.command([1700.0], 0.3)[0] == 0.0          # neutral too short
    esc, t = armed_esc()
    assert esc.command([1700.0], t)[0] > 0


def test_esc_dead_band_linear_range_and_saturation():
    p = EscParams()
    esc, t = armed_esc(8)
    pulses = np.array([1500 + p.dead_band_us - 1, 1500 - p.dead_band_us + 1, 1500 + p.dead_band_us,
                       1710, 1290, 1900, 2150, 1000])
    out = esc.command(pulses, t)
    assert out[:3].tolist() == [0.0, 0.0, 0.0]
    half = (210 - p.dead_band_us) / (p.span_us - p.dead_band_us)
    assert out[3] == pytest.approx(half) and out[4] == pytest.approx(-half)
    assert out[5:].tolist() == [1.0, 1.0, -1.0]


def test_esc_lost_signal_stops_and_needs_neutral_to_rearm():
    p = EscParams()
    esc, t = armed_esc()
    assert esc.command([1900.0], t)[0] == 1.0
    assert esc.command([np.nan], t + p.signal_timeout_s * 0.5)[0] == 1.0   # a gap shorter than the timeout
    assert esc.command([np.nan], t + p.signal_timeout_s * 1.5)[0] == 0.0   # lost
    t2 = t + 1.0
    assert esc.command([1900.0], t2)[0] == 0.0                               # back, but disarmed
    for k in range(30):
        esc.command([1500.0], t2 + 0.02 * (k + 1))
    assert esc.command([1900.0], t2 + 0.02 * 31)[0] == 1.0


def test_esc_ignores_a_glitch_pulse():
    esc, t = armed_esc()
    assert esc.command([1710.0], t)[0] > 0
    held = esc.command([1710.0], t + 0.02)[0]
    assert esc.command([3000.0], t + 0.04)[0] == held       # out of the valid range: held
    assert esc.command([1500.0], t + 0.06)[0] == 0.0


def test_permille_to_pulse_as_the_boats_drive_it():
    from hil_tests.agents.base import permille_to_pulse_us as hw_machine_pulse

    cmds = [1000, -1000, 1, -1, -3, 500, 2000, -2000, 37, -37]
    assert permille_to_pulse_us(cmds).tolist() == [hw_machine_pulse(c) for c in cmds]
    assert permille_to_pulse_us([-1, 1]).tolist() == [1499, 1500]   # floor, as MicroPython
