"""flotilla identify: known hulls recovered from noisy HIL runs (MCAP and Motive CSV), bad input refused."""

import json

import numpy as np
import pytest
import yaml

from ground_station.cli import main
from ground_station.identify import report
from ground_station.identify import kinematics
from ground_station.identify.runs import read_motive_csv
from hil_tests.hull import Hulls
from hil_tests.hull_params import FIELDS, NOMINAL, HullParams, sample
from identify_runs import simulate_run, write_mcap, write_motive_csv, write_thrust_csv

# Per parameter, beyond "within 3 sigma": (tolerance, largest relative standard error) on the
# 150 s synthetic runs. The output-error fit determines the masses, surge drags, n_r, reverse
# thrust, arm, lag and skeg to a fraction of a per cent (measured: errors <= 0.6 %, se <= 0.9 %);
# the sway drags y_v, y_vv and the quadratic yaw drag n_rr only weakly (a hull the skeg keeps
# straight sways at a few mm/s; measured errors up to 10 %, se 1-8 %).
STRONG = ("m11_kg", "m22_kg", "m33_kgm2", "x_u", "x_uu", "n_r", "thrust_rev_n", "thruster_arm_m",
          "motor_tau_s", "skeg_lift_n_s2pm2", "skeg_x_m")
WEAK = ("y_v", "y_vv", "n_rr")
BOUNDS = {name: (0.02, 0.01) for name in STRONG}
BOUNDS.update({name: (0.25, 0.15) for name in WEAK})
# the rule-of-thumb split of m11, m22, m33 (the test hulls follow the rule): 3 sigma only
BOUNDS.update({name: None for name in ("mass_kg", "inertia_z_kgm2", "x_udot_kg", "y_vdot_kg", "n_rdot_kgm2")})


def truth(p):
    h = Hulls(p, 1)
    out = {f: getattr(p, f) for f in FIELDS}
    out.update(skeg_lift_n_s2pm2=getattr(p, "skeg_lift_n_s2pm2", 0.0), skeg_x_m=getattr(p, "skeg_x_m", 0.0))
    out.update(m11_kg=h.m11[0], m22_kg=h.m22[0], m33_kgm2=h.m33[0])
    return out


def identify_json(capsys, *argv):
    code = main(["identify", *map(str, argv), "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    return json.loads(out.out)


def check_recovered(summ, p, scale=1.0, bounds=BOUNDS):
    t = truth(p)
    for name, got in summ["params"].items():
        if name == "thrust_fwd_n" or name not in bounds:
            continue
        want = t[name] * (1.0 if name in ("motor_tau_s", "thruster_arm_m", "skeg_x_m") else scale)
        v, se = got["value"], got["se"]
        assert abs(v - want) <= 3 * se + 1e-12, f"{name}: {v:.5g} vs truth {want:.5g}, se {se:.2g}"
        if bounds[name] is not None:
            tol, rel_se = bounds[name]
            assert abs(v - want) <= tol * abs(want), f"{name}: {v:.5g} vs truth {want:.5g}"
            assert se <= rel_se * abs(want), f"{name}: se {se:.2g} too large for a rich run"


@pytest.fixture(scope="module")
def nominal_run():
    return simulate_run(NOMINAL, np.random.default_rng(1))


@pytest.fixture(scope="module")
def other_hull():
    return sample(np.random.default_rng(7))


@pytest.fixture(scope="module")
def mcap_path(tmp_path_factory, nominal_run, other_hull):
    path = tmp_path_factory.mktemp("id") / "run.mcap"
    write_mcap(path, {1: nominal_run, 2: simulate_run(other_hull, np.random.default_rng(2))})
    return path


def test_mcap_run_recovers_the_nominal_hull(capsys, mcap_path):
    summ = identify_json(capsys, mcap_path, "--boat", 1, "--thrust-fwd-n", NOMINAL.thrust_fwd_n)
    assert summ["fixed"]["thrust_fwd_n"] == "given"
    check_recovered(summ, NOMINAL)


def test_mcap_run_recovers_a_sampled_hull_and_the_scale_is_the_calibration(capsys, mcap_path, other_hull):
    summ = identify_json(capsys, mcap_path, "--boat", 2, "--thrust-fwd-n", other_hull.thrust_fwd_n)
    check_recovered(summ, other_hull)
    # without a calibration the nominal thrust is assumed: every force and mass scales with it
    assumed = identify_json(capsys, mcap_path, "--boat", 2)
    assert assumed["fixed"]["thrust_fwd_n"] == "assumed"
    check_recovered(assumed, other_hull, scale=NOMINAL.thrust_fwd_n / other_hull.thrust_fwd_n)


def test_motive_csv_and_thrust_log_recover_the_hull(capsys, tmp_path, nominal_run):
    poses, thrust = tmp_path / "take.csv", tmp_path / "thrust.csv"
    write_motive_csv(poses, nominal_run, body="boat1", units="Millimeters")
    write_thrust_csv(thrust, nominal_run, boat="boat1", unit="permille")
    summ = identify_json(capsys, poses, "--thrust", thrust, "--thrust-fwd-n", NOMINAL.thrust_fwd_n)
    check_recovered(summ, NOMINAL)
    main(["identify", str(poses), "--thrust", str(thrust), "--thrust-fwd-n", str(NOMINAL.thrust_fwd_n)])
    text = capsys.readouterr().out
    snippet = yaml.safe_load(text[text.index("simulation:"):])
    hull = HullParams(**snippet["simulation"]["hull"]).validate()
    assert set(snippet["simulation"]["hull"]) == set(FIELDS)
    assert hull.n_r == pytest.approx(summ["params"]["n_r"]["value"], rel=1e-4)
    assert hull.thrust_fwd_n == pytest.approx(NOMINAL.thrust_fwd_n, rel=1e-4)


def test_motive_csv_axes_and_units(tmp_path, nominal_run):
    """A Y-up export in metres and a Z-up one in millimetres give the same tank poses."""
    a, b = tmp_path / "y.csv", tmp_path / "z.csv"
    write_motive_csv(a, nominal_run, up_axis="y", units="Meters")
    write_motive_csv(b, nominal_run, up_axis="z", units="Millimeters")
    ya = read_motive_csv(a, up_axis="y")
    zb = read_motive_csv(b, up_axis="z")
    ok = ya[6]
    assert ok.sum() > 0.99 * ok.size - 200 and np.array_equal(ok, zb[6])
    for i in (3, 4, 5):
        assert np.allclose(ya[i][ok], zb[i][ok], atol=2e-6)
    assert np.allclose(ya[3][ok], nominal_run["x"][ok], atol=2e-6)
    assert np.allclose(ya[4][ok], nominal_run["y"][ok], atol=2e-6)
    d = np.angle(np.exp(1j * (ya[5][ok] - nominal_run["yaw"][ok])))
    assert np.abs(d).max() < 1e-5


def test_acceleration_kernel_and_independent_frame_sets():
    dt = 1 / 120
    half = kinematics.half_frames(0.4, dt)
    k = kinematics.fit_kernels(half, dt)
    # set A and set B never share a frame (their noise is independent)
    for d in range(3):
        assert not np.any((k["a", d] != 0) & (k["b", 0] != 0))
    t = np.arange(2000) * dt
    x = np.sin(1.3 * t) + 0.2 * np.cos(3.1 * t)
    acc = -1.69 * np.sin(1.3 * t) - 0.2 * 9.61 * np.cos(3.1 * t)
    windows = np.lib.stride_tricks.sliding_window_view(x, 2 * half + 1)
    g = kinematics.accel_kernel(k, dt)
    assert g.sum() == pytest.approx(1.0)
    smoothed = np.convolve(acc, g, mode="valid")[1:-1]
    assert np.abs(windows @ k["a", 2] - smoothed).max() < 1e-3 * np.abs(acc).max()
    for s in "ab":
        assert np.abs(windows @ k[s, 1] - np.gradient(x, dt)[half:-half]).max() < 0.01


# --- bad input: one line FILE: problem, exit 2 -----------------------------------------
def _err(capsys, *argv):
    code = main(["identify", *map(str, argv)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert "\n" not in err and err.startswith("flotilla identify: ")
    return err


@pytest.fixture(scope="module")
def short_run():
    r = simulate_run(NOMINAL, np.random.default_rng(4), duration_s=40.0, dropouts=False)
    return r


def test_bad_files(capsys, tmp_path, short_run, mcap_path):
    poses, thrust = tmp_path / "take.csv", tmp_path / "thrust.csv"
    write_motive_csv(poses, short_run, body="boat1")
    write_thrust_csv(thrust, short_run, boat="boat1")
    assert f"{poses}: no rigid body 'boat9' (bodies: boat1)" in _err(
        capsys, poses, "--thrust", thrust, "--body", "boat9")
    assert "needs the thrust log too" in _err(capsys, poses)
    assert "several boats (1, 2): choose one with --boat" in _err(capsys, mcap_path)
    assert f"{mcap_path}: no mocap poses for boat 5" in _err(capsys, mcap_path, "--boat", 5)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,boat,l,r\n0,boat1,0,0\n")
    assert f"{bad}:1: columns must be" in _err(capsys, poses, "--thrust", bad)
    bad.write_text("time_s,boat,left_permille,right_permille\n0,boat1,0,0\n0.02,boat1,nan,10\n")
    assert f"{bad}:3: a per-mille command is NaN" in _err(capsys, poses, "--thrust", bad)
    bad.write_text("time_s,boat,left_us,right_us\n0,boat1,1500,x\n")
    assert f"{bad}:2: not a number" in _err(capsys, poses, "--thrust", bad)
    notmcap = tmp_path / "x.mcap"
    notmcap.write_bytes(b"hello, not an mcap file")
    assert f"{notmcap}: not a readable MCAP file" in _err(capsys, notmcap)
    assert "no such file" in _err(capsys, tmp_path / "none.mcap")
    notmotive = tmp_path / "n.csv"
    notmotive.write_text("a,b\n1,2\n")
    assert "not a Motive CSV export" in _err(capsys, notmotive, "--thrust", thrust)


def test_too_short_or_too_little_excitation(capsys, tmp_path, short_run):
    poses, thrust = tmp_path / "take.csv", tmp_path / "thrust.csv"
    cut = dict(short_run)
    keep = short_run["frame_t"] < 15.0
    for k in ("frame_t", "x", "y", "yaw"):
        cut[k] = short_run[k][keep]
    write_motive_csv(poses, cut)
    write_thrust_csv(thrust, short_run)
    assert "too short: " in _err(capsys, poses, "--thrust", thrust)
    # the same poses, but the log says the propellers never ran in reverse
    write_motive_csv(poses, short_run)
    fwd = dict(short_run, left_permille=np.abs(short_run["left_permille"]),
               right_permille=np.abs(short_run["right_permille"]))
    write_thrust_csv(thrust, fwd, unit="permille")
    err = _err(capsys, poses, "--thrust", thrust)
    assert "too little excitation: thrust_rev_n: the propellers never ran in reverse" in err


# --- the real lockstep harness: a boat's guidance transits and circles, identify recovers the hull ---
HIL_SCRIPT = {"commands": [      # boat1 from the start ring: to t2, to t3 clockwise, to t4
    {"at_s": 2, "send": "go", "boat": "boat1", "task": "t2"},
    {"at_s": 30, "send": "go", "boat": "boat1", "task": "t3", "clockwise": True},
    {"at_s": 55, "send": "go", "boat": "boat1", "task": "t4"},
]}
# The world records a pulse pair at the start of the physics step it acts over, on the
# clock the poses are stamped with: no --time-offset is needed.
HIL_BOUNDS = {name: (0.05, 0.03) for name in STRONG}
HIL_BOUNDS.update({name: None for name in WEAK})


def test_lockstep_hil_run_recovers_the_world_hull(capsys, tmp_path):
    from hil_tests.run import run_mission

    path = tmp_path / "hil.mcap"
    res = run_mission("config/missions/tank_experiment.yaml", HIL_SCRIPT, seed=3, agents="host",
                      duration_s=90.0, out=path)
    hull = res.world.physics.hulls.params[0]
    assert hull == NOMINAL                       # the mission overrides nothing
    summ = identify_json(capsys, path, "--boat", 1, "--thrust-fwd-n", hull.thrust_fwd_n)
    # the model fits to the mocap noise (a timing or model error shows here first)
    oe = summ["output_error"]
    assert oe["rms_position_m"] < 1.1 * oe["noise_position_m"]
    check_recovered(summ, hull, bounds=HIL_BOUNDS)
    # guidance circles excite sway little: the sway drags are either within 25 % or reported
    # as poorly determined (and printed so)
    t = truth(hull)
    for name in WEAK:
        v, se = summ["params"][name]["value"], summ["params"][name]["se"]
        assert abs(v - t[name]) <= 0.25 * abs(t[name]) or se > report.POORLY * abs(v), name
