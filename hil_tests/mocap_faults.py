"""Fault scripts for the virtual motion capture: validation, lookup and random scripts.

A script is plain data, a list of entries (all times are mocap frame
timestamps, simulated seconds; a window is ``at_s <= t < until_s``, no
``until_s`` = to the end of the run)::

    {"at_s": 2.0, "until_s": 2.5, "kind": "dropout"}                  # whole frames missing
    {"at_s": 3.0, "until_s": 4.0, "kind": "lost_body", "body": 2}     # tracking_valid false
    {"at_s": 3.0, "until_s": 4.0, "kind": "lost_body", "body": 2, "mode": "absent"}
    {"at_s": 5.0, "kind": "rate", "rate_hz": 60}                      # 120 -> 60 Hz from 5 s
    {"at_s": 6.0, "kind": "glitch", "body": 1, "dyaw_rad": 3.14159, "frames": 2}  # marker swap
    {"at_s": 7.0, "until_s": 8.0, "kind": "noise", "body": "all", "position_m": 0.002, "yaw_rad": 0.01}
    {"at_s": 9.0, "until_s": 9.5, "kind": "latency", "latency_s": 0.05}

Kinds and their fields (``body`` is a rigid body id or ``"all"``, default
``"all"``):

* ``dropout``: whole frames missing (frame numbers still advance, as when
  Motive's packets are lost). With a body id, only that body is missing from
  the frames (as ``lost_body`` with ``mode: absent``).
* ``lost_body``: ``mode`` ``"invalid"`` (default: the body stays in the frame
  with tracking_valid false and its last tracked pose, as Motive streams an
  occluded rigid body) or ``"absent"`` (not in the frame at all).
* ``rate``: ``rate_hz`` > 0 from the first frame at or after ``at_s``; back
  to the base rate at ``until_s`` if given.
* ``glitch``: the reported pose is offset by ``dx_m``, ``dy_m``, ``dyaw_rad``
  (default 0; the yaw is re-wrapped) and still marked valid, for ``frames``
  frames from ``at_s`` (default 1) or for the window up to ``until_s``.
* ``noise``: per-axis standard deviation ``position_m`` (x and y, metres)
  and/or ``yaw_rad`` replaces the body's setting in the window.
* ``latency``: ``latency_s`` >= 0 replaces the delivery latency of frames
  stamped in the window (body ``all`` only).

The names of :mod:`hil_tests.faults` (the whole harness's script) are
accepted too: ``mocap_dropout``, ``mocap_noise``, ``mocap_latency``, and its
``Fault`` objects. Overlapping ``rate``, ``noise`` and ``latency`` windows:
the one that started last wins; overlapping glitches add up.

Bad input raises :class:`MocapFaultError`, one line naming the entry and the
field: ``mocap fault 2 (glitch): dyaw_rad: must be a finite number, got 'pi'``.
"""

import math

from ground_station.errors import FlotillaError

KINDS = ("dropout", "lost_body", "rate", "glitch", "noise", "latency")
ALIASES = {"mocap_dropout": "dropout", "mocap_noise": "noise", "mocap_latency": "latency"}
# kind -> {field: (checker name, default)}; every kind also takes at_s, until_s, kind
FIELDS = {
    "dropout": {"body": ("body", "all")},
    "lost_body": {"body": ("body", "all"), "mode": ("mode", "invalid")},
    "rate": {"body": ("all_only", "all"), "rate_hz": ("positive", None)},
    "glitch": {"body": ("body", "all"), "dx_m": ("number", 0.0), "dy_m": ("number", 0.0),
               "dyaw_rad": ("number", 0.0), "frames": ("count", None)},
    "noise": {"body": ("body", "all"), "position_m": ("non_negative", None),
              "yaw_rad": ("non_negative", None)},
    "latency": {"body": ("all_only", "all"), "latency_s": ("non_negative", None)},
}
REQUIRED = {"rate": ("rate_hz",), "latency": ("latency_s",)}
LOST_MODES = ("invalid", "absent")


class MocapFaultError(FlotillaError, ValueError):
    exit_status = 2


def _as_dict(entry):
    """A plain dict from a dict or a hil_tests.faults.Fault (kind, at_s, until_s, params)."""
    if isinstance(entry, dict):
        return entry
    if all(hasattr(entry, a) for a in ("kind", "at_s", "until_s", "params")):
        d = {"kind": entry.kind, "at_s": entry.at_s, **entry.params}
        if entry.until_s is not None:
            d["until_s"] = entry.until_s
        return d
    return entry


def _check(where, name, how, value, bodies):
    if how in ("body", "all_only"):
        if value == "all":
            return "all"
        if how == "all_only":
            raise MocapFaultError(f"{where}: {name}: applies to every body, give 'all' or leave it out, not {value!r}")
        if isinstance(value, bool) or value not in bodies:
            known = ", ".join(str(b) for b in bodies)
            raise MocapFaultError(f"{where}: {name}: {value!r} is not a rigid body of the mocap ({known} or 'all')")
        return value
    if how == "mode":
        if value not in LOST_MODES:
            raise MocapFaultError(f"{where}: {name}: must be 'invalid' or 'absent', got {value!r}")
        return value
    if how == "count":
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise MocapFaultError(f"{where}: {name}: must be a whole number >= 1, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MocapFaultError(f"{where}: {name}: must be a finite number, got {value!r}")
    if how == "positive" and value <= 0:
        raise MocapFaultError(f"{where}: {name}: must be > 0, got {value!r}")
    if how == "non_negative" and value < 0:
        raise MocapFaultError(f"{where}: {name}: must be >= 0, got {value!r}")
    return float(value)


def validate_faults(faults, bodies):
    """A list of normalised fault dicts (every field filled, ``index`` added), or MocapFaultError."""
    if faults is None:
        return []
    if isinstance(faults, (str, bytes, dict)) or not hasattr(faults, "__iter__"):
        raise MocapFaultError(f"mocap faults: must be a list of entries, got {type(faults).__name__}")
    bodies = tuple(bodies)
    out = []
    for i, raw in enumerate(faults):
        entry = _as_dict(raw)
        if not isinstance(entry, dict):
            raise MocapFaultError(f"mocap fault {i}: must be a mapping {{at_s, kind, ...}}, got {raw!r}")
        kind = ALIASES.get(entry.get("kind"), entry.get("kind"))
        where = f"mocap fault {i} ({kind})" if kind in KINDS else f"mocap fault {i}"
        if kind not in KINDS:
            raise MocapFaultError(f"{where}: kind: unknown {entry.get('kind')!r}; known: {', '.join(KINDS)}")
        spec = FIELDS[kind]
        unknown = sorted(set(entry) - set(spec) - {"kind", "at_s", "until_s"}, key=str)
        if unknown:
            raise MocapFaultError(f"{where}: {unknown[0]}: not a field of {kind} "
                                  f"(fields: at_s, until_s, {', '.join(spec)})")
        if "at_s" not in entry:
            raise MocapFaultError(f"{where}: at_s: missing (required)")
        at_s = _check(where, "at_s", "non_negative", entry["at_s"], bodies)
        until_s = entry.get("until_s")
        if until_s is not None:
            until_s = _check(where, "until_s", "number", until_s, bodies)
            if until_s <= at_s:
                raise MocapFaultError(f"{where}: until_s: {until_s:g} must be after at_s {at_s:g}")
        for name in REQUIRED.get(kind, ()):
            if name not in entry:
                raise MocapFaultError(f"{where}: {name}: missing (required for {kind})")
        f = {"index": i, "kind": kind, "at_s": at_s, "until_s": until_s}
        for name, (how, default) in spec.items():
            f[name] = _check(where, name, how, entry[name], bodies) if name in entry else default
        if kind == "noise" and f["position_m"] is None and f["yaw_rad"] is None:
            raise MocapFaultError(f"{where}: position_m: give position_m and/or yaw_rad")
        if kind == "glitch":
            if f["frames"] is not None and until_s is not None:
                raise MocapFaultError(f"{where}: frames: give frames or until_s, not both")
            if f["frames"] is None and until_s is None:
                f["frames"] = 1
        if kind == "dropout" and f["body"] != "all":     # one body missing = that body absent
            f.update(kind="lost_body", mode="absent")
        out.append(f)
    return out


def active(fault, t_s):
    """Whether a normalised fault's window holds frame timestamp ``t_s``."""
    return fault["at_s"] <= t_s and (fault["until_s"] is None or t_s < fault["until_s"])


def random_faults(rng, duration_s, bodies, lost_per_min=0.0, lost_mean_s=0.5, glitches_per_min=0.0,
                  glitch_dyaw_rad=math.pi, dropouts_per_min=0.0, dropout_mean_s=0.1):
    """A random script (plain data, the same for the same Generator state).

    Per body: lost-body windows (Poisson starts at ``lost_per_min``, lengths
    exponential with mean ``lost_mean_s``) and one-frame glitches flipping the
    yaw by ``glitch_dyaw_rad`` (a marker swap) at ``glitches_per_min``; for
    the whole frame: dropout windows at ``dropouts_per_min``, mean length
    ``dropout_mean_s``. Feed the result to VirtualMocap(faults=...).
    """
    out = []

    def starts(per_min):
        t, times = 0.0, []
        if per_min <= 0:
            return times
        while True:
            t += float(rng.exponential(60.0 / per_min))
            if t >= duration_s:
                return times
            times.append(t)

    for body in bodies:
        for t in starts(lost_per_min):
            out.append({"at_s": t, "until_s": t + float(rng.exponential(lost_mean_s)) + 1e-3,
                        "kind": "lost_body", "body": body})
        for t in starts(glitches_per_min):
            out.append({"at_s": t, "kind": "glitch", "body": body, "dyaw_rad": glitch_dyaw_rad, "frames": 1})
    for t in starts(dropouts_per_min):
        out.append({"at_s": t, "until_s": t + float(rng.exponential(dropout_mean_s)) + 1e-3, "kind": "dropout"})
    return out
