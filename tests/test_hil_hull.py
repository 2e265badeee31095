"""The 3-DOF hull, its parameters and the ESC: physical checks (hil_tests.hull, hull_params, esc)."""

import math

import numpy as np
import pytest

from hil_tests.current import UniformCurrent
from hil_tests.esc import Esc, EscParams, permille_to_pulse_us
from hil_tests.hull import Hulls
from hil_tests.hull_params import FIELDS, NOMINAL, RANGES, corners, sample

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
    assert NOMINAL.top_speed_mps() == pytest.approx(0.446, abs=5e-4)
    assert NOMINAL.spin_rate_rps() == pytest.approx(0.53, abs=5e-3)


def test_spin_on_the_spot_rate():
    # equal forward and reverse thrust: a pure couple, the boat turns in place at spin_rate_rps
    p = NOMINAL.with_(thrust_rev_n=NOMINAL.thrust_fwd_n)
    h = settle(Hulls(p, 1), [[-1.0, 1.0]], 60.0)
    assert h.nu[0, 2] == pytest.approx(p.spin_rate_rps(), rel=1e-6)
    assert np.hypot(*h.nu[0, :2]) < 1e-12
    # the nominal hull's reverse is weaker, so it creeps forward and the Munk moment adds a little
    h = settle(Hulls(NOMINAL, 1), [[-1.0, 1.0]], 60.0)
    assert h.nu[0, 2] == pytest.approx(NOMINAL.spin_rate_rps(), rel=0.03)
    assert h.nu[0, 0] > 0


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
    for _ in range(3000):
        h.step(DT, [[0.0, 0.0]])
        e.append(kinetic_energy(h)[0])
    d = np.diff(e)
    assert (d < 0).all()
    assert e[-1] < 1e-3 * e[0]


def test_turning_at_speed_drifts_outward_in_sway():
    for cmd, sign in (([0.8, 1.0], 1), ([1.0, 0.8], -1)):
        h = settle(Hulls(NOMINAL, 1), [cmd], 30.0)
        u, v, r = h.nu[0]
        assert u > 0.01 and sign * r > 0.1
        # centre of the turn on the side r points to; sway points away from it
        assert sign * v < -1e-3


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
    assert permille_to_pulse_us([1000, -1000, 1, -1, 500, 2000]).tolist() == [
        1900, 1100, 1500, 1500, 1700, 1900]
