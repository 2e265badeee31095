"""The behaviour scenarios (tests/scenarios/*.json) on the Arduino firmware under simavr.

The same scenario files and expectations as tests/test_onboard_scenarios.py,
played by the same harness, but the boat is the real AVR ELF
(build/firmware/flotboat.elf) in the lock-step simavr harness: the ground
station's XBee bytes go in and the boat's come out through the harness's
pseudo-terminal (pyserial), telemetry is decoded with pymavlink, and the
thrust commands are read from the Timer1 compare registers.

Then the firmware must agree with the MicroPython implementation (run on
CPython, the reference runtime of the onboard tests) on every scenario: the
same sequence of states/tasks/failsafes/commands, the same ACKs, the motors
on and off at the same steps, the same counters, and the boat's path.  And a
run whose millis() counter wraps 40 % into the scenario must be identical to
a plain one.

Every run happens once per session (cached); firmware runs go two at a time
(one simavr process each), so the whole file takes ~30 s on 2 idle cores.
"""

import math
import sys
from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from scenarios import agreement, harness, runtimes

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "firmware" / "sim"))
import fwsim  # noqa: E402

NAMES = harness.all_names()
WRAP_NAMES = ("pose_loss", "heartbeat_loss")   # timeouts measured across the wrap

def _firmware_run(name, wrap_in_ms=None):
    sc = harness.load(name)
    if wrap_in_ms is not None:
        sc["boat"]["wrap_in_ms"] = wrap_in_ms
    runner = fwsim.FirmwareRunner(paint_stack=True)
    try:
        trace = harness.run_scenario(sc, runner)
        trace.info["stack_high_water"] = runner.stack_high_water()
        return sc, trace
    finally:
        runner.close()


@lru_cache(maxsize=None)
def firmware_runs():
    """{(name, wrap_in_ms): (scenario, trace)} for every scenario (+ wrap runs)."""
    jobs = [(n, None) for n in NAMES]
    for n in WRAP_NAMES:
        jobs.append((n, int(harness.load(n)["duration_s"] * 400)))
    with ThreadPoolExecutor(max_workers=2) as pool:
        futs = {job: pool.submit(_firmware_run, *job) for job in jobs}
        return {job: f.result() for job, f in futs.items()}


@lru_cache(maxsize=None)
def reference_run(name):
    sc = harness.load(name)
    runner = runtimes.ProcessRunner("cpython")
    try:
        return harness.run_scenario(sc, runner)
    finally:
        runner.close()


def firmware(name):
    return firmware_runs()[(name, None)]


def fingerprint(trace):
    msgs = [(t, m.get_type(), m.get_seq(), tuple(sorted(m.to_dict().items())))
            for t, m in sorted(trace.heartbeats + trace.statuses + trace.acks,
                               key=lambda tm: (tm[0], tm[1].get_seq()))]
    return list(zip(trace.left, trace.right)), msgs


def test_scenarios_found():
    assert {"go_and_circle", "pose_loss", "heartbeat_loss", "estop_latch",
            "malformed_frames", "retask_mid_transit", "signed_link"} <= set(NAMES)


def test_damaged_identity_never_drives():
    """A boat whose EEPROM identity is damaged falls back to the default system id
    (another boat's): it must not take that boat's pose and commands and drive.
    The go_and_circle scenario played to it: e-stopped from boot, go and resume
    denied, motors off throughout."""
    sc = harness.load("go_and_circle")
    cfg = fwsim.config_constants()
    sc["boat"]["system_id"] = cfg["DEFAULT_SYSTEM_ID"]
    sc["duration_s"] = 4
    sc["events"].append({"at_s": 2.0, "send": "resume"})
    rec = bytearray(fwsim.identity_image(cfg["DEFAULT_SYSTEM_ID"]))
    rec[37] ^= 0xFF   # CRC broken
    runner = fwsim.FirmwareRunner(eeprom=bytes(rec))
    try:
        trace = harness.run_scenario(sc, runner)
    finally:
        runner.close()
    failures = harness.check({"expect": [
        {"check": "motors_off", "from_s": 0.0, "to_s": 4.0},
        {"check": "ack", "of_event": 0, "result": "DENIED"},
        {"check": "ack", "of_event": 1, "result": "DENIED"},
        {"check": "status", "at_s": 3.0, "state": "estop"}]}, trace)
    assert not failures, "\n".join(failures)


ISR_FRAME_B = 64   # an interrupt (USART, Timer0) landing at the deepest point: ~30 B, doubled


def test_stack_fits_the_reserve_the_build_keeps():
    """The free SRAM was painted before boot: the deepest stack use over every
    scenario (signed SHA-256 inside the receive path is the deepest), plus an
    interrupt frame, stays within the FB_MIN_STACK_BYTES the size check keeps."""
    depth = {job: tr.info["stack_high_water"] for job, (_, tr) in firmware_runs().items()}
    deepest = max(depth.values())
    print(f"stack high water {deepest} B ({max(depth, key=depth.get)[0]}), reserve "
          f"{fwsim.config_constants()['MIN_STACK_BYTES']} B")
    assert 200 < deepest   # the paint was read (the boat does use its stack)
    assert deepest + ISR_FRAME_B <= fwsim.config_constants()["MIN_STACK_BYTES"]


@pytest.mark.parametrize("name", NAMES)
def test_firmware_meets_scenario(name):
    sc, trace = firmware(name)
    assert trace.info["runtime"] == "simavr"
    failures = harness.check(sc, trace)
    assert not failures, "\n".join(failures)


@pytest.mark.parametrize("name", NAMES)
def test_firmware_agrees_with_micropython(name):
    _, fw = firmware(name)
    agreement.firmware_agrees(fw, reference_run(name))


@pytest.mark.parametrize("name", WRAP_NAMES)
def test_millis_wrap_changes_nothing(name):
    sc, plain = firmware(name)
    wrap_ms = int(sc["duration_s"] * 400)
    sc_w, wrapped = firmware_runs()[(name, wrap_ms)]
    assert wrapped.info["start"] == 2**32 - wrap_ms and plain.info["start"] == 0
    assert fingerprint(wrapped) == fingerprint(plain)
    assert not harness.check(sc_w, wrapped)


def test_circle_radius_held_by_yaw_rate():
    """On the circle the hull turns at v/R: its speed over ground divided by
    its yaw rate (both from the hull's poses) is the radius, and the poses
    stay on the 0.25 m circle."""
    sc, trace = firmware("go_and_circle")
    t, l, r, pose = trace.arrays()
    sel = t >= 25.0
    dt = np.diff(t[sel])
    speed = np.hypot(np.diff(pose[sel, 0]), np.diff(pose[sel, 1])) / dt
    yaw_rate = np.diff(np.unwrap(pose[sel, 2])) / dt
    radius = float(np.median(speed / np.where(yaw_rate == 0, np.nan, yaw_rate)))
    cx, cy = 2.0, 1.0
    rho = np.hypot(pose[sel, 0] - cx, pose[sel, 1] - cy)
    assert abs(radius - 0.25) <= 0.03, f"v/w = {radius:.3f} m"
    assert abs(float(rho.mean()) - 0.25) <= 0.03 and math.isfinite(radius)
    assert (r[sel] != l[sel]).mean() > 0.9   # the thrusters hold the turn
