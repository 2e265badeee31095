"""Fault scripts: what fails when, in simulated seconds.

A fault script is YAML (or JSON) with one key, ``faults``, a list of entries::

    faults:
      - {at_s: 20, until_s: 22, kind: mocap_dropout, body: all}
      - {at_s: 40, until_s: 45, kind: link_down, node: boat2}
      - {at_s: 60, kind: glitch, body: 3, dx_m: 0.5}
      - {at_s: 80, until_s: 100, kind: boat_off, boat: boat1}
      - {at_s: 90, until_s: 90.2, kind: uart_corrupt, node: station, p: 0.1}

Every entry has ``at_s`` (>= 0) and ``kind``; ``until_s`` (> at_s) where the
kind lasts. The kinds, who carries them out, and their own fields are in
``KINDS``. Bad input is one line naming the file, the entry and the field:
``faults.yaml: faults[2].kind: unknown kind 'dropot' (did you mean 'dropout'?)``.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path

from ground_station.errors import FlotillaError

MAX_SCRIPT_BYTES = 1 << 20


class FaultScriptError(FlotillaError):
    exit_status = 2


# kind -> (subsystem, needs until_s, {field: type})  types: "body", "node", "boat",
# "number", "prob", "int"
KINDS = {
    # virtual motion capture (hil_tests.mocap)
    "mocap_dropout": ("mocap", True, {"body": "body"}),
    "lost_body": ("mocap", True, {"body": "body", "mode": "mode"}),
    "rate": ("mocap", False, {"rate_hz": "number"}),
    "glitch": ("mocap", False, {"body": "body", "dx_m": "number", "dy_m": "number",
                                "dyaw_rad": "number", "frames": "int"}),
    "mocap_noise": ("mocap", True, {"body": "body", "position_m": "number", "yaw_rad": "number"}),
    "mocap_latency": ("mocap", True, {"latency_s": "number"}),
    # the air (hil_tests.air)
    "loss": ("air", True, {"node": "node", "p": "prob"}),
    "burst_loss": ("air", True, {"node": "node", "p_enter": "prob", "p_leave": "prob"}),
    "corrupt": ("air", True, {"node": "node", "p": "prob"}),
    "air_latency": ("air", True, {"node": "node", "latency_s": "number"}),
    "link_down": ("air", True, {"node": "node"}),
    "uart_corrupt": ("air", True, {"node": "node", "p": "prob"}),   # bytes on the node's UART
    # the ground-station stand-in (hil_tests.station)
    "heartbeat_off": ("station", True, {}),
    "poses_off": ("station", True, {}),
    # boats
    "boat_off": ("boat", True, {"boat": "boat"}),
}


@dataclass(frozen=True)
class Fault:
    index: int
    kind: str
    subsystem: str
    at_s: float
    until_s: float | None
    params: dict = field(default_factory=dict)

    def active(self, t_s):
        if self.until_s is None:
            return t_s >= self.at_s
        return self.at_s <= t_s < self.until_s


def _hint(word, options):
    close = difflib.get_close_matches(str(word), list(options), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else f"; known: {', '.join(sorted(options))}"


def _number(where, v, lo=None, hi=None):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise FaultScriptError(f"{where}: must be a finite number, got {v!r}")
    if lo is not None and v < lo or hi is not None and v > hi:
        raise FaultScriptError(f"{where}: {v!r} outside {lo}..{hi}")
    return float(v)


def parse_faults(data, where="faults", bodies=(), nodes=(), boats=()):
    """Validated ``[Fault]`` (sorted by at_s, then file order) from plain data.

    ``bodies`` (rigid body ids), ``nodes`` (radio node names: boat names and
    ``station``) and ``boats`` (boat names), when given, are checked.
    """
    if data is None:
        return []
    if not isinstance(data, dict) or set(data) - {"faults", "commands"}:
        extra = sorted(set(data) - {"faults", "commands"}) if isinstance(data, dict) else None
        raise FaultScriptError(f"{where}: must be a mapping of 'faults' (and 'commands')"
                               + (f" (unknown {extra[0]!r})" if extra else ""))
    items = data.get("faults") or []
    if not isinstance(items, list):
        raise FaultScriptError(f"{where}: faults: must be a list of entries")
    out = []
    for i, item in enumerate(items):
        at = f"{where}: faults[{i}]"
        if not isinstance(item, dict):
            raise FaultScriptError(f"{at}: must be a mapping {{at_s: ..., kind: ...}}")
        kind = item.get("kind")
        if kind not in KINDS:
            raise FaultScriptError(f"{at}.kind: unknown kind {kind!r}{_hint(kind, KINDS)}")
        subsystem, lasting, spec = KINDS[kind]
        if "at_s" not in item:
            raise FaultScriptError(f"{at}.at_s: missing (required)")
        at_s = _number(f"{at}.at_s", item["at_s"], 0)
        until = item.get("until_s")
        if lasting and until is None:
            raise FaultScriptError(f"{at}.until_s: missing ({kind} lasts: give its end)")
        if not lasting and until is not None:
            raise FaultScriptError(f"{at}.until_s: {kind} is a single event, it takes no until_s")
        if until is not None:
            until = _number(f"{at}.until_s", until)
            if until <= at_s:
                raise FaultScriptError(f"{at}.until_s: {until:g} must be after at_s {at_s:g}")
        params = {}
        for key, value in item.items():
            if key in ("kind", "at_s", "until_s"):
                continue
            if key not in spec:
                raise FaultScriptError(f"{at}.{key}: {kind} takes no {key!r}{_hint(key, spec)}")
            params[key] = _value(f"{at}.{key}", spec[key], value, bodies, nodes, boats)
        out.append(Fault(i, kind, subsystem, at_s, until, params))
    return sorted(out, key=lambda f: (f.at_s, f.index))


def _value(where, kind, value, bodies, nodes, boats):
    if kind == "number":
        return _number(where, value)
    if kind == "prob":
        return _number(where, value, 0.0, 1.0)
    if kind == "mode":
        if value not in ("invalid", "absent"):
            raise FaultScriptError(f"{where}: must be invalid (tracked false) or absent, got {value!r}")
        return value
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise FaultScriptError(f"{where}: must be a whole number >= 1, got {value!r}")
        return value
    if kind == "body":
        if value == "all":
            return "all"
        if isinstance(value, bool) or not isinstance(value, int) or (bodies and value not in bodies):
            raise FaultScriptError(f"{where}: {value!r} is not a rigid body of the mission"
                                   + (f" ({', '.join(map(str, sorted(bodies)))} or all)" if bodies else ""))
        return value
    names = nodes if kind == "node" else boats
    if kind == "node" and value == "all":
        return "all"
    if not isinstance(value, str) or (names and value not in names):
        raise FaultScriptError(f"{where}: {value!r} is not a {'radio node' if kind == 'node' else 'boat'}"
                               f" of the mission{_hint(value, names) if names else ''}")
    return value


COMMANDS = ("go", "estop", "resume", "hold", "continue")


def parse_commands(data, where="script", boats=(), tasks=()):
    """The scripted station's commands (``commands:`` of a script), validated, by time.

    Entry: ``{at_s, send: go|estop|resume|hold|continue, boat: NAME|all,
    task: NAME (go only), clockwise: bool, radius_m}``. The daemon's
    allocator takes this role in a real mission.
    """
    items = (data or {}).get("commands") or [] if isinstance(data, dict) else None
    if not isinstance(items, list):
        raise FaultScriptError(f"{where}: commands: must be a list of entries")
    out = []
    for i, item in enumerate(items):
        at = f"{where}: commands[{i}]"
        if not isinstance(item, dict):
            raise FaultScriptError(f"{at}: must be a mapping {{at_s: ..., send: ...}}")
        known = {"at_s", "send", "boat", "task", "clockwise", "radius_m"}
        for key in item:
            if key not in known:
                raise FaultScriptError(f"{at}.{key}: unknown key{_hint(key, known)}")
        if item.get("send") not in COMMANDS:
            raise FaultScriptError(f"{at}.send: must be one of {', '.join(COMMANDS)}, got "
                                   f"{item.get('send')!r}")
        if "at_s" not in item:
            raise FaultScriptError(f"{at}.at_s: missing (required)")
        ev = {"at_s": _number(f"{at}.at_s", item["at_s"], 0), "send": item["send"],
              "boat": item.get("boat", "all")}
        if ev["boat"] != "all" and boats and ev["boat"] not in boats:
            raise FaultScriptError(f"{at}.boat: {ev['boat']!r} is not a boat of the mission"
                                   f"{_hint(ev['boat'], boats)}")
        if ev["send"] == "go":
            if "task" not in item:
                raise FaultScriptError(f"{at}.task: missing (go needs a task)")
            if tasks and item["task"] not in tasks:
                raise FaultScriptError(f"{at}.task: {item['task']!r} is not a task of the mission"
                                       f"{_hint(item['task'], tasks)}")
            ev["task"] = item["task"]
            ev["clockwise"] = bool(item.get("clockwise", False))
            if "radius_m" in item:
                ev["radius_m"] = _number(f"{at}.radius_m", item["radius_m"], 0.01, 5.0)
        out.append(ev)
    return sorted(out, key=lambda e: e["at_s"])


def read_script(path):
    """Plain data of a script file (YAML or JSON), bounded in size; one-line errors."""
    import yaml

    p = Path(path)
    try:
        if not p.is_file():
            raise FaultScriptError(f"{p}: not a regular file")
        if p.stat().st_size > MAX_SCRIPT_BYTES:
            raise FaultScriptError(f"{p}: {p.stat().st_size} bytes, a fault script is at most 1 MiB")
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise FaultScriptError(f"{p}: cannot read ({err.strerror})") from None
    except UnicodeDecodeError:
        raise FaultScriptError(f"{p}: not UTF-8 text") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        line = f":{mark.line + 1}" if mark else ""
        raise FaultScriptError(f"{p}{line}: not valid YAML ({getattr(err, 'problem', err)})") from None
    return data


def load_faults(path, **known):
    """Read and validate a fault script file (YAML or JSON)."""
    return parse_faults(read_script(path), where=str(path), **known)
