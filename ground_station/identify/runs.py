"""Reading a recorded run: the boat's poses and the pulses its ESCs were sent.

Two inputs give one :class:`Run`:

* a Motive CSV export of rigid-body poses (quaternion rotation) plus a thrust
  log CSV (``time_s,boat,left_us,right_us`` in pulse microseconds, or
  ``time_s,boat,left_permille,right_permille`` in the boats' per-mille
  commands; the header says which);
* an MCAP recording (JSON messages, jsonschema schemas) with the topics
  ``/mocap/frame`` ``{frame, stamp_s, boat: [...], x_m: [...], y_m: [...],
  yaw_rad: [...], valid: [...]}`` (one message a frame, a column per field;
  what the station records) or ``/mocap/pose`` ``{boat, x_m, y_m, yaw_rad,
  valid}`` (one message a pose) plus ``stamp_s`` (the frame's own mocap
  time: when the pose was true; the log time is when the station received
  it, latency included, and is used only without a stamp)
  and ``/boat/motors`` ``{boat, left_us, right_us}`` (``null``/NaN: no pulse;
  logged on change, each pair holds until the next), times ``t_s`` or else
  the message's log time.

Everything that is wrong with a file is a :class:`RunError`, one line
``FILE: problem`` (exit status 2).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.mocap.pose import position_to_tank, quaternion_yaw
from hil_tests.esc import permille_to_pulse_us

from ..errors import UsageError

POSE_TOPIC = "/mocap/pose"
FRAME_TOPIC = "/mocap/frame"
MOTORS_TOPIC = "/boat/motors"
LENGTH_UNITS_M = {"meters": 1.0, "centimeters": 0.01, "millimeters": 0.001}


class RunError(UsageError):
    """A recorded run that cannot be read or fitted: ``FILE: problem``, exit 2."""


@dataclass
class Run:
    """One boat's record. Times in seconds on one clock (the mocap's).

    ``pose_t_s`` (n,), ``x_m``, ``y_m`` (tank frame, metres), ``yaw_rad``,
    ``valid`` (bool: tracked); ``motor_t_s`` (m,), ``pulse_us`` (m, 2) left,
    right (NaN: no pulse).
    """

    source: str
    boat: str
    pose_t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    valid: np.ndarray
    motor_t_s: np.ndarray
    pulse_us: np.ndarray


def _float(text):
    text = text.strip()
    if text == "":
        return math.nan
    return float(text)


# --- Motive CSV ------------------------------------------------------------------
def _motive_header(path, rows):
    """(metadata dict, index of the Frame,Time row)."""
    if not rows or not rows[0] or rows[0][0].strip() != "Format Version":
        raise RunError(f"{path}: not a Motive CSV export (first cell is not 'Format Version'; "
                       "export with Header Information on)")
    meta = {rows[0][i].strip(): rows[0][i + 1].strip() for i in range(0, len(rows[0]) - 1, 2)}
    for i, row in enumerate(rows[:12]):
        if len(row) >= 2 and row[0].strip() == "Frame" and row[1].strip().startswith("Time"):
            return meta, i
    raise RunError(f"{path}: no 'Frame,Time (Seconds)' header row in the first 12 lines")


def _label_row(path, rows, upto, label):
    """The Type / Name / ID row: the label sits in column 0 or 1 depending on Motive's version."""
    for row in rows[1:upto]:
        if len(row) > 2 and label in (row[0].strip(), row[1].strip()):
            return [c.strip() for c in row]
    raise RunError(f"{path}: no '{label}' header row")


def _csv_rows(path):
    try:
        with open(path, newline="") as f:
            return list(csv.reader(f))
    except OSError as err:
        raise RunError(f"{path}: {err.strerror}") from None


def read_motive_csv(path, body=None, up_axis="y"):
    """Poses of one rigid body. Returns (name, motive id, t_s, x, y, yaw, valid)."""
    path = str(path)
    rows = _csv_rows(path)
    meta, frame_row = _motive_header(path, rows)
    rot = meta.get("Rotation Type", "Quaternion")
    if rot.lower() != "quaternion":
        raise RunError(f"{path}: Rotation Type is {rot!r}; export with Rotation Type = Quaternion")
    units = meta.get("Length Units", "Meters")
    if units.lower() not in LENGTH_UNITS_M:
        raise RunError(f"{path}: Length Units {units!r} is not Meters, Centimeters or Millimeters")
    scale = LENGTH_UNITS_M[units.lower()]
    types = _label_row(path, rows, frame_row, "Type")
    names = _label_row(path, rows, frame_row, "Name")
    ids = _label_row(path, rows, frame_row, "ID")
    kinds = rows[frame_row - 1]
    axes = [c.strip() for c in rows[frame_row]]
    bodies = {}
    for col in range(2, len(axes)):
        if col < len(types) and types[col] == "Rigid Body" and col < len(kinds):
            key = (kinds[col].strip(), axes[col])
            bodies.setdefault(names[col], {})[key] = col
    if not bodies:
        raise RunError(f"{path}: no rigid body columns (export with Rigid Bodies on)")
    if body is None:
        if len(bodies) > 1:
            raise RunError(f"{path}: several rigid bodies ({', '.join(sorted(bodies))}): choose one with --body")
        body = next(iter(bodies))
    if body not in bodies:
        raise RunError(f"{path}: no rigid body {body!r} (bodies: {', '.join(sorted(bodies))})")
    cols = bodies[body]
    need = [("Rotation", a) for a in "XYZW"] + [("Position", a) for a in "XYZ"]
    missing = [f"{k} {a}" for k, a in need if (k, a) not in cols]
    if missing:
        raise RunError(f"{path}: rigid body {body!r} lacks columns {', '.join(missing)}")
    idx = [cols[k] for k in need]
    motive_id = ids[idx[0]] if idx[0] < len(ids) else ""
    t, x, y, yaw, valid = [], [], [], [], []
    for lineno, row in enumerate(rows[frame_row + 1:], start=frame_row + 2):
        if not row or all(not c.strip() for c in row):
            continue
        try:
            ts = _float(row[1])
            vals = [_float(row[i]) if i < len(row) else math.nan for i in idx]
        except (ValueError, IndexError):
            raise RunError(f"{path}:{lineno}: not a number in the time or {body!r} columns") from None
        if not math.isfinite(ts):
            raise RunError(f"{path}:{lineno}: no time")
        qx, qy, qz, qw, px, py, pz = vals
        ok = all(math.isfinite(v) for v in vals)
        if ok:
            tx, ty, _ = position_to_tank((px * scale, py * scale, pz * scale), up_axis)
            psi = quaternion_yaw((qx, qy, qz, qw), up_axis)
            ok = math.isfinite(psi)
        else:
            tx = ty = psi = math.nan
        t.append(ts), x.append(tx), y.append(ty), yaw.append(psi), valid.append(ok)
    if not t:
        raise RunError(f"{path}: no frames")
    return body, motive_id, *map(np.asarray, (t, x, y, yaw)), np.asarray(valid, dtype=bool)


# --- thrust log CSV --------------------------------------------------------------
THRUST_HEADERS = {
    ("time_s", "boat", "left_us", "right_us"): "us",
    ("time_s", "boat", "left_permille", "right_permille"): "permille",
}


def read_thrust_csv(path, boats):
    """(t_s, pulse_us (m, 2)) of the rows whose boat is one of ``boats`` (or the only boat)."""
    path = str(path)
    rows = _csv_rows(path)
    if not rows:
        raise RunError(f"{path}: empty")
    head = tuple(c.strip() for c in rows[0])
    unit = THRUST_HEADERS.get(head)
    if unit is None:
        raise RunError(f"{path}:1: columns must be time_s,boat,left_us,right_us (pulse microseconds) "
                       f"or time_s,boat,left_permille,right_permille, not {','.join(head)}")
    data = [(n, r) for n, r in enumerate(rows[1:], start=2) if r and any(c.strip() for c in r)]
    present = sorted({r[1].strip() for _, r in data if len(r) > 1})
    wanted = [str(b) for b in boats if b is not None and str(b) != ""]
    chosen = next((b for b in wanted if b in present), None)
    if chosen is None:
        if len(present) != 1:
            raise RunError(f"{path}: no rows for boat {' or '.join(wanted) or '?'} "
                           f"(boats: {', '.join(present) or 'none'}); choose one with --boat")
        chosen = present[0]
    t, lr = [], []
    for lineno, r in data:
        if len(r) != 4:
            raise RunError(f"{path}:{lineno}: {len(r)} columns, expected 4")
        if r[1].strip() != chosen:
            continue
        try:
            ts, a, b = float(r[0]), _float(r[2]), _float(r[3])
        except ValueError:
            raise RunError(f"{path}:{lineno}: not a number") from None
        if not math.isfinite(ts):
            raise RunError(f"{path}:{lineno}: time_s is not a finite number")
        if unit == "permille":
            if not (math.isfinite(a) and math.isfinite(b)):
                raise RunError(f"{path}:{lineno}: a per-mille command is NaN or empty "
                               "(only pulse logs can say 'no pulse')")
            a, b = permille_to_pulse_us([a, b])
        t.append(ts), lr.append((a, b))
    return np.asarray(t, dtype=float), np.asarray(lr, dtype=float).reshape(-1, 2)


def read_csv_run(poses, thrust, body=None, boat=None, up_axis="y"):
    name, motive_id, t, x, y, yaw, valid = read_motive_csv(poses, body, up_axis)
    mt, pulse = read_thrust_csv(thrust, [boat, name, motive_id])
    return Run(f"{poses} + {thrust}", str(boat or name), t, x, y, yaw, valid, mt, pulse)


# --- MCAP ------------------------------------------------------------------------
def _num(value):
    return math.nan if value is None else float(value)


def read_mcap_run(path, boat=None):
    """One boat's poses and motor pulses from an MCAP recording (topics above)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = str(path)
    poses, motors = {}, {}
    try:
        with open(path, "rb") as f:
            for _schema, channel, message in make_reader(f).iter_messages(
                    topics=[FRAME_TOPIC, POSE_TOPIC, MOTORS_TOPIC], log_time_order=True):
                if channel.message_encoding != "json":
                    raise RunError(f"{path}: topic {channel.topic} is {channel.message_encoding!r}, "
                                   "expected JSON messages")
                try:
                    m = json.loads(message.data)
                    if channel.topic == FRAME_TOPIC:
                        t = float(m["stamp_s"]) if m.get("stamp_s") is not None else message.log_time / 1e9
                        cols = (m["boat"], m["x_m"], m["y_m"], m["yaw_rad"], m["valid"])
                        if len({len(c) for c in cols}) != 1:
                            raise ValueError("boat, x_m, y_m, yaw_rad and valid differ in length")
                        for b, x, y, a, ok in zip(*cols):
                            poses.setdefault(str(b), []).append((t, _num(x), _num(y), _num(a), bool(ok)))
                        continue
                    key = str(m["boat"])
                    logged = float(m["t_s"]) if m.get("t_s") is not None else message.log_time / 1e9
                    if channel.topic == POSE_TOPIC:
                        # when the pose was true (the frame's own stamp), not when it arrived
                        t = float(m["stamp_s"]) if m.get("stamp_s") is not None else logged
                        row = (t, _num(m["x_m"]), _num(m["y_m"]), _num(m["yaw_rad"]), bool(m["valid"]))
                        poses.setdefault(key, []).append(row)
                    else:
                        row = (logged, _num(m["left_us"]), _num(m["right_us"]))
                        motors.setdefault(key, []).append(row)
                except (ValueError, KeyError, TypeError) as err:
                    raise RunError(f"{path}: bad {channel.topic} message at log time "
                                   f"{message.log_time} ns ({type(err).__name__}: {err})") from None
    except OSError as err:
        raise RunError(f"{path}: {err.strerror}") from None
    except McapError as err:
        raise RunError(f"{path}: not a readable MCAP file ({err})") from None
    if not poses:
        raise RunError(f"{path}: no {FRAME_TOPIC} or {POSE_TOPIC} messages")
    if boat is None:
        if len(poses) > 1:
            raise RunError(f"{path}: several boats ({', '.join(sorted(poses))}): choose one with --boat")
        boat = next(iter(poses))
    boat = str(boat)
    if boat not in poses:
        raise RunError(f"{path}: no mocap poses for boat {boat} (boats: {', '.join(sorted(poses))})")
    if boat not in motors:
        raise RunError(f"{path}: no {MOTORS_TOPIC} messages for boat {boat}")
    p = np.asarray(sorted(poses[boat]), dtype=float)
    mo = np.asarray(sorted(motors[boat]), dtype=float)
    valid = (p[:, 4] > 0) & np.isfinite(p[:, 1:4]).all(axis=1)
    return Run(path, boat, p[:, 0], p[:, 1], p[:, 2], p[:, 3], valid, mo[:, 0], mo[:, 1:3])


def read_run(run, thrust=None, body=None, boat=None, up_axis="y"):
    """The command's RUN argument: ``.mcap`` alone, or a Motive CSV with ``thrust``."""
    run = str(run)
    if not Path(run).exists():
        raise RunError(f"{run}: no such file")
    if run.lower().endswith(".mcap"):
        if thrust is not None:
            raise RunError(f"{run}: an MCAP run carries its own motor pulses; drop --thrust")
        if body is not None:
            raise RunError(f"{run}: --body names a Motive rigid body; in an MCAP run choose with --boat")
        return read_mcap_run(run, boat)
    if thrust is None:
        raise RunError(f"{run}: a Motive CSV needs the thrust log too: --thrust THRUST.csv")
    return read_csv_run(run, thrust, body, boat, up_axis)
