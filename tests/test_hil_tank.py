"""Tank walls, contacts, current fields, disturbances and the Physics step (hil_tests.tank, current,
disturbance, physics)."""

import math

import numpy as np
import pytest

from hil_tests.current import FlowTankCurrent, UniformCurrent
from hil_tests.disturbance import Disturbance
from hil_tests.hull import Hulls
from hil_tests.hull_params import NOMINAL, RANGES
from hil_tests.physics import Physics, from_simulation
from hil_tests.tank import SITES, Tank

DT = 0.01
R = NOMINAL.hull_radius_m


def physics(n, walls="stop", restitution=0.5, current=None, disturbance=None):
    return Physics(Hulls(NOMINAL, n), Tank(4.5, 3.0, n, walls, restitution), current, disturbance)


def run(ph, pulse, seconds, t0=0.0):
    """Step ``ph`` with a fixed (n, 2) pulse array for ``seconds``; returns the end time."""
    k0 = int(round(t0 / DT))
    for k in range(int(round(seconds / DT))):
        ph.step(DT, (k0 + k) * DT, pulse)
    return t0 + seconds


def arm(ph, t0=0.0):
    return run(ph, np.full((ph.n, 2), 1500.0), 0.6, t0)


# --- walls -------------------------------------------------------------------------
def test_stop_wall_holds_the_boat_and_counts_one_touch_while_pressed():
    ph = physics(1)
    ph.place(0, 3.5, 1.5, 0.0)
    t = arm(ph)
    xs = []
    for k in range(1500):                                  # 15 s full ahead into the x = 4.5 wall
        ph.step(DT, t + k * DT, np.array([[1900.0, 1900.0]]))
        xs.append(ph.x[0])
    t += 15.0
    assert max(xs) <= 4.5 - R + 1e-12
    assert ph.x[0] == pytest.approx(4.5 - R)
    assert abs(ph.velocity_over_ground()[0, 0]) < 1e-9
    assert ph.wall_contacts.tolist() == [1]
    t = run(ph, np.array([[1100.0, 1100.0]]), 5.0, t)       # back off
    assert ph.x[0] < 4.5 - R - 0.2 and ph.tank.touching_wall().tolist() == [False]
    run(ph, np.array([[1900.0, 1900.0]]), 10.0, t)          # and hit it again
    assert ph.wall_contacts.tolist() == [2]


def test_sliding_along_a_wall_is_one_touch():
    ph = physics(1)
    ph.place(0, 1.0, 3.0 - R - 0.05, 0.3)                  # heading along +x, angled into y = 3 wall
    t = arm(ph)
    touching, xs = [], []
    for k in range(350):
        ph.step(DT, t + k * DT, np.array([[1900.0, 1900.0]]))
        touching.append(ph.tank.touching_wall()[0])
        xs.append(ph.x[0])
    first = touching.index(True)
    assert all(touching[first:]) and xs[-1] - xs[first] > 0.15   # slid 15 cm along it
    assert ph.wall_contacts.tolist() == [1]


def test_bounce_reverses_the_normal_velocity_times_restitution():
    ph = physics(1, walls="bounce", restitution=0.5)
    ph.place(0, 4.5 - R - 0.001, 1.5, 0.0)
    ph.hulls.nu[0] = (0.3, 0.0, 0.0)
    before = ph.velocity_over_ground()[0]
    ph.step(DT, 0.0, np.full((1, 2), np.nan))
    after = ph.velocity_over_ground()[0]
    assert after[0] == pytest.approx(-0.5 * before[0], rel=0.02)
    assert ph.x[0] <= 4.5 - R
    assert ph.wall_contacts.tolist() == [1]


def test_boat_boat_contact_counted_once_per_touch_and_no_passing_through():
    ph = physics(2)
    ph.place(0, 1.5, 1.5, 0.0)
    ph.place(1, 3.0, 1.5, math.pi)
    t = arm(ph)
    gaps = []
    for k in range(1000):                                   # 10 s head-on, both full ahead
        ph.step(DT, t + k * DT, np.full((2, 2), 1900.0))
        gaps.append(math.dist(ph.poses()[0, :2], ph.poses()[1, :2]))
    t += 10.0
    assert min(gaps) >= 2 * R - 1e-9                       # overlap resolved every step
    assert ph.x[0] < ph.x[1]
    assert ph.boat_contacts_per_boat.tolist() == [1, 1]
    assert ph.boat_contacts == 1
    t = run(ph, np.full((2, 2), 1100.0), 4.0, t)            # both back off
    assert math.dist(ph.poses()[0, :2], ph.poses()[1, :2]) > 2 * R + 0.1
    run(ph, np.full((2, 2), 1900.0), 8.0, t)                # and meet again
    assert ph.boat_contacts_per_boat.tolist() == [2, 2]
    assert ph.boat_contacts == 2


def test_boat_boat_momentum_conserved_in_a_collision():
    ph = physics(2, walls="bounce", restitution=1.0)
    ph.place(0, 2.0, 1.5, 0.0)
    ph.place(1, 2.0 + 2 * R + 0.001, 1.5, 0.0)
    ph.hulls.nu[0] = (0.3, 0.0, 0.0)
    ph.step(DT, 0.0, np.full((2, 2), np.nan))
    v = ph.velocity_over_ground()[:, 0]
    assert v[1] > 0.25 and abs(v[0]) < 0.05                 # equal masses, elastic: velocities swap


def test_tank_for_site():
    t = Tank.for_site("mcoste_tank", 3)
    assert (t.length_m, t.width_m) == SITES["mcoste_tank"] == (4.5, 3.0)
    t = Tank.for_site("simulation", 3, size_m=(20.0, 10.0))
    assert (t.length_m, t.width_m) == (20.0, 10.0)
    with pytest.raises(ValueError, match="site_size_m"):
        Tank.for_site("simulation", 3)
    with pytest.raises(ValueError, match="stop' or 'bounce"):
        Tank(4.5, 3.0, 1, walls="sticky")


def test_place_outside_the_tank_fails_fast():
    ph = physics(1)
    with pytest.raises(ValueError, match="not inside"):
        ph.place(0, 4.45, 1.0, 0.0)


# --- current -------------------------------------------------------------------------
def test_uniform_current_carries_a_drifting_boat_at_its_speed():
    cur = UniformCurrent(0.05, -0.02)
    ph = physics(1, current=cur)
    ph.place(0, 1.0, 1.5, 0.7)
    ph.hulls.nu[0, :2] = [-0.05 * math.cos(0.7) + 0.02 * math.sin(0.7),
                          0.05 * math.sin(0.7) + 0.02 * math.cos(0.7)]   # at rest over ground
    assert np.abs(ph.velocity_over_ground()).max() < 1e-12
    run(ph, np.full((1, 2), np.nan), 60.0)
    assert ph.velocity_over_ground()[0] == pytest.approx([0.05, -0.02], abs=2e-3)


def test_flow_tank_profile():
    f = FlowTankCurrent(0.1, 3.0, boundary_layer_m=0.3)
    v = f(np.full(5, 2.0), np.array([0.0, 0.15, 0.3, 1.5, 2.85]))
    assert v[:, 1].tolist() == [0.0] * 5
    assert v[:, 0] == pytest.approx([0.0, 0.1 * 0.5 ** (1 / 7), 0.1, 0.1, 0.1 * 0.5 ** (1 / 7)])
    with pytest.raises(ValueError, match="boundary layer"):
        FlowTankCurrent(0.1, 3.0, boundary_layer_m=2.0)


# --- disturbances -------------------------------------------------------------------------
def test_disturbance_stationary_std_and_correlation_time():
    sigma, tau = (2e-3, 1e-3, 5e-5), 0.5
    d = Disturbance(4000, sigma, tau, np.random.default_rng(7))
    start = d.step(DT).copy()
    assert start.std(axis=0) == pytest.approx(sigma, rel=0.05)
    for _ in range(int(round(tau / DT)) - 1):
        d.step(DT)
    end = d.value
    assert end.std(axis=0) == pytest.approx(sigma, rel=0.05)
    corr = [np.corrcoef(start[:, j], end[:, j])[0, 1] for j in range(3)]
    assert corr == pytest.approx([math.exp(-(tau - DT) / tau)] * 3, abs=0.05)


def test_disturbance_reproducible_by_seed():
    def draw(seed):
        d = Disturbance(3, (1e-3, 1e-3, 1e-4), 2.0, np.random.default_rng(seed))
        return np.array([d.step(DT).copy() for _ in range(2000)])
    a = draw(11)
    assert np.array_equal(a, draw(11)) and not np.allclose(a, draw(12))
    with pytest.raises(TypeError, match="Generator"):
        Disturbance(3, (1e-3, 1e-3, 1e-4), 2.0, 11)


def test_disturbance_moves_a_boat_and_replays():
    def end(seed):
        rng = np.random.default_rng(seed)
        ph = physics(1, disturbance=Disturbance(1, (2e-3, 2e-3, 1e-4), 1.0, rng))
        ph.place(0, 2.0, 1.5, 0.0)
        run(ph, np.full((1, 2), np.nan), 20.0)
        return ph.poses()[0]
    a = end(1)
    assert np.hypot(a[0] - 2.0, a[1] - 1.5) > 0.01
    assert np.array_equal(a, end(1)) and not np.array_equal(a, end(2))


# --- Physics ---------------------------------------------------------------------------------
def test_no_pulse_means_no_thrust():
    ph = physics(1)
    ph.place(0, 2.0, 1.5, 0.0)
    run(ph, np.full((1, 2), np.nan), 5.0)
    assert ph.poses()[0].tolist() == [2.0, 1.5, 0.0]


def test_pulses_drive_the_boat_to_top_speed_through_the_esc():
    ph = Physics(Hulls(NOMINAL, 1), Tank(60.0, 3.0, 1))
    ph.place(0, 1.0, 1.5, 0.0)
    t = arm(ph)
    run(ph, np.array([[1900.0, 1900.0]]), 40.0, t)
    assert ph.prop_cmd.tolist() == [[1.0, 1.0]]
    assert ph.velocity_over_ground()[0, 0] == pytest.approx(NOMINAL.top_speed_mps(), rel=1e-3)


def test_from_simulation_reads_the_section():
    rng = np.random.default_rng(0)
    ph = from_simulation("simulation", 4, {
        "site_size_m": [10, 6], "walls": "bounce", "restitution": 0.3,
        "current": {"flow_tank": {"speed_mps": 0.05, "boundary_layer_m": 0.5}},
        "disturbance": {"sigma": [1e-3, 1e-3, 6e-5], "tau_s": 2.0},
        "hull": {"motor_tau_s": 0.2}, "hull_spread": False}, rng)
    assert (ph.tank.length_m, ph.tank.width_m, ph.tank.walls, ph.tank.restitution) == (10, 6, "bounce", 0.3)
    assert ph.current.params.tolist() == [0.05, 0.5, 6.0]
    assert ph.hulls.motor_tau.tolist() == [0.2] * 4
    assert ph.disturbance.tau_s == 2.0
    spread = from_simulation("mcoste_tank", 4, {"hull_spread": True}, rng)
    assert len({p.mass_kg for p in spread.hulls.params}) == 4
    assert from_simulation("mcoste_tank", 2, None, rng).current is None


def test_from_simulation_takes_the_skeg_like_any_hull_field():
    rng = np.random.default_rng(2)
    ph = from_simulation("mcoste_tank", 2, {"hull": {"skeg_lift_n_s2pm2": -1.0, "skeg_x_m": -0.1}}, rng)
    assert ph.hulls.skeg_y.tolist() == [-1.0, -1.0] and ph.hulls.skeg_x.tolist() == [-0.1, -0.1]
    # the override reaches the dynamics: a skegless boat yawing at speed keeps more of its yaw
    runs = {}
    for name, hull in (("skeg", None), ("none", {"skeg_lift_n_s2pm2": 0.0})):
        ph = from_simulation("mcoste_tank", 1, {"hull": hull}, rng)
        ph.place(0, 1.0, 1.5, 0.0)
        ph.hulls.nu[0] = (0.4, 0.0, 0.5)
        run(ph, np.full((1, 2), np.nan), 0.5)
        runs[name] = ph.hulls.nu[0, 2]
    assert runs["none"] > runs["skeg"] > 0
    # spread around an overridden base keeps the skeg within its (narrow) range of that base
    lo, hi = RANGES["skeg_x_m"]
    spread = from_simulation("mcoste_tank", 8, {"hull": {"skeg_x_m": -0.1}, "hull_spread": True}, rng)
    xs = spread.hulls.skeg_x
    assert len(set(xs.tolist())) == 8 and (xs <= -0.1 * lo + 1e-15).all() and (xs >= -0.1 * hi - 1e-15).all()


@pytest.mark.parametrize("sim, match", [
    ({"wind": 1}, "simulation.wind: unknown key"),
    ({"hull": {"skeg_lift_n_s2pm2": 2.5}}, r"simulation.hull: .*skeg_lift_n_s2pm2 = 2.5"),
    ({"hull": {"mass": 1}}, "simulation.hull.mass: not a hull parameter"),
    ({"current": {"uniform": [0.1]}}, r"\[vx_mps, vy_mps\]"),
    ({"current": {"tide": 1}}, "unknown kind 'tide'"),
    ({"disturbance": {"sigma": [1, 2, 3]}}, "tau_s"),
    ({"site_size_m": [4.5, "x"]}, "not a finite number"),
])
def test_from_simulation_errors_name_the_key(sim, match):
    with pytest.raises(ValueError, match=match):
        from_simulation("mcoste_tank", 2, sim, np.random.default_rng(0))


def test_fleet_physics_equals_boat_by_boat_when_apart():
    rng = np.random.default_rng(9)
    pulses = rng.uniform(1100, 1900, (300, 3, 2))
    fleet = physics(3)
    singles = [physics(1) for _ in range(3)]
    for i in range(3):
        fleet.place(i, 1.0 + 1.2 * i, 1.5, 0.0)
        singles[i].place(0, 1.0 + 1.2 * i, 1.5, 0.0)
    t = arm(fleet)
    for s in singles:
        arm(s)
    for k in range(pulses.shape[0]):
        fleet.step(DT, t + k * DT, pulses[k])
        for i, s in enumerate(singles):
            s.step(DT, t + k * DT, pulses[k, i:i + 1])
    for i, s in enumerate(singles):
        assert np.array_equal(fleet.poses()[i], s.poses()[0])
