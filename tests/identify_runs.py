"""Test helpers for `flotilla identify`: a noisy HIL run with known hull parameters,
written as a Motive CSV export + thrust log, and as an MCAP recording with the
recorder's topics (/mocap/pose, /boat/motors; docs/identify.md)."""

from __future__ import annotations

import json
import math

import numpy as np

from drivers.mocap.pose import tank_to_motive
from hil_tests.esc import Esc, permille_to_pulse_us
from hil_tests.hull import Hulls

PHYSICS_DT_S = 0.01
MOCAP_HZ = 120.0
POS_NOISE_M = 0.0003
YAW_NOISE_RAD = 0.002


def excitation(rng, duration_s=150.0):
    """[(t_start_s, left_permille, right_permille)]: neutral (arming), steps forward and
    reverse at two levels, coast-downs, turns at speed both ways, spins both ways,
    then random steps of 1.5-4 s."""
    plan = [(1.0, 0, 0), (8.0, 1000, 1000), (7.0, 450, 450), (4.0, 0, 0), (6.0, -1000, -1000),
            (3.0, 0, 0), (6.0, 1000, 300), (6.0, 300, 1000), (4.0, -700, 700), (4.0, 700, -700),
            (3.0, 0, 0), (6.0, 1000, -200), (6.0, -200, 1000), (4.0, -600, -300)]
    out, t = [], 0.0
    for dur, a, b in plan:
        out.append((t, a, b))
        t += dur
    while t < duration_s:
        a, b = rng.integers(-1000, 1001, size=2)
        if rng.random() < 0.3:
            b = a + rng.integers(-200, 201)
        out.append((t, int(a), int(np.clip(b, -1000, 1000))))
        t += float(rng.uniform(1.5, 4.0))
    return out


def simulate_run(params, rng, duration_s=150.0, dropouts=True):
    """Hulls stepped at 10 ms through the ESC; mocap at 120 Hz with noise.

    Returns a dict: frame_t, x, y, yaw (noisy, NaN where the body was lost),
    log_t, left_permille, right_permille, left_us, right_us.
    """
    plan = excitation(rng, duration_s)
    starts = np.array([p[0] for p in plan])
    hull = Hulls(params, 1)
    hull.place(0, 2.25, 1.5, 0.0)
    esc = Esc((1, 2))
    n_steps = int(round(duration_s / PHYSICS_DT_S))
    states = np.empty((n_steps + 1, 3))
    states[0] = hull.eta[0]
    log = []
    for k in range(n_steps):
        t = k * PHYSICS_DT_S
        _, a, b = plan[int(np.searchsorted(starts, t + 1e-9, side="right")) - 1]
        pulse = permille_to_pulse_us([[a, b]])
        if not log or log[-1][1:3] != (a, b):      # logged on change, as the HIL recorder does
            log.append((t, a, b, float(pulse[0, 0]), float(pulse[0, 1])))
        hull.step(PHYSICS_DT_S, esc.command(pulse, t))
        states[k + 1] = hull.eta[0]
    phys_t = PHYSICS_DT_S * np.arange(n_steps + 1)
    frame_t = np.arange(0.0, duration_s, 1.0 / MOCAP_HZ)
    yaw_c = np.unwrap(states[:, 2])
    x = np.interp(frame_t, phys_t, states[:, 0]) + rng.normal(0, POS_NOISE_M, frame_t.size)
    y = np.interp(frame_t, phys_t, states[:, 1]) + rng.normal(0, POS_NOISE_M, frame_t.size)
    yaw = np.interp(frame_t, phys_t, yaw_c) + rng.normal(0, YAW_NOISE_RAD, frame_t.size)
    yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    if dropouts:   # a few lost-body stretches of 50-300 ms, as in a real tank
        for start in rng.uniform(5.0, duration_s - 5.0, size=6):
            lost = (frame_t >= start) & (frame_t < start + rng.uniform(0.05, 0.3))
            x[lost] = y[lost] = yaw[lost] = np.nan
    log = np.array(log)
    return {"frame_t": frame_t, "x": x, "y": y, "yaw": yaw, "log_t": log[:, 0],
            "left_permille": log[:, 1], "right_permille": log[:, 2],
            "left_us": log[:, 3], "right_us": log[:, 4]}


def write_motive_csv(path, run, body="boat1", body_id=1, up_axis="y", units="Meters"):
    """A Motive 1.23-format CSV export (header on, rigid bodies only, quaternions)."""
    scale = {"Meters": 1.0, "Millimeters": 1000.0}[units]
    n = run["frame_t"].size
    lines = [
        f"Format Version,1.23,Take Name,identify,Take Notes,,Capture Frame Rate,{MOCAP_HZ:.6f},"
        f"Export Frame Rate,{MOCAP_HZ:.6f},Capture Start Time,2024-05-01 10.00.00.000 AM,"
        f"Capture Start Frame,0,Total Frames in Take,{n},Total Exported Frames,{n},"
        f"Rotation Type,Quaternion,Length Units,{units},Coordinate Space,Global",
        "",
        ",Type," + ",".join(["Rigid Body"] * 7 + ["Rigid Body Marker"] * 3),
        ",Name," + ",".join([body] * 7 + [f"{body}:Marker1"] * 3),
        ",ID," + ",".join([str(body_id)] * 7 + ["11"] * 3),
        ",," + ",".join(["Rotation"] * 4 + ["Position"] * 3 + ["Position"] * 3),
        "Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,X,Y,Z",
    ]
    for i in range(n):
        t, xm, ym, psi = run["frame_t"][i], run["x"][i], run["y"][i], run["yaw"][i]
        if not math.isfinite(xm):
            lines.append(f"{i},{t:.6f},,,,,,,,,,")
            continue
        pos, q = tank_to_motive(xm, ym, psi, up_axis, height_m=0.05)
        p = [c * scale for c in pos]
        lines.append(f"{i},{t:.6f},{q[0]:.6f},{q[1]:.6f},{q[2]:.6f},{q[3]:.6f},"
                     f"{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f}")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def write_thrust_csv(path, run, boat="boat1", unit="us"):
    cols = ("left_us", "right_us") if unit == "us" else ("left_permille", "right_permille")
    with open(path, "w") as f:
        f.write(f"time_s,boat,{cols[0]},{cols[1]}\n")
        for t, a, b in zip(run["log_t"], run[cols[0]], run[cols[1]]):
            f.write(f"{t:.4f},{boat},{a:g},{b:g}\n")


POSE_SCHEMA = {"type": "object", "properties": {
    "t_s": {"type": "number"}, "boat": {"type": "integer"}, "x_m": {"type": ["number", "null"]},
    "y_m": {"type": ["number", "null"]}, "yaw_rad": {"type": ["number", "null"]},
    "valid": {"type": "boolean"}}}
MOTORS_SCHEMA = {"type": "object", "properties": {
    "t_s": {"type": "number"}, "boat": {"type": "integer"},
    "left_us": {"type": ["number", "null"]}, "right_us": {"type": ["number", "null"]}}}


def _or_null(v):
    return float(v) if math.isfinite(v) else None


def write_mcap(path, runs):
    """``runs``: {system id: run dict}. JSON messages, jsonschema schemas, log time = t_s in ns."""
    from mcap.writer import Writer

    msgs = []
    for boat, run in runs.items():
        for t, xm, ym, psi in zip(run["frame_t"], run["x"], run["y"], run["yaw"]):
            ok = math.isfinite(xm)
            msgs.append((t, 0, {"t_s": t, "boat": boat, "x_m": _or_null(xm), "y_m": _or_null(ym),
                                "yaw_rad": _or_null(psi), "valid": ok}))
        for t, a, b in zip(run["log_t"], run["left_us"], run["right_us"]):
            msgs.append((t, 1, {"t_s": t, "boat": boat, "left_us": _or_null(a), "right_us": _or_null(b)}))
    msgs.sort(key=lambda m: (m[0], m[1]))
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="flotilla tests")
        ids = []
        for topic, name, schema in (("/mocap/pose", "flotilla.MocapPose", POSE_SCHEMA),
                                    ("/boat/motors", "flotilla.BoatMotors", MOTORS_SCHEMA)):
            sid = w.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            ids.append(w.register_channel(topic=topic, message_encoding="json", schema_id=sid))
        for seq, (t, ch, m) in enumerate(msgs):
            ns = int(round(t * 1e9))
            w.add_message(ids[ch], log_time=ns, data=json.dumps(m).encode(), publish_time=ns, sequence=seq)
        w.finish()
