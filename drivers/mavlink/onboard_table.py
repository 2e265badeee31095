"""The onboard constants table: message ids, CRC_EXTRA and wire layouts for MicroPython.

``python -m drivers.mavlink.codegen --lang onboard-table --out FILE.py`` writes a
module with no imports, no typing, no dataclasses: plain ints, strings, tuples
and dicts, importable by MicroPython and CPython alike. Everything in it is
read from the generated dialect module (``drivers.mavlink.dialect()``); only
the base (non-extension) payload length comes from pymavlink's XML parser.

Contents of the written module (``NAME`` = upper-case message name)::

    DIALECT_HASH            cache key of the XML set the table was made from
    MSG_ID_NAME             message id
    CRC_EXTRA_NAME          CRC_EXTRA byte
    LEN_NAME                full payload length (bytes, all extension fields)
    MIN_LEN_NAME            payload length without extension fields
    FORMAT_NAME             struct format of the full payload, wire order,
                            little-endian, arrays expanded ("<hhhh...HB")
    FIELDS_NAME             ((field, struct code, count, byte offset), ...) in wire order
    MESSAGES                {msgid: (name, crc_extra, length, min_length, format, fields)}
    CRC_EXTRA               {msgid: crc_extra}
    <enum entries>          e.g. MAV_CMD_NAV_LOITER_UNLIM = 17, FLOTILLA_BOAT_STATE_GO = 1
    <protocol constants>    GCS_SYSTEM_ID, POSE_SLOTS, POSE_EMPTY, YAW_SCALE, ...
    SWITCH_<constant>       onboard switching limits (SWITCH_MAX_TASKS, SWITCH_COUNTS_TIMEOUT_MS, ...)

Unpacking on the boat: zero-pad the received payload to ``LEN_NAME`` (MAVLink 2
truncates trailing zero bytes) and ``struct.unpack(FORMAT_NAME, payload)``;
the values come out in the order of ``FIELDS_NAME`` (an array field gives
``count`` consecutive values).
"""

import struct
from pathlib import Path

from . import dialect, messages
from .codegen import DIALECT_XML, cache_key, dialect_sources

ONBOARD_MESSAGES = ("HEARTBEAT", "COMMAND_INT", "COMMAND_ACK",
                    "FLOTILLA_POSE_RELAY", "FLOTILLA_BOAT_STATUS",
                    "FLOTILLA_SWITCH_TASKS", "FLOTILLA_SWITCH_EDGES", "FLOTILLA_COUNTS",
                    "FLOTILLA_SWITCH")
ONBOARD_ENUMS = ("MAV_RESULT", "MAV_STATE", "FLOTILLA_BOAT_STATE", "FLOTILLA_FAILSAFE",
                 "FLOTILLA_COUNTS_FLAGS")
ONBOARD_NAMES = (
    "MAV_CMD_NAV_LOITER_UNLIM", "MAV_CMD_DO_FLIGHTTERMINATION", "MAV_CMD_COMPONENT_ARM_DISARM",
    "MAV_CMD_DO_PAUSE_CONTINUE", "MAV_FRAME_LOCAL_ENU", "MAV_TYPE_SURFACE_BOAT", "MAV_TYPE_GCS",
    "MAV_AUTOPILOT_GENERIC", "MAV_AUTOPILOT_INVALID", "MAV_MODE_FLAG_CUSTOM_MODE_ENABLED",
    "MAV_MODE_FLAG_SAFETY_ARMED", "MAV_MODE_FLAG_GUIDED_ENABLED",
)
PROTOCOL_CONSTANTS = (
    "GCS_SYSTEM_ID", "GCS_COMPONENT_ID", "BOAT_COMPONENT_ID", "POSE_SLOTS", "POSE_EMPTY",
    "YAW_SCALE", "COMMAND_XY_SCALE", "TASK_NONE", "CUSTOM_MODE_STATE_SHIFT",
    "CUSTOM_MODE_TASK_SHIFT", "CUSTOM_MODE_FAILSAFE_SHIFT",
)
# onboard switching (drivers/mavlink/switching.py), as SWITCH_<NAME>
SWITCHING_CONSTANTS = ("MAX_TASKS", "MAX_EDGES", "EDGES_PER_MESSAGE", "COUNTS_TIMEOUT_MS",
                       "SWITCH_REPORT_REPEATS")
FRAMING = {"MAVLINK_STX": 0xFD, "MAVLINK_HEADER_LEN": 10, "MAVLINK_CRC_LEN": 2,
           "MAVLINK_SIGNATURE_LEN": 13, "MAVLINK_IFLAG_SIGNED": 1}

_CODES = {"int8_t": "b", "uint8_t": "B", "char": "s", "int16_t": "h", "uint16_t": "H",
          "int32_t": "i", "uint32_t": "I", "int64_t": "q", "uint64_t": "Q",
          "float": "f", "double": "d", "uint8_t_mavlink_version": "B"}


def _class_for(d, name):
    return d.mavlink_map[getattr(d, f"MAVLINK_MSG_ID_{name}")]


def _min_lengths():
    """Base payload lengths by message name, from pymavlink's own XML parser."""
    import contextlib
    import io
    import tempfile

    from pymavlink.generator import mavparse

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for fname, data in dialect_sources(DIALECT_XML):
            (Path(tmp) / fname).write_bytes(data)
        for fname, _ in dialect_sources(DIALECT_XML):
            with contextlib.redirect_stdout(io.StringIO()):  # mavparse prints warnings
                xml = mavparse.MAVXML(str(Path(tmp) / fname), "2.0")
            for m in xml.message:
                out[m.name] = m.wire_min_length
    return out


def message_layout(cls):
    """``(format, fields)`` of a generated message class in wire order."""
    fields = []
    fmt = "<"
    offset = 0
    for name in cls.ordered_fieldnames:
        i = cls.fieldnames.index(name)
        ctype = cls.fieldtypes[i]
        count = cls.array_lengths[i] or 1
        code = _CODES[ctype]
        if code == "s":
            fmt += f"{count}s"
            size = count
        else:
            fmt += code * count
            size = struct.calcsize("<" + code) * count
        fields.append((name, code, count, offset))
        offset += size
    if struct.calcsize(fmt) != cls.unpacker.size:
        raise RuntimeError(f"{cls.msgname}: layout {fmt} disagrees with the generated unpacker")
    return fmt, tuple(fields)


def build_table(names=ONBOARD_MESSAGES):
    """The table as a dict ``{constant name: value}`` (what the module will hold)."""
    d = dialect()
    mins = _min_lengths()
    table = {"DIALECT_HASH": cache_key()}
    table.update(FRAMING)
    msgs, crcs = {}, {}
    for name in names:
        cls = _class_for(d, name)
        fmt, fields = message_layout(cls)
        table[f"MSG_ID_{name}"] = cls.id
        table[f"CRC_EXTRA_{name}"] = cls.crc_extra
        table[f"LEN_{name}"] = cls.unpacker.size
        table[f"MIN_LEN_{name}"] = mins[name]
        table[f"FORMAT_{name}"] = fmt
        table[f"FIELDS_{name}"] = fields
        msgs[cls.id] = (name, cls.crc_extra, cls.unpacker.size, mins[name], fmt, fields)
        crcs[cls.id] = cls.crc_extra
    table["MESSAGES"] = msgs
    table["CRC_EXTRA"] = crcs
    for enum in ONBOARD_ENUMS:
        for value, entry in sorted(d.enums[enum].items()):
            if not entry.name.endswith("_ENUM_END"):
                table[entry.name] = value
    for name in ONBOARD_NAMES:
        table[name] = getattr(d, name)
    for name in PROTOCOL_CONSTANTS:
        table[name] = getattr(messages, name)
    from . import switching

    for name in SWITCHING_CONSTANTS:
        table[name if name.startswith("SWITCH_") else "SWITCH_" + name] = getattr(switching, name)
    return table


def render_table(table):
    lines = [
        "# Flotilla MAVLink constants for the onboard code. GENERATED by",
        "#   python -m drivers.mavlink.codegen --lang onboard-table",
        "# from drivers/mavlink/flotilla.xml via pymavlink's mavgen. Do not edit.",
        "# MicroPython-compatible: no imports, plain ints/strings/tuples/dicts.",
        "",
    ]
    for key, value in table.items():
        lines.append(f"{key} = {value!r}")
    return "\n".join(lines) + "\n"


def write_onboard_table(path, names=ONBOARD_MESSAGES):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render_table(build_table(names)))
    return path
